"""What identifies a run's inputs beyond its settings: the content of the scene and its camera,
recorded in ``run.json`` under ``inputs`` so that a resume with a rewritten mesh file (same
name, other triangles) is refused instead of mixing two scenes in one ``metrics.csv``.

The frames' own inputs (map content, sweep overrides) are fingerprinted frame by frame
(:mod:`pipeline.experiments.runner`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

from .spec import RunSettings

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
