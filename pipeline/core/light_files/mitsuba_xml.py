"""Mitsuba 3 scene files of ``directional`` emitters: written, and read back."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

from ..errors import EnvstrataError, first_line
from ..lights import LightSet
from .common import lobe_notes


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
    for d, p, lobe in zip(lights.directions.cpu().tolist(), lights.power.cpu().tolist(), lobe_notes(lights)):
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
