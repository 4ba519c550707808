"""The adaptive merge (Alg. 2, Eq. 9–10): merge down to exactly N regions.

The region of minimum Γ is merged with the neighbour j minimising Γ(L_i + L_j, Δω_i + Δω_j)
until exactly N remain. Adjacency is sparse neighbour lists and candidates sit in a heap
with lazy invalidation (a popped entry whose region died or changed since is skipped),
O(R log R) instead of the paper's dense R × R matrix; the loop is a single-threaded warp
kernel. Ties are broken by region label.

Label maps are (H, W) numpy int arrays, 0..R−1 (:mod:`pipeline.numerics.strata_regions`).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from pipeline.core import warp_runtime
from pipeline.core.errors import EnvstrataError

from .graph import find_root
from .strata_regions import DEFAULT_A, DEFAULT_B, PixelData, Regions, compact, frozen_regions, region_adjacency

wp.set_module_options({"enable_backward": False})


@wp.func
def _heap_before(
    hkey: wp.array(dtype=wp.float64), hlab: wp.array(dtype=wp.int32), hver: wp.array(dtype=wp.int32), x: int, y: int
):
    """Heap order: (Γ, label, version) lexicographic, as Python's tuple comparison."""
    if hkey[x] != hkey[y]:
        return hkey[x] < hkey[y]
    if hlab[x] != hlab[y]:
        return hlab[x] < hlab[y]
    return hver[x] < hver[y]


@wp.func
def _heap_swap(
    hkey: wp.array(dtype=wp.float64), hlab: wp.array(dtype=wp.int32), hver: wp.array(dtype=wp.int32), x: int, y: int
):
    k = hkey[x]
    hkey[x] = hkey[y]
    hkey[y] = k
    lab = hlab[x]
    hlab[x] = hlab[y]
    hlab[y] = lab
    ver = hver[x]
    hver[x] = hver[y]
    hver[y] = ver


@wp.func
def _heap_push(
    hkey: wp.array(dtype=wp.float64),
    hlab: wp.array(dtype=wp.int32),
    hver: wp.array(dtype=wp.int32),
    size: int,
    key: wp.float64,
    label: int,
    version: int,
):
    """Insert into the binary heap of ``size`` entries; returns the new size."""
    hkey[size] = key
    hlab[size] = label
    hver[size] = version
    x = size
    while x > 0:
        up = (x - 1) // 2
        if not _heap_before(hkey, hlab, hver, x, up):
            break
        _heap_swap(hkey, hlab, hver, x, up)
        x = up
    return size + 1


@wp.func
def _heap_pop(
    hkey: wp.array(dtype=wp.float64), hlab: wp.array(dtype=wp.int32), hver: wp.array(dtype=wp.int32), size: int
):
    """Move the root to slot size − 1 and restore the heap on the first size − 1 slots."""
    last = size - 1
    _heap_swap(hkey, hlab, hver, 0, last)
    x = int(0)
    while 2 * x + 1 < last:
        c = 2 * x + 1
        if c + 1 < last and _heap_before(hkey, hlab, hver, c + 1, c):
            c = c + 1
        if not _heap_before(hkey, hlab, hver, c, x):
            break
        _heap_swap(hkey, hlab, hver, x, c)
        x = c
    return last


@wp.kernel
def _merge_kernel(
    lum: wp.array(dtype=wp.float64),  # (R,) region luminance, updated as regions merge
    omega: wp.array(dtype=wp.float64),  # (R,) region solid angle
    a: wp.float64,
    b: wp.float64,
    target: int,  # regions to leave
    head: wp.array(dtype=wp.int32),  # (R,) first neighbour entry of each region, −1 if none
    tail: wp.array(dtype=wp.int32),  # (R,) last neighbour entry
    nbr: wp.array(dtype=wp.int32),  # (E,) neighbour of an entry (a region, maybe since absorbed)
    nxt: wp.array(dtype=wp.int32),  # (E,) next entry of the same list, −1 at the end
    parent: wp.array(dtype=wp.int32),  # (R,) union-find: absorbed → absorber, roots point to themselves
    mark: wp.array(dtype=wp.int32),  # (R,) scratch, zeros: last scan that saw a region
    version: wp.array(dtype=wp.int32),  # (R,) zeros: heap entries with an older version are stale
    hkey: wp.array(dtype=wp.float64),  # (2R,) heap scratch
    hlab: wp.array(dtype=wp.int32),
    hver: wp.array(dtype=wp.int32),
    kept: wp.array(dtype=wp.int32),  # (R,) out: region i* of each merge
    absorbed: wp.array(dtype=wp.int32),  # (R,) out: region j* of each merge
    status: wp.array(dtype=wp.int32),  # (2,) out: merges done, 1 if the graph was disconnected
):
    r = lum.shape[0]
    size = int(0)
    for i in range(r):
        size = _heap_push(hkey, hlab, hver, size, wp.pow(lum[i], a) * wp.pow(omega[i], b), i, 0)
    remaining = r
    merges = int(0)
    while remaining > target and size > 0:
        size = _heap_pop(hkey, hlab, hver, size)
        i = hlab[size]
        if parent[i] == i and hver[size] == version[i]:  # else: stale entry
            # scan i's neighbours: resolve absorbed ones to their root, drop i itself and
            # duplicates (compacting the list), keep the j minimising (Γ(i ∪ j), j)
            stamp = merges + 1
            best = int(-1)
            best_key = wp.float64(0.0)
            prev = int(-1)
            e = int(head[i])
            while e >= 0:
                following = int(nxt[e])
                q = find_root(parent, int(nbr[e]))
                if q == i or mark[q] == stamp:
                    if prev < 0:
                        head[i] = following
                    else:
                        nxt[prev] = following
                else:
                    mark[q] = stamp
                    nbr[e] = q
                    prev = e
                    key = wp.pow(lum[i] + lum[q], a) * wp.pow(omega[i] + omega[q], b)
                    if best < 0 or key < best_key or (key == best_key and q < best):
                        best = q
                        best_key = key
                e = following
            tail[i] = prev
            if best < 0:
                continue  # no neighbour left: i is alone in its component, which is done
            j = best
            kept[merges] = i
            absorbed[merges] = j
            merges += 1
            lum[i] = lum[i] + lum[j]
            omega[i] = omega[i] + omega[j]
            parent[j] = i
            if head[j] >= 0:  # i inherits j's neighbour list
                if head[i] < 0:
                    head[i] = head[j]
                else:
                    nxt[tail[i]] = head[j]
                tail[i] = tail[j]
                head[j] = -1
            version[i] = version[i] + 1
            size = _heap_push(hkey, hlab, hver, size, wp.pow(lum[i], a) * wp.pow(omega[i], b), i, version[i])
            remaining -= 1
    status[0] = merges
    if remaining > target:
        status[1] = 1  # the region graph has more components than target


def merge_order(
    lum: np.ndarray,
    omega: np.ndarray,
    pairs: tuple[np.ndarray, np.ndarray],
    n: int,
    a: float = DEFAULT_A,
    b: float = DEFAULT_B,
) -> list[tuple[int, int]]:
    """Algorithm 2 on a region graph: the (kept, absorbed) merges that leave n regions.

    Picks i* = argmin Γ_i (ties: lower label), then j* = argmin over neighbours of
    Γ(L_i + L_j, Δω_i + Δω_j) (ties: lower label); j* is absorbed into i*. A binary heap
    with lazy invalidation (an entry whose region died or changed since is skipped) and
    sparse neighbour lists: j*'s list is appended to i*'s, and absorbed neighbours are
    resolved through a union-find and deduplicated when i*'s list is next scanned. It
    runs as one single-threaded warp kernel on the CPU.
    """
    r = len(lum)
    u = np.asarray(pairs[0], np.int64)
    v = np.asarray(pairs[1], np.int64)
    link = u != v
    src = np.concatenate([u[link], v[link]])
    dst = np.concatenate([v[link], u[link]])
    order = np.argsort(src, kind="stable")
    src, nbr = src[order], dst[order].astype(np.int32)
    e = len(src)
    nxt = np.arange(1, e + 1, dtype=np.int32)
    last = np.ones(e, bool)
    last[:-1] = src[1:] != src[:-1]
    nxt[last] = -1
    head = np.full(r, -1, np.int32)
    tail = np.full(r, -1, np.int32)
    starts = np.searchsorted(src, np.arange(r))
    stops = np.searchsorted(src, np.arange(r), side="right")
    has = stops > starts
    head[has] = starts[has]
    tail[has] = stops[has] - 1
    out = np.zeros((2, max(r, 1)), np.int32)
    status = np.zeros(2, np.int32)
    warp_runtime.init()
    arr = lambda x, dtype: wp.array(np.ascontiguousarray(x), dtype=dtype, device="cpu")  # noqa: E731
    kept_wp, absorbed_wp, status_wp = arr(out[0], wp.int32), arr(out[1], wp.int32), arr(status, wp.int32)
    wp.launch(
        _merge_kernel,
        dim=1,
        device="cpu",
        inputs=[
            arr(np.asarray(lum, np.float64), wp.float64),
            arr(np.asarray(omega, np.float64), wp.float64),
            float(a),
            float(b),
            int(n),
            arr(head, wp.int32),
            arr(tail, wp.int32),
            arr(nbr, wp.int32),
            arr(nxt, wp.int32),
            arr(np.arange(r, dtype=np.int32), wp.int32),
            arr(np.zeros(r, np.int32), wp.int32),
            arr(np.zeros(r, np.int32), wp.int32),
            arr(np.zeros(2 * r, np.float64), wp.float64),
            arr(np.zeros(2 * r, np.int32), wp.int32),
            arr(np.zeros(2 * r, np.int32), wp.int32),
        ],
        outputs=[kept_wp, absorbed_wp, status_wp],
    )
    wp.synchronize_device("cpu")
    count, disconnected = status_wp.numpy().tolist()
    if disconnected:
        raise EnvstrataError("region graph is disconnected: cannot merge down to the requested count")
    kept, absorbed = kept_wp.numpy()[:count].tolist(), absorbed_wp.numpy()[:count].tolist()
    return list(zip(kept, absorbed))


def adaptive_merge(
    labels: np.ndarray,
    pix: PixelData,
    n: int,
    a: float = DEFAULT_A,
    b: float = DEFAULT_B,
    frozen: np.ndarray | None = None,
) -> np.ndarray:
    """Algorithm 2 on a label map: merge down to exactly n regions (needs ≥ n regions).

    With ``frozen``, Algorithm 2 runs on the graph of the free regions alone (their
    adjacencies among themselves) down to n minus the frozen count.
    """
    labels = compact(labels)
    reg = Regions(labels, pix)
    if reg.count < n:
        raise EnvstrataError(f"adaptive merge needs at least {n} regions, got {reg.count}")
    if reg.count == n:
        return labels
    u, v, _ = region_adjacency(labels)
    free = np.nonzero(~frozen_regions(labels.reshape(-1), frozen, reg.count))[0]
    target = n - (reg.count - len(free))
    if target < 1 and reg.count > n:
        raise EnvstrataError(f"adaptive merge: {reg.count - len(free)} frozen strata leave no room for {n}")
    # Free regions keep their relative order, so ties break as on the whole graph.
    local = np.full(reg.count, -1, np.int64)
    local[free] = np.arange(len(free))
    link = (local[u] >= 0) & (local[v] >= 0)
    parent = np.arange(reg.count)
    order = merge_order(reg.lum[free], reg.omega[free], (local[u[link]], local[v[link]]), max(target, 1), a, b)
    for keep, absorbed in order:
        parent[free[absorbed]] = free[keep]
    # resolve chains absorbed → keep → … to the surviving root
    while True:
        nxt = parent[parent]
        if np.array_equal(nxt, parent):
            break
        parent = nxt
    return compact(parent[labels])
