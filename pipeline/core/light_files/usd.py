"""USD stages of ``UsdLux.DistantLight`` prims (needs usd-core): written, and read back."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from ..errors import EnvstrataError, first_line
from ..lights import LightSet
from .common import (
    USD_PACKAGE,
    export_angles_deg,
    intensity_colour,
    light_names,
    light_rotation,
    metadata,
    needs,
    payload,
)


def to_usd_stage(lights: LightSet):
    """An in-memory USD stage: ``/Lights`` (the default prim), one ``UsdLux.DistantLight`` per light.

    Each light: ``inputs:intensity`` = max(P), ``inputs:color`` = P / max(P), ``inputs:normalize`` =
    true (so ``intensity × 2^exposure × color`` is the irradiance at normal incidence whatever the
    angle), ``inputs:angle`` from :func:`export_angles_deg`, an ``xformOp:orient`` (double) turning
    its −Z along −d, and, for lights with lobes, ``envstrata:sharpness`` (the vMF κ; inf: a delta).
    The stage is +Y up with 1 metre per unit; its ``customLayerData["envstrata"]`` holds the method,
    parameters, map and units as JSON.
    """
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdGeom.Scope.Define(stage, "/Lights").GetPrim()
    stage.SetDefaultPrim(root)
    layer = stage.GetRootLayer()
    layer.documentation = (
        f"envstrata: {len(lights)} directional lights ({' '.join((lights.method or 'unknown').split())})"
    )
    layer.customLayerData = {"envstrata": json.dumps(metadata(lights))}
    kappa = None if lights.sharpness is None else lights.sharpness.cpu().tolist()
    angles = export_angles_deg(lights)
    for k, (name, d, p) in enumerate(
        zip(light_names(len(lights)), lights.directions.cpu().tolist(), lights.power.cpu().tolist())
    ):
        light = UsdLux.DistantLight.Define(stage, f"/Lights/{name}")
        intensity, colour = intensity_colour(p)
        light.CreateIntensityAttr(float(intensity))
        light.CreateColorAttr(Gf.Vec3f(*colour))
        light.CreateNormalizeAttr(True)
        light.CreateAngleAttr(float(angles[k]))
        x, y, z, w = light_rotation(d)
        UsdGeom.Xformable(light.GetPrim()).AddOrientOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Quatd(w, x, y, z))
        if kappa is not None:
            light.GetPrim().CreateAttribute("envstrata:sharpness", Sdf.ValueTypeNames.Double).Set(kappa[k])
    return stage


def write_usd(lights: LightSet, path: str | os.PathLike) -> None:
    """Write :func:`to_usd_stage` as ``.usda`` (text), ``.usdc`` (binary) or ``.usd`` (binary), atomically."""
    from ..atomic import atomic_path

    path = Path(path)
    needs(USD_PACKAGE, path)
    stage = to_usd_stage(lights)
    with atomic_path(path) as tmp:
        if not stage.GetRootLayer().Export(str(tmp)):
            raise EnvstrataError(f"{path}: USD could not write the stage")


#: A Z-up stage's vectors in this project's +Y-up frame: (x, y, z) -> (x, z, -y).
_FROM_Z_UP = ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0))


def read_usd(path: str | os.PathLike) -> LightSet:
    """The ``UsdLux.DistantLight`` prims of a USD stage as lights (the inverse of :func:`write_usd`).

    A light's direction is its world transform's +Z axis (it shines along −Z), turned into +Y up
    when the stage is Z up; its power is ``intensity × 2^exposure × color``, the normalised
    convention :func:`to_usd_stage` writes (a light without ``inputs:normalize`` is read the same
    way, its angle not counted). ``envstrata:sharpness`` on every light gives them lobes. A light with
    colour temperature enabled is refused.
    """
    path = Path(path)
    needs(USD_PACKAGE, path)
    from pxr import Gf, Tf, Usd, UsdGeom, UsdLux

    try:
        stage = Usd.Stage.Open(str(path))
    except Tf.ErrorException as exc:
        # USD's message names the C++ function and source line first, then " : " and what is wrong
        reason = first_line(str(exc).strip()).rsplit(" : ", 1)[-1].strip("'")
        raise EnvstrataError(f"{path}: not a readable USD stage ({reason})") from None
    if stage is None:
        raise EnvstrataError(f"{path}: not a readable USD stage")
    z_up = UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    time = Usd.TimeCode.Default()
    directions, power, kappa = [], [], []
    for prim in stage.Traverse():
        if not prim.IsA(UsdLux.DistantLight):
            continue
        light = UsdLux.DistantLight(prim)
        name = prim.GetPath().pathString
        if light.GetEnableColorTemperatureAttr().Get(time):
            raise EnvstrataError(f"{path}: {name} uses a colour temperature; only inputs:color is read")
        axis = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(time).TransformDir(Gf.Vec3d(0.0, 0.0, 1.0))
        d = [float(c) for c in axis]
        if z_up:
            d = [sum(r[i] * d[i] for i in range(3)) for r in _FROM_Z_UP]
        norm = math.sqrt(sum(c * c for c in d))
        if not norm > 0:
            raise EnvstrataError(f"{path}: {name}'s transform has no direction (a zero scale?)")
        directions.append([c / norm for c in d])
        scale = float(light.GetIntensityAttr().Get(time)) * 2.0 ** float(light.GetExposureAttr().Get(time))
        power.append([scale * float(c) for c in light.GetColorAttr().Get(time)])
        sharpness = prim.GetAttribute("envstrata:sharpness")
        kappa.append(float(sharpness.Get(time)) if sharpness and sharpness.HasValue() else None)
    if not directions:
        raise EnvstrataError(f"{path}: holds no UsdLux DistantLight")
    try:
        meta = json.loads(stage.GetRootLayer().customLayerData.get("envstrata", "{}"))
    except (TypeError, ValueError):
        meta = {}
    meta = meta if isinstance(meta, dict) else {}
    lobes = kappa if all(k is not None for k in kappa) else None
    return LightSet.from_dict(payload(meta, directions, power, lobes), source=str(path))
