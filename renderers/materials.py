"""Materials of the paper's Table 1 and the exact shading formula the ray caster evaluates.

A surface point x with unit shading normal n, unit direction to the eye v and
directional lights (ω_k, E_k) (unit direction towards the light, RGB power in
radiance × sr, see :mod:`pipeline.core.lights`) is shaded, per RGB channel, as

    L(x) = ka·A + Σ_k E_k · V(x, ω_k) · [ kd/π · max(0, n·ω_k)
                                           + ks·(ns + 2)/(2π) · max(0, r_k·v)^ns · max(0, n·ω_k) ]

with r_k = 2(n·ω_k)n − ω_k the mirror of ω_k about n, and V(x, ω_k) ∈ {0, 1} the
visibility: 0 when a shadow ray from x towards ω_k hits the scene (mesh or ground
plane), and also 0 when ω_k lies below the *geometric* plane of the triangle that was
hit (n_g·ω_k ≤ 0), which keeps interpolated normals from leaking light through the
back of a facet. The diffuse lobe integrates to kd for a constant environment: with
every pixel a light, Σ_k L Δω_k max(0, n·ω_k)/π → L, so such an environment gives
kd·L + ka·A on an unoccluded surface.

Lobe lights (``render(..., light_model="lobe")``): light k spreads E_k over the sphere as the
vMF lobe of sharpness κ_k about ω_k (:mod:`pipeline.core.lobes`), and its term becomes

    E_k · V(x, ω_k) · [ kd/π · D(κ_k, n·ω_k)
                        + ks·(ns + 2)/(ns + 1) · (e_k + 1)/(2π) · max(0, ω_k·r_v)^e_k · max(0, n·a_k) ]

with D(κ, c) = ∫ vMF_κ(ω) max(0, n·ω) dω (tabulated by 1D quadrature; the table reads it to 1e-4),
r_v = 2(n·v)n − v the mirrored view (so r_k·v = ω_k·r_v), and e_k the Phong lobe widened by
the light's: the Phong lobe as a density, (ns + 1)/(2π)·x^ns, has mean cosine
R_p = (ns + 1)/(ns + 2), its convolution with the vMF has mean cosine R = R_p·A₃(κ_k) (first
moments multiply), and e_k = (2R − 1)/(1 − R) is the shininess of that mean cosine.
a_k = normalise(ω_k + (λ_p/κ_k)·r_v), with λ_p the vMF concentration of R_p (Banerjee's
estimate), is the axis of their product, where its cosine is taken.
The shadow V and the geometric horizon are those of the centre direction ω_k. κ = ∞ gives
the delta formula above term for term. The lobe term is exact for the diffuse part and an
approximation for the Phong part whose error tests/renderers/test_render_lobes.py measures
against quadrature of the lobe.

The ambient term A is one RGB constant per environment map, shared by every light set
of that map so that it never favours a sampling method: envstrata uses the map's
mean radiance over the sphere, A = total_power / (4π) (see :func:`ambient_of_map`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from pipeline.core.envmap import total_power
from pipeline.core.errors import EnvstrataError

#: Table 1 of the paper: the diffuse coefficients shared by every material.
KA = 0.05
KD = 0.5
#: Table 1: the Phong specular coefficients and shininess indices.
PHONG_KS = (0.3, 0.6, 0.9)
PHONG_NS = (1.0, 10.0, 100.0, 1000.0)


@dataclass(frozen=True)
class Material:
    """Ambient, diffuse and normalised-Phong coefficients of the formula above (grey, unitless)."""

    ka: float = KA
    kd: float = KD
    ks: float = 0.0
    ns: float = 1.0

    def __post_init__(self):
        for name in ("ka", "kd", "ks"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise EnvstrataError(f"material {name} must be a finite number >= 0, got {value}")
        if not (math.isfinite(self.ns) and self.ns > 0):
            raise EnvstrataError(f"material ns (Phong shininess) must be a finite number > 0, got {self.ns}")

    @property
    def name(self) -> str:
        return "diffuse" if self.ks == 0 else f"phong_ks{self.ks:g}_ns{self.ns:g}"

    def key(self) -> dict:
        return {"ka": self.ka, "kd": self.kd, "ks": self.ks, "ns": self.ns}


def material(name: str | Material = "diffuse", ks: float | None = None, ns: float | None = None) -> Material:
    """``"diffuse"`` (ka 0.05, kd 0.5) or ``"phong"`` (the same plus ks, ns; default 0.6, 10)."""
    if isinstance(name, Material):
        return name
    if name == "diffuse":
        if ks not in (None, 0, 0.0):
            raise EnvstrataError(f"material diffuse takes no ks (got ks={ks}); use --material phong")
        return Material()
    if name == "phong":
        return Material(ks=0.6 if ks is None else float(ks), ns=10.0 if ns is None else float(ns))
    raise EnvstrataError(f"unknown material {name!r}; use diffuse or phong")


def table1() -> list[Material]:
    """Every material of Table 1: diffuse, then Phong for each (ks, ns) combination."""
    return [Material()] + [Material(ks=ks, ns=ns) for ks in PHONG_KS for ns in PHONG_NS]


def ambient_of_map(radiance: torch.Tensor) -> torch.Tensor:
    """A = mean radiance over the sphere = total_power / (4π): (3, H, W) -> (3,) float64."""
    if radiance.dim() != 3:
        raise EnvstrataError(f"ambient: expected one (3, H, W) map, got shape {tuple(radiance.shape)}")
    return total_power(radiance) / (4.0 * math.pi)
