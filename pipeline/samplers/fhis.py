"""Fast hierarchical importance sampling (Ostromoukhov, Donohue & Jodoin, "Fast hierarchical
importance sampling with blue noise properties", SIGGRAPH 2004, the paper's [11]) —
registry name ``fhis``.

The lat-long map (pixel units, x = column, y = row) is covered by one obtuse Robinson
triangle, the prototile of the Penrose tiling, which is subdivided by the golden-ratio
deflation of Robinson triangles (an acute "thin" triangle splits into one thin and one
obtuse, an obtuse one into two obtuse and one thin; repeated deflation gives the Penrose
P3 tiling). The density is the solid-angle-weighted luminance w = Y × Δω, so a tile's
importance is Σ w over the pixels whose centres it holds.

Hierarchical thresholding: a tile is subdivided while its importance exceeds a
threshold τ; the leaves at τ are the samples, one per tile that holds pixels. Child
importances never exceed their parent's, so lowering τ splits tiles in decreasing
order of importance (ties: more pixels first, then the earlier tile); we find the τ that
gives N tiles exactly (the limit the original's bisection on τ converges to): the tile
tree is grown in batches, every batch deflating all the candidate tiles at once
(vectorised over their pixels), until the tiles split in that order reach N. A split
adds 1 or 2 non-empty tiles; when the last split would overshoot N by one, its two
least important children stay together as one stratum.

Sample placement: the original moves each tile's point by a precomputed table of
correction vectors (obtained offline by Lloyd relaxation) to improve its blue-noise
spectrum. We do not tabulate them; instead each sample sits at its tile's energy
centroid (a unit-vector mean over the tile's pixels) — one density-weighted Lloyd step,
the same intent. Power: the tile's integral Σ radiance × Δω, so the total is conserved.

Parameters: none besides ``n`` (:class:`~pipeline.samplers.base.NoParams`). Deterministic
(no jitter; ``seed`` is ignored).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from pipeline.core.envmap import EnvMapBatch, weighted_luminance
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet, lights_from_labels

from .base import NoParams, register

GOLDEN = (1.0 + math.sqrt(5.0)) / 2.0
THIN, FAT = 0, 1


def _deflate(kind: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Children of K Robinson triangles (kinds (K,), vertices (K, 2) each, apex first).

    Returns child kinds (K, 3) (−1 in the unused third slot of a thin tile) and child
    vertices (K, 3, 3, 2), in the order of :func:`subdivide`.
    """
    thin = (kind == THIN)[:, None]
    p = a + (b - a) / GOLDEN
    q = b + (a - b) / GOLDEN
    r = b + (c - b) / GOLDEN
    kinds = np.where(thin, np.array([THIN, FAT, -1]), np.array([FAT, FAT, THIN]))
    verts = np.stack(
        [
            np.where(thin[..., None], np.stack([c, p, b], 1), np.stack([r, c, a], 1)),
            np.where(thin[..., None], np.stack([p, c, a], 1), np.stack([q, r, b], 1)),
            np.stack([r, q, a], 1),
        ],
        axis=1,
    )
    return kinds, verts


def subdivide(
    kind: int, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
    """Deflate one Robinson triangle into its children (kind, A, B, C).

    The first vertex is always the apex between the two equal sides.
    Thin (36° at A, AB = AC = φ·BC): P on AB with |AP| = |AB|/φ → (thin C P B), (fat P C A).
    Fat (108° at A, BC = φ·AB): Q on BA with |BQ| = |BA|/φ, R on BC with |BR| = |BC|/φ →
    (fat R C A), (fat Q R B), (thin R Q A).
    """
    kinds, verts = _deflate(np.array([kind]), *(np.asarray(v, dtype=np.float64)[None] for v in (a, b, c)))
    return [(int(k), *v) for k, v in zip(kinds[0], verts[0]) if k >= 0]


def _line(origin: np.ndarray, towards: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Coefficients (K, 3) of f(x, y) = n_x x + n_y y + c, zero on the line origin→towards
    and positive on the side of ``reference`` (all (K, 2))."""
    normal = np.stack([origin[:, 1] - towards[:, 1], towards[:, 0] - origin[:, 0]], axis=1)
    normal *= np.sign(((reference - origin) * normal).sum(axis=1))[:, None]
    return np.concatenate([normal, -(normal * origin).sum(axis=1, keepdims=True)], axis=1)


def _child_lines(kind: np.ndarray, verts: np.ndarray) -> np.ndarray:
    """The edges (K, 2, 3) that separate the children (vertices (K, 3, 3, 2) from
    :func:`_deflate`) of K tiles, as :func:`_line` coefficients.

    Thin (C P B), (P C A): they share P–C; f₀ ≥ 0 on B's side is child 0, else child 1.
    Fat (R C A), (Q R B), (R Q A): R–A cuts off child 0 (f₀ ≥ 0 on C's side); in the
    rest, R–Q separates child 1 (f₁ ≥ 0 on B's side) from child 2.
    """
    thin = (kind == THIN)[:, None]
    first = np.where(
        thin,
        _line(verts[:, 0, 1], verts[:, 0, 0], verts[:, 0, 2]),
        _line(verts[:, 0, 0], verts[:, 0, 2], verts[:, 0, 1]),
    )
    second = _line(verts[:, 1, 1], verts[:, 1, 0], verts[:, 1, 2])
    return np.stack([first, second], axis=1)


def _child_of_points(
    thin: np.ndarray, lines: np.ndarray, owner: np.ndarray, x: np.ndarray, y: np.ndarray
) -> np.ndarray:
    """Child slot (P,) in [0, 3) of points (x, y) inside their parent tiles ``owner`` (P,)
    (is-thin (K,), separating lines (K, 2, 3) from :func:`_child_lines`)."""
    # One flat np.take per coefficient: multi-dimensional fancy indexing is far slower.
    f0, f1 = (
        lines[:, i, 0].take(owner) * x + lines[:, i, 1].take(owner) * y + lines[:, i, 2].take(owner) for i in (0, 1)
    )
    return np.where(f0 >= 0, 0, np.where(thin.take(owner) | (f1 >= 0), 1, 2))


def prototile(width: int, height: int) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """An obtuse Robinson triangle (apex first, 108°) containing the rectangle [0, W] × [0, H]."""
    margin = 0.5
    tan36 = math.tan(math.radians(36.0))
    half = width / 2.0 + margin + (height + 2.0 * margin) / tan36
    a = np.array([width / 2.0 - half, -margin])
    c = np.array([width / 2.0 + half, -margin])
    apex = np.array([width / 2.0, -margin + half * tan36])
    return FAT, apex, a, c


def _min_barycentric(points: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Smallest barycentric coordinate of each point (P, 2) in triangle ABC (≥ 0 inside)."""
    v0, v1, v2 = b - a, c - a, points - a
    den = v0[0] * v1[1] - v1[0] * v0[1]
    beta = (v2[:, 0] * v1[1] - v1[0] * v2[:, 1]) / den
    gamma = (v0[0] * v2[:, 1] - v2[:, 0] * v0[1]) / den
    return np.minimum(np.minimum(beta, gamma), 1.0 - beta - gamma)


class _TileTree:
    """The Robinson-triangle hierarchy over the map's pixel centres, grown on demand.

    Node arrays: ``kind``, ``verts`` (·, 3, 2), ``importance`` (Σ density × area of its
    pixels), ``npix``, ``parent`` (children are numbered after their parent, in slot order) and
    ``nchild`` (non-empty children; −1 while not yet deflated). ``leaf`` (P,) is the
    deepest node so far of every pixel.
    """

    def __init__(self, energy: np.ndarray):
        h, w = energy.shape
        rows, cols = np.divmod(np.arange(h * w), w)
        self.x, self.y = cols + 0.5, rows + 0.5  # pixel centres
        self.energy = energy.ravel()
        kind, a, b, c = prototile(w, h)
        self.kind = np.array([kind])
        self.verts = np.stack([a, b, c])[None]
        self.importance = np.array([self.energy.sum()])
        self.npix = np.array([h * w])
        self.parent = np.array([-1])
        self.nchild = np.array([-1])
        self.leaf = np.zeros(h * w, dtype=np.int64)

    def deflate(self, nodes: np.ndarray) -> None:
        """Split the (not yet deflated) ``nodes`` into their non-empty children, at once."""
        local = np.full(len(self.kind), -1)
        local[nodes] = np.arange(len(nodes))
        pix = np.nonzero(local.take(self.leaf) >= 0)[0]
        owner = local.take(self.leaf.take(pix))
        kinds, verts = _deflate(self.kind[nodes], *(self.verts[nodes, i] for i in range(3)))
        lines = _child_lines(self.kind[nodes], verts)
        key = owner * 3 + _child_of_points(self.kind[nodes] == THIN, lines, owner, self.x.take(pix), self.y.take(pix))
        npix = np.bincount(key, minlength=3 * len(nodes))
        made = np.nonzero(npix)[0]  # (node, slot) pairs that hold pixels, in node order
        new_id = np.full(3 * len(nodes), -1)
        new_id[made] = len(self.kind) + np.arange(len(made))
        self.leaf[pix] = new_id.take(key)
        self.nchild[nodes] = np.bincount(made // 3, minlength=len(nodes))
        parents, slots = nodes[made // 3], made % 3
        self.kind = np.concatenate([self.kind, kinds[made // 3, slots]])
        self.verts = np.concatenate([self.verts, verts[made // 3, slots]])
        self.importance = np.concatenate(
            [self.importance, np.bincount(key, self.energy.take(pix), 3 * len(nodes))[made]]
        )
        self.npix = np.concatenate([self.npix, npix[made]])
        self.parent = np.concatenate([self.parent, parents])
        self.nchild = np.concatenate([self.nchild, np.full(len(made), -1)])


def penrose_tiles(energy: np.ndarray, n: int) -> np.ndarray:
    """Labels (H, W) int64 in [0, n): the Penrose tile holding each pixel centre.

    Args:
        energy: (H, W) float64 density × pixel area (Σ over a tile = its importance).
    """
    h, w = energy.shape
    tree = _TileTree(energy)
    while True:
        # Tiles of more than one pixel, in the order lowering τ splits them.
        cand = np.nonzero(tree.npix > 1)[0]
        order = cand[np.lexsort((cand, -tree.npix[cand], -tree.importance[cand]))]
        known = tree.nchild[order] >= 0
        stop = int(np.argmin(known)) if not known.all() else len(order)  # first tile not yet deflated
        count = 1 + np.cumsum(tree.nchild[order[:stop]] - 1)
        if n == 1 or (count >= n).any():
            break
        if stop == len(order):
            raise EnvstrataError(f"fhis cannot split a {w}x{h} map into exactly {n} Penrose tiles; use fewer lights")
        # Each split adds at most 2 tiles: deflate the next ⌈budget left / 2⌉ candidates
        # together (in order; any that end up unsplit cost only time).
        frontier = order[stop:][~known[stop:]]
        tree.deflate(frontier[: max(1, (n - int(count[-1] if stop else 1) + 1) // 2)])
    last = int(np.argmax(count >= n)) if n > 1 else -1
    split = np.zeros(len(tree.kind), dtype=bool)
    split[order[: last + 1]] = True
    # The stratum of a node is its highest ancestor-or-self whose parent was split.
    up = np.where((tree.parent < 0) | split[np.maximum(tree.parent, 0)], np.arange(len(split)), tree.parent)
    while not np.array_equal(up, up[up]):
        up = up[up]
    stratum = up[tree.leaf]
    if n > 1 and int(count[last]) == n + 1:
        # The last split overshoots by one: its two least important children stay together.
        kids = np.nonzero(tree.parent == order[last])[0]
        kids = kids[np.argsort(-tree.importance[kids], kind="stable")]
        stratum[stratum == kids[-1]] = kids[-2]
    _, labels = np.unique(stratum, return_inverse=True)
    return labels.reshape(h, w)


def fhis_lights(radiance: torch.Tensor, n: int) -> LightSet:
    """FHIS lights of one (3, H, W) map; ``labels`` maps each pixel to its tile."""
    labels = penrose_tiles(weighted_luminance(radiance).cpu().numpy(), n)
    return lights_from_labels(
        radiance, torch.from_numpy(labels).to(radiance.device), "fhis", "energy", fallback="area", count=n
    )


def sample_fhis(batch: EnvMapBatch, n: int, *, seed: int = 0, params: NoParams = NoParams()) -> list[LightSet]:
    return [fhis_lights(frame, n) for frame in batch.radiance]


register(
    "fhis",
    sample_fhis,
    NoParams,
    rank=8,
    paper_column=4,
    description="fast hierarchical importance sampling: Penrose (Robinson triangle) tiles thresholded by importance",
    reference="Ostromoukhov, Donohue & Jodoin 2004, Fast hierarchical importance sampling with blue noise "
    "properties (paper ref. [11])",
)
