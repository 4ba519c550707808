"""Lights files and exports, one reader and one writer per format, chosen by the file's suffix;
one module per format here, and their shared pieces in :mod:`.common`.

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

import os
from pathlib import Path

from ..errors import EnvstrataError
from ..lights import LightSet
from .common import GLTF_PACKAGE, USD_PACKAGE, export_angles_deg, light_rotation, needs, text_writer
from .gltf import read_gltf, to_gltf, write_gltf
from .mitsuba_xml import read_mitsuba_xml, to_mitsuba_xml
from .npz import read_npz, write_npz
from .pbrt import to_pbrt
from .usd import read_usd, to_usd_stage, write_usd

__all__ = [
    "LIGHTS_SUFFIXES",
    "check_lights_output",
    "export_angles_deg",
    "light_rotation",
    "read_gltf",
    "read_lights",
    "read_mitsuba_xml",
    "read_npz",
    "read_usd",
    "to_gltf",
    "to_mitsuba_xml",
    "to_pbrt",
    "to_usd_stage",
    "write_gltf",
    "write_lights",
    "write_npz",
    "write_usd",
]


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
        needs(_FORMATS[suffix][2], path)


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


#: Per suffix: (writer, reader or None, optional package or None). Every format's one code path.
_FORMATS = {
    ".json": (lambda lights, path: lights.to_json(path), None, None),
    ".npz": (write_npz, None, None),
    ".xml": (text_writer(to_mitsuba_xml), read_mitsuba_xml, None),
    ".pbrt": (text_writer(to_pbrt), None, None),
    ".usda": (write_usd, read_usd, USD_PACKAGE),
    ".usdc": (write_usd, read_usd, USD_PACKAGE),
    ".usd": (write_usd, read_usd, USD_PACKAGE),
    ".gltf": (write_gltf, read_gltf, GLTF_PACKAGE),
    ".glb": (write_gltf, read_gltf, GLTF_PACKAGE),
}
#: The suffixes ``sample --out`` writes.
LIGHTS_SUFFIXES = tuple(_FORMATS)
