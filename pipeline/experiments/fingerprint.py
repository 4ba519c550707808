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
    """The scene's geometry hash, the bytes of its mesh file (when it is one) and the camera
    of ``settings.view``, as JSON values. Raises EnvstrataError for an unknown scene or view."""
    from renderers.camera import view_camera  # the renderer's own definitions of both
    from renderers.scenes import get_scene

    scene = get_scene(settings.scene)
    record = {"scene": scene.key, "camera": dataclasses.asdict(view_camera(scene, settings.view))}
    path = Path(settings.scene)
    if path.is_file():
        record["scene_file"] = {"bytes": path.stat().st_size, "sha256": file_sha256(path)}
    return json.loads(json.dumps(record))  # tuples as lists: as run.json gives it back


def changed_inputs(stored: dict, now: dict) -> str:
    """Which of two :func:`run_inputs` records differ, in words."""
    names = {"scene": "the scene's geometry", "camera": "the camera", "scene_file": "the mesh file's content"}
    return ", ".join(names.get(k, k) for k in sorted({*stored, *now}) if stored.get(k) != now.get(k))


class FrameRecords:
    """The input record of each frame of a run (``records``: frame → record, as JSON values):
    what identifies its input — the map as sampled, and a sweep cell's overrides."""

    def __init__(self, frames: Sequence[Frame]):
        self.frames = list(frames)
        self.records: dict[str, dict] = {}

    def loaded(self, frame: Frame, radiance: torch.Tensor) -> dict:
        """Record (and return) ``frame``'s input, loaded as ``radiance`` (3, H, W)."""
        record = {
            "sha256": content_hash(radiance),
            "size": [int(radiance.shape[-1]), int(radiance.shape[-2])],
            "overrides": frame.overrides,
            "columns": frame.columns,
        }
        self.records[frame.name] = json.loads(json.dumps(record))  # as stored
        return self.records[frame.name]

    def check(self, folder: "ResultFolder", is_complete: Callable[[str], bool]) -> None:
        """Load every complete frame again and refuse one whose input is not the one it was computed from."""
        for frame in self.frames:
            if not is_complete(frame.name):
                continue
            stored = folder.read_input_record(frame.name)
            now = self.loaded(frame, frame.load())
            if now == stored:
                continue
            if now["size"] != stored.get("size"):
                what = "a {}x{} map then, {}x{} now".format(*stored.get("size", ["?", "?"]), *now["size"])
            elif now["sha256"] != stored.get("sha256"):
                what = f"map content sha256 {str(stored.get('sha256'))[:12]}… then, {now['sha256'][:12]}… now"
            else:
                what = "other sweep settings of the frame"
            raise EnvstrataError(
                f"{folder.root}: frame {frame.name} was computed from another input ({what}: another "
                "file, map size or --sanitize); use a new --out folder or the same input"
            )
