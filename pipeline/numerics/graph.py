"""Graphs on the equirectangular pixel grid: its 4-neighbour edges and union-find components.

The pixel grid wraps in longitude (column W−1 touches column 0) but not over the poles.
Connected components come from a single-threaded union-find warp kernel on the CPU, which
skips scipy's sparse-matrix construction and gives scipy's numbering (components in order
of their first node). :func:`find_root` and :func:`number_components` are warp functions
for other union-find kernels (mean-shift's bounded fusion, Algorithm 2's merge).
"""

from __future__ import annotations

import functools

import numpy as np
import warp as wp

from pipeline.core import warp_runtime

wp.set_module_options({"fast_math": True, "enable_backward": False})  # this module's kernels


@functools.lru_cache(maxsize=8)
def grid_edges(height: int, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """4-neighbour edges of an equirectangular pixel grid (columns wrap, poles do not).

    Returns (p, q, vertical): flat pixel indices p, q = right or lower neighbour of p, and
    whether the edge is vertical. Right neighbours of column W−1 are column 0. The arrays
    are cached per size and read-only.
    """
    idx = np.arange(height * width, dtype=np.int64).reshape(height, width)
    right = np.roll(idx, -1, axis=1)
    p = np.concatenate([idx.ravel(), idx[:-1].ravel()])
    q = np.concatenate([right.ravel(), idx[1:].ravel()])
    vertical = np.concatenate([np.zeros(height * width, bool), np.ones((height - 1) * width, bool)])
    if width == 1:  # a column has no horizontal neighbour but itself
        keep = vertical
        p, q, vertical = p[keep], q[keep], vertical[keep]
    for a in (p, q, vertical):
        a.flags.writeable = False
    return p, q, vertical


@wp.func
def find_root(parent: wp.array(dtype=wp.int32), x: int):
    """Union-find root of x, halving the path on the way."""
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@wp.func
def number_range(parent: wp.array(dtype=wp.int32), labels: wp.array(dtype=wp.int32), lo: int, hi: int):
    """Label every node lo .. hi − 1 (a union-find closed on that range, each root its
    component's smallest node) by its component, numbered 0, 1, … in order of each
    component's first node; returns the count."""
    c = int(0)
    for i in range(lo, hi):
        r = find_root(parent, i)
        if r == i:
            labels[i] = c
            c += 1
        else:
            labels[i] = labels[r]
    return c


@wp.func
def number_components(parent: wp.array(dtype=wp.int32), labels: wp.array(dtype=wp.int32)):
    """Label every node by its component, numbered in order of each component's first node
    (every root is its component's smallest node); returns the count."""
    return number_range(parent, labels, 0, parent.shape[0])


@wp.kernel
def _components_kernel(
    src: wp.array(dtype=wp.int32),
    dst: wp.array(dtype=wp.int32),
    parent: wp.array(dtype=wp.int32),
    labels: wp.array(dtype=wp.int32),
    count: wp.array(dtype=wp.int32),
):
    # One thread. Unions keep the smaller index as the root, so every root is the first
    # node of its component and a forward scan numbers components by their first node.
    n = parent.shape[0]
    for i in range(n):
        parent[i] = i
    for e in range(src.shape[0]):
        ra = find_root(parent, src[e])
        rb = find_root(parent, dst[e])
        if ra < rb:
            parent[rb] = ra
        elif rb < ra:
            parent[ra] = rb
    count[0] = number_components(parent, labels)


def components(src: np.ndarray, dst: np.ndarray, n: int) -> tuple[int, np.ndarray]:
    """Connected components of an undirected graph on nodes 0..n−1 with edges (src, dst).

    Args:
        src, dst: (E,) integer end nodes of the edges (self loops and repeats allowed).
        n: node count.

    Returns:
        The component count and (n,) int32 labels, the same as
        ``scipy.sparse.csgraph.connected_components(directed=False)``.
    """
    warp_runtime.init()
    labels = wp.empty(n, dtype=wp.int32, device="cpu")
    count = wp.zeros(1, dtype=wp.int32, device="cpu")
    wp.launch(
        _components_kernel,
        dim=1,
        device="cpu",
        inputs=[
            wp.array(np.ascontiguousarray(src, np.int32), dtype=wp.int32, device="cpu"),
            wp.array(np.ascontiguousarray(dst, np.int32), dtype=wp.int32, device="cpu"),
            wp.empty(n, dtype=wp.int32, device="cpu"),
        ],
        outputs=[labels, count],
    )
    wp.synchronize_device("cpu")
    return int(count.numpy()[0]), labels.numpy()


def connected_labels(linked: np.ndarray, p: np.ndarray, q: np.ndarray, height: int, width: int) -> np.ndarray:
    """Connected components of the pixel graph restricted to ``linked`` edges, (H, W) int32.

    Labels are numbered in row-major order of each component's first pixel.
    """
    _, labels = components(p[linked], q[linked], height * width)
    return labels.reshape(height, width)
