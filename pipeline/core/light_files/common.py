"""What several lights formats share: the optional packages they need, the note of a lobe
the delta-light exports carry, and the USD and glTF exports' frame, units and metadata."""

from __future__ import annotations

import math
from pathlib import Path

import torch

from ..errors import EnvstrataError
from ..lights import SCHEMA, SCHEMA_VERSION, LightSet

#: The optional packages the USD and glTF formats need: (module, pip name).
USD_PACKAGE = ("pxr", "usd-core")
GLTF_PACKAGE = ("pygltflib", "pygltflib")


def needs(package: tuple[str, str], path: Path):
    """Import ``package``'s module, or refuse ``path`` in one line naming what to install."""
    import importlib

    module, pip_name = package
    try:
        return importlib.import_module(module)
    except ImportError:
        raise EnvstrataError(
            f"{path}: {path.suffix.lower()} files need {pip_name}: pip install '{pip_name}' "
            "(or the export extra: pip install 'envstrata[export]')"
        ) from None


def text_writer(render):
    def write(lights: LightSet, path: Path) -> None:
        from ..atomic import write_text_atomic

        write_text_atomic(path, render(lights))

    return write


def lobe_notes(lights: LightSet) -> list[str]:
    """Per light, a note of its lobe for the exports (whose distant lights are deltas), or ''."""
    if lights.sharpness is None:
        return [""] * len(lights)
    from ..lobes import half_power_angle

    angles = half_power_angle(lights.sharpness.cpu()).tolist()
    return [
        "lobe: vMF sharpness %r, half-power cone %.4g deg (exported as a delta)" % (k, a) if math.isfinite(k) else ""
        for k, a in zip(lights.sharpness.cpu().tolist(), angles)
    ]


def export_angles_deg(lights: LightSet) -> list[float]:
    """Per light, the angular diameter (degrees) a soft directional light of the exports gets.

    A light with a lobe: the diameter of the cone holding half its power
    (:func:`pipeline.core.lobes.half_power_angle`; 0 for a delta). Lights without lobes but with
    strata (files before schema 3): the diameter of the cone of its stratum's solid angle Ω,
    2·acos(1 − Ω/2π). Otherwise (point samplers): 0, a delta.
    """
    if lights.sharpness is not None:
        from ..lobes import half_power_angle

        return half_power_angle(lights.sharpness.cpu()).tolist()
    if lights.labels is not None:
        from ..envmap import solid_angles

        labels = lights.labels.cpu().long().reshape(-1)
        omega = solid_angles(*lights.labels.shape).reshape(-1).double()
        per_light = torch.zeros(len(lights), dtype=torch.float64).index_add_(0, labels, omega)
        return torch.rad2deg(2 * torch.acos((1 - per_light / (2 * math.pi)).clamp(-1, 1))).tolist()
    return [0.0] * len(lights)


def light_rotation(d: list[float]) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) rotating +Z onto the unit vector ``d``: a light whose local −Z
    is the way it shines, rotated so, shines along −d (from a light seen in direction d)."""
    x, y, z = d
    if z >= 0:
        w = 1.0 + z
    else:  # 1 + z = (x² + y²) / (1 − z), without the cancellation near z = −1
        w = (x * x + y * y) / (1.0 - z)
    q = (-y, x, 0.0, w)
    norm = math.sqrt(sum(c * c for c in q))
    if norm < 1e-300:  # d = −Z: half a turn about X
        return (1.0, 0.0, 0.0, 0.0)
    return tuple(c / norm for c in q)


def intensity_colour(p: list[float]) -> tuple[float, list[float]]:
    """A power triple as intensity = its max and colour = p / max (white for a black light)."""
    peak = max(p)
    return (peak, [c / peak for c in p]) if peak > 0 else (0.0, [1.0, 1.0, 1.0])


def metadata(lights: LightSet) -> dict:
    """What the USD and glTF exports carry of a lights file besides the lights themselves."""
    return {
        "schema": SCHEMA,
        "version": SCHEMA_VERSION,
        "method": lights.method,
        "params": lights.params,
        "width": int(lights.width),
        "height": int(lights.height),
        "map": dict(lights.source),
        "units": "power = intensity x color (x 2^exposure in USD): sum of radiance x solid angle over the light's stratum, "
        "the irradiance on a facing surface; directions +Y up; each light shines along its local -Z",
    }


def payload(meta: dict, directions, power, kappa) -> dict:
    """A lights-file object (for :meth:`LightSet.from_dict`) from an export's metadata and lights."""
    payload = {
        "method": str(meta.get("method", "")),
        "directions": directions,
        "power": power,
        "params": meta.get("params", {}),
        "width": meta.get("width", 0),
        "height": meta.get("height", 0),
        "map": meta.get("map", {}),
    }
    if kappa is not None:
        payload["lobes"] = {
            "kind": "vmf",
            "sharpness": [k if k is not None and math.isfinite(k) else None for k in kappa],
        }
    return payload


def light_names(n: int) -> list[str]:
    width = len(str(max(n - 1, 0)))
    return [f"light_{k:0{width}d}" for k in range(n)]
