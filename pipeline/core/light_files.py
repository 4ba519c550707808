"""Lights files and exports: ``.json`` / ``.npz`` (read and write) and Mitsuba 3 / pbrt-v4 scene snippets.

The JSON schema is :class:`pipeline.core.lights.LightSet`'s (see that module's docstring);
the ``.npz`` form holds the same fields, labels as an array.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
from pathlib import Path

import torch

from .errors import EnvstrataError, first_line
from .lights import SCHEMA, SCHEMA_VERSION, LightSet


def read_lights(path: str | os.PathLike) -> LightSet:
    """A lights file as ``envstrata sample`` writes it: ``.json`` or ``.npz`` (by content)."""
    path = Path(path)
    if path.suffix.lower() in (".xml", ".pbrt"):
        raise EnvstrataError(
            f"{path}: an export for {'Mitsuba 3' if path.suffix.lower() == '.xml' else 'pbrt'}; "
            "read lights from the .json or .npz that `envstrata sample` writes"
        )
    try:
        with open(path, "rb") as fh:
            magic = fh.read(4)
    except FileNotFoundError:
        raise EnvstrataError(f"{path}: no such lights file") from None
    except OSError as exc:
        raise EnvstrataError(f"{path}: cannot read lights file ({exc.strerror})") from None
    return read_npz(path) if magic == b"PK\x03\x04" else LightSet.from_json(path)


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
