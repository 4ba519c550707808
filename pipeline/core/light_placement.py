"""One directional light per stratum: the label map -> lights step, and every pixel a light.

:func:`lights_from_labels` is the step every stratifying sampler ends with; :func:`pixel_lights`
is the paper's ground truth (every pixel of the map a light at its centre).
"""

from __future__ import annotations

from functools import cached_property

import torch

from .errors import EnvstrataError
from .lights import LightSet


class PixelTerms:
    """The per-pixel terms of a (3, H, W) map that :func:`lights_from_labels` needs whatever
    the strata: each computed on first use and kept, so that one map given many label maps
    (a target-error search's ladder) computes them once. All float64, flattened row-major."""

    def __init__(self, radiance: torch.Tensor):
        self.radiance = radiance
        self.height, self.width = radiance.shape[-2:]

    @cached_property
    def radiance64(self) -> torch.Tensor:
        """(3, H, W) the radiance in float64."""
        return self.radiance.double()

    @cached_property
    def omega(self) -> torch.Tensor:
        """(H·W,) pixel solid angles."""
        from .envmap import row_solid_angles

        return (
            row_solid_angles(self.height, self.width, device=self.radiance.device)[:, None]
            .expand(self.height, self.width)
            .reshape(-1)
        )

    @cached_property
    def power_count(self) -> torch.Tensor:
        """(H·W, 4) radiance × Δω and a 1 per pixel: one sum over a stratum gives its power
        and its pixel count."""
        from .envmap import row_solid_angles

        h, w = self.height, self.width
        rows = row_solid_angles(h, w, device=self.radiance.device)
        out = torch.empty((h * w, 4), dtype=torch.float64, device=self.radiance.device)
        torch.mul(self.radiance64, rows[:, None], out=out[:, :3].T.view(3, h, w))  # written in place
        out[:, 3] = 1.0
        return out

    @cached_property
    def dirs(self) -> torch.Tensor:
        """(H·W, 3) pixel-centre directions."""
        from .envmap import directions

        return directions(self.height, self.width, device=self.radiance.device, dtype=torch.float64).reshape(-1, 3)

    @cached_property
    def luminance(self) -> torch.Tensor:
        """(H·W,) luminance."""
        from .envmap import luminance

        return luminance(self.radiance64).reshape(-1)

    @cached_property
    def energy(self) -> torch.Tensor:
        """(H·W,) luminance × Δω (the energy placement's weights)."""
        return self.luminance * self.omega

    @cached_property
    def lit(self) -> torch.Tensor:
        """(H·W,) max(luminance, 0) × Δω (the lobes' weights): ``energy`` itself where no
        luminance is negative (a zero's sign changes no sum), so its sums can be shared."""
        if not bool((self.luminance < 0).any()):
            return self.energy
        return self.luminance.clamp_min(0.0) * self.omega


def pixel_lights(radiance: torch.Tensor, method: str = "ground_truth") -> LightSet:
    """Every pixel of a (3, H, W) map as its own directional light (the paper's ground truth).

    Directions are the pixel centres, power is radiance × exact solid angle (float64).
    Pixels with zero power are kept so that ``labels`` maps pixel (i, j) to light i·W + j.
    """
    from .envmap import directions, row_solid_angles

    _, h, w = radiance.shape
    dirs = directions(h, w, device=radiance.device, dtype=torch.float64).reshape(-1, 3)
    power = (radiance.double() * row_solid_angles(h, w, device=radiance.device)[:, None]).reshape(3, -1).T
    labels = torch.arange(h * w, device=radiance.device, dtype=torch.int32).reshape(h, w)
    return LightSet(dirs, power.contiguous(), labels, method=method, width=w, height=h)


def stratum_power(radiance: torch.Tensor, labels: torch.Tensor, n: int) -> torch.Tensor:
    """RGB power (n, 3) float64 of every stratum: Σ radiance × Δω over its pixels.

    Args:
        radiance: (3, H, W) linear RGB radiance.
        labels: (H, W) (or flat (H·W,)) integer stratum index in [0, n) of every pixel.
    """
    return _stratum_power(PixelTerms(radiance), labels, n)


def _stratum_power(terms: PixelTerms, labels: torch.Tensor, n: int) -> torch.Tensor:
    return _power_and_count(terms, labels, n)[0]


def _power_and_count(terms: PixelTerms, labels: torch.Tensor, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(n, 3) power and (n,) float64 pixel count of every stratum, in one pass over the pixels."""
    device = terms.radiance.device
    idx = labels.reshape(-1).to(device=device, dtype=torch.int64)
    sums = torch.zeros(n, 4, dtype=torch.float64, device=device).index_add_(0, idx, terms.power_count)
    return sums[:, :3].contiguous(), sums[:, 3]


#: Where ``placement="energy"`` puts a stratum whose energy centroid is undefined (it is black,
#: or its luminance-weighted mean direction vanishes): see :func:`lights_from_labels`.
FALLBACKS = ("centre", "area")

#: A mean direction shorter than this fraction of its total weight is "no direction".
_DEGENERATE = 1e-9


def lights_from_labels(
    radiance: torch.Tensor,
    labels: torch.Tensor,
    method: str = "",
    placement: str = "centre",
    *,
    fallback: str = "centre",
    count: int | None = None,
    empty: torch.Tensor | None = None,
    directions: torch.Tensor | None = None,
    params: dict | None = None,
    terms: PixelTerms | None = None,
) -> LightSet:
    """One directional light per stratum of a (3, H, W) map: the one label map → lights step.

    Power: Σ radiance × Δω over the stratum, accumulated in float64 (so the lights sum to
    the map's total power). Direction, with ``placement="centre"`` (the paper's "a
    directional light source located at the center"): the stratum's solid-angle-weighted
    mean direction, normalised; when that direction falls in a pixel of another stratum (a
    non-convex stratum), the stratum's pixel centre closest to it instead. A stratum
    whose mean vanishes (e.g. the whole sphere) uses its luminance-weighted mean
    direction instead, and +Y if that vanishes too. With ``placement="energy"``: the
    luminance × Δω weighted mean direction (where the stratum's light comes from, inside
    the stratum or not). Every mean is of unit vectors, so a stratum astride the seam or
    around a pole gets its true centre.

    Args:
        radiance: (3, H, W) linear RGB radiance.
        labels: (H, W) stratum index of every pixel, in [0, count).
        method: registry name recorded on the lights.
        placement: "centre" or "energy" (above); not used when ``directions`` is given.
        fallback: for ``placement="energy"``, a stratum without an energy centroid takes
            "centre": its ``placement="centre"`` direction; "area": its solid-angle
            centroid, else (a stratum wrapping the sphere) its first pixel's centre, else
            (a stratum without pixels) its row of ``empty``.
        count: number of strata, max label + 1 when None.
        empty: (count, 3) directions of strata that hold no pixel (``fallback="area"``);
            without it such a stratum is an error.
        directions: (count, 3) the lights' directions chosen by the caller (e.g. a
            stratum's k-centre pixel); only the power is computed then.
        params: the sampler's parameters, recorded on the lights.
        terms: ``radiance``'s :class:`PixelTerms`, where the caller keeps them across calls.

    Returns:
        A :class:`LightSet` whose light k is stratum k, ``labels`` the (H, W) int32 map.
    """
    if placement not in ("centre", "energy"):
        raise EnvstrataError(f"light placement must be 'centre' or 'energy', got {placement!r}")
    if fallback not in FALLBACKS:
        raise EnvstrataError(f"light fallback must be one of {', '.join(FALLBACKS)}, got {fallback!r}")
    if terms is None:
        terms = PixelTerms(radiance)
    elif terms.radiance is not radiance:
        raise EnvstrataError("lights_from_labels: the pixel terms are of another map")
    _, h, w = radiance.shape
    device = radiance.device
    flat = labels.to(device=device, dtype=torch.int64).reshape(-1)
    n = int(flat.max()) + 1 if count is None else count
    power, counts = _power_and_count(terms, flat, n)
    omega, dirs = terms.omega, terms.dirs
    energy_sums = None
    if directions is None:
        if placement == "centre":
            directions = _geometric_centres(terms, flat, n)
        else:
            weighted, total = energy_sums = _weighted_sums(terms, flat, n, terms.energy)
            length = weighted.norm(dim=1, keepdim=True)
            usable = (length[:, 0] > _DEGENERATE * total) & (total > 0)
            directions = weighted / length.clamp_min(1e-300)
            if not usable.all():  # black strata (or a vanishing mean) fall back
                other = (
                    _geometric_centres(terms, flat, n)
                    if fallback == "centre"
                    else _area_centroids(flat, dirs, omega, n, empty)
                )
                directions = torch.where(usable[:, None], directions, other)
    directions = directions.to(torch.float64)
    return LightSet(
        directions,
        power,
        labels.to(torch.int32).reshape(h, w),
        method=method,
        params=dict(params or {}),
        width=w,
        height=h,
        sharpness=_sharpness(terms, flat, directions, n, counts, energy_sums),
    )


def _weighted_sums(terms: PixelTerms, flat: torch.Tensor, n: int, weights: torch.Tensor):
    """(n, 3) Σ w d and (n,) Σ w over each stratum's pixels, for per-pixel weights w (H·W,)."""
    device = weights.device
    mean = torch.zeros((n, 3), dtype=torch.float64, device=device).index_add_(0, flat, terms.dirs * weights[:, None])
    return mean, torch.zeros(n, dtype=torch.float64, device=device).index_add_(0, flat, weights)


def _sharpness(
    terms: PixelTerms,
    flat: torch.Tensor,
    axes: torch.Tensor,
    n: int,
    counts: torch.Tensor,
    energy_sums: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> torch.Tensor:
    """(n,) vMF sharpness of each stratum's light (:func:`pipeline.core.lobes.sharpness_from_sums`):
    pixels weighted by luminance × Δω, or by Δω alone in a stratum without light. ``counts``:
    pixels per stratum; ``energy_sums``: the energy placement's sums, the same as the lit
    strata's here when no luminance is negative (then reused: a stratum's sums are added in
    pixel order either way)."""
    from .lobes import sharpness_from_sums

    if energy_sums is None or terms.lit is not terms.energy:
        energy_sums = _weighted_sums(terms, flat, n, terms.lit)
    mean, total = energy_sums
    lit = total > 0
    if not bool(lit.all()):  # strata without light: weighted by Δω alone
        dark_mean, dark_total = _weighted_sums(terms, flat, n, terms.omega)
        mean, total = torch.where(lit[:, None], mean, dark_mean), torch.where(lit, total, dark_total)
    return sharpness_from_sums(mean, total, axes, counts)


def _area_centroids(
    flat: torch.Tensor, dirs: torch.Tensor, omega: torch.Tensor, n: int, empty: torch.Tensor | None
) -> torch.Tensor:
    """(n, 3) ``fallback="area"`` directions of the strata ``flat`` (H·W,): the solid-angle
    centroid, else the first pixel's centre, else ``empty`` (strata without pixels)."""
    pixels = flat.shape[0]
    device = flat.device
    mean = torch.zeros((n, 3), dtype=torch.float64, device=device).index_add_(0, flat, dirs * omega[:, None])
    area = torch.zeros(n, dtype=torch.float64, device=device).index_add_(0, flat, omega)
    length = mean.norm(dim=1, keepdim=True)
    usable = (length[:, 0] > _DEGENERATE * area) & (length[:, 0] > 0)
    first = torch.full((n,), pixels, dtype=torch.int64, device=device)
    first.scatter_reduce_(0, flat, torch.arange(pixels, device=device), reduce="amin")
    hollow = first == pixels
    if bool(hollow.any()) and empty is None:
        raise EnvstrataError(f"{int(hollow.sum())} of {n} regions hold no pixel and no fallback direction was given")
    by_pixel = dirs[first.clamp_max(pixels - 1)]
    if empty is not None:
        by_pixel = torch.where(hollow[:, None], empty.to(device, torch.float64), by_pixel)
    return torch.where(usable[:, None], mean / length.clamp_min(1e-300), by_pixel)


def _geometric_centres(terms: PixelTerms, flat: torch.Tensor, n: int) -> torch.Tensor:
    """(n, 3) placement="centre" directions of the strata ``flat`` (H·W,) of the terms' map."""
    from .envmap import directions_to_pixels

    h, w, device = terms.height, terms.width, terms.radiance.device
    dirs, omega = terms.dirs, terms.omega
    mean = torch.zeros((n, 3), dtype=torch.float64, device=device).index_add_(0, flat, dirs * omega[:, None])
    norm = mean.norm(dim=1, keepdim=True)
    degenerate = norm[:, 0] < 1e-9
    if degenerate.any():
        lum = terms.energy
        by_lum = torch.zeros((n, 3), dtype=torch.float64, device=device).index_add_(0, flat, dirs * lum[:, None])
        mean = torch.where(degenerate[:, None], by_lum, mean)
        norm = mean.norm(dim=1, keepdim=True)
        up = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64, device=device).expand(n, 3)
        mean = torch.where(norm < 1e-300, up, mean)
        norm = mean.norm(dim=1, keepdim=True)
    centre = mean / norm
    row, col = directions_to_pixels(centre, h, w)
    outside = flat[row * w + col] != torch.arange(n, device=device)
    if outside.any():
        # closest pixel of the stratum to its mean: max over its pixels of d · centre
        score = (dirs * centre[flat]).sum(dim=1)
        best = torch.full((n,), -2.0, dtype=torch.float64, device=device).scatter_reduce(0, flat, score, "amax")
        hit = torch.nonzero(score == best[flat])[:, 0]
        pick = torch.full((n,), h * w, dtype=torch.int64, device=device).scatter_reduce(0, flat[hit], hit, "amin")
        centre = torch.where(outside[:, None], dirs[pick.clamp_max(h * w - 1)], centre)
    return centre
