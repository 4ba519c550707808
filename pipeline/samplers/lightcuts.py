"""Lightcuts (Walter, Fernandez, Arbree, Bala, Donikian & Greenberg, "Lightcuts: a scalable
approach to illumination", SIGGRAPH 2005, the paper's [12]) used as the paper used it —
registry name ``lightcuts``.

1. Base lights: ``base_lights`` (3000, as in the paper) lights from structured
   importance sampling (:mod:`.structured`), each with its stratum's power.
2. Light tree: agglomerative clustering of those directional lights. Every cluster C has
   an intensity I_C (the luminance of its power), the axis-aligned bounding box of its
   lights' unit directions and a representative light. The pair whose union has the
   smallest cost I_C · |bbox diagonal|² (intensity × squared angular bound: the chord of
   the box diagonal bounds the angle between its directions) is merged next, as in
   Walter et al.'s greedy build; every cluster keeps its best partner, so a merge
   rescans only the clusters whose partner it consumed (warp kernels; a scan walks the
   clusters sorted by box x and stops where the x gap alone bounds the cost above the
   best, which prunes work but not results). The merged cluster's
   representative is one of its children's, chosen with probability ∝ their intensity.
3. Horizontal cut: starting from the root, the cut cluster with the largest bound
   I_C · |bbox diagonal| (intensity × angular extent; material and geometry terms
   omitted, as in the paper) is replaced by its two children until the cut has N
   clusters.
4. One light per cut cluster at its representative's direction with the cluster's total
   RGB power (Σ radiance × Δω over its base strata, so the total is the map's power).

Randomised (the representatives): ``seed`` and the frame's content hash seed a
torch.Generator, so the same frame and seed give bit-identical lights wherever it sits in a batch.

Parameters (:class:`LightcutsParams`; None: structured's own default, and not recorded):

    ============== ============ ======= ========================================================
    name           type         default meaning
    ============== ============ ======= ========================================================
    base_lights    int          3000    structured lights the tree is built on (at least N, at
                                        most the map's pixel count)
    levels         int | None   None    structured's intensity levels for the base lights
    a              float | None None    structured's exponent of L in Γ
    b              float | None None    structured's exponent of Δω in Γ
    max_candidates int | None   None    structured's k-centre candidates per component
    ============== ============ ======= ========================================================
"""

from __future__ import annotations

import dataclasses
import heapq
from dataclasses import dataclass

import numpy as np
import torch
import warp as wp

from pipeline.core import warp_runtime
from pipeline.core.envmap import REC709, EnvMapBatch
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet, lights_from_labels

from ._points import frame_generator
from .base import register
from .structured import StructuredParams, structured_lights

wp.set_module_options({"enable_backward": False})


@wp.func
def _pair_cost(
    lo_a: wp.vec3d, hi_a: wp.vec3d, i_a: wp.float64, lo_b: wp.vec3d, hi_b: wp.vec3d, i_b: wp.float64
) -> wp.float64:
    """Cost of merging two clusters: (I_a + I_b) · |diagonal of the union of their boxes|²."""
    e0 = wp.max(hi_b[0], hi_a[0]) - wp.min(lo_b[0], lo_a[0])
    e1 = wp.max(hi_b[1], hi_a[1]) - wp.min(lo_b[1], lo_a[1])
    e2 = wp.max(hi_b[2], hi_a[2]) - wp.min(lo_b[2], lo_a[2])
    # summed left to right, like the numpy reference, so both pick the same pairs
    return (i_b + i_a) * (e0 * e0 + e1 * e1 + e2 * e2)


@wp.func
def _scan(
    lo: wp.array(dtype=wp.vec3d),
    hi: wp.array(dtype=wp.vec3d),
    inten: wp.array(dtype=wp.float64),
    order: wp.array(dtype=wp.int32),
    pos: wp.array(dtype=wp.int32),
    s: int,
    m: int,
    best: wp.array(dtype=wp.int32),
    best_cost: wp.array(dtype=wp.float64),
):
    """Cheapest partner of slot s among slots 0…m−1; ties go to the lowest slot, like argmin.

    ``order`` lists the live slots by the x of their box's lower corner (``pos`` inverts
    it). Walking out from s in that order, the x gap d = |lo_x(j) − lo_x(s)| grows and the
    union box is at least d wide in x, so I_s · d² (in floating point too: every rounding
    is monotone) bounds every cost further out: the walk stops once it exceeds the best.
    """
    lo_s = lo[s]
    hi_s = hi[s]
    i_s = inten[s]
    top = int(-1)
    top_cost = wp.float64(0.0)
    for side in range(2):
        step = 1 - 2 * side
        q = int(pos[s] + step)
        while q >= 0 and q < m:
            j = order[q]
            lo_j = lo[j]
            d = (lo_j[0] - lo_s[0]) * wp.float64(step)
            if top >= 0 and i_s * (d * d) > top_cost:
                break
            c = _pair_cost(lo_s, hi_s, i_s, lo_j, hi[j], inten[j])
            if top < 0 or c < top_cost or (c == top_cost and j < top):
                top = j
                top_cost = c
            q += step
    best[s] = top
    best_cost[s] = top_cost


@wp.kernel
def _first_scan_kernel(
    lo: wp.array(dtype=wp.vec3d),
    hi: wp.array(dtype=wp.vec3d),
    inten: wp.array(dtype=wp.float64),
    order: wp.array(dtype=wp.int32),
    pos: wp.array(dtype=wp.int32),
    first: int,
    best: wp.array(dtype=wp.int32),
    best_cost: wp.array(dtype=wp.float64),
):
    """Best partner of every light (one thread per light, slots first, first + 1, …)."""
    s = first + wp.tid()
    _scan(lo, hi, inten, order, pos, s, lo.shape[0], best, best_cost)


@wp.kernel
def _merge_kernel(
    lo: wp.array(dtype=wp.vec3d),  # (L,) slot boxes: lower corners, updated as clusters merge
    hi: wp.array(dtype=wp.vec3d),  # (L,) upper corners
    inten: wp.array(dtype=wp.float64),  # (L,) slot intensities
    best: wp.array(dtype=wp.int32),  # (L,) each slot's cheapest partner (from the first scan)
    best_cost: wp.array(dtype=wp.float64),  # (L,) its cost
    node: wp.array(dtype=wp.int32),  # (L,) tree node in each slot, 0…L−1 at the start
    order: wp.array(dtype=wp.int32),  # (L,) live slots sorted by lo_x, kept sorted as they merge
    pos: wp.array(dtype=wp.int32),  # (L,) each slot's place in ``order``
    uniforms: wp.array(dtype=wp.float64),  # (L − 1,) one uniform per merge, for the representative
    stale: wp.array(dtype=wp.int32),  # (L,) scratch
    left: wp.array(dtype=wp.int32),  # (L − 1,) out: children of cluster L + k
    right: wp.array(dtype=wp.int32),
    rep: wp.array(dtype=wp.int32),  # (2L − 1,) representative light, 0…L−1 preset for the lights
    node_lo: wp.array(dtype=wp.vec3d),  # (L − 1,) out: box of cluster L + k
    node_hi: wp.array(dtype=wp.vec3d),
    node_inten: wp.array(dtype=wp.float64),  # (L − 1,) out: intensity of cluster L + k
):
    """The L − 1 greedy merges, one after another (single thread, dim = 1)."""
    count = lo.shape[0]
    m = int(count)
    for k in range(count - 1):
        sa = int(0)  # the slot with the cheapest best pair (first on ties)
        for s in range(1, m):
            if best_cost[s] < best_cost[sa]:
                sa = s
        sb = best[sa]
        a = node[sa]
        b = node[sb]
        new = count + k
        left[k] = a
        right[k] = b
        lo[sa] = wp.vec3d(wp.min(lo[sa][0], lo[sb][0]), wp.min(lo[sa][1], lo[sb][1]), wp.min(lo[sa][2], lo[sb][2]))
        hi[sa] = wp.vec3d(wp.max(hi[sa][0], hi[sb][0]), wp.max(hi[sa][1], hi[sb][1]), wp.max(hi[sa][2], hi[sb][2]))
        node_lo[k] = lo[sa]
        node_hi[k] = hi[sa]
        total = inten[sa] + inten[sb]
        if uniforms[k] < inten[sa] / total:
            rep[new] = rep[a]
        else:
            rep[new] = rep[b]
        node_inten[k] = total
        inten[sa] = total
        node[sa] = new
        if m > 2:
            # keep ``order`` sorted: drop sb, then move sa left (its lo_x can only decrease)
            for r in range(pos[sb], m - 1):
                order[r] = order[r + 1]
                pos[order[r]] = r
            q = int(pos[sa])
            while q > 0 and lo[order[q - 1]][0] > lo[sa][0]:
                order[q] = order[q - 1]
                pos[order[q]] = q
                q -= 1
            order[q] = sa
            pos[sa] = q
            # clusters whose partner was A or B must look again (found before slots move)
            n_stale = int(0)
            for s in range(m):
                if s != sa and s != sb and (best[s] == sa or best[s] == sb):
                    stale[n_stale] = s
                    n_stale += 1
            last = m - 1
            if sb != last:  # retire slot sb: the last slot moves into it
                lo[sb] = lo[last]
                hi[sb] = hi[last]
                inten[sb] = inten[last]
                node[sb] = node[last]
                order[pos[last]] = sb
                pos[sb] = pos[last]
                best[sb] = best[last]
                best_cost[sb] = best_cost[last]
                for s in range(last):
                    if best[s] == last:
                        best[s] = sb
                for t in range(n_stale):
                    if stale[t] == last:
                        stale[t] = sb
                if sa == last:
                    sa = sb
            m -= 1
            _scan(lo, hi, inten, order, pos, sa, m, best, best_cost)
            for t in range(n_stale):
                _scan(lo, hi, inten, order, pos, stale[t], m, best, best_cost)


class LightTree:
    """Binary light tree over L lights; nodes 0…L−1 are the lights, L…2L−2 the clusters.

    Arrays (2L−1, …): ``left``/``right`` children (−1 for lights), ``lo``/``hi`` direction
    bounding boxes (·, 3), ``intensity``, ``rep`` (index of the representative light).
    """

    def __init__(
        self, directions: np.ndarray, intensity: np.ndarray, uniforms: np.ndarray, device: torch.device | str = "cpu"
    ):
        count = len(directions)
        self.device = torch.device(device)  # where the build's warp kernels run
        size = 2 * count - 1
        self.leaves = count
        self.left = np.full(size, -1, dtype=np.int64)
        self.right = np.full(size, -1, dtype=np.int64)
        self.lo = np.zeros((size, 3))
        self.hi = np.zeros((size, 3))
        self.intensity = np.zeros(size)
        self.rep = np.zeros(size, dtype=np.int64)
        self.lo[:count] = self.hi[:count] = directions
        # A floor keeps black lights from all costing 0 with each other (which would make
        # one cluster everybody's best partner and the build cubic); it is far below any
        # lit light, so it changes no merge between lit lights.
        floor = 1e-12 * float(intensity.mean()) if float(intensity.max()) > 0 else 1.0
        self.intensity[:count] = np.maximum(intensity, floor)
        self.rep[:count] = np.arange(count)
        self._build(uniforms)

    def _build(self, uniforms: np.ndarray) -> None:
        """Greedy agglomeration: merge the globally cheapest pair until one cluster is left.

        The m live clusters sit in slots 0…m−1 (a merge puts the new cluster in one child's
        slot and moves the last slot into the other's). Every slot keeps its cheapest
        partner. The cost is monotone — merging A and B never makes (A ∪ B, C) cheaper than
        (A, C), since intensity and box only grow (in floating point too) — so after a merge
        only the new cluster and the clusters whose partner was A or B need a new scan.
        The first scan (L rows of L costs) runs in parallel parts; the L − 1 merges, each
        depending on the last, run in one single-threaded warp kernel (see ``_merge_kernel``).
        """
        count = self.leaves
        if count < 2:
            return
        dev = self.device
        warp_runtime.init()
        wp_device = wp.device_from_torch(dev)
        # copies (torch.tensor, not as_tensor): the kernels update the slots in place
        lo = torch.tensor(self.lo[:count], dtype=torch.float64, device=dev)  # (L, 3) slot boxes
        hi = torch.tensor(self.hi[:count], dtype=torch.float64, device=dev)
        inten = torch.tensor(self.intensity[:count], dtype=torch.float64, device=dev)  # (L,)
        best = torch.empty(count, dtype=torch.int32, device=dev)
        best_cost = torch.empty(count, dtype=torch.float64, device=dev)
        lo_wp, hi_wp = wp.from_torch(lo, dtype=wp.vec3d), wp.from_torch(hi, dtype=wp.vec3d)
        inten_wp, best_wp, cost_wp = wp.from_torch(inten), wp.from_torch(best), wp.from_torch(best_cost)
        order = torch.argsort(lo[:, 0], stable=True).to(torch.int32)
        pos = torch.empty_like(order)
        pos[order.long()] = torch.arange(count, dtype=torch.int32, device=dev)
        order_wp, pos_wp = wp.from_torch(order), wp.from_torch(pos)
        workers = warp_runtime.cpu_workers(wp_device)
        bounds = [count * k // workers for k in range(workers + 1)]
        warp_runtime.launch_parts(
            _first_scan_kernel,
            [
                (hi_ - lo_, [lo_wp, hi_wp, inten_wp, order_wp, pos_wp, lo_], [best_wp, cost_wp])
                for lo_, hi_ in zip(bounds[:-1], bounds[1:])
                if hi_ > lo_
            ],
            wp_device,
        )
        left = torch.empty(count - 1, dtype=torch.int32, device=dev)
        right = torch.empty(count - 1, dtype=torch.int32, device=dev)
        rep = torch.arange(2 * count - 1, dtype=torch.int32, device=dev)
        node_lo = torch.empty(count - 1, 3, dtype=torch.float64, device=dev)
        node_hi = torch.empty(count - 1, 3, dtype=torch.float64, device=dev)
        node_inten = torch.empty(count - 1, dtype=torch.float64, device=dev)
        node = torch.arange(count, dtype=torch.int32, device=dev)
        stale = torch.empty(count, dtype=torch.int32, device=dev)
        u = torch.tensor(uniforms[: count - 1], dtype=torch.float64, device=dev)
        wp.launch(
            _merge_kernel,
            dim=1,
            device=wp_device,
            inputs=[
                lo_wp,
                hi_wp,
                inten_wp,
                best_wp,
                cost_wp,
                wp.from_torch(node),
                order_wp,
                pos_wp,
                wp.from_torch(u),
                wp.from_torch(stale),
            ],
            outputs=[
                wp.from_torch(left),
                wp.from_torch(right),
                wp.from_torch(rep),
                wp.from_torch(node_lo, dtype=wp.vec3d),
                wp.from_torch(node_hi, dtype=wp.vec3d),
                wp.from_torch(node_inten),
            ],
        )
        wp.synchronize_device(wp_device)
        self.left[count:], self.right[count:] = left.cpu().numpy(), right.cpu().numpy()
        self.lo[count:], self.hi[count:] = node_lo.cpu().numpy(), node_hi.cpu().numpy()
        self.intensity[count:] = node_inten.cpu().numpy()
        self.rep[:] = rep.cpu().numpy()

    @property
    def root(self) -> int:
        return 2 * self.leaves - 2

    def bound(self, node: int) -> float:
        """Cut refinement priority: intensity × angular extent (bbox diagonal)."""
        return float(self.intensity[node] * np.linalg.norm(self.hi[node] - self.lo[node]))

    def horizontal_cut(self, n: int) -> list[int]:
        """N nodes partitioning the lights, refining the largest bound first."""
        if not 1 <= n <= self.leaves:
            raise EnvstrataError(f"a cut of {n} clusters needs 1..{self.leaves} lights in the tree")
        heap = [(-self.bound(self.root), -self.intensity[self.root], self.root)]
        done: list[int] = []
        while len(heap) + len(done) < n:
            _, _, node = heapq.heappop(heap)
            if self.left[node] < 0:
                done.append(node)
                continue
            for child in (self.left[node], self.right[node]):
                heapq.heappush(heap, (-self.bound(child), -self.intensity[child], int(child)))
        return sorted(done + [item[2] for item in heap])

    def cluster_of_lights(self, cut: list[int]) -> np.ndarray:
        """(L,) index into ``cut`` of the cluster holding each light."""
        owner = np.full(self.leaves, -1, dtype=np.int64)
        for k, node in enumerate(cut):
            stack = [node]
            while stack:
                x = stack.pop()
                if self.left[x] < 0:
                    owner[x] = k
                else:
                    stack += [int(self.left[x]), int(self.right[x])]
        return owner


@dataclass(frozen=True)
class LightcutsParams:
    """The parameters of lightcuts (the module docstring's table)."""

    base_lights: int = 3000
    levels: int | None = None
    a: float | None = None
    b: float | None = None
    max_candidates: int | None = None

    def __post_init__(self):
        if isinstance(self.base_lights, bool) or not isinstance(self.base_lights, int) or self.base_lights < 1:
            raise EnvstrataError(f"lightcuts: base_lights must be a positive integer, got {self.base_lights!r}")
        StructuredParams(**self.structured())

    def structured(self) -> dict:
        """The structured parameters given (not None), for the base lights."""
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(StructuredParams)
            if getattr(self, f.name) is not None
        }


def lightcuts_lights(
    radiance: torch.Tensor, n: int, generator: torch.Generator, params: LightcutsParams = LightcutsParams()
) -> LightSet:
    """Lightcuts lights of one (3, H, W) map; ``labels`` maps each pixel to its cluster."""
    _, h, w = radiance.shape
    count = min(max(params.base_lights, n), h * w)
    structured_params = params.structured()
    base = structured_lights(radiance, count, StructuredParams(**structured_params))
    intensity = (base.power @ torch.tensor(REC709, dtype=torch.float64, device=base.power.device)).cpu().numpy()
    uniforms = (
        torch.rand(max(count - 1, 1), generator=generator, dtype=torch.float64, device=generator.device).cpu().numpy()
    )
    tree = LightTree(base.directions.cpu().numpy(), intensity, uniforms, device=radiance.device)
    cut = tree.horizontal_cut(n)
    owner = torch.from_numpy(tree.cluster_of_lights(cut)).to(radiance.device)
    labels = owner[base.labels.long()]
    reps = torch.from_numpy(tree.rep[cut]).to(radiance.device)
    return lights_from_labels(
        radiance,
        labels,
        "lightcuts",
        count=n,
        directions=base.directions[reps],
        params={"base_lights": count, **structured_params},
    )


def sample_lightcuts(
    batch: EnvMapBatch, n: int, *, seed: int = 0, params: LightcutsParams = LightcutsParams()
) -> list[LightSet]:
    return [lightcuts_lights(frame, n, frame_generator(seed, frame, "lightcuts"), params) for frame in batch.radiance]


register(
    "lightcuts",
    sample_lightcuts,
    LightcutsParams,
    rank=7,
    paper_column=3,
    randomised=True,
    description="lightcuts: agglomerative light tree over 3000 structured lights, horizontal cut of N clusters",
    reference="Walter et al. 2005, Lightcuts: a scalable approach to illumination (paper ref. [12])",
)
