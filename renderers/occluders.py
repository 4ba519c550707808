"""Occluder groups: the scene mesh cut into connected pieces, each with a box and a convexity flag.

Shadow rays are the renderer's main cost, and a ray leaving a surface starts inside the
mesh's bounding box, so the one-box test of the whole mesh rejects none of them. The
shadow rays' BVH (:mod:`renderers.bvh`) therefore keeps each *group* in its own subtree,
and a ray skips the subtree of the group it leaves from when that group is convex:

    if every vertex v of a group satisfies n_f·(v − x_f) ≤ tol for the outward unit
    normal n_f and a point x_f of each of its faces f (all of the group lies below the
    plane of each of its faces), then a ray starting at x + offset·n_f, with x on face f
    and direction ω with n_f·ω > 0, stays at height ≥ offset above that plane and can
    meet no triangle of the group as long as tol < offset.

The ray caster only casts shadow rays above the geometric horizon (n_g·ω > 0), and uses
this only when the hit face's normal was not flipped towards the camera (so n_g is the
outward normal), so the skip removes no occluder. Tests render with it on and off.

Groups are the connected components of the triangle mesh (triangles sharing a vertex);
when there are more than :data:`MAX_GROUPS`, the smallest ones are pooled into groups of
spatial neighbours (a pooled group of several components is never treated as convex).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

#: Most groups (warp's grouped mesh of the primary rays uses them too).
MAX_GROUPS = 48
#: Convexity tolerance as a fraction of the shadow-ray offset (see the module docstring).
CONVEX_TOL_FRACTION = 0.1


@wp.kernel
def _above_planes(
    points: wp.array(dtype=wp.vec3),
    normal: wp.array(dtype=wp.vec3),
    height: wp.array(dtype=float),
    tol: float,
    out: wp.array(dtype=wp.int32),
):
    """out[f] = 1 when some point lies more than ``tol`` above the plane n_f·x = h_f."""
    f = wp.tid()
    n = normal[f]
    h = height[f] + tol
    above = int(0)
    for k in range(points.shape[0]):
        if wp.dot(n, points[k]) > h:
            above = 1
            break
    out[f] = above


@dataclass(frozen=True)
class OccluderGroups:
    """A partition of the scene's faces for shadow rays.

    Attributes:
        face_group: (F,) int32 group of each face, in 0..G−1.
        lower, upper: (G, 3) float32 bounding box of each group's vertices (unpadded), metres.
        convex: (G,) bool, True when the group is one convex piece in the sense above.
    """

    face_group: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    convex: np.ndarray

    @property
    def count(self) -> int:
        return int(self.convex.shape[0])


def face_components(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """(F,) int component label of each face; faces sharing a vertex share a label (0..C−1)."""
    f = faces.astype(np.int64)
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]]])
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_vertices, n_vertices))
    _, vertex_label = connected_components(graph, directed=False)
    _, label = np.unique(vertex_label[f[:, 0]], return_inverse=True)
    return label.reshape(-1)


def is_convex(vertices: np.ndarray, faces: np.ndarray, tol: float) -> bool:
    """Whether all ``vertices`` (V, 3) lie within ``tol`` below the plane of every face (F, 3).

    Coordinates are centred first so that float32 rounding (~1e-7 of the piece's size)
    stays far below ``tol``. A warp kernel (one thread per face, CPU) scans the vertices.
    """
    used = np.unique(faces)
    centre = vertices[used].astype(np.float64).mean(axis=0)
    pts = vertices[used].astype(np.float64) - centre
    tri = vertices[faces].astype(np.float64) - centre
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    height = np.einsum("fx,fx->f", normal, tri.mean(axis=1))
    out = wp.zeros(len(faces), dtype=wp.int32, device="cpu")
    wp.launch(
        _above_planes,
        dim=len(faces),
        device="cpu",
        inputs=[
            wp.array(pts.astype(np.float32), dtype=wp.vec3, device="cpu"),
            wp.array(normal.astype(np.float32), dtype=wp.vec3, device="cpu"),
            wp.array(height.astype(np.float32), dtype=float, device="cpu"),
            float(tol),
            out,
        ],
    )
    return not out.numpy().any()


def occluder_groups(
    vertices: np.ndarray, faces: np.ndarray, offset: float, max_groups: int = MAX_GROUPS
) -> OccluderGroups:
    """Cut the mesh into at most ``max_groups`` groups; ``offset`` is the shadow-ray offset (m)."""
    label = face_components(faces, len(vertices))
    n_comp = int(label.max()) + 1 if len(label) else 0
    order = np.argsort(label, kind="stable")
    bounds = np.searchsorted(label[order], np.arange(n_comp + 1))
    comp_faces = [order[bounds[c] : bounds[c + 1]] for c in range(n_comp)]
    sizes = np.array([len(cf) for cf in comp_faces])
    if n_comp > max_groups:
        # Keep the largest components on their own; pool the rest by position along the
        # scene's longest axis into the remaining groups (neighbours share a box).
        keep = np.argsort(-sizes, kind="stable")[: max_groups // 2]
        rest = np.setdiff1d(np.arange(n_comp), keep)
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        axis = int(np.argmax(hi - lo))
        centre = np.array([vertices[faces[comp_faces[c]]][..., axis].mean() for c in rest])
        rest = rest[np.argsort(centre, kind="stable")]
        pools = np.array_split(rest, max_groups - len(keep))
        members = [[int(c)] for c in keep] + [[int(c) for c in pool] for pool in pools if len(pool)]
    else:
        members = [[c] for c in range(n_comp)]
    face_group = np.empty(len(faces), dtype=np.int32)
    lower = np.empty((len(members), 3), dtype=np.float32)
    upper = np.empty((len(members), 3), dtype=np.float32)
    convex = np.zeros(len(members), dtype=bool)
    tol = CONVEX_TOL_FRACTION * offset
    for g, comps in enumerate(members):
        idx = np.concatenate([comp_faces[c] for c in comps])
        face_group[idx] = g
        pts = vertices[faces[idx]].reshape(-1, 3)
        lower[g], upper[g] = pts.min(axis=0), pts.max(axis=0)
        convex[g] = len(comps) == 1 and is_convex(vertices, faces[idx], tol)
    return OccluderGroups(face_group, lower, upper, convex)
