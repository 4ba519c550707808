"""Scenes: the :class:`Scene` a renderer draws, the registry of built-in scenes, and user meshes.

Each built-in scene is one module of this package (``ball``, ``girl``, ``tableset``, ``tree``: the
paper's four test scenes, built procedurally as triangle meshes) whose builder ``(seed) -> Scene``
is added by one :func:`register` call at its end; :func:`registered_scenes` imports every public module of
the package (every folder of ``renderers.scenes.__path__``) and every module an ``envstrata.scenes``
entry point names (:func:`pipeline.core.plugins.load_modules`), so a new scene is one new file:
``get_scene``, :func:`scene_names` and the command line's ``--scene`` take it from here.

Scenes are in metres, +Y up, the ground (when present) is the plane y = 0, drawn as a
square of half-size ``ground_extent`` and intersected analytically by the ray caster
(it is not part of the triangle mesh). Geometry depends only on the name and seed,
never on the image resolution. :func:`get_scene` caches built scenes.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np

from pipeline.core.errors import EnvstrataError, first_line
from pipeline.core.plugins import load_modules

from ..camera import Camera
from ..primitives import Part, merge

#: The entry-point group of scene plug-ins: each entry names a module that calls :func:`register`.
ENTRY_POINT_GROUP = "envstrata.scenes"
#: The rank of a scene registered without one: after the built-in ones, by name.
DEFAULT_RANK = 1000
#: File suffixes :func:`get_scene` reads as a mesh (:func:`load_mesh`).
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")


@dataclass(eq=False)
class Scene:
    """A triangle mesh with shading normals, an optional ground plane and a default camera.

    Attributes:
        name: scene name (or the mesh file's stem).
        vertices: (V, 3) float32 positions, metres.
        faces: (F, 3) int32 vertex indices.
        corner_normals: (F, 3, 3) float32 unit shading normal at each face corner.
        camera: the default viewpoint (view 0).
        ground: True when the plane y = 0 is part of the scene.
        ground_extent: half-size of the ground square, metres.
        occluders: False when no point of the scene can shadow another (a single convex
            closed mesh and no ground): the ray caster then casts no shadow rays.
        orbit_elevation: (min, max) camera elevation in degrees for :func:`orbit_views`.
        seed: the seed the geometry was drawn with.
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    corner_normals: np.ndarray
    camera: Camera
    ground: bool = True
    ground_extent: float = 20.0
    occluders: bool = True
    orbit_elevation: tuple[float, float] = (8.0, 40.0)
    seed: int = 0
    _key: str = field(default="", repr=False)

    @property
    def triangle_count(self) -> int:
        return int(self.faces.shape[0])

    @property
    def key(self) -> str:
        """Content hash identifying the geometry (for the ground-truth cache)."""
        if not self._key:
            h = hashlib.sha256()
            for a in (self.vertices, self.faces, self.corner_normals):
                h.update(np.ascontiguousarray(a).tobytes())
            h.update(f"{self.ground}:{self.ground_extent}:{self.occluders}".encode())
            self._key = f"{self.name}-{h.hexdigest()[:16]}"
        return self._key

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)


def scene_from_parts(name: str, parts: list[Part], camera: Camera, seed: int = 0, **kwargs) -> Scene:
    vertices, faces, normals = merge(parts)
    return Scene(name, vertices, faces, normals, camera, seed=seed, **kwargs)


@dataclass(frozen=True)
class SceneInfo:
    """A registered scene: its name and builder."""

    name: str
    #: ``(seed) -> Scene``: the geometry may depend on the seed, never on the image size.
    build: Callable[[int], Scene]
    #: Listing position (lowest first) of :func:`registered_scenes`.
    rank: int = DEFAULT_RANK


_REGISTRY: dict[str, SceneInfo] = {}


def register(name: str, build: Callable[[int], Scene], *, rank: int = DEFAULT_RANK) -> None:
    """Add a scene under ``name`` (one call at the end of its module)."""
    if name in _REGISTRY:
        raise RuntimeError(f"scene {name!r} registered twice")
    _REGISTRY[name] = SceneInfo(name, build, rank)


def registered_scenes() -> dict[str, SceneInfo]:
    """Every registered scene by name, in listing order (``rank``, then name)."""
    load_modules(__package__, ENTRY_POINT_GROUP)
    return {info.name: info for info in sorted(_REGISTRY.values(), key=lambda info: (info.rank, info.name))}


def scene_names() -> tuple[str, ...]:
    """The names :func:`get_scene` accepts, in listing order."""
    return tuple(registered_scenes())


def scene_help() -> str:
    """What a ``--scene`` option takes, in words."""
    return f"{', '.join(scene_names())} or a mesh file (.obj, .ply)"


# --------------------------------------------------------------------------- user meshes


def _obj_has_index_zero(path: Path) -> bool:
    """Whether an OBJ file's faces use index 0, which OBJ does not have (its indices start at 1)."""
    if path.suffix.lower() != ".obj":
        return False
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            words = line.split()
            if words and words[0] == "f" and any(v.split("/")[0] == "0" for v in words[1:]):
                return True
    return False


def load_mesh(path: str | os.PathLike, height: float = 1.0, ground: bool = True) -> Scene:
    """Load an OBJ/PLY (anything trimesh reads) scaled to ``height`` metres, standing on y = 0.

    The mesh is centred over the origin in x and z, and the default camera frames its
    bounding sphere from the front-right, slightly above.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise EnvstrataError(f"{path}: no such mesh file")
    if _obj_has_index_zero(path):  # trimesh would read it as other vertices, silently
        raise EnvstrataError(f"{path}: a face uses vertex index 0; OBJ counts vertices from 1")
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for bad files
        raise EnvstrataError(f"{path}: cannot read mesh ({first_line(exc)})") from None
    vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64)
    if len(faces) == 0 or not np.isfinite(vertices).all():
        raise EnvstrataError(f"{path}: the mesh has no triangles or non-finite vertices")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise EnvstrataError(f"{path}: a face refers to a vertex that does not exist")
    corners = vertices[faces]
    areas = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    if not (areas > 0).any():
        raise EnvstrataError(f"{path}: every triangle of the mesh is degenerate (zero area)")
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    extent = float(hi[1] - lo[1]) or float((hi - lo).max())
    if extent <= 0:
        raise EnvstrataError(f"{path}: the mesh has zero size")
    scale = height / extent
    centre = np.array([(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2])
    part = Part((vertices - centre) * scale, faces)
    radius = float(np.linalg.norm((hi - lo) * scale) / 2)
    target = (0.0, float((hi[1] - lo[1]) * scale / 2), 0.0)
    distance = radius / math.tan(math.radians(20.0)) * 1.15
    eye = np.add(target, distance * np.array([0.35, 0.3, 0.89]))
    camera = Camera(eye=tuple(float(v) for v in eye), target=target, fov_deg=40.0)
    return scene_from_parts(path.stem, [part], camera, ground=ground, ground_extent=12.0 * max(radius, 1e-3))


@lru_cache(maxsize=16)
def _cached(name: str, seed: int) -> Scene:
    return registered_scenes()[name].build(seed)


def get_scene(scene: "str | Scene", seed: int = 0) -> Scene:
    """A built-in scene by name (cached), a mesh file path (.obj/.ply/...), or a Scene as is."""
    if isinstance(scene, Scene):
        return scene
    if not isinstance(scene, str):
        raise EnvstrataError(
            f"scene must be a name ({', '.join(scene_names())}), a mesh path or a Scene, got {type(scene).__name__}"
        )
    if scene in registered_scenes():
        return _cached(scene, int(seed))
    if Path(scene).suffix.lower() in MESH_SUFFIXES:
        return load_mesh(scene)
    raise EnvstrataError(f"unknown scene {scene!r}; use one of {scene_help()}")
