"""The shadow rays' own BVH: built on the host with numpy, traversed in packets by native code.

A shadow ray only needs *whether* something blocks it, and the rays of one pixel share
their origin; with the lights sorted by direction (``raycaster.direction_order``), a
packet of up to 32 of them goes down the tree together:

* each node is fetched once per packet; one 64-byte node holds the boxes of *both*
  children, their references and their occluder groups, so a child is tested before
  it is fetched, and a box holding the shared origin passes every ray without a test;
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

Measured on one core of the 2-core CPU (girl, 256², 300 lights): the shadow pass is about
1.4× faster in packets than one ray at a time through this BVH, and about 2× faster than
warp's own query; leaf size and SAH costs mattered little. The build is a full-sweep SAH, level by level (every node
of a level at once, in numpy), first over each group's triangles, then over the groups.
"""

from __future__ import annotations

from dataclasses import dataclass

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
        for name, value in (("lo", lo), ("hi", hi), ("group", group), ("left", left), ("right", right),
                            ("first", first), ("count", count)):
            setattr(self, name, np.concatenate([getattr(self, name), np.asarray(value, getattr(self, name).dtype)]))
        return ids


def _empty_nodes() -> _Nodes:
    i = lambda: np.zeros(0, np.int64)  # noqa: E731
    return _Nodes(np.zeros((0, 3)), np.zeros((0, 3)), i(), i(), i(), i(), i())


def _build_levels(nodes: _Nodes, lo, hi, weight, perm, starts, ends, groups, leaf_max: int,
                  median: bool = False) -> tuple[np.ndarray, int]:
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
        ids = nodes.append(box_lo, box_hi, group, np.full(len(a), -1), np.full(len(a), -1), a,
                           np.where(leaf, lens, 0))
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
        roots, sub_levels = _build_levels(nodes, lo, hi, np.ones(n_faces), perm, starts, starts + group_size,
                                          group_ids, LEAF_MAX, median)
        top_first = len(nodes.left)
        order = np.arange(len(roots))
        _, top_levels = _build_levels(nodes, nodes.lo[roots], nodes.hi[roots], group_size.astype(np.float64), order,
                                      [0], [len(roots)], [-1], 1, median)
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
        empty, root = nodes.append(np.stack([nodes.lo[root]] * 2), np.stack([nodes.hi[root]] * 2),
                                   [nodes.group[root], -1], [-1, root], [-1, root], [0, 0], [0, 0])
        nodes.right[root] = empty
    inner = np.nonzero(nodes.left >= 0)[0]
    inner = np.concatenate([[root], inner[inner != root]])
    index = np.full(len(nodes.left), -1, np.int64)
    index[inner] = np.arange(len(inner))
    out = np.zeros((len(inner), NODE_WORDS), dtype=np.float32)
    ints = out.view(np.int32)
    for c, links in enumerate((nodes.left, nodes.right)):
        child = links[inner]
        out[:, 6 * c:6 * c + 3] = nodes.lo[child] - pad
        out[:, 6 * c + 3:6 * c + 6] = nodes.hi[child] + pad
        is_leaf = nodes.left[child] < 0
        ints[:, 12 + c] = np.where(is_leaf, -1 - (nodes.first[child] * 16 + nodes.count[child]), index[child])
        ints[:, 14 + c] = nodes.group[child]
    return FlatBVH(out, np.ascontiguousarray(triangles), face)


# --------------------------------------------------------------------------- traversal

# Rays per packet (bits of the lane mask) on a CPU; a GPU thread keeps a small packet.
PACKET_CPU = 32
PACKET_GPU = 8

_PACKET_SNIPPET = r"""
    using namespace wp;
#if defined(__CUDA_ARCH__)
    #define ES_PACKET @PACKET_GPU@
    #define ES_LOWEST(x) (__ffs(x) - 1)
#else
    #define ES_PACKET @PACKET_CPU@
    #define ES_LOWEST(x) __builtin_ctz(x)
#endif
    // Plain min/max: every operand is finite here, so no NaN handling is needed.
    #define ES_MIN(a, b) ((a) < (b) ? (a) : (b))
    #define ES_MAX(a, b) ((a) > (b) ? (a) : (b))
    typedef unsigned int lanes_t;
    const float* node_data = nodes.data;
    const float* tri_data = triangles.data;
    const vec3* dirs = light_dir.data;
    const vec3* pows = light_pow.data;
    const int* ord = order.data;
    uint32* row = bits.data + (long long)row_index * words;
    for (int w = 0; w < words; ++w)
        row[w] = 0u;
    const int skip = own < 0 ? -2 : own;  // child groups are >= -1 (-1: mixed)
    const float ox = start[0], oy = start[1], oz = start[2];
    // The packet, one entry per lane: inverse direction, Woop set-up, and the light's bit.
    float inv_x[ES_PACKET], inv_y[ES_PACKET], inv_z[ES_PACKET];
    float shear_x[ES_PACKET], shear_y[ES_PACKET], scale_z[ES_PACKET];
    int axis_x[ES_PACKET], axis_y[ES_PACKET], axis_z[ES_PACKET], lane_bit[ES_PACKET];
    int stack_node[@STACK@];
    lanes_t stack_mask[@STACK@];
    // Warp's Woop ray-triangle test (native/intersect.h, as in mesh_query_ray_anyhit), operation
    // for operation, for lane l and the triangle's vertices relative to the origin.
    auto blocks = [&](const vec3& A, const vec3& B, const vec3& C, int l) -> bool {
        const int kx = axis_x[l], ky = axis_y[l], kz = axis_z[l];
        const float Sx = shear_x[l], Sy = shear_y[l], Sz = scale_z[l];
        const float Ax = A[kx] - Sx * A[kz];
        const float Ay = A[ky] - Sy * A[kz];
        const float Bx = B[kx] - Sx * B[kz];
        const float By = B[ky] - Sy * B[kz];
        const float Cx = C[kx] - Sx * C[kz];
        const float Cy = C[ky] - Sy * C[kz];
        float U = diff_product(Cx, By, Cy, Bx);
        float V = diff_product(Ax, Cy, Ay, Cx);
        float W = diff_product(Bx, Ay, By, Ax);
        if (U == 0.0f || V == 0.0f || W == 0.0f) {
            double CxBy = (double)Cx * (double)By;
            double CyBx = (double)Cy * (double)Bx;
            U = (float)(CxBy - CyBx);
            double AxCy = (double)Ax * (double)Cy;
            double AyCx = (double)Ay * (double)Cx;
            V = (float)(AxCy - AyCx);
            double BxAy = (double)Bx * (double)Ay;
            double ByAx = (double)By * (double)Ax;
            W = (float)(BxAy - ByAx);
        }
        if ((U < 0.0f || V < 0.0f || W < 0.0f) && (U > 0.0f || V > 0.0f || W > 0.0f))
            return false;
        const float det = U + V + W;
        if (det == 0.0f)
            return false;
        const float T = U * (Sz * A[kz]) + V * (Sz * B[kz]) + W * (Sz * C[kz]);
        if (xorf(T, sign_mask(det)) < 0.0f)
            return false;
        const float tri_t = T * (1.0f / det);
        return tri_t < 1.0e30f && tri_t >= 0.0f;
    };
    // Whether a box (corners relative to the origin) lies outside the rays' cone: its bounding
    // sphere does (the cone is padded far beyond float rounding).
    auto outside_cone = [&](float lx, float ly, float lz, float hx, float hy, float hz) -> bool {
        const float cx = 0.5f * (lx + hx), cy = 0.5f * (ly + hy), cz = 0.5f * (lz + hz);
        const float ex = hx - lx, ey = hy - ly, ez = hz - lz;
        const float r2 = 0.25f * (ex * ex + ey * ey + ez * ez);
        const float d2 = cx * cx + cy * cy + cz * cz;
        if (d2 <= 1.001f * r2)
            return false;  // the origin is (nearly) inside the sphere
        const float d = sqrtf(d2);
        const float sin_b = sqrtf(r2) / d;
        const float cos_b = sqrtf(ES_MAX(1.0f - sin_b * sin_b, 0.0f));
        const float along = (cone[0] * cx + cone[1] * cy + cone[2] * cz) / d;
        return along < cone_cos * cos_b - cone[3] * sin_b;
    };
    // Whether some ray of the cone might hit a triangle (vertices absolute): not when the origin
    // lies clearly on one side of its plane and every ray of the cone moves away from it, nor
    // when the triangle's box is outside the cone.
    auto reachable = [&](const float* t) -> bool {
        const vec3 a = vec3(t[0], t[1], t[2]) - start;
        const vec3 b = vec3(t[3], t[4], t[5]) - start;
        const vec3 c = vec3(t[6], t[7], t[8]) - start;
        const vec3 n = wp::cross(b - a, c - a);
        const float nn = wp::length(n);
        if (nn > 0.0f) {
            const float h = -wp::dot(n, a);  // |n| x the origin's height above the plane
            const float guard = 1.0e-5f * nn * (wp::length(a) + wp::length(b - a) + wp::length(c - a));
            const float along = (cone[0] * n[0] + cone[1] * n[1] + cone[2] * n[2]) / nn;
            if (h > guard && along >= cone[3] + 1.0e-6f)
                return false;
            if (h < -guard && along <= -cone[3] - 1.0e-6f)
                return false;
        }
        return !outside_cone(ES_MIN(ES_MIN(a[0], b[0]), c[0]), ES_MIN(ES_MIN(a[1], b[1]), c[1]),
                             ES_MIN(ES_MIN(a[2], b[2]), c[2]), ES_MAX(ES_MAX(a[0], b[0]), c[0]),
                             ES_MAX(ES_MAX(a[1], b[1]), c[1]), ES_MAX(ES_MAX(a[2], b[2]), c[2]));
    };
    if (cone_cos >= -1.0f) {
        // No ray at all when the cone reaches no triangle (see reachable) in the BVH.
        bool reach = false;
        int sp = 0;
        int node = 0;
        while (true) {
            const float* nd = node_data + node * 16;
            int next[2];
            int count = 0;
            for (int c = 0; c < 2 && !reach; ++c) {
                if (__float_as_int(nd[14 + c]) == skip)
                    continue;
                const float* b = nd + 6 * c;
                if (outside_cone(b[0] - ox, b[1] - oy, b[2] - oz, b[3] - ox, b[4] - oy, b[5] - oz))
                    continue;
                const int ref = __float_as_int(nd[12 + c]);
                if (ref < 0) {
                    const int code = -1 - ref;
                    const float* tri = tri_data + (code >> 4) * 9;
                    const float* tri_end = tri + (code & 15) * 9;
                    for (; tri < tri_end && !reach; tri += 9)
                        reach = reachable(tri);
                } else {
                    next[count++] = ref;
                }
            }
            if (reach)
                break;
            if (count == 2) {
                stack_node[sp++] = next[1];
                node = next[0];
            } else if (count == 1) {
                node = next[0];
            } else if (sp > 0) {
                node = stack_node[--sp];
            } else {
                break;
            }
        }
        if (!reach)
            return;
    }
    int j = j0;
    while (true) {
        // Gather the next rays that need the BVH, under the shade kernel's own conditions.
        int m = 0;
        for (; j < j1 && m < ES_PACKET; ++j) {
            const int k = ord[j];
            const vec3 w = dirs[k];
            if (wp::dot(ng, w) <= 0.0f)
                continue;
            if ((cull & 1) && wp::dot(ns, w) <= 0.0f)
                continue;
            if (cull & 2) {
                const vec3 e = pows[k];
                if (e[0] + e[1] + e[2] <= 0.0f)
                    continue;
            }
            float inv[3];
            for (int a = 0; a < 3; ++a) {  // |w| clamped away from 0: no 0 * inf (boxes are padded)
                float c = w[a];
                if (wp::abs(c) < 1.0e-12f)
                    c = (c < 0.0f) ? -1.0e-12f : 1.0e-12f;
                inv[a] = 1.0f / c;
            }
            // The padded box of the whole mesh first: most rays from the ground miss it.
            const float ax = (box_lo[0] - ox) * inv[0], bx = (box_hi[0] - ox) * inv[0];
            const float ay = (box_lo[1] - oy) * inv[1], by = (box_hi[1] - oy) * inv[1];
            const float az = (box_lo[2] - oz) * inv[2], bz = (box_hi[2] - oz) * inv[2];
            const float t0 = ES_MAX(ES_MAX(ES_MIN(ax, bx), ES_MIN(ay, by)), ES_MAX(ES_MIN(az, bz), 0.0f));
            const float t1 = ES_MIN(ES_MIN(ES_MAX(ax, bx), ES_MAX(ay, by)), ES_MAX(az, bz));
            if (!(t0 <= t1))
                continue;
            inv_x[m] = inv[0];
            inv_y[m] = inv[1];
            inv_z[m] = inv[2];
            // Ray-constant part of warp's Woop triangle test (native/intersect.h).
            int kz = max_dim(w);
            int kx = kz + 1;
            if (kx == 3) kx = 0;
            int ky = kx + 1;
            if (ky == 3) ky = 0;
            if (w[kz] < 0.0f) { int tmp = kx; kx = ky; ky = tmp; }
            axis_x[m] = kx;
            axis_y[m] = ky;
            axis_z[m] = kz;
            shear_x[m] = w[kx] / w[kz];
            shear_y[m] = w[ky] / w[kz];
            scale_z[m] = 1.0f / w[kz];
            lane_bit[m] = k - k0;
            ++m;
        }
        if (m == 0)
            break;
        if (count_index >= 0)
            ray_count.data[count_index] += m;
        lanes_t alive = (m == 32) ? ~0u : ((1u << m) - 1u);
        int sp = 0;
        int node = 0;
        lanes_t mask = alive;
        while (true) {
            const float* nd = node_data + node * 16;
            lanes_t hit[2];
            int ref[2];
            for (int c = 0; c < 2; ++c) {
                ref[c] = __float_as_int(nd[12 + c]);
                hit[c] = 0u;
                if (__float_as_int(nd[14 + c]) == skip)
                    continue;  // the convex group the rays leave from
                // Slab test of the child's box for every lane still in the mask.
                const float* b = nd + 6 * c;
                const float lx = b[0] - ox, ly = b[1] - oy, lz = b[2] - oz;
                const float hx = b[3] - ox, hy = b[4] - oy, hz = b[5] - oz;
                if (cone_cos >= -1.0f && outside_cone(lx, ly, lz, hx, hy, hz))
                    continue;  // every ray lies in the cone: all of them miss this box
                lanes_t todo = mask, h = 0u;
                if (lx <= 0.0f && ly <= 0.0f && lz <= 0.0f && hx >= 0.0f && hy >= 0.0f && hz >= 0.0f) {
                    h = mask;  // the origin is in the box: each lane's test would pass (t0 = 0 <= t1)
                    todo = 0u;
                }
                while (todo) {
                    const int l = ES_LOWEST(todo);
                    todo &= todo - 1u;
                    const float ax = lx * inv_x[l], bx = hx * inv_x[l];
                    const float ay = ly * inv_y[l], by = hy * inv_y[l];
                    const float az = lz * inv_z[l], bz = hz * inv_z[l];
                    const float t0 = ES_MAX(ES_MAX(ES_MIN(ax, bx), ES_MIN(ay, by)), ES_MAX(ES_MIN(az, bz), 0.0f));
                    const float t1 = ES_MIN(ES_MIN(ES_MAX(ax, bx), ES_MAX(ay, by)), ES_MAX(az, bz));
                    h |= ((lanes_t)(t0 <= t1)) << l;
                }
                if (h && ref[c] < 0) {
                    // A leaf: its triangles against each ray that reaches it, with exactly the
                    // operations of warp's any-hit query (mesh_query_ray_anyhit).
                    const int code = -1 - ref[c];
                    const float* tri = tri_data + (code >> 4) * 9;
                    const float* tri_end = tri + (code & 15) * 9;
                    for (; tri < tri_end && h; tri += 9) {
                        const vec3 A = vec3(tri[0], tri[1], tri[2]) - start;
                        const vec3 B = vec3(tri[3], tri[4], tri[5]) - start;
                        const vec3 C = vec3(tri[6], tri[7], tri[8]) - start;
                        lanes_t rays = h;
                        while (rays) {
                            const int l = ES_LOWEST(rays);
                            rays &= rays - 1u;
                            if (blocks(A, B, C, l)) {  // record it and retire the ray from the packet
                                row[lane_bit[l] >> 5] |= 1u << (lane_bit[l] & 31);
                                alive &= ~(1u << l);
                                h &= ~(1u << l);
                            }
                        }
                    }
                    h = 0u;  // nothing below a leaf
                }
                hit[c] = h;
            }
            if (!alive)
                break;
            hit[0] &= alive;
            hit[1] &= alive;
            if (hit[0] && hit[1]) {  // child 0 first, child 1 later
                stack_node[sp] = ref[1];
                stack_mask[sp++] = hit[1];
                node = ref[0];
                mask = hit[0];
            } else if (hit[0] || hit[1]) {
                const int c = hit[0] ? 0 : 1;
                node = ref[c];
                mask = hit[c];
            } else {
                mask = 0u;
                while (sp > 0 && !mask) {  // the next deferred child some live ray still reaches
                    --sp;
                    node = stack_node[sp];
                    mask = stack_mask[sp] & alive;
                }
                if (!mask)
                    break;
            }
        }
    }
    #undef ES_PACKET
    #undef ES_LOWEST
    #undef ES_MIN
    #undef ES_MAX
"""
_PACKET_SNIPPET = (_PACKET_SNIPPET.replace("@PACKET_CPU@", str(PACKET_CPU)).replace("@PACKET_GPU@", str(PACKET_GPU))
                   .replace("@STACK@", str(STACK_SIZE)))


@wp.func_native(_PACKET_SNIPPET)
def occlusion_bits(nodes: wp.array(dtype=float), triangles: wp.array(dtype=float), light_dir: wp.array(dtype=wp.vec3),
                   light_pow: wp.array(dtype=wp.vec3), order: wp.array(dtype=wp.int32), j0: int, j1: int, k0: int,
                   start: wp.vec3, ns: wp.vec3, ng: wp.vec3, own: int, cull: int, box_lo: wp.vec3, box_hi: wp.vec3,
                   cone: wp.vec4, cone_cos: float, bits: wp.array(dtype=wp.uint32), row_index: int, words: int,
                   ray_count: wp.array(dtype=wp.int32), count_index: int):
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
