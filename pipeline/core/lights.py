"""Directional light sets: what every sampler returns and every renderer consumes.

A :class:`LightSet` is N directional lights: unit ``directions`` (N, 3) and RGB ``power``
(N, 3), both float64 torch tensors. Power is Σ radiance × Δω over the light's stratum
(W/m² of irradiance on a surface facing the light), so a stratifying sampler's powers sum
to the map's total power.

Lights file, JSON (``LightSet.to_json`` / ``LightSet.from_json``), schema version 2::

    {"schema": "envstrata.lights", "version": 2,
     "units": {...},                   # the two lines below, in words
     "method": str, "params": {...},   # the sampler and its parameters
     "n": int,
     "directions": [[x, y, z], ...],   # n unit vectors towards the light, world frame, +Y up
     "power": [[r, g, b], ...],        # n finite triples ≥ 0: Σ radiance × solid angle over the
                                       # stratum (irradiance on a surface facing the light:
                                       # W/m² for a map in W/(m²·sr))
     "width": int, "height": int,      # the map sampled
     "map": {"name": str, "sha256": str},   # which map (pipeline.core.envmap.content_hash), if known
     "labels": {"runs": [label, count, label, count, ...]},  # the strata, if any: the (height,
                                       # width) label map, row-major, run-length encoded;
                                       # stratum k is light k
     "timing_s": {stage: seconds},
     "power_dropped": [r, g, b]}       # scene-aware sampling only: the power of the directions
                                       # the scene cannot receive, left out of every light

Version 1 (files without ``schema``) had no ``units``, ``map`` or ``labels`` and is read as
well. The ``.npz`` form (:func:`write_npz`) holds the same fields, labels as an array.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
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
        power_dropped: (3,) float64 power of the map's directions the scene cannot receive
            (scene-aware sampling, :func:`pipeline.samplers.sample`'s ``receptance``), else None.
    """

    directions: torch.Tensor
    power: torch.Tensor
    labels: torch.Tensor | None = None
    method: str = ""
    params: dict[str, Any] = field(default_factory=dict)
    timing_s: dict[str, float] = field(default_factory=dict)
    width: int = 0
    height: int = 0
    #: The map sampled, when known: {"name": ..., "sha256": content hash}.
    source: dict[str, str] = field(default_factory=dict)
    power_dropped: torch.Tensor | None = None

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

    def __len__(self) -> int:
        return self.directions.shape[0]

    @property
    def n(self) -> int:
        return len(self)

    def total_power(self) -> torch.Tensor:
        """Σ power over lights, (3,) float64."""
        return self.power.sum(dim=0)

    def to(self, device) -> "LightSet":
        labels = None if self.labels is None else self.labels.to(device)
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
            None if self.power_dropped is None else self.power_dropped.to(device),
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
        width, height = (_count(data.get(key, 0) or 0, source, key) for key in ("width", "height"))
        labels = _labels(data["labels"], source, width, height, len(dirs)) if data.get("labels") is not None else None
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
SCHEMA_VERSION = 2
UNITS = {
    "directions": "unit vectors from the scene towards each light, world frame, +Y up (Mitsuba 3's envmap frame)",
    "power": "RGB, sum of radiance x solid angle over the light's stratum: the irradiance the light gives a "
    "surface facing it (W/m^2 for a map in W/(m^2 sr))",
    "labels": "row-major (height, width) strata map, run-length encoded as label, count pairs; stratum k is light k",
}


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


def pixel_lights(radiance: torch.Tensor, method: str = "ground_truth") -> LightSet:
    """Every pixel of a (3, H, W) map as its own directional light (the paper's ground truth).

    Directions are the pixel centres, power is radiance × exact solid angle (float64).
    Pixels with zero power are kept so that ``labels`` maps pixel (i, j) to light i·W + j.
    """
    from .envmap import directions, row_solid_angles

    _, h, w = radiance.shape
    dirs = directions(h, w, device=radiance.device, dtype=torch.float64).reshape(-1, 3)
    power = (radiance.double() * row_solid_angles(h, w, device=radiance.device)[:, None]).reshape(3, -1).T
    labels = torch.arange(h * w, device=radiance.device, dtype=torch.int32).reshape(h, w)
    return LightSet(dirs, power.contiguous(), labels, method=method, width=w, height=h)


def stratum_power(radiance: torch.Tensor, labels: torch.Tensor, n: int) -> torch.Tensor:
    """RGB power (n, 3) float64 of every stratum: Σ radiance × Δω over its pixels.

    Args:
        radiance: (3, H, W) linear RGB radiance.
        labels: (H, W) (or flat (H·W,)) integer stratum index in [0, n) of every pixel.
    """
    from .envmap import row_solid_angles

    _, h, w = radiance.shape
    weighted = (radiance.double() * row_solid_angles(h, w, device=radiance.device)[:, None]).reshape(3, -1)
    idx = labels.reshape(-1).to(device=radiance.device, dtype=torch.int64)
    return torch.zeros(n, 3, dtype=torch.float64, device=radiance.device).index_add_(0, idx, weighted.T)


#: Where ``placement="energy"`` puts a stratum whose energy centroid is undefined (it is black,
#: or its luminance-weighted mean direction vanishes): see :func:`lights_from_labels`.
FALLBACKS = ("centre", "area")

#: A mean direction shorter than this fraction of its total weight is "no direction".
_DEGENERATE = 1e-9


def lights_from_labels(
    radiance: torch.Tensor,
    labels: torch.Tensor,
    method: str = "",
    placement: str = "centre",
    *,
    fallback: str = "centre",
    count: int | None = None,
    empty: torch.Tensor | None = None,
    directions: torch.Tensor | None = None,
    params: dict | None = None,
) -> LightSet:
    """One directional light per stratum of a (3, H, W) map: the one label map → lights step.

    Power: Σ radiance × Δω over the stratum, accumulated in float64 (so the lights sum to
    the map's total power). Direction, with ``placement="centre"`` (the paper's "a
    directional light source located at the center"): the stratum's solid-angle-weighted
    mean direction, normalised; when that direction falls in a pixel of another stratum (a
    non-convex stratum), the stratum's pixel centre closest to it instead. A stratum
    whose mean vanishes (e.g. the whole sphere) uses its luminance-weighted mean
    direction instead, and +Y if that vanishes too. With ``placement="energy"``: the
    luminance × Δω weighted mean direction (where the stratum's light comes from, inside
    the stratum or not). Every mean is of unit vectors, so a stratum astride the seam or
    around a pole gets its true centre.

    Args:
        radiance: (3, H, W) linear RGB radiance.
        labels: (H, W) stratum index of every pixel, in [0, count).
        method: registry name recorded on the lights.
        placement: "centre" or "energy" (above); not used when ``directions`` is given.
        fallback: for ``placement="energy"``, a stratum without an energy centroid takes
            "centre": its ``placement="centre"`` direction; "area": its solid-angle
            centroid, else (a stratum wrapping the sphere) its first pixel's centre, else
            (a stratum without pixels) its row of ``empty``.
        count: number of strata, max label + 1 when None.
        empty: (count, 3) directions of strata that hold no pixel (``fallback="area"``);
            without it such a stratum is an error.
        directions: (count, 3) the lights' directions chosen by the caller (e.g. a
            stratum's k-centre pixel); only the power is computed then.
        params: the sampler's parameters, recorded on the lights.

    Returns:
        A :class:`LightSet` whose light k is stratum k, ``labels`` the (H, W) int32 map.
    """
    if placement not in ("centre", "energy"):
        raise EnvstrataError(f"light placement must be 'centre' or 'energy', got {placement!r}")
    if fallback not in FALLBACKS:
        raise EnvstrataError(f"light fallback must be one of {', '.join(FALLBACKS)}, got {fallback!r}")
    from .envmap import directions as pixel_directions
    from .envmap import luminance, row_solid_angles

    _, h, w = radiance.shape
    device = radiance.device
    flat = labels.to(device=device, dtype=torch.int64).reshape(-1)
    n = int(flat.max()) + 1 if count is None else count
    power = stratum_power(radiance, flat, n)
    if directions is None:
        omega = row_solid_angles(h, w, device=device)[:, None].expand(h, w).reshape(-1)
        dirs = pixel_directions(h, w, device=device, dtype=torch.float64).reshape(-1, 3)
        if placement == "centre":
            directions = _geometric_centres(radiance, flat, dirs, omega, n)
        else:
            lum = luminance(radiance.double()).reshape(-1) * omega
            weighted = torch.zeros((n, 3), dtype=torch.float64, device=device).index_add_(0, flat, dirs * lum[:, None])
            total = torch.zeros(n, dtype=torch.float64, device=device).index_add_(0, flat, lum)
            length = weighted.norm(dim=1, keepdim=True)
            usable = (length[:, 0] > _DEGENERATE * total) & (total > 0)
            directions = weighted / length.clamp_min(1e-300)
            if not usable.all():  # black strata (or a vanishing mean) fall back
                other = (
                    _geometric_centres(radiance, flat, dirs, omega, n)
                    if fallback == "centre"
                    else _area_centroids(flat, dirs, omega, n, empty)
                )
                directions = torch.where(usable[:, None], directions, other)
    return LightSet(
        directions.to(torch.float64),
        power,
        labels.to(torch.int32).reshape(h, w),
        method=method,
        params=dict(params or {}),
        width=w,
        height=h,
    )


def _area_centroids(
    flat: torch.Tensor, dirs: torch.Tensor, omega: torch.Tensor, n: int, empty: torch.Tensor | None
) -> torch.Tensor:
    """(n, 3) ``fallback="area"`` directions of the strata ``flat`` (H·W,): the solid-angle
    centroid, else the first pixel's centre, else ``empty`` (strata without pixels)."""
    pixels = flat.shape[0]
    device = flat.device
    mean = torch.zeros((n, 3), dtype=torch.float64, device=device).index_add_(0, flat, dirs * omega[:, None])
    area = torch.zeros(n, dtype=torch.float64, device=device).index_add_(0, flat, omega)
    length = mean.norm(dim=1, keepdim=True)
    usable = (length[:, 0] > _DEGENERATE * area) & (length[:, 0] > 0)
    first = torch.full((n,), pixels, dtype=torch.int64, device=device)
    first.scatter_reduce_(0, flat, torch.arange(pixels, device=device), reduce="amin")
    hollow = first == pixels
    if bool(hollow.any()) and empty is None:
        raise EnvstrataError(f"{int(hollow.sum())} of {n} regions hold no pixel and no fallback direction was given")
    by_pixel = dirs[first.clamp_max(pixels - 1)]
    if empty is not None:
        by_pixel = torch.where(hollow[:, None], empty.to(device, torch.float64), by_pixel)
    return torch.where(usable[:, None], mean / length.clamp_min(1e-300), by_pixel)


def _geometric_centres(
    radiance: torch.Tensor, flat: torch.Tensor, dirs: torch.Tensor, omega: torch.Tensor, n: int
) -> torch.Tensor:
    """(n, 3) placement="centre" directions of the strata ``flat`` (H·W,) of a (3, H, W) map."""
    from .envmap import directions_to_pixels, luminance

    _, h, w = radiance.shape
    device = radiance.device
    mean = torch.zeros((n, 3), dtype=torch.float64, device=device).index_add_(0, flat, dirs * omega[:, None])
    norm = mean.norm(dim=1, keepdim=True)
    degenerate = norm[:, 0] < 1e-9
    if degenerate.any():
        lum = luminance(radiance.double()).reshape(-1) * omega
        by_lum = torch.zeros((n, 3), dtype=torch.float64, device=device).index_add_(0, flat, dirs * lum[:, None])
        mean = torch.where(degenerate[:, None], by_lum, mean)
        norm = mean.norm(dim=1, keepdim=True)
        up = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64, device=device).expand(n, 3)
        mean = torch.where(norm < 1e-300, up, mean)
        norm = mean.norm(dim=1, keepdim=True)
    centre = mean / norm
    row, col = directions_to_pixels(centre, h, w)
    outside = flat[row * w + col] != torch.arange(n, device=device)
    if outside.any():
        # closest pixel of the stratum to its mean: max over its pixels of d · centre
        score = (dirs * centre[flat]).sum(dim=1)
        best = torch.full((n,), -2.0, dtype=torch.float64, device=device).scatter_reduce(0, flat, score, "amax")
        hit = torch.nonzero(score == best[flat])[:, 0]
        pick = torch.full((n,), h * w, dtype=torch.int64, device=device).scatter_reduce(0, flat[hit], hit, "amin")
        centre = torch.where(outside[:, None], dirs[pick.clamp_max(h * w - 1)], centre)
    return centre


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
    except FileNotFoundError:
        raise EnvstrataError(f"{path}: no such lights file") from None
    except (OSError, ValueError, KeyError, RecursionError, zipfile.BadZipFile) as exc:
        raise EnvstrataError(f"{path}: not a readable lights .npz ({first_line(exc)})") from None
    lights = LightSet.from_dict(payload, source=str(path))
    if labels is not None:
        if tuple(labels.shape) != (lights.height, lights.width) or labels.min() < 0 or labels.max() >= len(lights):
            raise EnvstrataError(f"{path}: 'labels' is not a {lights.width}x{lights.height} map of light indices")
        lights.labels = labels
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
    for d, p in zip(lights.directions.cpu().tolist(), lights.power.cpu().tolist()):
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
    for d, p in zip(lights.directions.cpu().tolist(), lights.power.cpu().tolist()):
        lines.append(
            'LightSource "distant" "point3 from" [ %r %r %r ] "point3 to" [ 0 0 0 ] "rgb L" [ %r %r %r ]'
            % (d[0], d[1], d[2], p[0], p[1], p[2])
        )
    return "\n".join(lines) + "\n"
