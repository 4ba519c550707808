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

import torch
import warp as wp

from pipeline.core import warp_runtime
from pipeline.core.errors import EnvstrataError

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


@wp.kernel
def _kcenter_kernel(
    points: wp.array(dtype=wp.vec3d),  # (M,) unit vectors, sets stored one after another
    weights: wp.array(dtype=wp.float64),  # (M,) weights of the mean direction
    starts: wp.array(dtype=wp.int32),  # (S + 1,) first point of each set
    ks: wp.array(dtype=wp.int32),  # (S,) centres per set
    centre_starts: wp.array(dtype=wp.int32),  # (S + 1,) first output slot of each set's centres
    best: wp.array(dtype=wp.float64),  # (M,) scratch: quantised similarity to the nearest centre
    centres: wp.array(dtype=wp.int32),  # (Σk,) out: chosen centres, local indices, in order
    assignment: wp.array(dtype=wp.int32),  # (M,) out: index of the nearest centre, 0..k−1
):
    s = wp.tid()
    lo = starts[s]
    hi = starts[s + 1]
    k = ks[s]
    out = centre_starts[s]
    done = wp.float64(1e300)  # chosen centres: never chosen again nor reassigned
    # mean direction (weighted), the rotation-invariant reference of the first centre
    acc = wp.vec3d()
    wsum = wp.float64(0.0)
    for p in range(lo, hi):
        acc += weights[p] * points[p]
        wsum += weights[p]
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
        q = points[p]
        sim = _quantise(wp.dot(q, ref))
        y = _quantise(q[1])
        if (
            p == lo
            or sim < top
            or (
                sim == top
                and (y > top_y or (y == top_y and _azimuth_key(q, phi_ref) > _azimuth_key(points[nxt], phi_ref)))
            )
        ):
            nxt = p
            top = sim
            top_y = y
    for c in range(k):
        centre = points[nxt]
        chosen = nxt
        centres[out + c] = chosen - lo
        top = done
        # one fused pass: points closer to the new centre join it; find the next farthest
        for p in range(lo, hi):
            q = points[p]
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
                    or (y == top_y and _azimuth_key(q, phi_ref) > _azimuth_key(points[nxt], phi_ref))
                ):
                    nxt = p
                    top = sim
                    top_y = y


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
    # parts of about equal work Σ k·M (one part on CUDA, where every set is a GPU thread)
    work = torch.cumsum(ks.double() * sizes.double(), 0)
    workers = warp_runtime.cpu_workers(wp_device)
    cuts = torch.searchsorted(work, work[-1] * torch.arange(1, workers, dtype=torch.float64, device=device) / workers)
    bounds = sorted(set([0, len(ks)] + [int(c) + 1 for c in cuts.cpu() if 0 < int(c) + 1 < len(ks)]))
    pts_wp, w_wp, best_wp = wp.from_torch(pts, dtype=wp.vec3d), wp.from_torch(w), wp.from_torch(best)
    centres_wp, assignment_wp = wp.from_torch(centres), wp.from_torch(assignment)
    parts = [
        (
            hi - lo,
            [
                pts_wp,
                w_wp,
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
