"""Lights files and exports, one reader and one writer per format, chosen by the file's suffix.

- ``.json`` / ``.npz``: the lights file (:class:`pipeline.core.lights.LightSet`'s schema, see that
  module's docstring; the ``.npz`` holds the same fields, labels as an array). Read by content.
- ``.xml``: a Mitsuba 3 scene of ``directional`` emitters (:func:`to_mitsuba_xml`); read back too.
- ``.pbrt``: a pbrt-v4 snippet of ``distant`` lights (:func:`to_pbrt`); write only.
- ``.usda`` / ``.usdc`` / ``.usd``: a USD stage of ``UsdLux.DistantLight`` prims (:func:`write_usd`,
  needs usd-core); read back too.
- ``.gltf`` / ``.glb``: glTF 2.0 nodes carrying ``KHR_lights_punctual`` directional lights
  (:func:`write_gltf`, needs pygltflib); read back too.

Units, every format: a light's power P (RGB, Σ radiance × solid angle over its stratum) is the
irradiance it gives a surface facing it, in the map's units × sr (W/m² for a map in W/(m²·sr));
the exports carry the same numbers. USD: ``intensity × 2^exposure × color`` = P at normal
incidence (``inputs:normalize`` on, so ``angle`` does not change it; ``intensity`` = max(P),
``color`` = P / max(P), ``exposure`` 0). glTF: ``intensity × color`` = P, the map's radiance taken
as luminance in cd/m² so that P reads as illuminance in lux, glTF's unit (no 683 lm/W factor is
applied: a map calibrated in W/(m²·sr) needs ×683 × its luminance weights to be photometric);
``color`` = P / max(P). Frames: directions are in this project's world frame, +Y up, right-handed —
glTF's frame, and the USD stage's (``upAxis = "Y"``); each light's local −Z axis (the way USD and
glTF lights shine) points along −d, from the light into the scene.
"""

from __future__ import annotations

import json
import math
import os
import re
import zipfile
from pathlib import Path

import torch

from .errors import EnvstrataError, first_line
from .lights import SCHEMA, SCHEMA_VERSION, LightSet

#: The optional packages the USD and glTF formats need: (module, pip name).
_USD = ("pxr", "usd-core")
_GLTF = ("pygltflib", "pygltflib")


def _needs(package: tuple[str, str], path: Path):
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


def write_lights(lights: LightSet, path: str | os.PathLike) -> None:
    """Write ``lights`` in the format of ``path``'s suffix (:data:`LIGHTS_SUFFIXES`), atomically."""
    path = Path(path)
    check_lights_output(path)
    _FORMATS[path.suffix.lower()][0](lights, path)


def check_lights_output(path: str | os.PathLike) -> None:
    """Refuse, before any work, a lights output of unknown type or whose package is missing."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in _FORMATS:
        raise EnvstrataError(f"{path}: unknown output type {suffix or '(none)'!r} (use {', '.join(_FORMATS)})")
    if _FORMATS[suffix][2] is not None:
        _needs(_FORMATS[suffix][2], path)


def read_lights(path: str | os.PathLike) -> LightSet:
    """Lights from any file :func:`write_lights` writes but ``.pbrt``: ``.json`` or ``.npz`` (by content),
    ``.xml``, ``.usda``/``.usdc``/``.usd``, ``.gltf``/``.glb``."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".pbrt":
        raise EnvstrataError(
            f"{path}: an export for pbrt, not read back; read lights from .json, .npz, .xml, .usda or .gltf"
        )
    if not path.exists():
        raise EnvstrataError(f"{path}: no such lights file")
    if suffix in _FORMATS and _FORMATS[suffix][1] is not None:
        return _FORMATS[suffix][1](path)
    try:
        with open(path, "rb") as fh:
            magic = fh.read(4)
    except OSError as exc:
        raise EnvstrataError(f"{path}: cannot read lights file ({exc.strerror})") from None
    return read_npz(path) if magic == b"PK\x03\x04" else LightSet.from_json(path)


def _text_writer(render):
    def write(lights: LightSet, path: Path) -> None:
        from .atomic import write_text_atomic

        write_text_atomic(path, render(lights))

    return write


def write_npz(lights: LightSet, path: str | os.PathLike) -> None:
    """Write a LightSet as .npz (arrays + JSON strings for params/timing), atomically."""
    import numpy as np

    from .atomic import atomic_path

    arrays = {
        "schema": np.array(SCHEMA),
        "version": np.array(SCHEMA_VERSION, np.int64),
        "directions": lights.directions.cpu().numpy(),
        "power": lights.power.cpu().numpy(),
        "method": np.array(lights.method),
        "size": np.array([lights.width, lights.height], np.int64),
        "params": np.array(json.dumps(lights.params)),
        "timing_s": np.array(json.dumps(lights.timing_s)),
        "map": np.array(json.dumps(lights.source)),
    }
    if lights.labels is not None:
        arrays["labels"] = lights.labels.cpu().numpy()
    if lights.sharpness is not None:
        arrays["sharpness"] = lights.sharpness.cpu().numpy()  # inf: a delta light
    if lights.power_dropped is not None:
        arrays["power_dropped"] = lights.power_dropped.cpu().numpy()
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)


def read_npz(path: str | os.PathLike) -> LightSet:
    """Read a LightSet written by :func:`write_npz` (no pickles are ever loaded)."""
    import numpy as np

    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in ("directions", "power") if k not in data]
            if missing:
                raise EnvstrataError(f"{path}: missing array(s) {', '.join(missing)}")
            size = data["size"].tolist() if "size" in data else [0, 0]
            payload = {
                "method": str(data["method"]) if "method" in data else "",
                "directions": data["directions"].tolist(),
                "power": data["power"].tolist(),
                "params": json.loads(str(data["params"])) if "params" in data else {},
                "timing_s": json.loads(str(data["timing_s"])) if "timing_s" in data else {},
                "map": json.loads(str(data["map"])) if "map" in data else {},
                "width": size[0] if len(size) == 2 else None,
                "height": size[1] if len(size) == 2 else None,
                "power_dropped": data["power_dropped"].tolist() if "power_dropped" in data else None,
            }
            if "schema" in data:
                payload.update(schema=str(data["schema"]), version=data["version"].tolist())
            labels = torch.from_numpy(data["labels"].astype("int32")) if "labels" in data else None
            sharpness = data["sharpness"].astype("float64") if "sharpness" in data else None
    except FileNotFoundError:
        raise EnvstrataError(f"{path}: no such lights file") from None
    except (OSError, ValueError, KeyError, RecursionError, zipfile.BadZipFile) as exc:
        raise EnvstrataError(f"{path}: not a readable lights .npz ({first_line(exc)})") from None
    lights = LightSet.from_dict(payload, source=str(path))
    if labels is not None:
        if tuple(labels.shape) != (lights.height, lights.width) or labels.min() < 0 or labels.max() >= len(lights):
            raise EnvstrataError(f"{path}: 'labels' is not a {lights.width}x{lights.height} map of light indices")
        lights.labels = labels
    if sharpness is not None:
        if sharpness.shape != (len(lights),) or np.isnan(sharpness).any() or (sharpness < 0).any():
            raise EnvstrataError(f"{path}: 'sharpness' must hold one lobe sharpness >= 0 (inf: a delta) per light")
        lights.sharpness = torch.from_numpy(sharpness)
    return lights


def to_mitsuba_xml(lights: LightSet) -> str:
    """A Mitsuba 3 scene file holding one ``directional`` emitter per light, and nothing else.

    ``mitsuba.load_file`` loads it as it is, and a full scene takes it in with
    ``<include filename="lights.xml"/>``. Mitsuba's ``direction`` is the direction the light
    travels (−d for a light seen in direction d) and ``irradiance`` is the light's power (W/m²
    on a facing surface), in this project's world frame (+Y up, the same as Mitsuba's
    ``envmap``). Render with the ``path`` integrator (``max_depth`` 2 for direct light only):
    the ``direct`` integrator with several emitter samples counts delta lights once per sample.
    """
    lines = [
        '<scene version="3.0.0">',
        '    <!-- envstrata: %d directional lights (%s); +Y up; use <include filename="..."/> from a scene '
        "and the path integrator -->" % (len(lights), _xml_comment(lights.method or "unknown")),
    ]
    for d, p, lobe in zip(lights.directions.cpu().tolist(), lights.power.cpu().tolist(), _lobe_notes(lights)):
        if lobe:
            lines.append("    <!-- %s -->" % lobe)
        lines.append('    <emitter type="directional">')
        lines.append('        <vector name="direction" x="%r" y="%r" z="%r"/>' % (-d[0], -d[1], -d[2]))
        lines.append('        <rgb name="irradiance" value="%r, %r, %r"/>' % tuple(p))
        lines.append("    </emitter>")
    lines.append("</scene>")
    return "\n".join(lines) + "\n"


def _xml_comment(text: str) -> str:
    """``text`` safe inside an XML comment (no ``--``) and on one line."""
    return " ".join(text.replace("--", "- -").split())


def to_pbrt(lights: LightSet) -> str:
    """pbrt-v4 scene snippet: one ``LightSource "distant"`` per light.

    ``from`` is the light direction d and ``to`` the origin, so light travels along −d;
    ``L`` is the light's power (pbrt-v4's distant light delivers irradiance L·scale on a
    facing surface). Directions are in this project's world frame, +Y up; the header says so
    and gives the transform that puts them into a +Z-up scene.
    """
    lines = [
        "# envstrata: %d distant lights (%s)" % (len(lights), " ".join((lights.method or "unknown").split())),
        "# Frame: +Y up (Mitsuba 3's envmap frame). For a +Z-up scene, wrap these lines in",
        "#   AttributeBegin",
        "#   Rotate 90 1 0 0    # (x, y, z) -> (x, -z, y): this frame's +Y up becomes +Z up",
        "#   ...the LightSource lines...",
        "#   AttributeEnd",
        "# L is each light's irradiance on a facing surface (radiance x solid angle of its stratum).",
    ]
    for d, p, lobe in zip(lights.directions.cpu().tolist(), lights.power.cpu().tolist(), _lobe_notes(lights)):
        if lobe:
            lines.append("# " + lobe)
        lines.append(
            'LightSource "distant" "point3 from" [ %r %r %r ] "point3 to" [ 0 0 0 ] "rgb L" [ %r %r %r ]'
            % (d[0], d[1], d[2], p[0], p[1], p[2])
        )
    return "\n".join(lines) + "\n"


def _lobe_notes(lights: LightSet) -> list[str]:
    """Per light, a note of its lobe for the exports (whose distant lights are deltas), or ''."""
    if lights.sharpness is None:
        return [""] * len(lights)
    from .lobes import half_power_angle

    angles = half_power_angle(lights.sharpness.cpu()).tolist()
    return [
        "lobe: vMF sharpness %r, half-power cone %.4g deg (exported as a delta)" % (k, a) if math.isfinite(k) else ""
        for k, a in zip(lights.sharpness.cpu().tolist(), angles)
    ]


# --------------------------------------------------------------------------- Mitsuba 3 .xml, read back

_XML_LOBE = re.compile(r"lobe: vMF sharpness ([0-9.eE+-]+)")
_XML_HEADER = re.compile(r"envstrata: \d+ directional lights \((.*)\); \+Y up")


def read_mitsuba_xml(path: str | os.PathLike) -> LightSet:
    """The ``directional`` emitters of a Mitsuba 3 scene file, as :func:`to_mitsuba_xml` writes them.

    Each emitter's ``direction`` (a ``<vector>``: the way the light travels) gives the light's
    direction −direction/|direction|, its ``irradiance`` (``<rgb>`` of 1 or 3 values, or ``<float>``)
    its power. Other elements (shapes, sensors, integrators) are ignored; another emitter type, a
    ``to_world`` transform instead of ``direction`` or a spectrum is refused. The lobe sharpness in
    the comment before an emitter (what :func:`to_mitsuba_xml` writes) is read back.
    """
    import xml.etree.ElementTree as ET

    path = Path(path)
    try:
        root = ET.parse(path, ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))).getroot()
    except ET.ParseError as exc:
        raise EnvstrataError(f"{path}: not a readable Mitsuba scene file ({first_line(exc)})") from None
    except OSError as exc:
        raise EnvstrataError(f"{path}: cannot read lights file ({exc.strerror})") from None
    if root.tag != "scene":
        raise EnvstrataError(f"{path}: not a Mitsuba scene file (root element <{root.tag}>, not <scene>)")
    directions, power, kappa, note, method = [], [], [], None, ""
    for element in root:
        if element.tag is ET.Comment:
            text = element.text or ""
            header = _XML_HEADER.search(text)
            method = header.group(1).strip() if header else method
            lobe = _XML_LOBE.search(text)
            note = float(lobe.group(1)) if lobe else None
            continue
        if element.tag != "emitter":
            note = None
            continue
        k = len(directions)
        kind = element.get("type")
        if kind != "directional":
            raise EnvstrataError(f"{path}: emitter {k} is of type {kind!r}; only directional emitters are read")
        vector = element.find("vector[@name='direction']")
        if vector is None:
            raise EnvstrataError(f'{path}: emitter {k} has no <vector name="direction"> (to_world is not read)')
        d = _xml_numbers(path, k, vector, "direction", 3)
        norm = math.sqrt(sum(c * c for c in d))
        if not norm > 0:
            raise EnvstrataError(f"{path}: emitter {k}'s direction is zero")
        directions.append([-c / norm for c in d])
        power.append(_xml_irradiance(path, k, element))
        kappa.append(note)
        note = None
    if not directions:
        raise EnvstrataError(f"{path}: holds no directional emitter")
    payload = {"method": method, "directions": directions, "power": power}
    if any(k is not None for k in kappa):
        payload["lobes"] = {"kind": "vmf", "sharpness": kappa}
    return LightSet.from_dict(payload, source=str(path))


def _xml_numbers(path: Path, k: int, element, what: str, count: int) -> list[float]:
    """The numbers of ``value="a, b, c"`` or of x/y/z attributes, ``count`` of them (1 broadcasts)."""
    if element.get("value") is not None:
        text = element.get("value").replace(",", " ").split()
    else:
        text = [element.get(axis) for axis in "xyz"]
    try:
        values = [float(v) for v in text]
    except (TypeError, ValueError):
        raise EnvstrataError(f"{path}: emitter {k}'s {what} is not {count} numbers ({element.attrib})") from None
    if len(values) == 1 and count == 3:
        values = values * 3
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise EnvstrataError(f"{path}: emitter {k}'s {what} is not {count} finite numbers ({element.attrib})")
    return values


def _xml_irradiance(path: Path, k: int, emitter) -> list[float]:
    found = [e for e in emitter if e.get("name") == "irradiance"]
    if not found:
        return [1.0, 1.0, 1.0]  # Mitsuba's default irradiance
    if found[0].tag not in ("rgb", "float"):
        raise EnvstrataError(f"{path}: emitter {k}'s irradiance is a <{found[0].tag}>; only <rgb> and <float> are read")
    return _xml_numbers(path, k, found[0], "irradiance", 3)


# --------------------------------------------------------------------------- USD and glTF


def export_angles_deg(lights: LightSet) -> list[float]:
    """Per light, the angular diameter (degrees) a soft directional light of the exports gets.

    A light with a lobe: the diameter of the cone holding half its power
    (:func:`pipeline.core.lobes.half_power_angle`; 0 for a delta). Lights without lobes but with
    strata (files before schema 3): the diameter of the cone of its stratum's solid angle Ω,
    2·acos(1 − Ω/2π). Otherwise (point samplers): 0, a delta.
    """
    if lights.sharpness is not None:
        from .lobes import half_power_angle

        return half_power_angle(lights.sharpness.cpu()).tolist()
    if lights.labels is not None:
        from .envmap import solid_angles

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


def _rotate(q, v) -> list[float]:
    """``v`` rotated by the unit quaternion q = (x, y, z, w)."""
    x, y, z, w = q
    # v + 2w (u × v) + 2 u × (u × v), u = (x, y, z)
    t = [2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]), 2 * (x * v[1] - y * v[0])]
    return [
        v[0] + w * t[0] + (y * t[2] - z * t[1]),
        v[1] + w * t[1] + (z * t[0] - x * t[2]),
        v[2] + w * t[2] + (x * t[1] - y * t[0]),
    ]


def _intensity_colour(p: list[float]) -> tuple[float, list[float]]:
    """A power triple as intensity = its max and colour = p / max (white for a black light)."""
    peak = max(p)
    return (peak, [c / peak for c in p]) if peak > 0 else (0.0, [1.0, 1.0, 1.0])


def _metadata(lights: LightSet) -> dict:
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


def _payload(meta: dict, directions, power, kappa) -> dict:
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


def _names(n: int) -> list[str]:
    width = len(str(max(n - 1, 0)))
    return [f"light_{k:0{width}d}" for k in range(n)]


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
    layer.customLayerData = {"envstrata": json.dumps(_metadata(lights))}
    kappa = None if lights.sharpness is None else lights.sharpness.cpu().tolist()
    angles = export_angles_deg(lights)
    for k, (name, d, p) in enumerate(
        zip(_names(len(lights)), lights.directions.cpu().tolist(), lights.power.cpu().tolist())
    ):
        light = UsdLux.DistantLight.Define(stage, f"/Lights/{name}")
        intensity, colour = _intensity_colour(p)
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
    from .atomic import atomic_path

    path = Path(path)
    _needs(_USD, path)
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
    _needs(_USD, path)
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
    return LightSet.from_dict(_payload(meta, directions, power, lobes), source=str(path))


def to_gltf(lights: LightSet):
    """A ``pygltflib.GLTF2``: one node per light, rotated so its −Z shines along −d, carrying a
    ``KHR_lights_punctual`` directional light with ``intensity`` = max(P) (lux: see the module
    docstring) and ``color`` = P / max(P); each light's ``extras`` holds its vMF sharpness (null: a
    delta) and half-power angle, the file's ``extras["envstrata"]`` the method, map and units."""
    import pygltflib

    angles = export_angles_deg(lights)
    kappa = [None] * len(lights) if lights.sharpness is None else lights.sharpness.cpu().tolist()
    nodes, defs = [], []
    for k, (name, d, p) in enumerate(
        zip(_names(len(lights)), lights.directions.cpu().tolist(), lights.power.cpu().tolist())
    ):
        intensity, colour = _intensity_colour(p)
        extras = {"half_power_angle_deg": angles[k]}
        if lights.sharpness is not None:
            extras["sharpness"] = kappa[k] if math.isfinite(kappa[k]) else None
        defs.append({"type": "directional", "name": name, "color": colour, "intensity": intensity, "extras": extras})
        nodes.append(
            pygltflib.Node(
                name=name, rotation=list(light_rotation(d)), extensions={"KHR_lights_punctual": {"light": k}}
            )
        )
    return pygltflib.GLTF2(
        asset=pygltflib.Asset(version="2.0", generator="envstrata"),
        scene=0,
        scenes=[pygltflib.Scene(name="envstrata lights", nodes=list(range(len(nodes))))],
        nodes=nodes,
        extensionsUsed=["KHR_lights_punctual"],
        extensions={"KHR_lights_punctual": {"lights": defs}},
        extras={"envstrata": _metadata(lights)},
    )


def write_gltf(lights: LightSet, path: str | os.PathLike) -> None:
    """Write :func:`to_gltf` as ``.gltf`` (JSON) or ``.glb`` (binary), atomically."""
    from .atomic import atomic_path

    path = Path(path)
    _needs(_GLTF, path)
    gltf = to_gltf(lights)
    with atomic_path(path) as tmp:
        (gltf.save_binary if path.suffix.lower() == ".glb" else gltf.save_json)(str(tmp))


def read_gltf(path: str | os.PathLike) -> LightSet:
    """The ``KHR_lights_punctual`` directional lights of a glTF file's scene (the inverse of :func:`write_gltf`).

    A light's direction is its node's world +Z axis (node matrices or TRS, composed down the
    scene's hierarchy), its power ``intensity × color`` (the extension's defaults 1 and white). A
    point or spot light is refused. The lights' ``extras.sharpness`` give them lobes.
    """
    path = Path(path)
    pygltflib = _needs(_GLTF, path)
    try:
        gltf = pygltflib.GLTF2().load(str(path))
    except Exception as exc:  # pygltflib raises what its parser meets (JSON, struct, KeyError ...)
        raise EnvstrataError(f"{path}: not a readable glTF file ({first_line(exc)})") from None
    if gltf is None:
        raise EnvstrataError(f"{path}: not a readable glTF file")
    defs = ((gltf.extensions or {}).get("KHR_lights_punctual") or {}).get("lights") or []
    nodes = gltf.nodes or []
    children = {c for n in nodes for c in (n.children or [])}
    if gltf.scenes:
        roots = gltf.scenes[gltf.scene or 0].nodes or []
    else:
        roots = [i for i in range(len(nodes)) if i not in children]
    directions, power, kappa = [], [], []
    stack = [(i, ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))) for i in roots]
    seen = set()
    while stack:
        index, parent = stack.pop(0)
        if index in seen or not 0 <= index < len(nodes):
            raise EnvstrataError(f"{path}: node {index} is missing or in a cycle")
        seen.add(index)
        node = nodes[index]
        world = _matmul(parent, _node_linear(node))
        stack[:0] = [(c, world) for c in node.children or []]
        ref = (node.extensions or {}).get("KHR_lights_punctual")
        if ref is None:
            continue
        k = ref.get("light") if isinstance(ref, dict) else None
        if not isinstance(k, int) or not 0 <= k < len(defs):
            raise EnvstrataError(f"{path}: node {index} names light {k!r}, not one of the file's {len(defs)}")
        light = defs[k]
        if light.get("type") != "directional":
            raise EnvstrataError(f"{path}: light {k} is a {light.get('type')} light; only directional lights are read")
        d = [world[r][2] for r in range(3)]
        norm = math.sqrt(sum(c * c for c in d))
        if not norm > 0:
            raise EnvstrataError(f"{path}: node {index}'s transform has no direction (a zero scale?)")
        directions.append([c / norm for c in d])
        intensity = light.get("intensity", 1.0)
        colour = light.get("color", [1.0, 1.0, 1.0])
        if not isinstance(intensity, (int, float)) or not isinstance(colour, list) or len(colour) != 3:
            raise EnvstrataError(f"{path}: light {k}'s intensity or color is malformed")
        power.append([float(intensity) * float(c) for c in colour])
        extras = light.get("extras") if isinstance(light.get("extras"), dict) else {}
        if "sharpness" not in extras:
            kappa.append(None)
        else:  # null: a delta
            kappa.append(math.inf if extras["sharpness"] is None else extras["sharpness"])
    if not directions:
        raise EnvstrataError(f"{path}: holds no KHR_lights_punctual directional light in its scene")
    meta = (gltf.extras or {}).get("envstrata") if isinstance(gltf.extras, dict) else None
    lobes = kappa if all(k is not None for k in kappa) else None
    return LightSet.from_dict(
        _payload(meta if isinstance(meta, dict) else {}, directions, power, lobes), source=str(path)
    )


def _node_linear(node) -> tuple:
    """The 3×3 linear part of a glTF node's transform (its ``matrix``, column-major, or R·S)."""
    if node.matrix:
        m = node.matrix
        return tuple(tuple(float(m[c * 4 + r]) for c in range(3)) for r in range(3))
    x, y, z, w = node.rotation or (0.0, 0.0, 0.0, 1.0)
    s = node.scale or (1.0, 1.0, 1.0)
    rot = (
        (1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )
    return tuple(tuple(rot[r][c] * s[c] for c in range(3)) for r in range(3))


def _matmul(a, b) -> tuple:
    return tuple(tuple(sum(a[r][i] * b[i][c] for i in range(3)) for c in range(3)) for r in range(3))


#: Per suffix: (writer, reader or None, optional package or None). Every format's one code path.
_FORMATS = {
    ".json": (lambda lights, path: lights.to_json(path), None, None),
    ".npz": (write_npz, None, None),
    ".xml": (_text_writer(to_mitsuba_xml), read_mitsuba_xml, None),
    ".pbrt": (_text_writer(to_pbrt), None, None),
    ".usda": (write_usd, read_usd, _USD),
    ".usdc": (write_usd, read_usd, _USD),
    ".usd": (write_usd, read_usd, _USD),
    ".gltf": (write_gltf, read_gltf, _GLTF),
    ".glb": (write_gltf, read_gltf, _GLTF),
}
#: The suffixes ``sample --out`` writes.
LIGHTS_SUFFIXES = tuple(_FORMATS)
