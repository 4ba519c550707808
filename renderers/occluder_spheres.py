"""A few bounding spheres around the scene's triangles, each inside one occluder group.

A shadow ray from x can only be blocked by a triangle inside one of these spheres, so a
direction outside every sphere's cone seen from x (half-angle asin(r/|c − x|)) needs no
ray. The spheres are subtrees of the shadow rays' BVH (:mod:`renderers.bvh`): starting
from the root, the subtree of mixed groups or of the largest radius is replaced by its
two children until there are :data:`MAX_SPHERES` (the kernels keep one bit per sphere
in a 64-bit mask). A sphere is the smallest one about its triangles' box centre holding
every vertex, padded by :data:`PAD_FRACTION` of the scene's size; it records its group,
so that rays leaving a convex group ignore that group's spheres as they ignore its
triangles.
"""

from __future__ import annotations

import heapq

import numpy as np

from .bvh import FlatBVH

#: Most spheres (bits of the kernels' sphere mask).
MAX_SPHERES = 64
#: Radius padding as a fraction of the scene's size (far above float32 rounding of the triangle test).
PAD_FRACTION = 1e-4


def _triangle_range(ints: np.ndarray, ref: int) -> tuple[int, int]:
    """First and one-past-last leaf-order triangle under a child reference of one group."""
    lo = hi = ref
    while lo >= 0:
        lo = int(ints[lo, 12])
    while hi >= 0:
        hi = int(ints[hi, 13])
    first = (-1 - lo) >> 4
    last_code = -1 - hi
    return first, (last_code >> 4) + (last_code & 15)


def occluder_spheres(flat: FlatBVH, max_spheres: int = MAX_SPHERES) -> tuple[np.ndarray, np.ndarray]:
    """(K, 4) float32 centre xyz and padded radius, and (K,) int32 group, of the scene's spheres."""
    ints = flat.nodes.view(np.int32)
    points = flat.triangles.reshape(-1, 3, 3).astype(np.float64)
    size = float(np.linalg.norm(points.reshape(-1, 3).max(0) - points.reshape(-1, 3).min(0)))
    pad = PAD_FRACTION * max(size, 1e-6)

    def item(ref: int, group: int):
        if group < 0:  # mixed groups: always split, first
            return (-np.inf, ref, group, None)
        first, last = _triangle_range(ints, ref)
        if last <= first:
            return None  # the empty leaf of a one-leaf tree
        pts = points[first:last].reshape(-1, 3)
        centre = 0.5 * (pts.min(0) + pts.max(0))
        radius = float(np.sqrt(((pts - centre) ** 2).sum(1).max())) + pad
        return (-radius, ref, group, centre)

    heap = [it for c in range(2) if (it := item(int(ints[0, 12 + c]), int(ints[0, 14 + c]))) is not None]
    heapq.heapify(heap)
    done = []
    while heap and len(heap) + len(done) < max_spheres or (heap and heap[0][2] < 0):
        entry = heapq.heappop(heap)
        ref = entry[1]
        if ref < 0:  # a leaf cannot be split
            done.append(entry)
            continue
        for c in range(2):
            it = item(int(ints[ref, 12 + c]), int(ints[ref, 14 + c]))
            if it is not None:
                heapq.heappush(heap, it)
    kept = sorted(done + heap, key=lambda e: e[1])
    if len(kept) > max_spheres:
        raise ValueError(f"{len(kept)} occluder groups need more than {max_spheres} spheres")
    spheres = np.array([[*e[3], -e[0]] for e in kept], dtype=np.float32).reshape(-1, 4)
    groups = np.array([e[2] for e in kept], dtype=np.int32)
    return spheres, groups
