"""Mean-shift clustering of equirectangular maps in the joint spatial–range domain (Eq. 2–3).

Every pixel (i, j) is a 5-D feature (x, y, r, g, b): its column and row in pixels and its
colour (tone-mapped to [0, 1] for the paper's adaptive variant, raw radiance for the
classical one). Starting at its own feature, each pixel climbs to a mode by iterating
Eq. 2, the kernel-weighted mean of the features around the current point, with the
product kernel of Eq. 3 and a Gaussian profile:

    K(y − x) = exp(−½ ‖(y − x)ˢ / h_s‖²) · exp(−½ ‖(y − x)ʳ / h_r‖²)

so ``h_s`` (pixels) and ``h_r`` (range units) are the standard deviations of the spatial
and range Gaussians. (The constant C/(h_s² h_r²) cancels in Eq. 2.)

Truncation: the kernel is cut to zero where either factor's normalised distance exceeds
``truncation`` (default 3, i.e. the usual 3σ window, where the Gaussian has fallen to
1.1 %): the spatial window is a disc of radius ``truncation · h_s`` pixels around the
current point (4.5 px with the defaults) and range neighbours farther than
``truncation · h_r`` are skipped.

Sphere topology: columns wrap (a window near φ = 0 reads columns W−1, W−2, …, and a mode
may sit across the seam); rows do not (the window is cut at the poles, as in the plane).
Positions are tracked relative to the starting pixel, so a map rolled by whole columns
gives bit-identical modes.

Convergence: a pixel stops when its shift, measured in bandwidth units
(‖Δˢ/h_s‖² + ‖Δʳ/h_r‖²)^½, drops below ``tolerance`` or after ``max_iter`` iterations.

Segments (mode fusion): as in EDISON, touching pixels are fused by the range part of their
modes only — adjacency already makes them spatially close, and the spatial part of a mode
barely moves in a flat region, so a spatial test would depend on the pixel (or block) pitch.
Two rules (``fusion``):

- ``"chain"`` (default): two 4-neighbours are linked when their mode colours are within
  h_r, and segments are the connected components (EDISON's transitive closure over touching
  pixels). A segment ends where the filtered colour jumps by more than h_r; a smooth
  gradient chains into one segment.
- ``"bounded"``: edges are taken in order of increasing mode-colour distance (Kruskal), and
  two segments are joined only if the box bounding all their mode colours keeps a diagonal
  ≤ h_r, so *every* pair of a segment is within h_r (Comaniciu and Meer's grouping without
  chaining): a gradient gives about one segment per h_r of range.

Either way a piecewise-constant map whose regions differ by more than h_r gives one
segment per 4-connected region, and every segment is 4-connected on the sphere (columns
wrap, poles do not). ``benchmarks/bench_accuracy.py`` compares the two rules' lights.

Block grid: with ``grid`` g > 1 the features are averaged over g×g blocks and clustered
there with spatial bandwidth h_s/g (the same window on the sphere); the fusion rule does
not involve the pitch, so regions aligned to the blocks come out exactly as at grid 1
(``tests/numerics/test_meanshift.py``); on other maps the labels of the two grids may differ
(README, "The paper's sampler, measured", compares them).

The inner loop is a warp-lang kernel (one thread per pixel, all frames of a batch in one
launch) that runs on the tensor's device, CPU or CUDA; the interface is torch. On the CPU
the rows are split over parallel launches (:func:`pipeline.core.warp_runtime.launch_parts`);
the result does not depend on the split. Connected components and the fusion are
single-threaded union-find kernels on the CPU (:mod:`pipeline.numerics.graph`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import warp as wp

from pipeline.core import warp_runtime
from pipeline.core.envmap import as_batch
from pipeline.core.errors import EnvstrataError

from .graph import connected_labels, find_root, grid_edges, number_components

#: Defaults for a 1024×512 tone-mapped map: a spatial σ of 1.5 px (a 3σ window of radius
#: 4.5 px) and a range σ of 0.2 on [0, 1], chosen by the sweep of
#: ``benchmarks/bench_accuracy.py`` (README); with chained fusion it cuts a map where the
#: tone-mapped colour jumps by more than 0.2 — around lights and strong edges — and leaves
#: the rest to Algorithm 1.
DEFAULT_H_S = 1.5
DEFAULT_H_R = 0.2
DEFAULT_TRUNCATION = 3.0
DEFAULT_TOLERANCE = 0.1
DEFAULT_MAX_ITER = 20
DEFAULT_GRID = 2

#: Table resolution of the Gaussian profile (entries per unit of squared normalised
#: distance); linear interpolation keeps the relative error of the weights below 1e-5.
_LUT_PER_UNIT = 256

wp.set_module_options({"fast_math": True, "enable_backward": False})  # this module's kernels


def _gaussian_table(truncation: float, device: torch.device) -> torch.Tensor:
    """exp(−u/2) sampled at u = k/_LUT_PER_UNIT for u up to 2·truncation² (+2 guard entries)."""
    count = int(np.ceil(2.0 * truncation * truncation * _LUT_PER_UNIT)) + 2
    u = torch.arange(count, dtype=torch.float64) / _LUT_PER_UNIT
    return torch.exp(-0.5 * u).float().to(device)


@wp.func
def _climb(
    feat: wp.array3d(dtype=wp.vec3),
    b: int,
    i: int,
    j: int,
    hs2: float,
    inv_hs2: float,
    inv_hr2: float,
    cut2: float,
    lut: wp.array(dtype=float),
    lut_scale: float,
    tol2: float,
    max_iter: int,
):
    """Iterate Eq. 2 from pixel (i, j) of frame b; returns (dy, dx, colour, iterations)."""
    height = feat.shape[1]
    width = feat.shape[2]
    c = feat[b, i, j]
    dy = float(0.0)
    dx = float(0.0)
    it = int(0)
    reach = wp.sqrt(cut2 * hs2)  # spatial truncation radius in pixels
    while it < max_iter:
        it += 1
        wsum = float(0.0)
        sy = float(0.0)
        sx = float(0.0)
        sc = wp.vec3(0.0, 0.0, 0.0)
        top = wp.max(int(wp.ceil(dy - reach)) + i, 0)
        bottom = wp.min(int(wp.floor(dy + reach)) + i, height - 1)
        for row in range(top, bottom + 1):
            ry = float(row - i) - dy
            # columns of this row inside the spatial disc: |rx| ≤ sqrt(reach² − ry²)
            span = wp.sqrt(wp.max(cut2 * hs2 - ry * ry, 0.0))
            lo = int(wp.ceil(dx - span))
            hi = int(wp.floor(dx + span))
            col = (j + lo) % width
            if col < 0:
                col += width
            for rel in range(lo, hi + 1):
                q = feat[b, row, col]
                d = q - c
                dr2 = wp.dot(d, d) * inv_hr2
                if dr2 <= cut2:
                    rx = float(rel) - dx
                    # Gaussian exp(−u/2) from the table, linear interpolation
                    u = ((ry * ry + rx * rx) * inv_hs2 + dr2) * lut_scale
                    k = int(u)
                    t = u - float(k)
                    w = lut[k] + t * (lut[k + 1] - lut[k])
                    wsum += w
                    sy += w * float(row - i)
                    sx += w * float(rel)
                    sc += w * q
                col += 1
                if col == width:
                    col = 0
        if wsum <= 0.0:
            break
        ny = sy / wsum
        nx = sx / wsum
        nc = sc / wsum
        dc = nc - c
        shift2 = ((ny - dy) * (ny - dy) + (nx - dx) * (nx - dx)) * inv_hs2 + wp.dot(dc, dc) * inv_hr2
        dy = ny
        dx = nx
        c = nc
        if shift2 < tol2:
            break
    return dy, dx, c, it


@wp.kernel
def _mean_shift_kernel(
    feat: wp.array3d(dtype=wp.vec3),  # (B, H, W) colours
    chunk: int,  # consecutive pixels of a row per thread (W on CPU: thread start-up is costly there)
    row0: int,  # this launch does rows row0, row0 + row_step, … (CPU launches split the rows)
    row_step: int,
    hs2: float,
    inv_hs2: float,
    inv_hr2: float,
    cut2: float,  # truncation², in bandwidth units
    lut: wp.array(dtype=float),  # exp(−u/2) at u = k / lut_scale, k = 0 .. 2·cut2·lut_scale + 1
    lut_scale: float,
    tol2: float,
    max_iter: int,
    out_disp: wp.array3d(dtype=wp.vec2),  # (B, H, W) mode − pixel, (dy, dx) pixels
    out_col: wp.array3d(dtype=wp.vec3),  # (B, H, W) mode colour
    out_iter: wp.array3d(dtype=wp.int32),
):
    b, ti, part = wp.tid()
    i = row0 + ti * row_step
    start = part * chunk
    stop = wp.min(start + chunk, feat.shape[2])
    for j in range(start, stop):
        dy, dx, c, it = _climb(feat, b, i, j, hs2, inv_hs2, inv_hr2, cut2, lut, lut_scale, tol2, max_iter)
        out_disp[b, i, j] = wp.vec2(dy, dx)
        out_col[b, i, j] = c
        out_iter[b, i, j] = it


@dataclass
class Modes:
    """Per-pixel modes of a (B, 3, H, W) batch.

    Attributes:
        displacement: (B, H, W, 2) float32, mode position minus pixel position, (row, column)
            in pixels (columns unwrapped: may exceed the seam).
        colour: (B, H, W, 3) float32 mode colour.
        iterations: (B, H, W) int32 iterations used.
    """

    displacement: torch.Tensor
    colour: torch.Tensor
    iterations: torch.Tensor


def _check_bandwidths(h_s: float, h_r: float, truncation: float, tolerance: float, max_iter: int) -> None:
    for name, value in (("h_s", h_s), ("h_r", h_r), ("truncation", truncation), ("tolerance", tolerance)):
        if not (isinstance(value, (int, float)) and value > 0 and np.isfinite(value)):
            raise EnvstrataError(f"mean-shift {name} must be a positive number, got {value!r}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
        raise EnvstrataError(f"mean-shift max_iter must be a positive integer, got {max_iter!r}")


def mean_shift_modes(
    features: torch.Tensor,
    h_s: float = DEFAULT_H_S,
    h_r: float = DEFAULT_H_R,
    truncation: float = DEFAULT_TRUNCATION,
    tolerance: float = DEFAULT_TOLERANCE,
    max_iter: int = DEFAULT_MAX_ITER,
) -> Modes:
    """Run Eq. 2 from every pixel of a (3, H, W) or (B, 3, H, W) feature batch to its mode."""
    _check_bandwidths(h_s, h_r, truncation, tolerance, max_iter)
    batch, _ = as_batch(features)
    if not torch.isfinite(batch).all():
        raise EnvstrataError("mean-shift input holds NaN or infinite values")
    warp_runtime.init()
    b, _, h, w = batch.shape
    device = batch.device
    feat = batch.float().permute(0, 2, 3, 1).contiguous()
    disp = torch.empty((b, h, w, 2), dtype=torch.float32, device=device)
    col = torch.empty((b, h, w, 3), dtype=torch.float32, device=device)
    iters = torch.empty((b, h, w), dtype=torch.int32, device=device)
    wp_device = wp.device_from_torch(device)
    chunk = 1 if wp_device.is_cuda else w
    steps = min(warp_runtime.cpu_workers(wp_device), h)  # interleaved rows balance the parts' work
    args = [
        wp.from_torch(feat, dtype=wp.vec3),
        chunk,
        0,
        steps,
        h_s * h_s,
        1.0 / (h_s * h_s),
        1.0 / (h_r * h_r),
        truncation * truncation,
        wp.from_torch(_gaussian_table(truncation, device)),
        float(_LUT_PER_UNIT),
        tolerance * tolerance,
        max_iter,
    ]
    outputs = [
        wp.from_torch(disp, dtype=wp.vec2),
        wp.from_torch(col, dtype=wp.vec3),
        wp.from_torch(iters, dtype=wp.int32),
    ]
    parts = [
        ((b, (h - r + steps - 1) // steps, (w + chunk - 1) // chunk), args[:2] + [r] + args[3:], outputs)
        for r in range(steps)
    ]
    warp_runtime.launch_parts(_mean_shift_kernel, parts, wp_device)
    return Modes(disp, col, iters)


@wp.kernel
def _fuse_kernel(
    src: wp.array(dtype=wp.int32),
    dst: wp.array(dtype=wp.int32),
    colour: wp.array(dtype=wp.vec3d),
    limit2: wp.float64,
    parent: wp.array(dtype=wp.int32),
    low: wp.array(dtype=wp.vec3d),
    high: wp.array(dtype=wp.vec3d),
    labels: wp.array(dtype=wp.int32),
    count: wp.array(dtype=wp.int32),
):
    # One thread. Edges come sorted by mode distance; a union keeps the smaller index as the
    # root (as _components_kernel) and the root holds the box of its segment's mode colours.
    n = parent.shape[0]
    for i in range(n):
        parent[i] = i
        low[i] = colour[i]
        high[i] = colour[i]
    for e in range(src.shape[0]):
        ra = find_root(parent, src[e])
        rb = find_root(parent, dst[e])
        if ra != rb:
            lo = wp.min(low[ra], low[rb])
            hi = wp.max(high[ra], high[rb])
            extent = hi - lo
            if wp.dot(extent, extent) <= limit2:
                root = wp.min(ra, rb)
                parent[wp.max(ra, rb)] = root
                low[root] = lo
                high[root] = hi
    count[0] = number_components(parent, labels)


def _edge_distances(colour: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 4-neighbour edges (p, q) of the grid and the squared distance of their (H·W, 3) mode colours."""
    p, q, _ = grid_edges(height, width)
    diff = colour[p] - colour[q]
    return p, q, np.einsum("ij,ij->i", diff, diff)


def fuse_modes(colour: np.ndarray, h_r: float, height: int, width: int) -> np.ndarray:
    """Segments of one frame from its (H·W, 3) mode colours by the "bounded" rule: (H, W) int32.

    4-neighbour edges whose mode colours are within ``h_r`` are taken in order of increasing
    distance (ties by edge index, so the result is deterministic); two segments are joined
    when the box bounding all their mode colours keeps a diagonal ≤ ``h_r``. Labels are
    numbered in row-major order of each segment's first pixel.
    """
    warp_runtime.init()
    colour = np.ascontiguousarray(colour, dtype=np.float64)
    p, q, dist2 = _edge_distances(colour, height, width)
    near = np.nonzero(dist2 <= h_r * h_r)[0]
    order = near[np.argsort(dist2[near], kind="stable")]
    n = height * width
    labels = wp.empty(n, dtype=wp.int32, device="cpu")
    count = wp.zeros(1, dtype=wp.int32, device="cpu")
    wp.launch(
        _fuse_kernel,
        dim=1,
        device="cpu",
        inputs=[
            wp.array(p[order].astype(np.int32), dtype=wp.int32, device="cpu"),
            wp.array(q[order].astype(np.int32), dtype=wp.int32, device="cpu"),
            wp.array(colour, dtype=wp.vec3d, device="cpu"),
            float(h_r * h_r),
            wp.empty(n, dtype=wp.int32, device="cpu"),
            wp.empty(n, dtype=wp.vec3d, device="cpu"),
            wp.empty(n, dtype=wp.vec3d, device="cpu"),
        ],
        outputs=[labels, count],
    )
    wp.synchronize_device("cpu")
    return labels.numpy().reshape(height, width)


#: Mode fusion rules of :func:`segment_modes` (module docstring).
FUSION_RULES = ("chain", "bounded")
DEFAULT_FUSION = "chain"


def chain_modes(colour: np.ndarray, h_r: float, height: int, width: int) -> np.ndarray:
    """Segments of one frame: 4-neighbours whose (H·W, 3) mode colours are within ``h_r``
    are linked; (H, W) int32 connected components in row-major order of their first pixel."""
    p, q, dist2 = _edge_distances(colour, height, width)
    return connected_labels(dist2 <= h_r * h_r, p, q, height, width)


def segment_modes(modes: Modes, h_r: float, fusion: str = DEFAULT_FUSION) -> torch.Tensor:
    """Label map (B, H, W) int32 of a batch's modes, fused per frame by ``fusion``
    (:func:`chain_modes` or :func:`fuse_modes`)."""
    if fusion not in FUSION_RULES:
        raise EnvstrataError(f"mean-shift fusion must be one of {', '.join(FUSION_RULES)}, got {fusion!r}")
    fuse = chain_modes if fusion == "chain" else fuse_modes
    b, h, w, _ = modes.colour.shape
    colour = modes.colour.detach().double().cpu().numpy().reshape(b, h * w, 3)
    out = np.stack([fuse(colour[f], h_r, h, w) for f in range(b)])
    return torch.from_numpy(out).to(modes.colour.device)


def mean_shift_segments(
    features: torch.Tensor,
    h_s: float = DEFAULT_H_S,
    h_r: float = DEFAULT_H_R,
    truncation: float = DEFAULT_TRUNCATION,
    tolerance: float = DEFAULT_TOLERANCE,
    max_iter: int = DEFAULT_MAX_ITER,
    grid: int = DEFAULT_GRID,
    fusion: str = DEFAULT_FUSION,
) -> tuple[torch.Tensor, Modes]:
    """Mean-shift segmentation of a (3, H, W) or (B, 3, H, W) batch.

    Args:
        features: range values per pixel: the tone-mapped map in [0, 1] (adaptive, Sec. 3.2)
            or raw radiance (classical, Sec. 3.1).
        h_s: spatial bandwidth (Gaussian σ) in pixels of ``features``.
        h_r: range bandwidth (Gaussian σ) in the units of ``features``.
        truncation, tolerance, max_iter: see the module docstring.
        grid: clustering grid step. With ``grid`` = g > 1 (and H, W divisible by g) the
            features are averaged over g×g blocks, clustered there with spatial bandwidth
            h_s/g, and every pixel takes its block's segment, so segments stay 4-connected
            and cover the map; this costs about 1/g⁴ of the full-resolution search.
            ``grid=1`` clusters every pixel.
        fusion: how touching pixels' modes form segments, "chain" or "bounded" (module
            docstring).

    Returns:
        labels: (B, H, W) int32 segment ids 0..S−1 per frame (or (H, W) for a single map).
        modes: the per-pixel (or per-block) :class:`Modes`.
    """
    batch, single = as_batch(features)
    if isinstance(grid, bool) or not isinstance(grid, int) or grid < 1:
        raise EnvstrataError(f"mean-shift grid must be a positive integer, got {grid!r}")
    h, w = batch.shape[-2:]
    if grid > 1 and (h % grid or w % grid):
        grid = 1  # the block grid must tile the map; small odd sizes cluster every pixel
    coarse = torch.nn.functional.avg_pool2d(batch.float(), grid) if grid > 1 else batch
    modes = mean_shift_modes(coarse, h_s / grid, h_r, truncation, tolerance, max_iter)
    labels = segment_modes(modes, h_r, fusion)
    if grid > 1:
        labels = labels.repeat_interleave(grid, dim=1).repeat_interleave(grid, dim=2)
    return (labels[0] if single else labels), modes
