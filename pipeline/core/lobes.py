"""Light lobes: the spread of a light's stratum as a von Mises–Fisher (vMF) lobe.

A lobe light k keeps its direction μ_k and power P_k and spreads that power over the sphere as

    L_k(ω) = a_k · exp(κ_k (μ_k·ω − 1)),   a_k = P_k · κ_k / (2π (1 − e^{−2κ_k}))

(a spherical Gaussian whose integral over the sphere is exactly P_k: the vMF density times
P_k). κ_k, the sharpness (concentration), is moment-matched to the stratum: the
luminance × Δω weighted mean of its pixel directions, projected on μ_k, is the mean
resultant length R, and κ solves A₃(κ) = coth κ − 1/κ = R, the vMF's own mean resultant
length (maximum likelihood; Banerjee et al. 2005, "Clustering on the unit hypersphere using
von Mises-Fisher distributions", eq. 4.4, refined by Newton steps). A stratum of one pixel
has R = 1 and κ = ∞: a delta light, as before.

Shading against a lobe (:mod:`renderers.materials` has the formula):
- the clamped cosine, ∫ vMF(ω) max(0, n·ω) dω = D(κ, n·μ), is tabulated here by 1D
  quadrature (:func:`cosine_table`; the azimuth integral is closed-form), so a renderer
  looks it up;
- a Phong lobe of shininess e around the mirror direction is widened by the lobe to the
  Phong lobe whose mean cosine is the product of both mean cosines, (e+1)/(e+2)·A₃(κ)
  (first moments of a convolution multiply; the renderer computes it);
- :func:`vmf_quadrature` gives nodes and weights of the lobe itself, for an exact reference
  and for the renderer-free lighting error.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import torch

#: R at or above this is a delta light (κ = ∞): a stratum of one pixel, or pixels all alike.
DELTA_RESULTANT = 1.0 - 1e-12
#: The range of κ the cosine table covers; sharper lobes shade as deltas (their cosine
#: differs from max(0, n·μ) by less than 4e-4 at the horizon and nowhere else), broader as KAPPA_MIN.
KAPPA_MIN = 1e-2
KAPPA_MAX = 1e6
#: Rows (κ, log-spaced) and columns (n·μ) of the cosine table.
TABLE_ROWS = 161
TABLE_COLUMNS = 257
#: A row spans n·μ within ±TABLE_REACH/√κ of the horizon (clamped to ±1); beyond it the lobe
#: lies wholly on one side of the horizon, where D is exactly A₃(κ)·n·μ or 0.
TABLE_REACH = 8.0


def mean_resultant(kappa: torch.Tensor) -> torch.Tensor:
    """A₃(κ) = coth κ − 1/κ, the mean resultant length of a vMF on the sphere (float64).

    κ = ∞ gives 1, κ → 0 gives κ/3 (series, where the difference would cancel).
    """
    k = torch.as_tensor(kappa, dtype=torch.float64)
    small = k < 1e-3
    safe = torch.where(small, torch.ones_like(k), k)
    # coth κ − 1/κ with coth κ = 1 + 2e^{−2κ}/(1 − e^{−2κ}) (no overflow for large κ)
    e = torch.exp(-2.0 * safe)
    big = 1.0 + 2.0 * e / (-torch.expm1(-2.0 * safe)) - 1.0 / safe
    series = k / 3.0 - k**3 / 45.0
    out = torch.where(small, series, big)
    return torch.where(torch.isinf(k), torch.ones_like(k), out)


def concentration(resultant: torch.Tensor) -> torch.Tensor:
    """κ with A₃(κ) = R for mean resultant lengths R (float64); R ≥ :data:`DELTA_RESULTANT` → ∞.

    Start from Banerjee et al.'s closed-form estimate R(3 − R²)/(1 − R²), then Newton on
    A₃(κ) − R, whose derivative is 1/κ² − 1/sinh²κ.
    """
    r = torch.as_tensor(resultant, dtype=torch.float64).clamp(0.0, 1.0)
    delta = r >= DELTA_RESULTANT
    rr = torch.where(delta, torch.zeros_like(r), r)
    k = rr * (3.0 - rr * rr) / (1.0 - rr * rr)
    for _ in range(6):
        safe = k.clamp_min(1e-6)
        f = mean_resultant(safe) - rr
        # 1/sinh²κ = 4e^{−2κ}/(1 − e^{−2κ})², no overflow
        e = torch.exp(-2.0 * safe)
        slope = 1.0 / safe**2 - 4.0 * e / torch.expm1(-2.0 * safe) ** 2
        slope = torch.where(safe < 1e-3, torch.full_like(safe, 1.0 / 3.0), slope)
        k = (safe - f / slope.clamp_min(1e-300)).clamp_min(0.0)
    k = torch.where(rr == 0, torch.zeros_like(k), k)
    return torch.where(delta, torch.full_like(k, math.inf), k)


def amplitude(power: torch.Tensor, kappa: torch.Tensor) -> torch.Tensor:
    """(N, 3) peak radiance a of each lobe, so that ∫ a·exp(κ(μ·ω − 1)) dω = power.

    Args:
        power: (N, 3) float64 RGB power.
        kappa: (N,) float64 sharpness; ∞ (a delta light) gives ∞ where the power is not 0.
    """
    k = torch.as_tensor(kappa, dtype=torch.float64, device=power.device)
    small = k < 1e-8
    safe = torch.where(small, torch.ones_like(k), k)
    per_power = torch.where(
        small, torch.full_like(k, 1.0 / (4.0 * math.pi)), safe / (-2.0 * math.pi * torch.expm1(-2.0 * safe))
    )
    per_power = torch.where(torch.isinf(k), torch.full_like(k, math.inf), per_power)
    out = power.double() * per_power[:, None]
    return torch.where(power == 0, torch.zeros_like(out), out)


def half_power_angle(kappa: torch.Tensor) -> torch.Tensor:
    """Angular diameter (degrees) of the cone about μ holding half a lobe's power (0 for a delta).

    For a vMF, P(angle < θ) = (1 − e^{−κ(1−cos θ)}) / (1 − e^{−2κ}); this is 2θ at 1/2,
    e.g. for a USD ``DistantLight``'s ``angle``.
    """
    k = torch.as_tensor(kappa, dtype=torch.float64)
    safe = k.clamp_min(1e-12)
    one_minus_cos = -torch.log1p(0.5 * torch.expm1(-2.0 * safe)) / safe
    theta = torch.acos((1.0 - one_minus_cos).clamp(-1.0, 1.0))
    return torch.where(torch.isinf(k), torch.zeros_like(k), torch.rad2deg(2.0 * theta))


def sharpness_from_sums(
    mean: torch.Tensor, total: torch.Tensor, axes: torch.Tensor, counts: torch.Tensor
) -> torch.Tensor:
    """(n,) κ of every stratum, moment-matched about its light's direction, from its sums.

    Args:
        mean: (n, 3) float64 Σ w d over each stratum's pixels (w: luminance × Δω, or Δω where a
            stratum is black; d: the pixel-centre direction); the energy placement sums the same.
        total: (n,) float64 Σ w.
        axes: (n, 3) float64 unit light directions μ.
        counts: (n,) pixels per stratum; a stratum of one pixel is a delta (κ = ∞).

    Returns:
        κ from R = (Σ w d)·μ / Σ w, clamped to [0, 1]: a light placed away from its stratum's
        energy gets a broader lobe, one whose stratum is a single pixel a delta.
    """
    resultant = (mean * axes).sum(dim=1) / total.clamp_min(1e-300)
    resultant = torch.where(total > 0, resultant, torch.ones_like(resultant))
    kappa = concentration(resultant)
    return torch.where(counts <= 1, torch.full_like(kappa, math.inf), kappa)


def frame(axes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Two unit vectors (N, 3) completing each unit axis (N, 3) to an orthonormal frame
    (Duff et al. 2017, "Building an orthonormal basis, revisited")."""
    x, y, z = axes.unbind(-1)
    sign = torch.where(z >= 0, 1.0, -1.0).to(axes.dtype)
    a = -1.0 / (sign + z)
    b = x * y * a
    t = torch.stack([1.0 + sign * x * x * a, sign * b, -sign * x], dim=-1)
    u = torch.stack([b, sign + y * y * a, -y], dim=-1)
    return t, u


def vmf_quadrature(
    axes: torch.Tensor, kappa: torch.Tensor, rings: int = 24, spokes: int = 32
) -> tuple[torch.Tensor, torch.Tensor]:
    """Nodes and weights of each vMF lobe: rings × spokes directions per lobe.

    In t = μ·ω the vMF's density is uniform in u = e^{κ(t−1)} ∈ [e^{−2κ}, 1]: Gauss–Legendre
    nodes in u (``rings``) times equally spaced azimuths (``spokes``). A delta lobe's nodes all
    sit at μ.

    Returns:
        nodes (N, Q, 3) float64 unit directions and weights (Q,) float64 summing to 1,
        Q = rings·spokes.
    """
    device = axes.device
    x, w = np.polynomial.legendre.leggauss(rings)
    x = torch.as_tensor((x + 1.0) / 2.0, dtype=torch.float64, device=device)
    w = torch.as_tensor(w / 2.0, dtype=torch.float64, device=device)
    k = torch.as_tensor(kappa, dtype=torch.float64, device=device)[:, None].clamp_min(1e-12)
    # log u = log(e^{−2κ} + (1 − e^{−2κ}) x) = log1p(expm1(−2κ)(1 − x))
    t = 1.0 + torch.log1p(torch.expm1(-2.0 * k) * (1.0 - x)[None]) / k
    t = t.clamp(-1.0, 1.0)
    phi = (torch.arange(spokes, dtype=torch.float64, device=device) + 0.5) * (2.0 * math.pi / spokes)
    e1, e2 = frame(axes.double())
    sin_t = torch.sqrt((1.0 - t * t).clamp_min(0.0))
    ring = (
        torch.cos(phi)[None, None, :, None] * e1[:, None, None]
        + torch.sin(phi)[None, None, :, None] * e2[:, None, None]
    )
    nodes = t[:, :, None, None] * axes.double()[:, None, None] + sin_t[:, :, None, None] * ring
    weights = (w[:, None] / spokes).expand(rings, spokes).reshape(-1)
    return nodes.reshape(axes.shape[0], rings * spokes, 3), weights


def _azimuth_mean_ramp(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Mean over φ of max(0, a + b cos φ), b ≥ 0: a, 0, or (a·acos(−a/b) + √(b² − a²))/π."""
    inside = (a.abs() < b) & (b > 0)
    ratio = torch.where(inside, a / torch.where(b > 0, b, torch.ones_like(b)), torch.zeros_like(a))
    mid = (a * torch.acos(-ratio.clamp(-1.0, 1.0)) + torch.sqrt((b * b - a * a).clamp_min(0.0))) / math.pi
    return torch.where(inside, mid, torch.where(a > 0, a, torch.zeros_like(a)))


def lobe_cosine(kappa: torch.Tensor, cosine: torch.Tensor, nodes: int = 48) -> torch.Tensor:
    """D(κ, c) = ∫ vMF_κ(ω) max(0, n·ω) dω for n·μ = c, by quadrature (float64, broadcast).

    The azimuth is integrated in closed form; the polar integral, in u = e^{κ(t−1)} where the
    density is uniform, by Gauss–Legendre on the three pieces between the kinks at t = ±√(1−c²).
    κ = ∞ gives max(0, c).
    """
    k, c = torch.broadcast_tensors(
        torch.as_tensor(kappa, dtype=torch.float64), torch.as_tensor(cosine, dtype=torch.float64)
    )
    c = c.clamp(-1.0, 1.0)
    finite = torch.isfinite(k)
    ks = torch.where(finite, k, torch.ones_like(k)).clamp_min(1e-12)
    s = torch.sqrt((1.0 - c * c).clamp_min(0.0))
    em = torch.expm1(-2.0 * ks)  # e^{−2κ} − 1 (negative)

    def x_of(t):  # u position, in [0, 1], of polar cosine t
        return (torch.expm1(ks * (t - 1.0)) - em) / (-em)

    edges = torch.stack([torch.zeros_like(c), x_of(-s), x_of(s), torch.ones_like(c)], dim=-1).clamp(0.0, 1.0)
    xg, wg = np.polynomial.legendre.leggauss(nodes)
    xg = torch.as_tensor((xg + 1.0) / 2.0, dtype=torch.float64)
    wg = torch.as_tensor(wg / 2.0, dtype=torch.float64)
    total = torch.zeros_like(c)
    for piece in range(3):
        lo, hi = edges[..., piece, None], edges[..., piece + 1, None]
        x = lo + (hi - lo) * xg
        t = (1.0 + torch.log1p(em[..., None] * (1.0 - x)) / ks[..., None]).clamp(-1.0, 1.0)
        g = _azimuth_mean_ramp(c[..., None] * t, s[..., None] * torch.sqrt((1.0 - t * t).clamp_min(0.0)))
        total = total + ((hi - lo)[..., 0]) * (g * wg).sum(-1)
    return torch.where(finite, total, c.clamp_min(0.0))


def _row_kappas() -> torch.Tensor:
    return torch.logspace(math.log10(KAPPA_MIN), math.log10(KAPPA_MAX), TABLE_ROWS, dtype=torch.float64)


def row_reach(kappa: torch.Tensor) -> torch.Tensor:
    """Half-width in n·μ of each table row about the horizon: min(1, TABLE_REACH/√κ)."""
    return (TABLE_REACH / torch.sqrt(torch.as_tensor(kappa, dtype=torch.float64))).clamp_max(1.0)


@lru_cache(maxsize=1)
def cosine_table() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """D(κ, c) tabulated for a renderer (computed once per process, a fraction of a second).

    Returns:
        table (TABLE_ROWS, TABLE_COLUMNS) float64: row j is κ_j = KAPPA_MIN·(KAPPA_MAX/KAPPA_MIN)^(j/(rows−1)),
        column i is c = reach_j·(2i/(columns − 1) − 1); reach (rows,) float64 (:func:`row_reach`);
        slope (rows,) float64 A₃(κ_j), D's value per unit c beyond the reach.
    """
    kappas = _row_kappas()
    reach = row_reach(kappas)
    columns = torch.linspace(-1.0, 1.0, TABLE_COLUMNS, dtype=torch.float64)
    table = lobe_cosine(kappas[:, None], reach[:, None] * columns[None, :])
    return table, reach, mean_resultant(kappas)


def table_row(kappa: torch.Tensor) -> torch.Tensor:
    """κ's fractional row in :func:`cosine_table` (rows log-spaced in κ), clamped to the table (float64)."""
    k = torch.as_tensor(kappa, dtype=torch.float64)
    per_log = (TABLE_ROWS - 1) / (math.log(KAPPA_MAX) - math.log(KAPPA_MIN))
    return (torch.log(k.clamp(KAPPA_MIN, KAPPA_MAX)) - math.log(KAPPA_MIN)) * per_log


def lookup_cosine(kappa: torch.Tensor, cosine: torch.Tensor) -> torch.Tensor:
    """D(κ, c) from :func:`cosine_table` as a renderer reads it (the same interpolation, float64).

    Linear in c within a row, linear in log κ between rows; κ ≥ KAPPA_MAX (and ∞) is max(0, c).
    """
    table, reach, slope = cosine_table()
    k, c = torch.broadcast_tensors(
        torch.as_tensor(kappa, dtype=torch.float64), torch.as_tensor(cosine, dtype=torch.float64)
    )
    pos = table_row(k)
    j0 = pos.floor().long().clamp(0, TABLE_ROWS - 2)
    f = (pos - j0).clamp(0.0, 1.0)

    def row(j):
        r = reach[j]
        col = (c / r + 1.0) * 0.5 * (TABLE_COLUMNS - 1)
        i0 = col.floor().long().clamp(0, TABLE_COLUMNS - 2)
        g = (col - i0).clamp(0.0, 1.0)
        inside = table[j, i0] * (1 - g) + table[j, i0 + 1] * g
        return torch.where(c > r, slope[j] * c, torch.where(c < -r, torch.zeros_like(c), inside))

    out = row(j0) * (1 - f) + row(j0 + 1) * f
    return torch.where(k >= KAPPA_MAX, c.clamp_min(0.0), out)
