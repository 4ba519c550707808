"""The paper's four test scenes, built procedurally as triangle meshes, and user meshes.

- ``ball``: one sphere, no ground — convex, so nothing can shadow anything (Section 4.1);
- ``girl``: a stylised standing girl (head, hair with pigtails, torso, pleated dress,
  arms, hands, legs, feet) on a ground plane (Sections 4.2, 4.4);
- ``tableset``: a round table with four chairs, plates, cups and a fruit bowl on a floor;
- ``tree``: a trunk with seeded random branches and foliage clusters on a ground plane.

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

import numpy as np

from pipeline.core.errors import EnvstrataError, first_line

from .camera import Camera
from .primitives import Part, box, displaced_blob, ellipsoid, lathe, limb, merge, rotation_y, torus_arc

#: Names :func:`get_scene` accepts.
SCENES = ("ball", "girl", "tableset", "tree")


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


def _scene(name: str, parts: list[Part], camera: Camera, seed: int = 0, **kwargs) -> Scene:
    vertices, faces, normals = merge(parts)
    return Scene(name, vertices, faces, normals, camera, seed=seed, **kwargs)


# --------------------------------------------------------------------------- ball


def build_ball(seed: int = 0) -> Scene:
    """A unit sphere at the origin (96 × 192 lat-long tessellation, ~37k triangles)."""
    parts = [ellipsoid((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), rings=96, segments=192)]
    camera = Camera(eye=(0.0, 0.0, 3.6), target=(0.0, 0.0, 0.0), fov_deg=40.0)
    return _scene("ball", parts, camera, seed=seed, ground=False, occluders=False, orbit_elevation=(-60.0, 60.0))


# --------------------------------------------------------------------------- girl


def build_girl(seed: int = 0) -> Scene:
    """A stylised girl about 1.45 m tall facing +Z, standing on the ground (~50k triangles)."""
    parts: list[Part] = []
    for side in (-1.0, 1.0):
        x = 0.085 * side
        # Shoes: flattened ellipsoids, toes towards +Z.
        parts.append(ellipsoid((x, 0.045, 0.03), (0.052, 0.045, 0.11), 16, 32))
        # Legs: shin and thigh, knees slightly apart.
        parts.append(limb((x, 0.07, 0.0), (x * 1.03, 0.40, 0.005), 0.036, 0.043, 24, 6))
        parts.append(limb((x * 1.03, 0.40, 0.005), (x * 0.95, 0.70, 0.0), 0.045, 0.062, 24, 6))
        # Socks' cuffs.
        parts.append(
            lathe([(0.0, 0.0), (0.041, 0.0), (0.043, 0.02), (0.041, 0.04), (0.0, 0.04)], 24).transformed(
                translation=(x, 0.09, 0.0)
            )
        )
        # Arms: puff sleeve, upper arm, forearm, hand.
        shoulder = np.array([0.165 * side, 1.06, 0.0])
        elbow = np.array([0.215 * side, 0.83, 0.03])
        wrist = np.array([0.235 * side, 0.63, 0.07])
        parts.append(ellipsoid(shoulder + [0.01 * side, -0.02, 0.0], (0.07, 0.065, 0.07), 16, 32))
        parts.append(limb(shoulder, elbow, 0.036, 0.031, 20, 5))
        parts.append(limb(elbow, wrist, 0.031, 0.026, 20, 5))
        parts.append(ellipsoid(wrist + [0.005 * side, -0.05, 0.01], (0.028, 0.05, 0.035), 12, 24))
        # Pigtails: a hair tie and a braid hanging behind the shoulders.
        tie = np.array([0.125 * side, 1.31, -0.05])
        parts.append(ellipsoid(tie, (0.035, 0.035, 0.035), 10, 20))
        parts.append(limb(tie, tie + [0.04 * side, -0.12, -0.02], 0.045, 0.05, 20, 5))
        parts.append(limb(tie + [0.04 * side, -0.12, -0.02], tie + [0.05 * side, -0.26, -0.03], 0.05, 0.022, 20, 5))
    # Dress: a pleated skirt from the waist to the knees, and the bodice up to the neck.
    pleats = lambda phi, y: 1.0 + 0.06 * np.clip((0.84 - y) / 0.4, 0.0, 1.0) * np.cos(14.0 * phi)  # noqa: E731
    skirt = [(0.0, 0.47), (0.29, 0.47), (0.305, 0.49), (0.26, 0.58), (0.2, 0.7), (0.15, 0.8), (0.135, 0.86)]
    bodice = [(0.135, 0.86), (0.13, 0.9), (0.145, 0.98), (0.15, 1.04), (0.13, 1.09), (0.07, 1.12), (0.0, 1.125)]
    profile = np.array(skirt + bodice[1:])
    fine = np.stack(
        [np.interp(np.linspace(0, len(profile) - 1, 60), np.arange(len(profile)), profile[:, c]) for c in range(2)], -1
    )
    parts.append(lathe(fine, 112, wobble=pleats).transformed(scale=(1.0, 1.0, 0.8)))
    # Neck and head; the face points along +Z.
    parts.append(limb((0.0, 1.08, 0.0), (0.0, 1.19, 0.0), 0.038, 0.04, 20, 4))
    parts.append(ellipsoid((0.0, 1.29, 0.01), (0.115, 0.128, 0.118), 56, 112))
    parts.append(ellipsoid((0.0, 1.275, 0.122), (0.014, 0.018, 0.018), 8, 16))  # nose
    for side in (-1.0, 1.0):
        parts.append(ellipsoid((0.113 * side, 1.28, 0.0), (0.016, 0.03, 0.02), 8, 16))  # ears
    # Hair: a cap over the back and top of the head, with a fringe above the brow.
    cap = ellipsoid((0.0, 1.3, -0.005), (0.127, 0.14, 0.13), 48, 96)
    v = cap.vertices
    keep = np.all((v[cap.faces, 2] < 0.045) | (v[cap.faces, 1] > 1.335), axis=1)
    parts.append(Part(v, cap.faces[keep]))
    camera = Camera(eye=(0.9, 1.25, 2.75), target=(0.0, 0.66, 0.0), fov_deg=36.0)
    return _scene("girl", parts, camera, seed=seed, ground_extent=12.0)


# --------------------------------------------------------------------------- tableset


def _chair(angle_deg: float, distance: float) -> list[Part]:
    """A chair facing the table centre from ``distance`` at ``angle_deg`` about +Y."""
    local: list[Part] = [box((0.0, 0.45, 0.0), (0.42, 0.04, 0.42))]
    for sx in (-1, 1):
        for sz in (-1, 1):
            local.append(box((0.18 * sx, 0.215, 0.18 * sz), (0.035, 0.43, 0.035)))
        local.append(box((0.18 * sx, 0.72, 0.19), (0.035, 0.5, 0.035)))  # back posts
    for y in (0.62, 0.76, 0.9):
        local.append(box((0.0, y, 0.19), (0.36, 0.05, 0.025)))  # back slats
    rot = rotation_y(angle_deg)
    offset = rot @ np.array([0.0, 0.0, distance])
    return [p.transformed(rot, offset) for p in local]


def _cup(position, angle_deg: float) -> list[Part]:
    wall = [
        (0.0, 0.0),
        (0.028, 0.0),
        (0.036, 0.02),
        (0.041, 0.075),
        (0.042, 0.08),
        (0.037, 0.08),
        (0.034, 0.02),
        (0.025, 0.008),
        (0.0, 0.008),
    ]
    # An arc of 200° in the XY plane, turned to open towards the cup's wall on +X.
    a = math.radians(-100.0)
    turn = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    handle = torus_arc(0.024, 0.006, 200.0, 24, 10).transformed(turn, (0.04, 0.045, 0.0))
    rot = rotation_y(angle_deg)
    pos = np.asarray(position, dtype=np.float64)
    return [lathe(wall, 40).transformed(rot, pos), handle.transformed(rot, pos)]


def build_tableset(seed: int = 0) -> Scene:
    """A round table set for four, with chairs, on a floor (~40k triangles)."""
    top_y = 0.74
    parts: list[Part] = [
        lathe([(0.0, top_y - 0.04), (0.58, top_y - 0.04), (0.6, top_y - 0.02), (0.58, top_y), (0.0, top_y)], 128),
        lathe(
            [
                (0.0, 0.0),
                (0.3, 0.0),
                (0.3, 0.03),
                (0.08, 0.06),
                (0.05, 0.1),
                (0.045, top_y - 0.04),
                (0.0, top_y - 0.04),
            ],
            64,
        ),
    ]
    rng = np.random.default_rng(seed)
    for k in range(4):
        angle = 90.0 * k + 45.0
        parts += _chair(angle, 0.78)
        rot = rotation_y(angle)
        plate_at = rot @ np.array([0.0, top_y, 0.36])
        plate = [(0.0, 0.0), (0.07, 0.0), (0.115, 0.014), (0.12, 0.018), (0.113, 0.018), (0.07, 0.006), (0.0, 0.006)]
        parts.append(lathe(plate, 64).transformed(translation=plate_at))
        parts += _cup(rot @ np.array([0.17, top_y, 0.3]), angle + rng.uniform(-20.0, 20.0))
    # Centrepiece: a bowl of fruit.
    bowl = [
        (0.0, 0.0),
        (0.05, 0.0),
        (0.11, 0.04),
        (0.14, 0.09),
        (0.133, 0.09),
        (0.1, 0.045),
        (0.045, 0.007),
        (0.0, 0.007),
    ]
    parts.append(lathe(bowl, 64).transformed(translation=(0.0, top_y, 0.0)))
    for k in range(6):
        a = 2 * math.pi * k / 6 + rng.uniform(-0.2, 0.2)
        parts.append(ellipsoid((0.065 * math.cos(a), top_y + 0.06, 0.065 * math.sin(a)), (0.037, 0.035, 0.037), 12, 24))
    parts.append(ellipsoid((0.0, top_y + 0.11, 0.0), (0.04, 0.038, 0.04), 12, 24))
    camera = Camera(eye=(1.2, 1.75, 2.2), target=(0.0, 0.42, 0.0), fov_deg=40.0)
    return _scene("tableset", parts, camera, seed=seed, ground_extent=12.0, orbit_elevation=(15.0, 45.0))


# --------------------------------------------------------------------------- tree


def build_tree(seed: int = 0) -> Scene:
    """A trunk with two levels of seeded random branches and lumpy foliage clusters (~45k triangles)."""
    rng = np.random.default_rng(seed)
    trunk_top = np.array([0.0, 1.25, 0.0])
    parts: list[Part] = [
        lathe([(0.0, 0.0), (0.2, 0.0), (0.13, 0.08), (0.11, 0.3), (0.09, 1.0), (0.075, 1.25), (0.0, 1.3)], 32),
    ]
    tips = []
    n_main = 5
    for k in range(n_main):
        az = 2 * math.pi * (k + rng.uniform(-0.2, 0.2)) / n_main
        up = math.radians(rng.uniform(35.0, 55.0))
        d = np.array([math.cos(up) * math.sin(az), math.sin(up), math.cos(up) * math.cos(az)])
        start = trunk_top - [0.0, rng.uniform(0.0, 0.25), 0.0]
        end = start + d * rng.uniform(0.6, 0.8)
        parts.append(limb(start, end, 0.055, 0.035, 16, 3))
        for _ in range(2):
            d2 = d + rng.normal(size=3) * 0.5 + [0.0, 0.3, 0.0]
            d2 /= np.linalg.norm(d2)
            tip = end + d2 * rng.uniform(0.35, 0.5)
            parts.append(limb(end, tip, 0.032, 0.018, 12, 3))
            tips.append(tip)
    for tip in tips:
        parts.append(displaced_blob(tip + [0.0, 0.08, 0.0], rng.uniform(0.28, 0.38), rng, rings=24, segments=48))
    parts.append(displaced_blob(trunk_top + [0.0, 0.45, 0.0], 0.5, rng, rings=32, segments=64))
    camera = Camera(eye=(0.0, 1.6, 5.2), target=(0.0, 1.05, 0.0), fov_deg=42.0)
    return _scene("tree", parts, camera, seed=seed, ground_extent=15.0, orbit_elevation=(5.0, 35.0))


# --------------------------------------------------------------------------- user meshes


def load_mesh(path: str | os.PathLike, height: float = 1.0, ground: bool = True) -> Scene:
    """Load an OBJ/PLY (anything trimesh reads) scaled to ``height`` metres, standing on y = 0.

    The mesh is centred over the origin in x and z, and the default camera frames its
    bounding sphere from the front-right, slightly above.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise EnvstrataError(f"{path}: no such mesh file")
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
    return _scene(path.stem, [part], camera, ground=ground, ground_extent=12.0 * max(radius, 1e-3))


_BUILDERS = {"ball": build_ball, "girl": build_girl, "tableset": build_tableset, "tree": build_tree}


@lru_cache(maxsize=16)
def _cached(name: str, seed: int) -> Scene:
    return _BUILDERS[name](seed)


def get_scene(scene: "str | Scene", seed: int = 0) -> Scene:
    """A built-in scene by name (cached), a mesh file path (.obj/.ply/...), or a Scene as is."""
    if isinstance(scene, Scene):
        return scene
    if not isinstance(scene, str):
        raise EnvstrataError(
            f"scene must be a name ({', '.join(SCENES)}), a mesh path or a Scene, got {type(scene).__name__}"
        )
    if scene in _BUILDERS:
        return _cached(scene, int(seed))
    if Path(scene).suffix.lower() in (".obj", ".ply", ".stl", ".off", ".glb", ".gltf"):
        return load_mesh(scene)
    raise EnvstrataError(f"unknown scene {scene!r}; use one of {', '.join(SCENES)} or a mesh file (.obj, .ply)")
