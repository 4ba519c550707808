"""Procedural triangle-mesh primitives for the built-in scenes (numpy, float64, +Y up).

Every builder returns a :class:`Part` — ``vertices`` (V, 3) and ``faces`` (F, 3) with
counter-clockwise (outward) winding. :func:`merge` joins parts into one mesh, welds
coincident vertices and computes per-corner shading normals: smooth (area-weighted
vertex normals) on curved surfaces, the face normal across creases sharper than
:data:`CREASE_DEG`, so boxes stay flat-shaded while spheres are smooth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

#: A corner whose smooth vertex normal is more than this far from its face normal is flat-shaded.
CREASE_DEG = 35.0


@dataclass
class Part:
    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64

    def transformed(self, rotation: np.ndarray | None = None, translation=(0.0, 0.0, 0.0), scale=1.0) -> "Part":
        v = self.vertices * np.asarray(scale, dtype=np.float64)
        if rotation is not None:
            v = v @ np.asarray(rotation, dtype=np.float64).T
        return Part(v + np.asarray(translation, dtype=np.float64), self.faces)


def rotation_y(degrees: float) -> np.ndarray:
    """Right-handed rotation about +Y (same convention as pipeline.core.envmap.rotation_matrix_y)."""
    a = math.radians(degrees)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_from_y(direction) -> np.ndarray:
    """The rotation taking +Y to the unit vector ``direction`` (Rodrigues' formula)."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    y = np.array([0.0, 1.0, 0.0])
    axis = np.cross(y, d)
    s, c = np.linalg.norm(axis), float(np.dot(y, d))
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / s
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * kx + (1.0 - c) * (kx @ kx)


def lathe(
    profile: Sequence[Sequence[float]],
    segments: int = 48,
    wobble: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> Part:
    """Surface of revolution about +Y of a (K, 2) profile of (radius, height) points.

    The profile runs from bottom to top for an outward-facing surface; points with
    radius 0 close the surface at the axis. ``wobble(phi, y)`` optionally scales the
    radius with azimuth (e.g. pleats of a skirt).
    """
    prof = np.asarray(profile, dtype=np.float64)
    k = len(prof)
    phi = np.arange(segments) * (2.0 * math.pi / segments)
    r = np.broadcast_to(prof[:, None, 0], (k, segments)).copy()
    y = np.broadcast_to(prof[:, None, 1], (k, segments))
    if wobble is not None:
        r = r * wobble(phi[None, :], y)
    verts = np.stack([r * np.sin(phi), y, r * np.cos(phi)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(k - 1), np.arange(segments), indexing="ij")
    a = i * segments + j
    b = i * segments + (j + 1) % segments
    c, d = a + segments, b + segments
    faces = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    return Part(verts, faces)


def ellipsoid(center, radii, rings: int = 24, segments: int = 48) -> Part:
    """An ellipsoid with semi-axes ``radii`` (x, y, z) centred at ``center``."""
    t = np.linspace(-math.pi / 2, math.pi / 2, rings + 1)
    part = lathe(np.stack([np.cos(t), np.sin(t)], -1), segments)
    return part.transformed(translation=center, scale=radii)


def limb(start, end, r0: float, r1: float, segments: int = 24, rings: int = 6) -> Part:
    """A tapered capsule from ``start`` (radius r0) to ``end`` (radius r1), rounded ends."""
    start, end = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
    length = float(np.linalg.norm(end - start))
    t = np.linspace(0.0, math.pi / 2, rings + 1)
    bottom = np.stack([r0 * np.sin(t), -r0 * np.cos(t)], -1)
    top = np.stack([r1 * np.cos(t), length + r1 * np.sin(t)], -1)
    part = lathe(np.concatenate([bottom, top]), segments)
    return part.transformed(rotation_from_y(end - start), start)


def box(center, size) -> Part:
    """An axis-aligned box of full extents ``size`` (x, y, z) centred at ``center``."""
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    faces = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ]
    )
    return Part(corners, faces).transformed(translation=center, scale=size)


def torus_arc(radius: float, tube: float, arc_deg: float = 360.0, segments: int = 32, sides: int = 12) -> Part:
    """A torus (or an arc of one) in the XY plane about the origin, tube radius ``tube``."""
    closed = arc_deg >= 360.0
    n_u = segments if closed else segments + 1
    u = np.arange(n_u) * (math.radians(arc_deg) / segments)
    v = np.arange(sides) * (2.0 * math.pi / sides)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    ring = radius + tube * np.cos(vv)
    verts = np.stack([ring * np.cos(uu), ring * np.sin(uu), tube * np.sin(vv)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(segments), np.arange(sides), indexing="ij")
    a = i * sides + j
    b = i * sides + (j + 1) % sides
    c = ((i + 1) % n_u) * sides + j
    d = ((i + 1) % n_u) * sides + (j + 1) % sides
    faces = np.concatenate([np.stack([a, c, d], -1).reshape(-1, 3), np.stack([a, d, b], -1).reshape(-1, 3)])
    return Part(verts, faces)


def displaced_blob(
    center,
    radius: float,
    rng: np.random.Generator,
    amplitude: float = 0.18,
    waves: int = 6,
    rings: int = 24,
    segments: int = 48,
) -> Part:
    """A lumpy sphere: radius × (1 + amplitude·Σ random plane waves of the direction)."""
    unit = ellipsoid((0, 0, 0), (1, 1, 1), rings, segments)
    d = unit.vertices / np.linalg.norm(unit.vertices, axis=1, keepdims=True)
    k = rng.normal(size=(waves, 3)) * 2.5
    phase = rng.uniform(0, 2 * math.pi, waves)
    bump = np.sin(d @ k.T + phase).mean(axis=1)
    return Part(d * (radius * (1.0 + amplitude * bump))[:, None] + np.asarray(center, dtype=np.float64), unit.faces)


def merge(parts: Sequence[Part], weld_tol: float = 1e-7) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Join parts into one welded mesh with per-corner normals.

    Returns:
        vertices (V, 3) float32, faces (F, 3) int32, corner_normals (F, 3, 3) float32
        (unit shading normal of each face corner).
    """
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts])
    verts = np.concatenate([p.vertices for p in parts])
    faces = np.concatenate([p.faces + off for p, off in zip(parts, offsets[:-1])])
    # Weld coincident vertices (lathe poles, shared seams) so smooth normals are continuous.
    _, first, inverse = np.unique(
        np.round(verts / weld_tol).astype(np.int64), axis=0, return_index=True, return_inverse=True
    )
    verts = verts[first]
    faces = inverse.reshape(-1)[faces]
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])]
    tri = verts[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 × area
    area2 = np.linalg.norm(cross, axis=1)
    keep = area2 > 1e-14
    faces, cross, area2 = faces[keep], cross[keep], area2[keep]
    face_n = cross / area2[:, None]
    vert_n = np.zeros_like(verts)
    for c in range(3):
        np.add.at(vert_n, faces[:, c], cross)
    vert_n /= np.maximum(np.linalg.norm(vert_n, axis=1, keepdims=True), 1e-30)
    corner = vert_n[faces]  # (F, 3, 3)
    sharp = np.einsum("fcx,fx->fc", corner, face_n) < math.cos(math.radians(CREASE_DEG))
    corner = np.where(sharp[..., None], face_n[:, None, :], corner)
    return verts.astype(np.float32), faces.astype(np.int32), corner.astype(np.float32)
