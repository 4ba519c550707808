"""Hochbaum–Shmoys farthest-point k-centre clustering of unit vectors on the sphere.

The greedy farthest-point rule (Gonzalez 1985; Hochbaum & Shmoys 1985) picks a first
centre, then repeatedly adds the point farthest (chordal distance) from the centres chosen
so far. Its covering radius is at most twice the optimal k-centre radius. The paper's
Algorithm 1 uses it to split a bright region "evenly" into N_k parts.

Seam independence: the result must not depend on where the longitude seam of the map is
(a rotation about +Y only relabels pixels). So the first centre is the point farthest from
the set's (weighted) mean direction, not "point 0", and every argmax / argmin compares
similarities p·c (equivalent to chordal distances) quantised to 2^-32 (far above float64
noise, far below pixel spacing), breaking exact ties by keys that a rotation about +Y
leaves unchanged: height y, then the signed azimuth relative to the mean direction; the
point index is the last resort (only for coincident points).

Speed: the greedy rule costs O(k·M) per set. It runs as a warp-lang kernel, one thread
per point set, so that many sets (all the regions Algorithm 1 splits in a round) go in one
launch; each new centre is one fused pass over the set that updates every point's
similarity to its nearest centre and finds the next farthest point, with no host
round-trips. The kernel runs on the tensors' device (CPU or CUDA).
"""

from __future__ import annotations

import numpy as np
import torch
import warp as wp

from pipeline.core import warp_runtime
from pipeline.core.errors import EnvstrataError

from .graph import find_root, number_range

#: Distances are compared on this grid so that float64 noise cannot pick a different point.
_QUANTUM = 2.0**-32

wp.set_module_options({"enable_backward": False})


@wp.func
def _quantise(x: wp.float64) -> wp.float64:
    """x on the 2^-32 grid, in grid units, as an integral float64 (|x| < 2^19 here).

    Adding and subtracting 1.5·2^52 rounds to the nearest integer, halfway cases to even
    (like torch.round), without a call to rint.
    """
    magic = wp.float64(6755399441055744.0)
    return (x * wp.float64(4294967296.0) + magic) - magic


@wp.func
def _azimuth_key(q: wp.vec3d, phi_ref: wp.float64) -> wp.float64:
    """Quantised signed azimuth of q relative to the reference azimuth, in [−π, π)."""
    two_pi = wp.float64(6.283185307179586)
    rel = wp.atan2(q[0], -q[2]) - phi_ref + wp.float64(3.141592653589793)
    return _quantise(rel - two_pi * wp.floor(rel / two_pi) - wp.float64(3.141592653589793))


@wp.func
def _kcenter_set(
    points: wp.array(dtype=wp.vec3d),  # unit vectors, read as points[index[p]]
    weights: wp.array(dtype=wp.float64),  # weights of the mean direction, read as weights[index[p]]
    index: wp.array(dtype=wp.int32),  # (M,) each position's point
    lo: int,  # the set's positions lo .. hi − 1
    hi: int,
    k: int,  # centres of the set
    out: int,  # first output slot of the set's centres
    best: wp.array(dtype=wp.float64),  # (M,) scratch: quantised similarity to the nearest centre
    centres: wp.array(dtype=wp.int32),  # (Σk,) out: chosen centres, local positions, in order
    assignment: wp.array(dtype=wp.int32),  # (M,) out: index of the nearest centre, 0..k−1
):
    """Farthest-point k-centre of one set (the positions lo .. hi − 1)."""
    done = wp.float64(1e300)  # chosen centres: never chosen again nor reassigned
    # mean direction (weighted), the rotation-invariant reference of the first centre
    acc = wp.vec3d()
    wsum = wp.float64(0.0)
    for p in range(lo, hi):
        acc += weights[index[p]] * points[index[p]]
        wsum += weights[index[p]]
    acc = acc / wp.max(wsum, wp.float64(1e-300))
    norm = wp.length(acc)
    ref = wp.vec3d(wp.float64(0.0), wp.float64(1.0), wp.float64(0.0))
    if norm > wp.float64(1e-9):
        ref = acc / norm  # a set symmetric about the origin keeps +Y, also fixed by the rotation
    phi_ref = wp.atan2(ref[0], -ref[2])
    # Every argmin below is lexicographic: least similar, then highest (quantised y), then
    # largest relative azimuth (computed only on such ties), then lowest index.
    nxt = lo
    top = done
    top_y = wp.float64(0.0)
    for p in range(lo, hi):  # first centre: the point least similar to the reference
        q = points[index[p]]
        sim = _quantise(wp.dot(q, ref))
        y = _quantise(q[1])
        if (
            p == lo
            or sim < top
            or (
                sim == top
                and (y > top_y or (y == top_y and _azimuth_key(q, phi_ref) > _azimuth_key(points[index[nxt]], phi_ref)))
            )
        ):
            nxt = p
            top = sim
            top_y = y
    for c in range(k):
        centre = points[index[nxt]]
        chosen = nxt
        centres[out + c] = chosen - lo
        top = done
        # one fused pass: points closer to the new centre join it; find the next farthest
        for p in range(lo, hi):
            q = points[index[p]]
            sim = _quantise(wp.dot(q, centre))
            if p == chosen:
                sim = done  # a centre coincident with an earlier one still owns itself
                best[p] = sim
                assignment[p] = c
            elif c == 0 or sim > best[p]:
                best[p] = sim
                assignment[p] = c
            else:
                sim = best[p]
            if p == lo or sim <= top:
                y = _quantise(q[1])
                if (
                    p == lo
                    or sim < top
                    or y > top_y
                    or (y == top_y and _azimuth_key(q, phi_ref) > _azimuth_key(points[index[nxt]], phi_ref))
                ):
                    nxt = p
                    top = sim
                    top_y = y


@wp.kernel
def _kcenter_kernel(
    points: wp.array(dtype=wp.vec3d),  # (M,) unit vectors, sets stored one after another
    weights: wp.array(dtype=wp.float64),  # (M,) weights of the mean direction
    index: wp.array(dtype=wp.int32),  # (M,) 0 .. M − 1: the sets' points in place
    starts: wp.array(dtype=wp.int32),  # (S + 1,) first point of each set
    ks: wp.array(dtype=wp.int32),  # (S,) centres per set
    centre_starts: wp.array(dtype=wp.int32),  # (S + 1,) first output slot of each set's centres
    best: wp.array(dtype=wp.float64),  # (M,) scratch
    centres: wp.array(dtype=wp.int32),  # (Σk,) out: chosen centres, local indices, in order
    assignment: wp.array(dtype=wp.int32),  # (M,) out: index of the nearest centre, 0..k−1
):
    s = wp.tid()
    _kcenter_set(points, weights, index, starts[s], starts[s + 1], ks[s], centre_starts[s], best, centres, assignment)


@wp.kernel
def _cells_kernel(
    points: wp.array(dtype=wp.vec3d),  # (H·W,) every pixel's direction
    weights: wp.array(dtype=wp.float64),  # (H·W,) every pixel's weight (solid angle)
    index: wp.array(dtype=wp.int32),  # (M,) the sets' flat pixel indices, one set after another
    first: int,  # the launch's first set
    starts: wp.array(dtype=wp.int32),  # (S + 1,) first position of each set
    ks: wp.array(dtype=wp.int32),  # (S,) cells per set
    centre_starts: wp.array(dtype=wp.int32),  # (S + 1,) first output slot of each set's centres
    best: wp.array(dtype=wp.float64),  # (M,) scratch
    centres: wp.array(dtype=wp.int32),  # (Σk,) scratch: the centres
    assignment: wp.array(dtype=wp.int32),  # (M,) out: each position's cell in its set
    local: wp.array(dtype=wp.int32),  # (H·W,) scratch, all −1 between launches: pixel → position
    parent: wp.array(dtype=wp.int32),  # (M,) scratch: union-find of the positions
    width: int,
    height: int,
    piece: wp.array(dtype=wp.int32),  # (M,) out: each position's piece, 0 .. within its set
    pieces: wp.array(dtype=wp.int32),  # (S,) out: pieces per set
):
    s = first + wp.tid()
    lo = starts[s]
    hi = starts[s + 1]
    _kcenter_set(points, weights, index, lo, hi, ks[s], centre_starts[s], best, centres, assignment)
    for p in range(lo, hi):
        local[index[p]] = p
        parent[p] = p
    # 4-neighbours (columns wrap, rows stop at the poles) in the same cell are one piece;
    # positions of other sets (written concurrently) fall outside lo .. hi − 1
    for p in range(lo, hi):
        px = index[p]
        row = px // width
        col = px - row * width
        for side in range(2):
            nb = row * width + (col + 1) % width
            if side == 1:
                nb = px + width
            if side == 0 or row + 1 < height:
                q = local[nb]
                if q >= lo and q < hi and assignment[q] == assignment[p]:
                    ra = find_root(parent, p)
                    rb = find_root(parent, q)
                    if ra < rb:
                        parent[rb] = ra
                    elif rb < ra:
                        parent[ra] = rb
    # roots are each piece's first position: number the pieces in that order
    pieces[s] = number_range(parent, piece, lo, hi)
    for p in range(lo, hi):
        local[index[p]] = -1


def _work_bounds(ks: np.ndarray, sizes: np.ndarray, workers: int) -> list[int]:
    """Cut the sets into ``workers`` runs of about equal work Σ k·M: the runs' first sets and the set count."""
    work = np.cumsum(ks.astype(np.float64) * sizes.astype(np.float64))
    cuts = np.searchsorted(work, work[-1] * np.arange(1, workers, dtype=np.float64) / workers)
    return sorted(set([0, len(ks)] + [int(c) + 1 for c in cuts if 0 < int(c) + 1 < len(ks)]))


class PixelGrid:
    """A map's pixel directions and solid angles as warp arrays (CPU), and the scratch of
    :func:`kcenter_pieces` on it, made once so that a split of a small region costs little more
    than its pixels.

    Args:
        dirs: (H·W, 3) float64 unit vectors, row-major; omega: (H·W,) float64 weights.
    """

    def __init__(self, dirs: np.ndarray, omega: np.ndarray, height: int, width: int):
        warp_runtime.init()
        self.height, self.width = int(height), int(width)
        n = self.height * self.width
        dirs, omega = np.ascontiguousarray(dirs, np.float64), np.ascontiguousarray(omega, np.float64)
        cpu = dict(device="cpu")
        self.arrays = {
            "points": wp.array(dirs, dtype=wp.vec3d, **cpu),
            "weights": wp.array(omega, dtype=wp.float64, **cpu),
            "index": wp.zeros(n, dtype=wp.int32, **cpu),
            "starts": wp.zeros(n + 1, dtype=wp.int32, **cpu),
            "ks": wp.zeros(n, dtype=wp.int32, **cpu),
            "centre_starts": wp.zeros(n + 1, dtype=wp.int32, **cpu),
            "best": wp.zeros(n, dtype=wp.float64, **cpu),
            "centres": wp.zeros(n, dtype=wp.int32, **cpu),
            "assignment": wp.zeros(n, dtype=wp.int32, **cpu),
            "local": wp.array(np.full(n, -1, np.int32), dtype=wp.int32, **cpu),
            "parent": wp.zeros(n, dtype=wp.int32, **cpu),
            "piece": wp.zeros(n, dtype=wp.int32, **cpu),
            "pieces": wp.zeros(n, dtype=wp.int32, **cpu),
        }
        self.views = {k: a.numpy() for k, a in self.arrays.items()}  # numpy views of the same memory


def kcenter_pieces(
    grid: PixelGrid, pixels: np.ndarray, starts: np.ndarray, ks: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Farthest-point k-centre cells of pixel sets, cut into 4-connected pieces (one launch).

    Set s is the flat pixel indices ``pixels[starts[s]:starts[s + 1]]`` of ``grid`` (the sets
    disjoint); its cells are :func:`kcenter_sets`' (weights: the grid's solid angles), and a
    piece is a 4-connected part of a cell (columns wrap across the seam, rows stop at the poles).

    Returns:
        piece: (M,) int64, each pixel's piece within its set, numbered in order of each
            piece's first pixel in ``pixels``.
        pieces: (S,) int64, the pieces of each set.
    """
    m, sets = len(pixels), len(ks)
    sizes = np.diff(starts)
    if sets == 0 or int(starts[0]) != 0 or int(starts[-1]) != m or (ks < 1).any() or (ks > sizes).any():
        raise EnvstrataError("k-centre sets need starts 0 .. M (one more than ks) and 1 <= k <= set size")
    view, arr = grid.views, grid.arrays
    view["index"][:m] = pixels
    view["starts"][: sets + 1] = starts
    view["ks"][:sets] = ks
    np.cumsum(ks, out=view["centre_starts"][1 : sets + 1])
    inputs = [arr["points"], arr["weights"], arr["index"], 0] + [
        arr[k] for k in ("starts", "ks", "centre_starts", "best", "centres", "assignment", "local", "parent")
    ]
    inputs += [grid.width, grid.height]
    outputs = [arr["piece"], arr["pieces"]]
    bounds = _work_bounds(ks, sizes, warp_runtime.cpu_workers("cpu")) if sets > 1 else [0, 1]
    parts = [(hi - lo, inputs[:3] + [lo] + inputs[4:], outputs) for lo, hi in zip(bounds[:-1], bounds[1:])]
    warp_runtime.launch_parts(_cells_kernel, parts, "cpu")
    return view["piece"][:m].astype(np.int64), view["pieces"][:sets].astype(np.int64)


def kcenter_sets(
    points: torch.Tensor, starts: torch.Tensor, ks: torch.Tensor, weights: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Farthest-point k-centre of many point sets at once (one kernel launch).

    Args:
        points: (M, 3) float64 unit vectors, the sets stored one after another (any device).
        starts: (S + 1,) int64, set s is ``points[starts[s]:starts[s + 1]]`` (non-empty).
        ks: (S,) int64, 1 ≤ ks[s] ≤ size of set s.
        weights: optional (M,) non-negative weights (e.g. solid angles) used only for each
            set's mean direction that fixes its first centre; uniform when None.

    Returns:
        centres: (Σ ks,) int64, set s's centres at ``[cumsum(ks)[s−1] : cumsum(ks)[s]]``,
            as indices local to the set, in the order they were chosen.
        assignment: (M,) int64, the nearest centre (0..ks[s]−1, chordal distance) of every
            point within its set; exact ties go to the earlier centre.
    """
    device = points.device
    pts = points.to(torch.float64).contiguous()
    m = pts.shape[0]
    if m >= 2**31:
        raise EnvstrataError(f"k-centre supports fewer than 2^31 points, got {m}")
    starts = starts.to(device=device, dtype=torch.int32).contiguous()
    ks = ks.to(device=device, dtype=torch.int32).contiguous()
    w = (
        torch.ones(m, dtype=torch.float64, device=device)
        if weights is None
        else weights.to(device=device, dtype=torch.float64).contiguous()
    )
    sizes = starts[1:] - starts[:-1]
    if (
        len(starts) != len(ks) + 1
        or int(starts[0]) != 0
        or int(starts[-1]) != m
        or bool((ks < 1).any())
        or bool((ks > sizes).any())
    ):
        raise EnvstrataError("k-centre sets need starts 0 .. M (one more than ks) and 1 <= k <= set size")
    centre_starts = torch.zeros(len(ks) + 1, dtype=torch.int32, device=device)
    centre_starts[1:] = torch.cumsum(ks, 0)
    centres = torch.empty(int(centre_starts[-1]), dtype=torch.int32, device=device)
    assignment = torch.empty(m, dtype=torch.int32, device=device)
    if len(ks) == 0:
        return centres.long(), assignment.long()
    best = torch.empty(m, dtype=torch.float64, device=device)
    warp_runtime.init()
    wp_device = wp.device_from_torch(device)
    bounds = _work_bounds(ks.cpu().numpy(), sizes.cpu().numpy(), warp_runtime.cpu_workers(wp_device))
    index = torch.arange(m, dtype=torch.int32, device=device)
    pts_wp, w_wp, best_wp = wp.from_torch(pts, dtype=wp.vec3d), wp.from_torch(w), wp.from_torch(best)
    index_wp = wp.from_torch(index)
    centres_wp, assignment_wp = wp.from_torch(centres), wp.from_torch(assignment)
    parts = [
        (
            hi - lo,
            [
                pts_wp,
                w_wp,
                index_wp,
                wp.from_torch(starts[lo : hi + 1]),
                wp.from_torch(ks[lo:hi]),
                wp.from_torch(centre_starts[lo : hi + 1]),
                best_wp,
            ],
            [centres_wp, assignment_wp],
        )
        for lo, hi in zip(bounds[:-1], bounds[1:])
    ]
    warp_runtime.launch_parts(_kcenter_kernel, parts, wp_device)
    return centres.long(), assignment.long()


def farthest_point_kcenter(
    points: torch.Tensor, k: int, weights: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Greedy farthest-point k-centre (a 2-approximation) on unit vectors.

    Args:
        points: (M, 3) float64 unit vectors (any device).
        k: number of centres, 1 ≤ k ≤ M.
        weights: optional (M,) non-negative weights (e.g. solid angles) used only for the
            mean direction that fixes the first centre; uniform when None.

    Returns:
        centres: (k,) int64 indices into ``points``, in the order they were chosen.
        assignment: (M,) int64 in [0, k): the nearest centre (chordal distance) of every
            point; exact ties go to the earlier centre. ``assignment[centres[c]] == c``.
    """
    if points.dim() != 2 or points.shape[1] != 3:
        raise EnvstrataError(f"k-centre points must be (M, 3), got {tuple(points.shape)}")
    m = points.shape[0]
    if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= m:
        raise EnvstrataError(f"k-centre needs 1 <= k <= {m} (the number of points), got k = {k!r}")
    if weights is not None and tuple(weights.shape) != (m,):
        raise EnvstrataError(f"k-centre weights must be ({m},), got {tuple(weights.shape)}")
    starts = torch.tensor([0, m], dtype=torch.int64)
    return kcenter_sets(points, starts, torch.tensor([k], dtype=torch.int64), weights)
