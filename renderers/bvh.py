"""The shadow rays' own BVH: built on the host with numpy, traversed in packets by native code.

A shadow ray only needs *whether* something blocks it, and the rays of one pixel share
their origin; with the lights sorted by direction (``raycaster.direction_order``), a
packet of up to 64 of them (32 when they are not in one cone, 8 on a GPU) goes down the
tree together:

* each node is fetched once per packet; one 64-byte node holds the boxes of *both*
  children, their references and their occluder groups, so a child is tested before
  it is fetched, and a box holding the shared origin passes every ray without a test;
* with the rays in one cone (an exact GT's block), a child's box is first tested for the
  whole packet at once, with the packet's smallest and largest inverse direction per
  axis: when those bounds say every ray hits (or misses) the box, each ray's own slab
  test would say the same; undecided boxes are tested ray by ray (8 rays at a time on a
  CPU), and the nearer child along the packet's direction is visited first, so that
  blocked rays leave the packet sooner;
* the triangles' vertices are copied in leaf order (36 bytes each), so a leaf is one
  contiguous read, tested against each ray that reaches it; a blocked ray leaves the
  packet (any-hit);
* subtrees never mix occluder groups below the top levels, and every child records its
  group, so rays leaving a convex group skip that group's subtree with one integer
  compare (see :mod:`renderers.occluders`);
* boxes are padded by :data:`PAD_FRACTION` of the scene's size, so float rounding in
  the slab test never rejects a triangle the triangle test would accept, and that test
  is warp's own (Woop), operation for operation: every answer is the one of
  ``wp.mesh_query_ray_anyhit`` over the same triangles.

The build is a full-sweep SAH, level by level (every node of a level at once, in numpy),
first over each group's triangles, then over the groups. The traversal is native code,
the body of :func:`occlusion_bits` in ``bvh_packet.cpp`` beside this module (the README's
"Performance" section has its speed against one ray at a time and warp's own query).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources

import numpy as np
import warp as wp

#: Most triangles in a leaf (the leaf count field has 4 bits).
LEAF_MAX = 4
#: SAH cost of one node step relative to one triangle test.
TRAVERSAL_COST = 1.0
#: Box padding as a fraction of the scene's size (see the module docstring).
PAD_FRACTION = 1e-5
#: Floats per node: child boxes (2 × 6), child references (2), child groups (2).
NODE_WORDS = 16
#: Entries of the traversal stack; the build guarantees the tree is no deeper.
STACK_SIZE = 64


@dataclass(frozen=True)
class FlatBVH:
    """The BVH as flat arrays (see :func:`build_bvh`).

    Attributes:
        nodes: (N, 16) float32; words 0–5 / 6–11 are child 0 / 1 boxes (lo xyz, hi xyz),
            words 12–13 the child references and 14–15 the child groups, stored as int32
            bits. A reference r ≥ 0 is an inner node; r < 0 a leaf holding the triangles
            first .. first + count − 1 with −1 − r = first·16 + count. A child group is
            the occluder group of every triangle under the child, or −1 when mixed.
        triangles: (F, 9) float32 vertices a, b, c of each triangle in leaf order.
        face: (F,) int32 original face index of each leaf-order triangle.
    """

    nodes: np.ndarray
    triangles: np.ndarray
    face: np.ndarray


def _surface(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    e = np.maximum(hi - lo, 0.0)
    return e[..., 0] * e[..., 1] + e[..., 1] * e[..., 2] + e[..., 2] * e[..., 0]


def _segment_scan(values: np.ndarray, seg: np.ndarray, op, span: float) -> np.ndarray:
    """Running min (op = np.minimum) or max within each segment of ``seg`` (sorted ids).

    Segments are shifted apart by more than the value range ``span`` so one ufunc scan
    restarts at each segment; float64 keeps the shift's rounding far below SAH's needs.
    """
    sign = -1.0 if op is np.minimum else 1.0
    shift = (sign * 4.0 * span * seg)[:, None]
    return op.accumulate(values + shift, axis=0) - shift


def _best_splits(lo, hi, cent, weight, tris, seg, first, lens):
    """Full-sweep SAH over every segment at once.

    ``tris`` holds the segments' items one after another (segment ``seg[i]`` of length
    ``lens[seg]`` starting at ``first[seg]``). Returns per segment the best cost
    Σ area·weight and its split (left count, axis), and the items sorted along each
    axis within their segments, (3, n).
    """
    n_seg = len(first)
    span = float(np.max(hi) - np.min(lo)) + 1.0
    best_cost = np.full(n_seg, np.inf)
    best_pos = np.zeros(n_seg, dtype=np.int64)
    best_axis = np.zeros(n_seg, dtype=np.int64)
    sorted_tris = np.empty((3, len(tris)), dtype=tris.dtype)
    local = np.arange(len(tris)) - first[seg]  # position within the segment
    ok = local < lens[seg] - 1  # a split after this position leaves both sides non-empty
    j = np.nonzero(ok)[0]
    rseg = seg.max() - seg[::-1]  # segment ids of the reversed sequence, increasing
    for axis in range(3):
        # Sort by (segment, centroid) with one float64 key: segments are 4·span apart.
        t = tris[np.argsort(seg * (4.0 * span) + cent[tris, axis], kind="stable")]
        sorted_tris[axis] = t
        l_lo = _segment_scan(lo[t], seg, np.minimum, span)
        l_hi = _segment_scan(hi[t], seg, np.maximum, span)
        r_lo = _segment_scan(lo[t][::-1], rseg, np.minimum, span)[::-1]
        r_hi = _segment_scan(hi[t][::-1], rseg, np.maximum, span)[::-1]
        # Split after position j: left = 0..j, right = j+1..len-1.
        w = np.cumsum(weight[t])
        w_left = w - (w[first] - weight[t[first]])[seg]
        w_total = w_left[first + lens - 1][seg]
        cost = np.full(len(t), np.inf)
        cost[j] = _surface(l_lo[j], l_hi[j]) * w_left[j] + _surface(r_lo[j + 1], r_hi[j + 1]) * (w_total[j] - w_left[j])
        seg_min = np.minimum.reduceat(cost, first)
        better = seg_min < best_cost
        at = np.nonzero((cost == seg_min[seg]) & better[seg] & ok)[0]
        at_seg, first_at = np.unique(seg[at], return_index=True)
        best_cost[at_seg] = seg_min[at_seg]
        best_pos[at_seg] = local[at[first_at]] + 1
        best_axis[at_seg] = axis
    return best_cost, best_pos, best_axis, sorted_tris


@dataclass
class _Nodes:
    """The build's node table: box, children (−1: a leaf), leaf triangle range, group."""

    lo: np.ndarray
    hi: np.ndarray
    left: np.ndarray
    right: np.ndarray
    first: np.ndarray
    count: np.ndarray
    group: np.ndarray

    def append(self, lo, hi, group, left, right, first, count) -> np.ndarray:
        """Add nodes (arrays, one entry each); returns their ids."""
        ids = np.arange(len(self.left), len(self.left) + len(group))
        for name, value in (
            ("lo", lo),
            ("hi", hi),
            ("group", group),
            ("left", left),
            ("right", right),
            ("first", first),
            ("count", count),
        ):
            setattr(self, name, np.concatenate([getattr(self, name), np.asarray(value, getattr(self, name).dtype)]))
        return ids


def _empty_nodes() -> _Nodes:
    i = lambda: np.zeros(0, np.int64)  # noqa: E731
    return _Nodes(np.zeros((0, 3)), np.zeros((0, 3)), i(), i(), i(), i(), i())


def _build_levels(
    nodes: _Nodes, lo, hi, weight, perm, starts, ends, groups, leaf_max: int, median: bool = False
) -> tuple[np.ndarray, int]:
    """SAH subtrees over each segment perm[starts[k]:ends[k]] of items, level by level.

    Items are triangles (weight 1) or, for the top of the tree, whole groups (weight:
    their triangle count, ``leaf_max`` 1). ``perm`` is reordered in place so that each
    leaf's items are contiguous. ``median`` splits at the middle instead of the SAH
    position (bounded depth for degenerate input). Returns the root node of each segment
    and the number of levels.
    """
    cent = 0.5 * (lo + hi)
    roots = np.full(len(starts), -1, np.int64)
    a, b = np.asarray(starts, np.int64), np.asarray(ends, np.int64)
    group = np.asarray(groups, np.int64)
    parent = np.full(len(a), -1, np.int64)  # node to link to; −1: root of segment `side`
    side = np.arange(len(a))
    levels = 0
    while len(a):
        levels += 1
        lens = b - a
        first = np.concatenate([[0], np.cumsum(lens)[:-1]])
        seg = np.repeat(np.arange(len(a)), lens)
        idx = np.repeat(a - first, lens) + np.arange(lens.sum())  # positions in perm
        tris = perm[idx]
        box_lo = np.minimum.reduceat(lo[tris], first)
        box_hi = np.maximum.reduceat(hi[tris], first)
        cost, pos, axis, sorted_tris = _best_splits(lo, hi, cent, weight, tris, seg, first, lens)
        area = _surface(box_lo, box_hi)
        with np.errstate(divide="ignore", invalid="ignore"):
            split_cost = TRAVERSAL_COST + np.where(area > 0, cost / area, lens)
        # SAH: a leaf when small enough and no split is cheaper.
        leaf = (lens <= 1) | ((lens <= leaf_max) & (lens <= split_cost))
        if median:
            leaf, pos = lens <= leaf_max, lens // 2
        ids = nodes.append(box_lo, box_hi, group, np.full(len(a), -1), np.full(len(a), -1), a, np.where(leaf, lens, 0))
        is_root = parent < 0
        roots[side[is_root]] = ids[is_root]
        nodes.left[parent[~is_root & (side == 0)]] = ids[~is_root & (side == 0)]
        nodes.right[parent[~is_root & (side == 1)]] = ids[~is_root & (side == 1)]
        # Split the others along their best axis: reorder their triangles, then halve.
        moving = ~leaf[seg]
        perm[idx[moving]] = sorted_tris[axis[seg[moving]], np.nonzero(moving)[0]]
        split = ~leaf
        mid = a[split] + pos[split]
        a, b = np.concatenate([a[split], mid]), np.concatenate([mid, b[split]])
        group = np.tile(group[split], 2)
        parent = np.tile(ids[split], 2)
        side = np.repeat([0, 1], split.sum())
    return roots, levels


def build_bvh(vertices: np.ndarray, faces: np.ndarray, face_group: np.ndarray | None = None) -> FlatBVH:
    """Build the shadow-ray BVH of triangles ``faces`` (F, 3) over ``vertices`` (V, 3).

    ``face_group`` (F,) assigns each face an occluder group; subtrees are built per group.
    """
    vertices = np.asarray(vertices, dtype=np.float32)
    faces = np.asarray(faces, dtype=np.int64)
    n_faces = len(faces)
    if n_faces == 0:
        raise ValueError("a BVH needs at least one triangle")
    face_group = np.zeros(n_faces, np.int64) if face_group is None else np.asarray(face_group, np.int64)
    tri = vertices[faces].astype(np.float64)  # (F, 3 corners, 3)
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    # Pad every box (and so every node box) so that the slab test is conservative.
    size = float(np.linalg.norm(vertices.max(0) - vertices.min(0))) + float(np.abs(vertices).max())
    pad = PAD_FRACTION * max(size, 1e-6)

    group_ids, group_size = np.unique(face_group, return_counts=True)
    for median in (False, True):
        # Each group's triangles on their own subtree, then a tree over the groups' boxes.
        perm = np.argsort(face_group, kind="stable")
        starts = np.concatenate([[0], np.cumsum(group_size)[:-1]])
        nodes = _empty_nodes()
        roots, sub_levels = _build_levels(
            nodes, lo, hi, np.ones(n_faces), perm, starts, starts + group_size, group_ids, LEAF_MAX, median
        )
        top_first = len(nodes.left)
        order = np.arange(len(roots))
        _, top_levels = _build_levels(
            nodes,
            nodes.lo[roots],
            nodes.hi[roots],
            group_size.astype(np.float64),
            order,
            [0],
            [len(roots)],
            [-1],
            1,
            median,
        )
        if sub_levels + top_levels <= STACK_SIZE:  # the traversal stack holds one entry per level
            break
    else:
        raise ValueError(f"BVH deeper than the traversal stack ({STACK_SIZE}) even with median splits")
    root = top_first  # the first node the top build adds
    # A top leaf holds one group (order[first]): its parent links to that group's root instead.
    top = np.arange(top_first, len(nodes.left))
    for links in (nodes.left, nodes.right):
        child = links[top]
        to_leaf = child >= 0
        to_leaf[to_leaf] = nodes.left[child[to_leaf]] < 0
        links[top[to_leaf]] = roots[order[nodes.first[child[to_leaf]]]]
    if nodes.left[root] < 0:  # a single group: its root is the tree's root
        root = roots[0]
    return _flatten(nodes, root, tri[perm].reshape(-1, 9).astype(np.float32), perm.astype(np.int32), pad)


def _flatten(nodes: _Nodes, root: int, triangles: np.ndarray, face: np.ndarray, pad: float) -> FlatBVH:
    """Lay the inner nodes out, root first, as 64-byte two-child nodes (see :class:`FlatBVH`)."""
    if nodes.left[root] < 0:  # the whole mesh is one leaf: a root holding it and an empty leaf
        empty, root = nodes.append(
            np.stack([nodes.lo[root]] * 2),
            np.stack([nodes.hi[root]] * 2),
            [nodes.group[root], -1],
            [-1, root],
            [-1, root],
            [0, 0],
            [0, 0],
        )
        nodes.right[root] = empty
    inner = np.nonzero(nodes.left >= 0)[0]
    inner = np.concatenate([[root], inner[inner != root]])
    index = np.full(len(nodes.left), -1, np.int64)
    index[inner] = np.arange(len(inner))
    out = np.zeros((len(inner), NODE_WORDS), dtype=np.float32)
    ints = out.view(np.int32)
    for c, links in enumerate((nodes.left, nodes.right)):
        child = links[inner]
        out[:, 6 * c : 6 * c + 3] = nodes.lo[child] - pad
        out[:, 6 * c + 3 : 6 * c + 6] = nodes.hi[child] + pad
        is_leaf = nodes.left[child] < 0
        ints[:, 12 + c] = np.where(is_leaf, -1 - (nodes.first[child] * 16 + nodes.count[child]), index[child])
        ints[:, 14 + c] = nodes.group[child]
    return FlatBVH(out, np.ascontiguousarray(triangles), face)


# --------------------------------------------------------------------------- traversal


def _native_body(name: str) -> str:
    """The C++ function body in the package file ``name``, less its leading ``//`` comment lines
    (so the compiled code, and warp's cache key, are those of the body alone)."""
    lines = resources.files(__package__).joinpath(name).read_text(encoding="utf-8").splitlines(keepends=True)
    while lines and lines[0].startswith("//"):
        lines.pop(0)
    return "".join(lines)


# Rays per packet (bits of the lane mask) on a CPU; a GPU thread keeps a small packet.
PACKET_CPU = 64
PACKET_GPU = 8

#: The traversal's C++ (``bvh_packet.cpp``) with the packet sizes and the stack depth filled in.
_PACKET_SNIPPET = (
    _native_body("bvh_packet.cpp")
    .replace("@PACKET_CPU@", str(PACKET_CPU))
    .replace("@PACKET_GPU@", str(PACKET_GPU))
    .replace("@STACK@", str(STACK_SIZE))
)


@wp.func_native(_PACKET_SNIPPET)
def occlusion_bits(
    nodes: wp.array(dtype=float),
    triangles: wp.array(dtype=float),
    light_dir: wp.array(dtype=wp.vec3),
    light_pow: wp.array(dtype=wp.vec3),
    order: wp.array(dtype=wp.int32),
    j0: int,
    j1: int,
    k0: int,
    start: wp.vec3,
    ns: wp.vec3,
    ng: wp.vec3,
    own: int,
    cull: int,
    box_lo: wp.vec3,
    box_hi: wp.vec3,
    cone: wp.vec4,
    cone_cos: float,
    bits: wp.array(dtype=wp.uint32),
    row_index: int,
    words: int,
    ray_count: wp.array(dtype=wp.int32),
    count_index: int,
):
    """Which shadow rays from ``start`` a triangle blocks, as bits (see :func:`renderers.kernels.visibility`).

    The lights are ``order[j0:j1]`` (indices into ``light_dir``, all in k0 .. k0 + 32·words);
    a ray is cast for light k when n_g·ω > 0, and also n_s·ω > 0 when ``cull & 1`` and
    power > 0 when ``cull & 2`` (visibility kept for lights of other powers leaves that off),
    and bit k − k0 of row ``row_index`` of ``bits`` is set when a triangle blocks it (all
    other bits are cleared). ``own`` ≥ 0 is a convex group the rays cannot hit. With
    ``cone_cos`` ≥ −1, every ray's direction lies in the cone of axis ``cone[:3]``,
    sine ``cone[3]`` and cosine ``cone_cos`` of its half-angle, and a child whose box's
    bounding sphere lies outside it is skipped without a per-ray test, and no ray is cast
    when the cone reaches no leaf (−2: no cone). With ``count_index`` ≥ 0, the rays cast
    (those that passed the culls and the mesh's box) are added to ``ray_count[count_index]``.
    """
    ...
