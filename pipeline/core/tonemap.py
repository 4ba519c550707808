"""Eq. 4 of the paper: the global tone mapping that makes mean-shift adaptive.

The paper compresses radiance with the first stage of Ferradans et al. 2011 (its
reference [28]) so that one fixed range bandwidth acts as a small bandwidth in dark
regions and a large one in highlights. Per frame and per channel c, with float64
statistics:

    I   = max(I, 0) + 1e-6
    mu  = sqrt(mean(I) · median(I))                     (geometric mean of mean and median)
    z   = −0.37 · (log10(mu) + 4 − rho) + 1.9
    Is  = mu · 10^z                                     semisaturation
    IM  = 100 · Is,  m = Is / 10^1.2,  n = 0.74
    eta = 100/1.85 (R, G), 100/8.7 (B)
    s0  = IM^n / (IM^n + Is^n) − eta · log10(IM + m)    (makes the two pieces meet at IM)
    Î   = eta · log10(I + m) + s0    if I ≤ IM           (Weber–Fechner)
          I^n / (I^n + Is^n)         otherwise            (Naka–Rushton)

then each channel is min-max normalised to [0, 1] (a constant channel maps to 0).
``semisaturation="luminance"`` computes mu from Rec. 709 luminance instead of each
channel, so all three channels share one Is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .checks import check_radiance
from .envmap import REC709, as_batch
from .errors import EnvstrataError

#: Offset added before the log, as in the definition; keeps black pixels finite.
EPSILON = 1e-6
#: Naka–Rushton exponent.
NR_EXPONENT = 0.74
#: Weber–Fechner slope per channel (R, G, B).
ETA = (100.0 / 1.85, 100.0 / 1.85, 100.0 / 8.7)


@dataclass
class ToneMapParams:
    """Per-frame, per-channel parameters of Eq. 4, each a (B, 3) float64 tensor."""

    mu: torch.Tensor
    z: torch.Tensor
    semisaturation: torch.Tensor  # Is
    knee: torch.Tensor  # IM
    offset: torch.Tensor  # m
    s0: torch.Tensor

    def describe(self, frame: int = 0) -> str:
        rows = []
        for c, name in enumerate("RGB"):
            rows.append(
                f"{name}: mu={self.mu[frame, c]:.4g} z={self.z[frame, c]:.4g} Is={self.semisaturation[frame, c]:.4g} "
                f"IM={self.knee[frame, c]:.4g} m={self.offset[frame, c]:.4g} s0={self.s0[frame, c]:.4g}"
            )
        return "\n".join(rows)


def _median(values: torch.Tensor) -> torch.Tensor:
    """Median along the last axis, averaging the two middle values as numpy does.

    On the CPU numpy's partition selects both middle values in one pass; elsewhere
    ``kthvalue`` (no size limit, unlike ``torch.quantile``'s 2**24 elements).
    """
    count = values.shape[-1]
    if values.device.type == "cpu":
        return torch.from_numpy(np.median(values.detach().numpy(), axis=-1)).to(values.dtype)
    lower = torch.kthvalue(values, (count + 1) // 2, dim=-1).values
    if count % 2:
        return lower
    upper = torch.kthvalue(values, count // 2 + 1, dim=-1).values
    return 0.5 * (lower + upper)


def _offset_radiance(x: torch.Tensor) -> torch.Tensor:
    """max(x, 0) + 1e-6 as a fresh float64 (B, 3, H, W) tensor (never ``x`` itself): Eq. 4's I."""
    return x.to(torch.float64, copy=True).clamp_min_(0.0).add_(EPSILON)


def tone_map_params(x: torch.Tensor, rho: float = -2.0, semisaturation: str = "channel") -> ToneMapParams:
    """Eq. 4's statistics for a (B, 3, H, W) batch; see the module docstring."""
    if semisaturation not in ("channel", "luminance"):
        raise EnvstrataError(f"semisaturation must be 'channel' or 'luminance', got {semisaturation!r}")
    batch, _ = as_batch(x)
    return _params_of(_offset_radiance(batch), rho, semisaturation)


def _params_of(i: torch.Tensor, rho: float, semisaturation: str) -> ToneMapParams:
    """:func:`tone_map_params` from Eq. 4's I (:func:`_offset_radiance`)."""
    b = i.shape[0]
    flat = i.reshape(b, 3, -1)
    if semisaturation == "luminance":
        w = torch.tensor(REC709, dtype=torch.float64, device=flat.device)
        lum = torch.einsum("bcp,c->bp", flat, w)
        mu = torch.sqrt(lum.mean(dim=-1) * _median(lum))[:, None].expand(b, 3)
    else:
        mu = torch.sqrt(flat.mean(dim=-1) * _median(flat))
    z = -0.37 * (torch.log10(mu) + 4.0 - rho) + 1.9
    i_s = mu * torch.pow(10.0, z)
    i_m = 100.0 * i_s
    m = i_s / 10.0**1.2
    eta = torch.tensor(ETA, dtype=torch.float64, device=flat.device)
    n = NR_EXPONENT
    s0 = i_m**n / (i_m**n + i_s**n) - eta * torch.log10(i_m + m)
    return ToneMapParams(mu, z, i_s, i_m, m, s0)


def tone_map_curve(x: torch.Tensor, params: ToneMapParams) -> torch.Tensor:
    """Eq. 4 before normalisation, float64, for a (B, 3, H, W) batch."""
    return _curve_of(_offset_radiance(x), params)


def _curve_of(i: torch.Tensor, params: ToneMapParams) -> torch.Tensor:
    """:func:`tone_map_curve` from Eq. 4's I (:func:`_offset_radiance`), a new tensor."""
    shape = (-1, 3, 1, 1)
    i_m = params.knee.reshape(shape)
    m = params.offset.reshape(shape)
    s0 = params.s0.reshape(shape)
    eta = torch.tensor(ETA, dtype=torch.float64, device=i.device).reshape(1, 3, 1, 1)
    out = torch.add(i, m).log10_().mul_(eta).add_(s0)  # Weber–Fechner, the branch of most pixels
    # Naka–Rushton only where it applies (the pow is costly), on the bright pixels gathered in
    # row-major order by one index (a boolean mask would scan the map once per use)
    bright = torch.nonzero((i > i_m).reshape(-1))[:, 0]
    if len(bright):
        plane = i.shape[-2] * i.shape[-1]
        i_s = params.semisaturation.reshape(-1)[bright // plane]  # frame·3 + channel of each pixel
        # written as 1 / (1 + (Is/I)^n): stays finite for I up to float64's max
        out.view(-1)[bright] = 1.0 / (1.0 + torch.pow(i_s / i.reshape(-1)[bright], NR_EXPONENT))
    return out


def _normalise_(y: torch.Tensor) -> torch.Tensor:
    """Min-max normalise each channel of a (B, C, H, W) batch to [0, 1] in place (``y`` is
    overwritten and returned); a constant channel → 0."""
    lo, hi = torch.aminmax(y.flatten(-2), dim=-1)
    lo, hi = lo[..., None, None], hi[..., None, None]
    span = hi - lo
    flat = span <= 0
    out = y.sub_(lo).div_(torch.where(flat, torch.ones_like(span), span))
    return out.masked_fill_(flat, 0.0) if bool(flat.any()) else out


def tone_map(x: torch.Tensor, rho: float = -2.0, semisaturation: str = "channel") -> torch.Tensor:
    """Tone-map radiance with Eq. 4 and normalise each channel to [0, 1].

    Args:
        x: (3, H, W) or (B, 3, H, W) linear radiance, any float dtype (float16 is
            promoted), finite; negatives count as 0.
        rho: the exposure-like offset of the semisaturation exponent (default −2).
        semisaturation: "channel" (per-channel mu, the paper) or "luminance".

    Returns:
        Same shape as ``x``, float32 in [0, 1].

    Example:
        >>> from pipeline.core.synthetic import sky_with_sun
        >>> y = tone_map(sky_with_sun(32))
        >>> bool(y.min() >= 0 and y.max() <= 1)
        True
    """
    check_radiance(x, "tone_map", equirect=False)
    if isinstance(rho, bool) or not isinstance(rho, (int, float)) or not math.isfinite(rho):
        raise EnvstrataError(f"tone_map: rho must be a finite number, got {rho!r}")
    batch, single = as_batch(x)
    if semisaturation not in ("channel", "luminance"):
        raise EnvstrataError(f"semisaturation must be 'channel' or 'luminance', got {semisaturation!r}")
    i = _offset_radiance(batch)  # once, for the statistics and the curve
    out = _normalise_(_curve_of(i, _params_of(i, rho, semisaturation))).float()
    return out[0] if single else out
