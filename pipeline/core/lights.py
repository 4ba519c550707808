"""Directional light sets: what every sampler returns and every renderer consumes.

A :class:`LightSet` is N directional lights: unit ``directions`` (N, 3) and RGB ``power``
(N, 3), both float64 torch tensors. Power is Σ radiance × Δω over the light's stratum
(W/m² of irradiance on a surface facing the light), so a stratifying sampler's powers sum
to the map's total power.

Lights file, JSON (``LightSet.to_json`` / ``LightSet.from_json``), schema version 4::

    {"schema": "envstrata.lights", "version": 4,
     "units": {...},                   # the two lines below, in words
     "method": str, "params": {...},   # the sampler and its parameters
     "n": int,
     "directions": [[x, y, z], ...],   # n unit vectors towards the light, world frame, +Y up
     "power": [[r, g, b], ...],        # n finite triples ≥ 0: Σ radiance × solid angle over the
                                       # stratum (irradiance on a surface facing the light:
                                       # W/m² for a map in W/(m²·sr))
     "width": int, "height": int,      # the map sampled
     "map": {"name": str, "pixels_sha256": str},  # which map, if known: its name and the sha256 of
                                       # its shape and float32 pixels (pipeline.core.envmap.content_hash;
                                       # not the file's checksum)
     "labels": {"runs": [label, count, label, count, ...]},  # the strata, if any: the (height,
                                       # width) label map, row-major, run-length encoded;
                                       # stratum k is light k
     "lobes": {"kind": "vmf",          # each light's spread, if any (pipeline.core.lobes):
               "sharpness": [κ or null, ...],     # concentration ≥ 0; null: a delta light
               "amplitude": [[r, g, b] or null, ...],  # peak radiance a: a·exp(κ(d·ω − 1))
                                       # integrates to the light's power (written for other
                                       # tools; checked against power and κ on reading)
               "half_power_angle_deg": [θ, ...]},  # diameter of the cone holding half the power
     "timing_s": {stage: seconds},
     "power_dropped": [r, g, b]}       # scene-aware sampling only: the power of the directions
                                       # the scene cannot receive, left out of every light

Version 1 (files without ``schema``) had no ``units``, ``map`` or ``labels``, version 2 no
``lobes``, version 3 named ``pixels_sha256`` ``sha256``; all are read as well (the old name read
as the new). The ``.npz`` form (:func:`write_npz`) holds the same fields, labels as an array.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from .atomic import write_text_atomic
from .errors import EnvstrataError, first_line


@dataclass
class LightSet:
    """N directional lights sampled from one environment map.

    Attributes:
        directions: (N, 3) float64 unit vectors (towards the light).
        power: (N, 3) float64 RGB power, Σ radiance × Δω of the light's stratum.
        labels: (H, W) int32 strata map (stratum k → light k), None for point samplers.
        method: registry name of the sampler that made it.
        params: the sampler's parameters (JSON-serialisable).
        timing_s: seconds per stage, e.g. {"meanshift": 0.4, "total": 0.9}.
        width, height: size of the map it was sampled from.
        sharpness: (N,) float64 vMF concentration κ ≥ 0 of each light's lobe, ∞ for a delta
            light (:mod:`pipeline.core.lobes`), or None for lights without lobes (point
            samplers, the ground truth, files before schema version 3). The lobe spreads the
            light's power about its direction; directions and power do not depend on it.
        power_dropped: (3,) float64 power of the map's directions the scene cannot receive
            (scene-aware sampling, :func:`pipeline.samplers.sample`'s ``receptance``), else None.
        stats: the sampler's own account of how it made the lights (a small dataclass, e.g.
            tmms's :class:`pipeline.samplers.tmms.StageStats`: each stage's region count and
            seconds), or None. In memory only: lights files do not carry it.
    """

    directions: torch.Tensor
    power: torch.Tensor
    labels: torch.Tensor | None = None
    method: str = ""
    params: dict[str, Any] = field(default_factory=dict)
    timing_s: dict[str, float] = field(default_factory=dict)
    width: int = 0
    height: int = 0
    #: The map sampled, when known: {"name": ..., "pixels_sha256": content hash of its pixels}.
    source: dict[str, str] = field(default_factory=dict)
    sharpness: torch.Tensor | None = None
    power_dropped: torch.Tensor | None = None
    stats: Any = None

    def __post_init__(self):
        self.directions = torch.as_tensor(self.directions, dtype=torch.float64)
        self.power = torch.as_tensor(self.power, dtype=torch.float64, device=self.directions.device)
        if self.directions.dim() != 2 or self.directions.shape[1] != 3:
            raise EnvstrataError(f"light directions must be (N, 3), got {tuple(self.directions.shape)}")
        if self.power.shape != self.directions.shape:
            raise EnvstrataError(
                f"light power must match directions (N, 3): got {tuple(self.power.shape)} vs {tuple(self.directions.shape)}"
            )
        if self.labels is not None and self.labels.dtype != torch.int32:
            self.labels = self.labels.to(torch.int32)
        if self.sharpness is not None:
            self.sharpness = torch.as_tensor(self.sharpness, dtype=torch.float64, device=self.directions.device)
            if tuple(self.sharpness.shape) != (len(self),):
                raise EnvstrataError(f"light sharpness must be ({len(self)},), got {tuple(self.sharpness.shape)}")
            bad = torch.isnan(self.sharpness) | (self.sharpness < 0)
            if bool(bad.any()):
                k = int(bad.nonzero()[0, 0])
                raise EnvstrataError(
                    f"light {k}'s lobe sharpness is {float(self.sharpness[k])}; it must be >= 0 (inf: a delta)"
                )

    def __len__(self) -> int:
        return self.directions.shape[0]

    def __repr__(self) -> str:
        """One line: ``LightSet(300 lights, power=(r, g, b), map=grace, method=tmms, lobes: 287, strata 1024x512)``."""
        parts = [f"{len(self)} lights", "power=(%s)" % ", ".join(f"{v:.4g}" for v in self.total_power().tolist())]
        if self.source.get("name"):
            parts.append(f"map={self.source['name']}")
        parts.append(f"method={self.method or '?'}")
        if self.sharpness is not None:
            parts.append(f"lobes: {int(torch.isfinite(self.sharpness).sum())}")
        if self.labels is not None:
            parts.append(f"strata {self.labels.shape[1]}x{self.labels.shape[0]}")
        if self.power_dropped is not None:
            parts.append("power_dropped=(%s)" % ", ".join(f"{v:.4g}" for v in self.power_dropped.tolist()))
        return f"LightSet({', '.join(parts)})"

    @property
    def n(self) -> int:
        return len(self)

    def total_power(self) -> torch.Tensor:
        """Σ power over lights, (3,) float64."""
        return self.power.sum(dim=0)

    def as_lobes(self) -> "LightSet":
        """These lights with lobes: themselves, or (lights without lobes) as many delta lobes (κ = ∞)."""
        if self.sharpness is not None:
            return self
        deltas = torch.full((len(self),), math.inf, dtype=torch.float64, device=self.directions.device)
        return dataclasses.replace(self, sharpness=deltas)

    def lobe_amplitude(self) -> torch.Tensor:
        """(N, 3) peak radiance of each lobe: its integral over the sphere is the light's power."""
        from .lobes import amplitude

        if self.sharpness is None:
            raise EnvstrataError("these lights have no lobes")
        return amplitude(self.power, self.sharpness)

    def to(self, device) -> "LightSet":
        labels = None if self.labels is None else self.labels.to(device)
        sharpness = None if self.sharpness is None else self.sharpness.to(device)
        return LightSet(
            self.directions.to(device),
            self.power.to(device),
            labels,
            self.method,
            dict(self.params),
            dict(self.timing_s),
            self.width,
            self.height,
            dict(self.source),
            sharpness,
            None if self.power_dropped is None else self.power_dropped.to(device),
            self.stats,
        )

    # ------------------------------------------------------------------ JSON

    def to_dict(self) -> dict[str, Any]:
        """The lights as the JSON schema above (version :data:`SCHEMA_VERSION`)."""
        data = {
            "schema": SCHEMA,
            "version": SCHEMA_VERSION,
            "units": UNITS,
            "method": self.method,
            "params": self.params,
            "n": len(self),
            "directions": self.directions.cpu().tolist(),
            "power": self.power.cpu().tolist(),
            "width": int(self.width),
            "height": int(self.height),
        }
        if self.source:
            data["map"] = dict(self.source)
        if self.labels is not None:
            values, counts = torch.unique_consecutive(self.labels.cpu().reshape(-1), return_counts=True)
            data["labels"] = {"runs": torch.stack([values.long(), counts]).T.reshape(-1).tolist()}
        if self.sharpness is not None:
            data["lobes"] = _lobes_entry(self)
        data["timing_s"] = self.timing_s
        if self.power_dropped is not None:
            data["power_dropped"] = self.power_dropped.cpu().tolist()
        return data

    def to_json(self, path: str | os.PathLike) -> None:
        """Write the JSON schema above atomically (temp file + rename)."""
        write_text_atomic(path, json.dumps(self.to_dict(), indent=1))

    @classmethod
    def from_dict(cls, data: Any, source: str = "lights") -> "LightSet":
        """Validate a parsed JSON object against the schema and build a LightSet."""
        if not isinstance(data, dict):
            raise EnvstrataError(f"{source}: expected a JSON object, got {type(data).__name__}")
        if "schema" in data or "version" in data:
            if data.get("schema") != SCHEMA:
                raise EnvstrataError(f"{source}: not an envstrata lights file (schema {_short(data.get('schema'))})")
            version = data.get("version")
            if version not in range(1, SCHEMA_VERSION + 1) or isinstance(version, bool):
                raise EnvstrataError(
                    f"{source}: lights schema version {_short(version)}; this envstrata reads "
                    f"versions 1 to {SCHEMA_VERSION} (a newer envstrata wrote it?)"
                )
        missing = [k for k in ("directions", "power") if k not in data]
        if missing:
            raise EnvstrataError(f"{source}: missing key(s) {', '.join(missing)}")
        dirs = _triples(data["directions"], source, "directions")
        power = _triples(data["power"], source, "power")
        if len(dirs) != len(power):
            raise EnvstrataError(f"{source}: {len(dirs)} directions but {len(power)} power entries")
        if not dirs:
            raise EnvstrataError(f"{source}: holds no lights")
        if "n" in data and _count(data["n"], source, "n") != len(dirs):
            raise EnvstrataError(f"{source}: n = {data['n']} but {len(dirs)} lights are listed")
        for i, d in enumerate(dirs):
            norm = math.sqrt(sum(c * c for c in d))
            if abs(norm - 1.0) > 1e-6:
                raise EnvstrataError(f"{source}: direction {i} is not a unit vector (length {norm:.6g})")
        for i, p in enumerate(power):
            if min(p) < 0:
                raise EnvstrataError(f"{source}: power {i} is negative ({p})")
        params = data.get("params", {})
        timing = data.get("timing_s", {})
        mapped = data.get("map", {})
        if not all(isinstance(v, dict) for v in (params, timing, mapped)):
            raise EnvstrataError(f"{source}: 'params', 'timing_s' and 'map' must be JSON objects")
        if "sha256" in mapped and "pixels_sha256" not in mapped:  # versions 1 to 3: the same hash, renamed in 4
            mapped = {("pixels_sha256" if k == "sha256" else k): v for k, v in mapped.items()}
        width, height = (_count(data.get(key, 0) or 0, source, key) for key in ("width", "height"))
        labels = _labels(data["labels"], source, width, height, len(dirs)) if data.get("labels") is not None else None
        sharpness = _sharpness(data["lobes"], source, power) if data.get("lobes") is not None else None
        return cls(
            torch.tensor(dirs, dtype=torch.float64).reshape(-1, 3),
            torch.tensor(power, dtype=torch.float64).reshape(-1, 3),
            labels,
            method=str(data.get("method", "")),
            params=params,
            timing_s=timing,
            width=width,
            height=height,
            source={str(k): str(v) for k, v in mapped.items()},
            sharpness=sharpness,
            power_dropped=_dropped(data.get("power_dropped"), source),
        )

    @classmethod
    def from_json(cls, path: str | os.PathLike) -> "LightSet":
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise EnvstrataError(f"{path}: no such lights file") from None
        except UnicodeDecodeError as exc:
            raise EnvstrataError(f"{path}: not a JSON lights file (not UTF-8 text: byte {exc.start})") from None
        except OSError as exc:
            raise EnvstrataError(f"{path}: cannot read lights file ({exc.strerror})") from None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise EnvstrataError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
        except RecursionError:
            raise EnvstrataError(f"{path}: JSON nested too deeply to be a lights file") from None
        except ValueError as exc:  # e.g. an integer of more digits than Python converts
            raise EnvstrataError(f"{path}: not a usable JSON lights file ({first_line(exc)})") from None
        return cls.from_dict(data, source=str(path))


#: The ``schema`` and ``version`` a lights file carries (see the module docstring).
SCHEMA = "envstrata.lights"
SCHEMA_VERSION = 4
UNITS = {
    "directions": "unit vectors from the scene towards each light, world frame, +Y up (Mitsuba 3's envmap frame)",
    "power": "RGB, sum of radiance x solid angle over the light's stratum: the irradiance the light gives a "
    "surface facing it (W/m^2 for a map in W/(m^2 sr))",
    "labels": "row-major (height, width) strata map, run-length encoded as label, count pairs; stratum k is light k",
    "lobes": "von Mises-Fisher lobe per light: radiance amplitude*exp(sharpness*(direction . w - 1)) integrates "
    "over the sphere to the light's power; sharpness null is a delta light",
}


def _lobes_entry(lights: "LightSet") -> dict[str, Any]:
    """The ``lobes`` object of a lights file (infinite sharpness, a delta, written as null)."""
    from .lobes import half_power_angle

    kappa = lights.sharpness.cpu()
    amp = lights.lobe_amplitude().cpu()
    finite = torch.isfinite(kappa).tolist()
    return {
        "kind": "vmf",
        "sharpness": [k if f else None for k, f in zip(kappa.tolist(), finite)],
        "amplitude": [a if f else None for a, f in zip(amp.tolist(), finite)],
        "half_power_angle_deg": half_power_angle(kappa).tolist(),
    }


def _sharpness(value: Any, source: str, power: list[list[float]]) -> torch.Tensor:
    """Check a file's ``lobes`` object and return its (n,) sharpness (null -> inf)."""
    from .lobes import amplitude

    n = len(power)
    if not isinstance(value, dict) or value.get("kind", "vmf") != "vmf":
        raise EnvstrataError(f'{source}: \'lobes\' must be {{"kind": "vmf", "sharpness": [...]}}')
    raw = value.get("sharpness")
    if not isinstance(raw, list) or len(raw) != n:
        raise EnvstrataError(f"{source}: 'lobes' must hold one sharpness per light ({n})")
    kappa = []
    for i, k in enumerate(raw):
        if k is None:
            kappa.append(math.inf)
        elif isinstance(k, bool) or not isinstance(k, (int, float)) or not (math.isfinite(k) and k >= 0):
            raise EnvstrataError(
                f"{source}: lobe {i} has sharpness {_short(k)}; it must be a finite number >= 0 or null"
            )
        else:
            kappa.append(float(k))
    kappa_t = torch.tensor(kappa, dtype=torch.float64)
    if value.get("amplitude") is not None:
        amp = value["amplitude"]
        if not isinstance(amp, list) or len(amp) != n:
            raise EnvstrataError(f"{source}: 'lobes' must hold one amplitude per light ({n})")
        expected = amplitude(torch.tensor(power, dtype=torch.float64).reshape(-1, 3), kappa_t)
        for i, a in enumerate(amp):
            if a is None:
                if math.isfinite(kappa[i]):
                    raise EnvstrataError(f"{source}: lobe {i} has no amplitude but a finite sharpness")
                continue
            if not isinstance(a, list) or len(a) != 3 or not all(isinstance(c, (int, float)) for c in a):
                raise EnvstrataError(f"{source}: lobe {i}'s amplitude must be 3 numbers, got {_short(a)}")
            if not torch.allclose(torch.tensor(a, dtype=torch.float64), expected[i], rtol=1e-6, atol=0.0):
                raise EnvstrataError(
                    f"{source}: lobe {i}'s amplitude {_short(a)} does not integrate to its power (damaged file?)"
                )
    return kappa_t


def _dropped(value: Any, source: str) -> torch.Tensor | None:
    """The optional ``power_dropped`` triple (finite, ≥ 0) as (3,) float64."""
    if value is None:
        return None
    triple = _triples([value], source, "power_dropped")[0]
    if min(triple) < 0:
        raise EnvstrataError(f"{source}: power_dropped is negative ({triple})")
    return torch.tensor(triple, dtype=torch.float64)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _count(value: Any, source: str, key: str) -> int:
    """A non-negative integer field of a lights file, below 2^31."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 2**31:
        raise EnvstrataError(f"{source}: '{key}' must be a whole number from 0 to 2^31 - 1, got {_short(value)}")
    return value


def _labels(value: Any, source: str, width: int, height: int, n: int) -> torch.Tensor:
    """Decode ``{"runs": [label, count, ...]}`` into an (height, width) int32 strata map."""
    runs = value.get("runs") if isinstance(value, dict) else None
    if not isinstance(runs, list) or len(runs) % 2 or not all(type(v) is int for v in runs):
        raise EnvstrataError(f"{source}: 'labels' must be {{\"runs\": [label, count, ...]}} with whole numbers")
    values, counts = runs[0::2], runs[1::2]
    if any(not 0 <= v < n for v in values) or any(c < 1 for c in counts):
        raise EnvstrataError(f"{source}: 'labels' holds a label outside 0..{n - 1} or a run shorter than 1")
    if sum(counts) != width * height or width * height == 0:
        raise EnvstrataError(
            f"{source}: 'labels' covers {sum(counts)} pixels, the {width}x{height} map has {width * height}"
        )
    flat = torch.repeat_interleave(torch.tensor(values, dtype=torch.int32), torch.tensor(counts, dtype=torch.int64))
    return flat.reshape(height, width)


def _triples(value: Any, source: str, key: str) -> list[list[float]]:
    """Check that ``value`` is a list of finite numeric triples."""
    if not isinstance(value, list):
        raise EnvstrataError(f"{source}: '{key}' must be a list of [x, y, z] triples")
    out = []
    for i, item in enumerate(value):
        if not isinstance(item, list) or len(item) != 3:
            raise EnvstrataError(f"{source}: '{key}'[{i}] must be a list of 3 numbers, got {_short(item)}")
        if not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in item):
            raise EnvstrataError(f"{source}: '{key}'[{i}] holds a non-number: {_short(item)}")
        try:
            triple = [float(c) for c in item]
        except OverflowError:
            triple = [math.inf]
        if not all(math.isfinite(c) for c in triple):
            raise EnvstrataError(f"{source}: '{key}'[{i}] is not finite: {_short(item)}")
        out.append(triple)
    return out


# The placement step and the file formats live in their own modules; importing them here keeps
# ``pipeline.core.lights`` the one place to import light sets and their helpers from.
from .light_files import read_lights, read_npz, to_mitsuba_xml, to_pbrt, write_lights, write_npz  # noqa: E402
from .light_placement import FALLBACKS, lights_from_labels, pixel_lights, stratum_power  # noqa: E402

__all__ = [
    "FALLBACKS",
    "SCHEMA",
    "SCHEMA_VERSION",
    "UNITS",
    "LightSet",
    "lights_from_labels",
    "pixel_lights",
    "read_lights",
    "read_npz",
    "stratum_power",
    "to_mitsuba_xml",
    "to_pbrt",
    "write_lights",
    "write_npz",
]
