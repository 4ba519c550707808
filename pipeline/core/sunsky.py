"""Physically based day skies: Mitsuba 3's Hosek–Wilkie sun and sky, one map per time step.

This module makes a frame's map; the spec and the day's frames are :mod:`pipeline.core.sky_day`, the
sun's position :mod:`pipeline.core.solar`, the emitter :mod:`pipeline.core.mitsuba_sky`; their names are
also reachable from here (``sunsky.parse_spec``, ``sunsky.frames``, ...).

A spec ``sunsky:LAT,LON,DATE[,STEP_MINUTES[,TURBIDITY]][:OPTION]...`` names a place, a day and
a step; its frames run from sunrise to sunset, one every STEP minutes of local time (default
10, on the clock: 06:10, 06:20, …), each an equirectangular map of Mitsuba's ``sunsky``
emitter (the Hosek–Wilkie sky [2012] with its solar disc [2013]) with the sun where it stands
then. Options: a bare integer is the map height (default 512: 1024×512), ``albedo=A`` the
ground albedo in [0, 1] (default 0.3), ``tz=HOURS`` the local time's offset from UTC
(default: the nominal zone of the longitude, round(LON/15) hours; a country's legal time,
summer time included, may differ: give it as ``tz=2`` for central Europe in summer).
Example: ``sunsky:48.14,11.58,2026-06-21,10:256:tz=2``.

Geometry. Maps follow the project's convention (:mod:`pipeline.core.envmap`: row 0 the zenith,
+Y up), and the compass is laid on it so that φ *is* the compass azimuth: north at φ = 0
(−Z), east at φ = 90° (+X), south at φ = 180° (+Z), west at φ = 270° (−X) — a right-handed
frame, the sky as seen from inside. Mitsuba's sunsky is +Z up; the emitter gets a
``to_world`` that takes its +Z to our +Y, and the sun direction in our frame.

The sun's position is computed in :mod:`pipeline.core.solar` (NOAA's solar-position formulas,
geometric: no refraction, as the sky model has none); sunrise and sunset, in
:mod:`pipeline.core.sky_day`, are the times the centre of the sun crosses the horizon. Radiance is Mitsuba's, in its units (RGB variant: its spectral
radiance folded into linear sRGB), evaluated

- for the sky, at every pixel centre, and as the mean of 8×8 equal-area sub-samples in the
  pixels within 10° (or 3 pixels) of the sun, where the aureole is steep;
- for the sun, on a fixed quadrature of the solar disc in the sun's own frame (8 rings of
  equal solid angle × 256 azimuths, midpoints), each sample's power (radiance × its solid
  angle, in float64) added to the pixel that holds it. The disc's power therefore does not
  depend on where the pixel boundaries fall: it is continuous in time as the sun moves, and
  it lands in the one to four pixels the disc overlaps. The outer ring's midpoints stay a
  sixteenth of a ring (11 float32 ulps of cos γ) inside the rim, clear of the rounding of
  Mitsuba's float32 rim test. (Mitsuba 3.9's RGB sun is uniform over its disc, so the
  quadrature is exact; Mitsuba's own cone sampling reads 0.2 % lower, the float32 rounding
  of 1 − cos of the 0.27° half-aperture in its pdf.)

Near the horizon the model's RGB sun has a slightly negative blue channel (Mitsuba's
documentation warns of it); negative channels are set to 0 (:attr:`SkyMap.clamped` counts
them). Below the horizon the model gives no radiance, and neither do the maps.

Mitsuba is an optional dependency (``pip install 'envstrata[sky]'``) and is imported in
:mod:`pipeline.core.mitsuba_sky` only, inside the functions that need it. The fastest working
variant is used: ``llvm_ad_rgb`` where Dr.Jit finds an LLVM it can use (16 or newer; Debian:
``apt-get install libllvm19``), else ``scalar_rgb`` (a Python loop, much slower; the README gives
both times); ``ENVSTRATA_SUNSKY_VARIANT`` picks one. A frame is bit-identical from run to run for
one variant; the variants agree to float32 rounding.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
import torch

from .envmap import EnvMapBatch, directions, directions_to_pixels, row_solid_angles
from .errors import EnvstrataError
from .mitsuba_sky import (
    MITSUBA_MISSING,
    SUN_APERTURE_DEG,
    TO_WORLD,
    VARIANT_ENV,
    VARIANTS,
    Evaluator,
    evaluator,
    require_mitsuba,
    variant,
)
from .sky_day import (
    DEFAULT_ALBEDO,
    DEFAULT_HEIGHT,
    DEFAULT_STEP_MINUTES,
    DEFAULT_TURBIDITY,
    MAX_HEIGHT,
    PREFIX,
    SPEC_HELP,
    TURBIDITY_RANGE,
    Daylight,
    SkyFrame,
    SkySpec,
    daylight,
    describe_day,
    frame_name,
    frames,
    is_spec,
    parse_spec,
    with_height,
)
from .solar import julian_day, solar_position, sun_direction

__all__ = [
    "DEFAULT_ALBEDO",
    "DEFAULT_HEIGHT",
    "DEFAULT_STEP_MINUTES",
    "DEFAULT_TURBIDITY",
    "Daylight",
    "Evaluator",
    "MAX_HEIGHT",
    "MITSUBA_MISSING",
    "PREFIX",
    "SKY_NEAR_DEGREES",
    "SKY_NEAR_PIXELS",
    "SKY_SUBSAMPLES",
    "SPEC_HELP",
    "SUN_APERTURE_DEG",
    "SUN_AZIMUTHS",
    "SUN_RINGS",
    "SkyFrame",
    "SkyMap",
    "SkySpec",
    "TO_WORLD",
    "TURBIDITY_RANGE",
    "VARIANTS",
    "VARIANT_ENV",
    "daylight",
    "describe_day",
    "evaluator",
    "frame_attributes",
    "frame_name",
    "frames",
    "is_spec",
    "julian_day",
    "parse_spec",
    "render",
    "render_frame",
    "require_mitsuba",
    "sky_map",
    "solar_position",
    "sun_direction",
    "sun_quadrature",
    "variant",
    "with_height",
]

#: The sun-disc quadrature: rings of equal solid angle × azimuths per ring.
SUN_RINGS = 8
SUN_AZIMUTHS = 256
#: Sky pixels whose centre lies within this angle of the sun (or SKY_NEAR_PIXELS pixel
#: heights, whichever is larger) are integrated with SKY_SUBSAMPLES² sub-samples.
SKY_NEAR_DEGREES = 10.0
SKY_NEAR_PIXELS = 3
SKY_SUBSAMPLES = 8


# --------------------------------------------------------------------------- one map


@dataclass
class SkyMap:
    """A frame's map, (3, H, 2H) float32, with what went into it."""

    radiance: torch.Tensor
    sun_power: np.ndarray  # (3,) the disc's quadrature: Σ radiance × dω, before clamping
    clamped: int = 0  # channels of pixels set from negative to 0
    model: str = ""
    info: dict = field(default_factory=dict)


@functools.lru_cache(maxsize=4)
def _grid(height: int):
    """Pixel-centre directions (H·W, 3) float64, row solid angles (H,), the row edges' cosines."""
    width = 2 * height
    d = directions(height, width, dtype=torch.float64).numpy().reshape(-1, 3)
    d.setflags(write=False)
    cos_edges = np.cos(np.arange(height + 1) * (math.pi / height))
    return d, row_solid_angles(height, width).numpy(), cos_edges


def _pixel_of(d: np.ndarray, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column (int) of the pixel holding each direction (N, 3)."""
    row, col = directions_to_pixels(torch.from_numpy(np.ascontiguousarray(d, dtype=np.float64)), height, 2 * height)
    return row.numpy(), col.numpy()


def _sun_frame(sun: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing ``sun`` to an orthonormal frame (horizontal first)."""
    e1 = np.cross(np.array([0.0, 1.0, 0.0]), sun)
    if np.linalg.norm(e1) < 1e-9:  # the sun at the zenith
        e1 = np.array([1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(sun, e1)


def sun_quadrature(sun, rings: int = SUN_RINGS, azimuths: int = SUN_AZIMUTHS) -> tuple[np.ndarray, float]:
    """Directions (rings·azimuths, 3) and the common solid angle of each sample of the solar disc
    around ``sun``: rings of equal solid angle, each sample at its cell's midpoint."""
    sun = np.asarray(sun, dtype=np.float64)
    sun = sun / np.linalg.norm(sun)
    half = math.radians(SUN_APERTURE_DEG / 2.0)
    u_max = 1.0 - math.cos(half)  # 1 − cos γ: uniform in solid angle
    u = (np.arange(rings) + 0.5) / rings * u_max
    gamma = np.arccos(1.0 - u)
    psi = 2.0 * math.pi * (np.arange(azimuths)[None, :] + 0.5 + 0.5 * (np.arange(rings)[:, None] % 2)) / azimuths
    e1, e2 = _sun_frame(sun)
    sg, cg = np.sin(gamma)[:, None, None], np.cos(gamma)[:, None, None]
    d = cg * sun + sg * (np.cos(psi)[..., None] * e1 + np.sin(psi)[..., None] * e2)
    return d.reshape(-1, 3), 2.0 * math.pi * u_max / (rings * azimuths)


def _subsamples(rows: np.ndarray, cols: np.ndarray, height: int, n: int) -> np.ndarray:
    """n×n equal-area sub-sample directions (P, n², 3) of pixels (rows, cols): uniform in cos θ
    and φ within each pixel, so their mean radiance × Δω is the pixel's integral."""
    width = 2 * height
    _, _, cos_edges = _grid(height)
    f = (np.arange(n) + 0.5) / n
    cos_t = cos_edges[rows][:, None] + (cos_edges[rows + 1] - cos_edges[rows])[:, None] * f[None]  # (P, n)
    phi = (cols[:, None] + f[None]) * (2.0 * math.pi / width)  # (P, n)
    cos_t = np.repeat(cos_t, n, axis=1)  # (P, n²): cos θ slow, φ fast
    phi = np.tile(phi, (1, n))
    sin_t = np.sqrt(np.clip(1.0 - cos_t * cos_t, 0.0, None))
    return np.stack([sin_t * np.sin(phi), cos_t, -sin_t * np.cos(phi)], axis=-1)


def sky_map(
    sun,
    height: int,
    turbidity: float = DEFAULT_TURBIDITY,
    albedo: float = DEFAULT_ALBEDO,
    model: Evaluator | None = None,
) -> SkyMap:
    """The (3, H, 2H) map of Mitsuba's sunsky with the sun towards ``sun`` (a unit direction of
    the maps' frame): the sky at pixel centres (sub-sampled near the sun), the solar disc
    integrated into the pixels it covers (see the module docstring)."""
    if isinstance(height, bool) or not isinstance(height, int) or not 1 <= height <= MAX_HEIGHT:
        raise EnvstrataError(f"sunsky: the map height must be an integer in 1..{MAX_HEIGHT}, got {height!r}")
    model = model or evaluator(float(turbidity), float(albedo))
    sun = np.asarray(sun, dtype=np.float64)
    sun = sun / np.linalg.norm(sun)
    width = 2 * height
    centres, omega, _ = _grid(height)
    image = model.radiance("sky", centres, sun).reshape(height, width, 3)
    # The aureole: sub-sample the pixels near the sun.
    near = max(math.radians(SKY_NEAR_DEGREES), SKY_NEAR_PIXELS * math.pi / height)
    rows, cols = np.divmod(np.flatnonzero(centres @ sun >= math.cos(near)), width)
    if rows.size:
        n = SKY_SUBSAMPLES
        sub = _subsamples(rows, cols, height, n)
        values = model.radiance("sky", sub.reshape(-1, 3), sun).reshape(rows.size, n * n, 3)
        image[rows, cols] = values.mean(axis=1)
    # The solar disc: each quadrature sample's power into its pixel.
    disc, weight = sun_quadrature(sun)
    sun_radiance = model.radiance("sun", disc, sun)
    power = sun_radiance * weight
    r, c = _pixel_of(disc, height)
    sun_image = np.zeros((height, width, 3))
    np.add.at(sun_image, (r, c), power)
    image += sun_image / omega[:, None, None]
    negative = image < 0
    clamped = int(negative.sum())
    if clamped:
        image[negative] = 0.0
    radiance = torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1), dtype=np.float32))
    return SkyMap(radiance, power.sum(axis=0), clamped, model.model)


def render_frame(spec: SkySpec | str, frame: SkyFrame, height: int | None = None) -> SkyMap:
    """One frame of a spec's day as a :class:`SkyMap` (``height`` overrides the spec's)."""
    spec = parse_spec(spec) if isinstance(spec, str) else spec
    skymap = sky_map(frame.direction, height or spec.height, spec.turbidity, spec.albedo)
    skymap.info = frame_attributes(spec, frame, skymap)
    return skymap


def render(spec: SkySpec | str, indices=None, height: int | None = None) -> EnvMapBatch:
    """Frames of a day as a (B, 3, H, W) :class:`EnvMapBatch` named by local time
    (``indices``: which of :func:`frames`, default all)."""
    spec = parse_spec(spec) if isinstance(spec, str) else spec
    day = frames(spec)
    picked = [day[k] for k in (range(len(day)) if indices is None else indices)]
    if not picked:
        raise EnvstrataError("sunsky: no frame picked")
    maps = [render_frame(spec, frame, height).radiance for frame in picked]
    return EnvMapBatch(torch.stack(maps), [frame.name for frame in picked])


def frame_attributes(spec: SkySpec, frame: SkyFrame, skymap: SkyMap | None = None) -> dict:
    """What an EXR of the frame records in its header: OpenEXR's standard ``capDate``,
    ``utcOffset``, ``latitude`` and ``longitude``, and ``envstrata:*`` (time, sun direction,
    elevation, azimuth, the spec and the model)."""
    attributes = {
        "capDate": frame.time.strftime("%Y:%m:%d %H:%M:%S"),
        "utcOffset": float(-spec.utc_offset * 3600.0),  # OpenEXR: UTC = local time + utcOffset
        "latitude": float(spec.latitude),
        "longitude": float(spec.longitude),
        "envstrata:time": frame.time.isoformat(),
        "envstrata:timeUTC": frame.utc.isoformat(),
        "envstrata:sunDirection": np.array(frame.direction, dtype=np.float32),
        "envstrata:sunDirectionText": " ".join(f"{v:.9f}" for v in frame.direction),
        "envstrata:sunElevationDeg": float(frame.elevation),
        "envstrata:sunAzimuthDeg": float(frame.azimuth),
        "envstrata:source": spec.text(),
        "envstrata:convention": "row 0 zenith, +Y up, phi = compass azimuth (north -Z, east +X, south +Z)",
    }
    if skymap is not None:
        attributes["envstrata:model"] = skymap.model
    return attributes
