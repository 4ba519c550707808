"""What identifies a run's inputs beyond its settings: the content of the scene and its camera,
recorded in ``run.json`` under ``inputs`` so that a resume with a rewritten mesh file (same
name, other triangles) is refused instead of mixing two scenes in one ``metrics.csv``.

The frames' own inputs (map content, sweep overrides) are fingerprinted frame by frame
(:class:`FrameRecords`, ``frames/<frame>.input.json``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

import torch

from pipeline.core.checks import check_size
from pipeline.core.envmap import content_hash
from pipeline.core.errors import EnvstrataError

from .spec import Frame, RunSettings

if TYPE_CHECKING:  # result_folder names changed_inputs of this module
    from .result_folder import ResultFolder

#: Read files in blocks of this many bytes when hashing them.
_BLOCK = 1 << 20


def file_sha256(path: str | Path) -> str:
    """sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(_BLOCK):
            digest.update(block)
    return digest.hexdigest()


def run_inputs(settings: RunSettings) -> dict:
    """The scene's geometry hash, the bytes of its mesh file (when it is one), the camera of
    ``settings.view`` and the material, as JSON values. Raises EnvstrataError for an unknown
    scene, view or material, a render size or light count below 1: a run is refused before
    it writes anything, so a bad argument leaves no folder that blocks the corrected run."""
    from renderers.camera import view_camera  # the renderer's own definitions of all three
    from renderers.materials import material
    from renderers.scenes import get_scene

    check_size(settings.height, settings.width, "render size (--width, --height)")
    for name in ("n", "runs"):
        value = getattr(settings, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise EnvstrataError(f"{name} must be a positive integer, got {value!r}")
    scene = get_scene(settings.scene)
    record = {
        "scene": scene.key,
        "camera": dataclasses.asdict(view_camera(scene, settings.view)),
        "material": material(settings.material, settings.ks, settings.ns).key(),
    }
    path = Path(settings.scene)
    if path.is_file():
        record["scene_file"] = {"bytes": path.stat().st_size, "sha256": file_sha256(path)}
    return json.loads(json.dumps(record))  # tuples as lists: as run.json gives it back


def changed_inputs(stored: dict, now: dict) -> str:
    """Which of two :func:`run_inputs` records differ, in words."""
    stored, now = (r if isinstance(r, dict) else {} for r in (stored, now))
    names = {
        "scene": "the scene's geometry",
        "camera": "the camera",
        "scene_file": "the mesh file's content",
        "material": "the material",
    }
    return ", ".join(names.get(k, k) for k in sorted({*stored, *now}) if stored.get(k) != now.get(k))


class FrameRecords:
    """The input record of each frame of a run (``records``: frame → record, as JSON values):
    what identifies its input — the map as sampled, a sweep cell's overrides, and in a time
    sequence its predecessor's name and record digest (so, by the chain, every frame before
    it): a frame inserted, removed or changed before a computed frame changes its record,
    as its flicker and the temporal methods' lights depend on what came before."""

    def __init__(self, frames: Sequence[Frame], previous: dict[str, str] | None = None):
        self.frames = list(frames)
        self.previous = previous or {}  # frame → the frame before it (time sequences only)
        self.records: dict[str, dict] = {}
        self._by_name = {f.name: f for f in self.frames}
        self._unloadable: set[str] = set()

    def _link(self, name: str) -> dict:
        """A predecessor as a record holds it: its name and its record's digest (None: it does not load)."""
        if name not in self.records and name not in self._unloadable:
            try:
                self.loaded(self._by_name[name], self._by_name[name].load())
            except EnvstrataError:
                self._unloadable.add(name)
        record = self.records.get(name)
        digest = None if record is None else hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()
        return {"name": name, "sha256": digest}

    def loaded(self, frame: Frame, radiance: torch.Tensor) -> dict:
        """Record (and return) ``frame``'s input, loaded as ``radiance`` (3, H, W)."""
        record = {
            "sha256": content_hash(radiance),
            "size": [int(radiance.shape[-1]), int(radiance.shape[-2])],
            "overrides": frame.overrides,
            "columns": frame.columns,
        }
        if frame.name in self.previous:
            record["previous"] = self._link(self.previous[frame.name])
        self.records[frame.name] = json.loads(json.dumps(record))  # as stored
        return self.records[frame.name]

    def check(self, folder: "ResultFolder", is_complete: Callable[[str], bool]) -> None:
        """Load every complete frame again and refuse one whose input is not the one it was computed from."""
        for k, frame in enumerate(self.frames):
            if not is_complete(frame.name):
                following = self.frames[k + 1].name if k + 1 < len(self.frames) else None
                if following in self.previous and is_complete(following):
                    self._link(frame.name)  # the next frame's record needs this one's
                continue
            stored = folder.read_input_record(frame.name)
            now = self.loaded(frame, frame.load())
            if now == stored:
                continue
            if now["size"] != stored.get("size"):
                what = "a {}x{} map then, {}x{} now".format(*stored.get("size", ["?", "?"]), *now["size"])
            elif now["sha256"] != stored.get("sha256"):
                what = f"map content sha256 {str(stored.get('sha256'))[:12]}… then, {now['sha256'][:12]}… now"
            elif now.get("previous") != stored.get("previous"):
                before, after = (
                    str((r or {}).get("name", "no frame")) for r in (stored.get("previous"), now.get("previous"))
                )
                raise EnvstrataError(
                    f"{folder.root}: frame {frame.name} was computed after another frame than now ("
                    + (f"{before} then, {after} now" if before != after else f"{before} or a frame before it changed")
                    + "): a frame was inserted, removed or changed before it; use a new --out folder"
                )
            else:
                what = "other sweep settings of the frame"
            raise EnvstrataError(
                f"{folder.root}: frame {frame.name} was computed from another input ({what}: another "
                "file, map size or --sanitize); use a new --out folder or the same input"
            )
