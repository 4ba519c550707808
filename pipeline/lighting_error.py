"""The renderer-free lighting error: how well N lights reproduce a map's lighting.

For normals n on a Fibonacci sphere and cosine-lobe exponents e, the integral of the map's
radiance against max(0, n·ω)^e over every pixel of the map (each pixel a light, the paper's
ground truth) is compared with the same integral over the lights (:func:`lighting_error`).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import torch

from .core.errors import EnvstrataError
from .core.kept import Kept

#: Cosine-lobe exponents of :func:`lighting_error`: 1 is diffuse irradiance, 20 and 100 are
#: glossy lobes (Phong ns of Table 1's range and sharper).
DEFAULT_LOBES = (1, 20, 100)
#: Pixels per chunk of the dense product (bounds memory at K × chunk float64 per lobe).
_PIXEL_CHUNK = 1 << 15


def fibonacci_sphere(count: int, device=None) -> torch.Tensor:
    """``count`` nearly uniform unit vectors (count, 3) float64 on the sphere (Fibonacci lattice)."""
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise EnvstrataError(f"normals must be a positive integer, got {count!r}")
    k = torch.arange(count, dtype=torch.float64, device=device)
    y = 1.0 - 2.0 * (k + 0.5) / count
    r = torch.sqrt((1.0 - y * y).clamp_min(0.0))
    phi = k * (torch.pi * (3.0 - 5.0**0.5))
    return torch.stack([r * torch.sin(phi), y, -r * torch.cos(phi)], dim=1)


@dataclass(frozen=True)
class NormalSet:
    """Normals a lighting error is taken over, each weighted by how much of an image shows it
    (:func:`pipeline.experiments.scene_aware.scene_normals`: the normals a scene shows).

    Attributes:
        normals: (K, 3) float64 unit normals.
        weights: (K,) float64 weights ≥ 0 (image pixels); the error is the weighted RMSE.
    """

    normals: torch.Tensor
    weights: torch.Tensor

    def __post_init__(self):
        if self.normals.dim() != 2 or self.normals.shape[1] != 3 or self.weights.shape != self.normals.shape[:1]:
            raise EnvstrataError(
                f"a normal set is (K, 3) normals with (K,) weights, got {tuple(self.normals.shape)} "
                f"and {tuple(self.weights.shape)}"
            )
        if len(self.weights) == 0 or not bool((self.weights >= 0).all()) or not float(self.weights.sum()) > 0:
            raise EnvstrataError("a normal set needs weights >= 0 that do not all vanish")


def _query(normals: "int | NormalSet", device) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The (K, 3) query normals and their (K,) weights (None: every normal alike)."""
    if isinstance(normals, NormalSet):
        return normals.normals.to(device, torch.float64), normals.weights.to(device, torch.float64)
    return fibonacci_sphere(normals, device=device), None


@dataclass(frozen=True)
class CapOccluder:
    """A shadow stand-in: every direction within ``half_angle`` degrees of ``axis`` is blocked
    for every normal, for the map's pixels and for the lights alike (as a shadow ray would)."""

    axis: tuple[float, float, float] = (0.0, 1.0, 0.0)
    half_angle: float = 30.0

    def visible(self, directions: torch.Tensor) -> torch.Tensor:
        axis = torch.tensor(self.axis, dtype=torch.float64, device=directions.device)
        axis = axis / axis.norm()
        return (directions.double() @ axis) < torch.cos(torch.deg2rad(torch.tensor(float(self.half_angle))))


def lobe_integrals(
    directions: torch.Tensor, power: torch.Tensor, normals: torch.Tensor, lobes=DEFAULT_LOBES
) -> torch.Tensor:
    """Σ_k power_k · max(0, n · d_k)^e for every normal n and lobe exponent e.

    Args:
        directions: (P, 3) unit directions towards the lights (or pixel centres).
        power: (P, 3) float64 RGB power of each.
        normals: (K, 3) unit normals.
        lobes: exponents e.

    Returns:
        (len(lobes), K, 3) float64.
    """
    out = torch.zeros((len(lobes), normals.shape[0], 3), dtype=torch.float64, device=normals.device)
    directions = directions.to(device=normals.device, dtype=torch.float64)
    power = power.to(device=normals.device, dtype=torch.float64)
    for start in range(0, directions.shape[0], _PIXEL_CHUNK):
        cos = (normals @ directions[start : start + _PIXEL_CHUNK].T).clamp_min(0.0)
        chunk_power = power[start : start + _PIXEL_CHUNK]
        for slot, e in enumerate(lobes):
            out[slot] += (cos if e == 1 else cos.pow(e)) @ chunk_power
    return out


def lighting_error(
    lights,
    envmap: torch.Tensor,
    normals: "int | NormalSet" = 256,
    lobes=DEFAULT_LOBES,
    occluder: CapOccluder | None = None,
    reference: torch.Tensor | None = None,
    light_model: str = "delta",
) -> dict[int, float]:
    """How well N lights reproduce a map's lighting, without a renderer: relative RMSE per lobe.

    For ``normals`` normals n on a Fibonacci sphere and each lobe exponent e, the integral
    Σ L(ω) max(0, n · ω)^e Δω over *every pixel* of the map at its full resolution (each
    pixel a light, the paper's ground truth) is compared with Σ_k P_k max(0, n · d_k)^e over
    the lights: e = 1 is diffuse irradiance, larger e a glossy lobe. The error of a lobe is
    ‖I_lights − I_map‖ / ‖I_map‖ over all normals and the three channels. With an
    ``occluder`` the directions it blocks are dropped from both sums. ``normals`` may instead
    be a :class:`NormalSet` (e.g. the normals a scene shows), each normal's squared
    differences then weighted by its weight.

    Args:
        lights: a :class:`pipeline.core.lights.LightSet` (directions and float64 power).
        envmap: (3, H, W) linear radiance the lights were sampled from.
        normals, lobes, occluder: the queries.
        reference: the map's integrals from :func:`lighting_reference` with the same
            queries, to skip recomputing them for every light set of one map.
        light_model: "delta" scores each light as its direction; "lobe" as its vMF lobe
            (``lights.sharpness``), integrated by :func:`pipeline.core.lobes.vmf_quadrature`
            (24 × 32 nodes a lobe; a delta light stays one direction).

    Returns:
        {e: relative RMSE} per lobe exponent; 0.0 where both are zero, inf where only the
        map's integral is zero.
    """
    if envmap.dim() != 3 or envmap.shape[0] != 3:
        raise EnvstrataError(f"lighting_error needs a (3, H, W) map, got {tuple(envmap.shape)}")
    device = envmap.device
    query, weights = _query(normals, device)
    if reference is None:
        reference = lighting_reference(envmap, normals, lobes, occluder)
    elif tuple(reference.shape) != (len(lobes), query.shape[0], 3):
        raise EnvstrataError(
            f"lighting_error: the reference is {tuple(reference.shape)}, these queries need "
            f"({len(lobes)}, {query.shape[0]}, 3)"
        )
    directions, power = _light_directions(lights, device, light_model)
    if occluder is not None:
        power = power * occluder.visible(directions)[:, None]
    ours = lobe_integrals(directions, power, query, lobes)
    result = {}
    root = None if weights is None else weights.sqrt()[:, None]
    for slot, e in enumerate(lobes):
        ref, diff = reference[slot], ours[slot] - reference[slot]
        if root is not None:
            ref, diff = ref * root, diff * root
        scale, diff = ref.norm(), diff.norm()
        result[e] = float(diff / scale) if scale > 0 else (0.0 if diff == 0 else float("inf"))
    return result


def _light_directions(lights, device, light_model: str) -> tuple[torch.Tensor, torch.Tensor]:
    """(P, 3) directions and (P, 3) float64 power the lights put on the sphere: one per light,
    or (light_model "lobe") the quadrature nodes of every lobe, each with its share of the power."""
    directions = lights.directions.to(device=device, dtype=torch.float64)
    power = lights.power.to(device=device, dtype=torch.float64)
    if light_model == "delta":
        return directions, power
    if light_model != "lobe":
        raise EnvstrataError(f"light model must be delta or lobe, got {light_model!r}")
    if lights.sharpness is None:
        raise EnvstrataError(f"lighting_error: light set {lights.method or ''!r} has no lobes (light model 'lobe')")
    from .core.lobes import vmf_quadrature

    kappa = lights.sharpness.to(device)
    spread = torch.isfinite(kappa)
    nodes, weights = vmf_quadrature(directions[spread], kappa[spread])
    lobe_power = power[spread][:, None, :] * weights[None, :, None]
    return (
        torch.cat([directions[~spread], nodes.reshape(-1, 3)]),
        torch.cat([power[~spread], lobe_power.reshape(-1, 3)]),
    )


def lighting_reference(
    envmap: torch.Tensor, normals: "int | NormalSet" = 256, lobes=DEFAULT_LOBES, occluder: CapOccluder | None = None
) -> torch.Tensor:
    """The map's own lobe integrals, every pixel a light: (len(lobes), K normals, 3) float64.

    The last few are kept by the map's content (its bytes, shape and dtype) and the queries,
    so that scoring many light sets of one map (a bench's N, a paper's methods) computes them once."""
    if not torch.isfinite(envmap).all():
        raise EnvstrataError("lighting_error: the map holds NaN or infinite values")
    key = (_bytes_key(envmap), str(envmap.device), _normals_key(normals), tuple(lobes), occluder)
    return _REFERENCES.get(key, lambda: _reference(envmap, normals, lobes, occluder))


#: References kept by :func:`lighting_reference` (each (lobes, K, 3) float64: small); handed out
#: as copies, which the caller may change.
_REFERENCES: "Kept[torch.Tensor]" = Kept(16, copy=torch.Tensor.clone)


def _bytes_key(t: torch.Tensor) -> tuple:
    data = t.detach().cpu().contiguous()
    return (tuple(data.shape), str(data.dtype), hashlib.sha256(data.numpy().tobytes()).hexdigest())


def _normals_key(normals: "int | NormalSet"):
    if isinstance(normals, NormalSet):
        return (_bytes_key(normals.normals), _bytes_key(normals.weights))
    return normals


def _reference(envmap: torch.Tensor, normals, lobes, occluder) -> torch.Tensor:
    from .core.lights import pixel_lights

    pixels = pixel_lights(envmap)
    power = pixels.power
    if occluder is not None:
        power = power * occluder.visible(pixels.directions)[:, None]
    keep = power.abs().sum(dim=1) > 0  # black pixels add nothing
    return lobe_integrals(pixels.directions[keep], power[keep], _query(normals, envmap.device)[0], lobes)
