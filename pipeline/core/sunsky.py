"""Physically based day skies: Mitsuba 3's Hosek–Wilkie sun and sky, one map per time step.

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

The sun's position is computed here (NOAA's solar-position formulas, geometric: no
refraction, as the sky model has none); sunrise and sunset are the times the centre of the
sun crosses the horizon. Radiance is Mitsuba's, in its units (RGB variant: its spectral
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

Mitsuba is an optional dependency (``pip install 'envstrata[sky]'``) and is imported here
only, inside the functions that need it. The fastest working variant is used: ``llvm_ad_rgb``
(about 0.1 s per 1024×512 frame on 2 cores) where Dr.Jit finds an LLVM it can use (16 or
newer; Debian: ``apt-get install libllvm19``), else ``scalar_rgb`` (a Python loop, about 2 s per
1024×512 frame); ``ENVSTRATA_SUNSKY_VARIANT`` picks one. A frame is bit-identical from run to
run for one variant; the variants agree to float32 rounding.
"""

from __future__ import annotations

import datetime as dt
import functools
import importlib.util
import math
import os
import re
import subprocess
import sys
import threading
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from .envmap import EnvMapBatch, directions, directions_to_pixels, row_solid_angles
from .errors import EnvstrataError

PREFIX = "sunsky:"
#: The one line a sunsky source gives where Mitsuba is not installed.
MITSUBA_MISSING = "sunsky: needs Mitsuba 3 (pip install 'envstrata[sky]')"
SPEC_HELP = "sunsky:LAT,LON,DATE[,STEP_MINUTES[,TURBIDITY]][:HEIGHT][:albedo=A][:tz=HOURS]"

DEFAULT_HEIGHT = 512
DEFAULT_STEP_MINUTES = 10.0
DEFAULT_TURBIDITY = 3.0
DEFAULT_ALBEDO = 0.3
#: Mitsuba's sunsky accepts turbidity in [1, 10] (the range of the Hosek–Wilkie data).
TURBIDITY_RANGE = (1.0, 10.0)
#: Mitsuba's default solar aperture (degrees): the sun's mean angular diameter.
SUN_APERTURE_DEG = 0.5358
MAX_HEIGHT = 8192

#: The sun-disc quadrature: rings of equal solid angle × azimuths per ring.
SUN_RINGS = 8
SUN_AZIMUTHS = 256
#: Sky pixels whose centre lies within this angle of the sun (or SKY_NEAR_PIXELS pixel
#: heights, whichever is larger) are integrated with SKY_SUBSAMPLES² sub-samples.
SKY_NEAR_DEGREES = 10.0
SKY_NEAR_PIXELS = 3
SKY_SUBSAMPLES = 8

VARIANT_ENV = "ENVSTRATA_SUNSKY_VARIANT"
VARIANTS = ("llvm_ad_rgb", "scalar_rgb")


# --------------------------------------------------------------------------- the spec


@dataclass(frozen=True)
class SkySpec:
    """A place, a day and a step: what a ``sunsky:`` spec names (see the module docstring)."""

    latitude: float
    longitude: float
    date: dt.date
    step_minutes: float = DEFAULT_STEP_MINUTES
    turbidity: float = DEFAULT_TURBIDITY
    albedo: float = DEFAULT_ALBEDO
    utc_offset_hours: float | None = None
    height: int = DEFAULT_HEIGHT

    def __post_init__(self):
        _check_range("latitude", self.latitude, -90.0, 90.0)
        _check_range("longitude", self.longitude, -180.0, 180.0)
        if not isinstance(self.date, dt.date) or isinstance(self.date, dt.datetime):
            raise EnvstrataError(f"sunsky: the date must be a datetime.date, got {self.date!r}")
        if not (isinstance(self.step_minutes, (int, float)) and math.isfinite(self.step_minutes)):
            raise EnvstrataError(f"sunsky: STEP_MINUTES must be a number of minutes, got {self.step_minutes!r}")
        if self.step_minutes <= 0:
            raise EnvstrataError(f"sunsky: STEP_MINUTES must be > 0, got {self.step_minutes:g}")
        lo, hi = TURBIDITY_RANGE
        _check_range("turbidity", self.turbidity, lo, hi, "Mitsuba's sunsky range")
        _check_range("albedo", self.albedo, 0.0, 1.0)
        if self.utc_offset_hours is not None:
            _check_range("tz (hours from UTC)", self.utc_offset_hours, -12.0, 14.0)
        if isinstance(self.height, bool) or not isinstance(self.height, int) or not 1 <= self.height <= MAX_HEIGHT:
            raise EnvstrataError(f"sunsky: the map height must be an integer in 1..{MAX_HEIGHT}, got {self.height!r}")

    @property
    def utc_offset(self) -> float:
        """Hours local time is ahead of UTC: ``tz=`` or the longitude's nominal zone."""
        if self.utc_offset_hours is not None:
            return float(self.utc_offset_hours)
        return float(round(self.longitude / 15.0))

    @property
    def tzinfo(self) -> dt.timezone:
        return dt.timezone(dt.timedelta(hours=self.utc_offset))

    def text(self) -> str:
        """The spec written out in full (every default spelled), as :func:`parse_spec` reads it."""

        def num(x) -> str:  # the shortest text that reads back as the same float
            return repr(float(x)).removesuffix(".0")

        return (
            f"{PREFIX}{num(self.latitude)},{num(self.longitude)},{self.date.isoformat()},{num(self.step_minutes)},"
            f"{num(self.turbidity)}:{self.height}:albedo={num(self.albedo)}:tz={num(self.utc_offset)}"
        )


def _check_range(what: str, value, lo: float, hi: float, range_name: str = "") -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise EnvstrataError(f"sunsky: {what} must be a number, got {value!r}")
    if not lo <= value <= hi:
        where = f" ({range_name})" if range_name else ""
        raise EnvstrataError(f"sunsky: {what} {value:g} is out of range [{lo:g}, {hi:g}]{where}")


def is_spec(text: str) -> bool:
    return isinstance(text, str) and text.startswith(PREFIX)


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise EnvstrataError(f"sunsky: {what} {text.strip()!r} is not a number (expected {SPEC_HELP})") from None
    if not math.isfinite(value):
        raise EnvstrataError(f"sunsky: {what} must be finite, got {text.strip()!r}")
    return value


def parse_spec(text: str) -> SkySpec:
    """Read ``sunsky:LAT,LON,DATE[,STEP_MINUTES[,TURBIDITY]][:HEIGHT][:albedo=A][:tz=HOURS]``.

    Every problem is one :class:`EnvstrataError` line: a latitude outside [-90, 90], a
    longitude outside [-180, 180], a date that is not ISO (YYYY-MM-DD), STEP ≤ 0, a turbidity
    outside Mitsuba's [1, 10], an albedo outside [0, 1], an unknown option.
    """
    if not is_spec(text):
        raise EnvstrataError(f"{text!r} is not a sunsky spec ({SPEC_HELP})")
    head, *options = text[len(PREFIX) :].split(":")
    fields = [f.strip() for f in head.split(",")]
    if not 3 <= len(fields) <= 5 or not all(fields):
        raise EnvstrataError(f"sunsky: expected {SPEC_HELP}, got {text!r}")
    latitude = _number(fields[0], "latitude")
    longitude = _number(fields[1], "longitude")
    try:
        if not re.fullmatch(r"\d{4}-\d{2}-\d{2}", fields[2]):
            raise ValueError
        date = dt.date.fromisoformat(fields[2])
    except ValueError:
        raise EnvstrataError(f"sunsky: date {fields[2]!r} does not parse (expected an ISO date, YYYY-MM-DD)") from None
    kwargs: dict = {}
    if len(fields) > 3:
        kwargs["step_minutes"] = _number(fields[3], "STEP_MINUTES")
    if len(fields) > 4:
        kwargs["turbidity"] = _number(fields[4], "turbidity")
    for option in options:
        option = option.strip()
        key, sep, value = option.partition("=")
        if not sep and re.fullmatch(r"\d+", option):
            kwargs["height"] = int(option)
        elif sep and key.strip() in ("albedo", "tz", "height"):
            key = key.strip()
            if key == "height":
                if not re.fullmatch(r"\s*\d+\s*", value):
                    raise EnvstrataError(f"sunsky: height must be a whole number of pixels, got {value.strip()!r}")
                kwargs["height"] = int(value)
            else:
                kwargs["albedo" if key == "albedo" else "utc_offset_hours"] = _number(value, key)
        else:
            raise EnvstrataError(f"sunsky: unknown option {option!r} (options: HEIGHT, albedo=A, tz=HOURS)")
    return SkySpec(latitude, longitude, date, **kwargs)


# --------------------------------------------------------------------------- the sun's position


def julian_day(when: dt.datetime) -> float:
    """Julian day of an aware datetime (UTC taken from its offset)."""
    if when.tzinfo is None:
        raise EnvstrataError("julian_day: the time must carry its UTC offset")
    seconds = (when - dt.datetime(1970, 1, 1, tzinfo=dt.timezone.utc)).total_seconds()
    return seconds / 86400.0 + 2440587.5


def solar_position(latitude: float, longitude: float, jd) -> tuple[np.ndarray, np.ndarray]:
    """Geometric elevation and compass azimuth (degrees, north = 0, east = 90) of the sun's
    centre, for Julian day(s) ``jd`` (UTC), by NOAA's solar calculator (after Meeus): accurate
    to about 0.01° in this century. No atmospheric refraction."""
    jd = np.asarray(jd, dtype=np.float64)
    t = (jd - 2451545.0) / 36525.0
    mean_long = np.radians((280.46646 + t * (36000.76983 + t * 0.0003032)) % 360.0)
    anomaly = np.radians(357.52911 + t * (35999.05029 - 0.0001537 * t))
    ecc = 0.016708634 - t * (0.000042037 + 0.0000001267 * t)
    centre = (
        np.sin(anomaly) * (1.914602 - t * (0.004817 + 0.000014 * t))
        + np.sin(2 * anomaly) * (0.019993 - 0.000101 * t)
        + np.sin(3 * anomaly) * 0.000289
    )
    omega = np.radians(125.04 - 1934.136 * t)
    apparent_long = np.radians(np.degrees(mean_long) + centre - 0.00569 - 0.00478 * np.sin(omega))
    mean_obliquity = 23.0 + (26.0 + (21.448 - t * (46.815 + t * (0.00059 - t * 0.001813))) / 60.0) / 60.0
    obliquity = np.radians(mean_obliquity + 0.00256 * np.cos(omega))
    declination = np.arcsin(np.sin(obliquity) * np.sin(apparent_long))
    y = np.tan(obliquity / 2.0) ** 2
    equation_of_time = 4.0 * np.degrees(  # minutes
        y * np.sin(2 * mean_long)
        - 2 * ecc * np.sin(anomaly)
        + 4 * ecc * y * np.sin(anomaly) * np.cos(2 * mean_long)
        - 0.5 * y * y * np.sin(4 * mean_long)
        - 1.25 * ecc * ecc * np.sin(2 * anomaly)
    )
    utc_minutes = ((jd - 0.5) % 1.0) * 1440.0
    true_solar_minutes = (utc_minutes + equation_of_time + 4.0 * longitude) % 1440.0
    hour_angle = np.radians(true_solar_minutes / 4.0 - 180.0)
    lat = math.radians(latitude)
    cos_zenith = math.sin(lat) * np.sin(declination) + math.cos(lat) * np.cos(declination) * np.cos(hour_angle)
    elevation = 90.0 - np.degrees(np.arccos(np.clip(cos_zenith, -1.0, 1.0)))
    azimuth = np.degrees(
        np.arctan2(np.sin(hour_angle), np.cos(hour_angle) * math.sin(lat) - np.tan(declination) * math.cos(lat))
    )
    return elevation, (azimuth + 180.0) % 360.0


def sun_direction(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """The unit direction (float64) of elevation/compass azimuth in the maps' frame:
    θ = 90° − elevation, φ = azimuth; (sin θ sin φ, cos θ, −sin θ cos φ)."""
    theta = math.radians(90.0 - elevation_deg)
    phi = math.radians(azimuth_deg)
    return np.array([math.sin(theta) * math.sin(phi), math.cos(theta), -math.sin(theta) * math.cos(phi)])


@dataclass(frozen=True)
class Daylight:
    """Sunrise and sunset of a day at a place (local aware datetimes); either is None when the
    sun does not cross the horizon that day (it is up at midnight: midnight sun)."""

    sunrise: dt.datetime | None
    sunset: dt.datetime | None


def _local_midnight(spec: SkySpec) -> dt.datetime:
    return dt.datetime(spec.date.year, spec.date.month, spec.date.day, tzinfo=spec.tzinfo)


def _elevation_at(spec: SkySpec, seconds: np.ndarray) -> np.ndarray:
    jd0 = julian_day(_local_midnight(spec))
    return solar_position(spec.latitude, spec.longitude, jd0 + np.asarray(seconds, dtype=np.float64) / 86400.0)[0]


def _crossing(spec: SkySpec, a: float, b: float) -> float:
    """The second (local, from midnight) in [a, b] where the elevation changes sign, by bisection."""
    ea = float(_elevation_at(spec, a))
    for _ in range(60):
        mid = 0.5 * (a + b)
        em = float(_elevation_at(spec, mid))
        if (em >= 0) == (ea >= 0):
            a, ea = mid, em
        else:
            b = mid
        if b - a < 1e-3:
            break
    return 0.5 * (a + b)


def daylight(spec: SkySpec) -> Daylight:
    """Sunrise and sunset on the spec's local day: the minutes where the centre of the sun
    crosses the horizon, refined to a millisecond. Polar night is an error."""
    minutes = np.arange(0, 1441) * 60.0
    up = _elevation_at(spec, minutes) >= 0
    if not up.any():
        raise EnvstrataError(
            f"sunsky: no sunrise at {spec.latitude:g}, {spec.longitude:g} on {spec.date.isoformat()}: "
            "the sun stays below the horizon all day (polar night)"
        )
    midnight = _local_midnight(spec)
    rises = np.flatnonzero(~up[:-1] & up[1:])
    sets = np.flatnonzero(up[:-1] & ~up[1:])
    sunrise = sunset = None
    if rises.size:
        sunrise = midnight + dt.timedelta(seconds=_crossing(spec, minutes[rises[0]], minutes[rises[0] + 1]))
    if sets.size:
        sunset = midnight + dt.timedelta(seconds=_crossing(spec, minutes[sets[-1]], minutes[sets[-1] + 1]))
    return Daylight(sunrise, sunset)


# --------------------------------------------------------------------------- frames


@dataclass(frozen=True)
class SkyFrame:
    """One time step: its name (``sunsky_2026-06-21T06:10``), local time, and the sun's
    geometric elevation, compass azimuth (degrees) and unit direction in the maps' frame."""

    name: str
    time: dt.datetime
    elevation: float
    azimuth: float
    direction: tuple[float, float, float]

    @property
    def utc(self) -> dt.datetime:
        return self.time.astimezone(dt.timezone.utc)


def frame_name(when: dt.datetime) -> str:
    """``sunsky_YYYY-MM-DDTHH:MM`` in local time (``:SS`` added when the seconds are not 0)."""
    clock = when.strftime("%H:%M") + (when.strftime(":%S") if when.second else "")
    return f"sunsky_{when.date().isoformat()}T{clock}"


def frames(spec: SkySpec | str) -> list[SkyFrame]:
    """The frames of a day: every STEP minutes of local time (from midnight, whole seconds)
    at which the sun's centre is above the horizon, from sunrise to sunset. No Mitsuba needed."""
    spec = parse_spec(spec) if isinstance(spec, str) else spec
    light = daylight(spec)
    step = spec.step_minutes * 60.0
    count = int(math.floor(86400.0 / step - 1e-9)) + 1
    seconds = np.unique(np.round(np.arange(count) * step))
    seconds = seconds[seconds < 86400.0]
    elevation, azimuth = solar_position(
        spec.latitude, spec.longitude, julian_day(_local_midnight(spec)) + seconds / 86400.0
    )
    keep = np.flatnonzero(elevation >= 0)
    if not keep.size:
        rise = light.sunrise.strftime("%H:%M:%S") if light.sunrise else "00:00"
        fall = light.sunset.strftime("%H:%M:%S") if light.sunset else "24:00"
        raise EnvstrataError(
            f"sunsky: no time step of {spec.step_minutes:g} min falls between sunrise {rise} and sunset {fall} "
            f"(local time, UTC{spec.utc_offset:+g}); use a smaller STEP_MINUTES"
        )
    midnight = _local_midnight(spec)
    out = []
    for k in keep:
        when = midnight + dt.timedelta(seconds=float(seconds[k]))
        direction = sun_direction(float(elevation[k]), float(azimuth[k]))
        out.append(SkyFrame(frame_name(when), when, float(elevation[k]), float(azimuth[k]), tuple(direction.tolist())))
    return out


# --------------------------------------------------------------------------- Mitsuba


def require_mitsuba() -> None:
    """Raise the one-line error unless Mitsuba 3 can be imported (checked without importing it)."""
    try:
        found = importlib.util.find_spec("mitsuba") is not None
    except (ImportError, ValueError):  # a broken or blocked install (sys.modules["mitsuba"] = None)
        found = False
    if not found:
        raise EnvstrataError(MITSUBA_MISSING)


def _import_mitsuba():
    require_mitsuba()
    try:
        import drjit
        import mitsuba
    except ImportError as exc:
        raise EnvstrataError(f"{MITSUBA_MISSING}: {exc}") from None
    return mitsuba, drjit


_PROBE = """
import mitsuba as mi, drjit as dr
mi.set_variant("llvm_ad_rgb")
e = mi.load_dict({"type": "sunsky", "sun_direction": [0.0, 0.6, 0.8]})
si = dr.zeros(mi.SurfaceInteraction3f, 2)
si.wi = -mi.Vector3f([0.0, 0.0], [0.6, 0.0], [0.8, 1.0])
print(dr.sum(e.eval(si)[0]))
"""


@functools.lru_cache(maxsize=1)
def variant() -> str:
    """The Mitsuba variant frames are computed with: ``ENVSTRATA_SUNSKY_VARIANT`` if set, else
    ``llvm_ad_rgb`` when Dr.Jit's LLVM backend can compile the sunsky kernels, else ``scalar_rgb``.

    LLVM 15 aborts the whole process on one of the kernels, so: LLVM ≤ 15 (or none) →
    scalar; LLVM ≥ 19 → llvm; 16–18 → a one-off probe in a child process decides."""
    mi, dr = _import_mitsuba()
    chosen = os.environ.get(VARIANT_ENV, "").strip()
    if chosen:
        if chosen not in VARIANTS or chosen not in mi.variants():
            available = [v for v in VARIANTS if v in mi.variants()]
            raise EnvstrataError(f"{VARIANT_ENV}={chosen}: not a usable variant here (use one of {available})")
        return chosen
    if "llvm_ad_rgb" not in mi.variants():
        return "scalar_rgb"
    try:
        major = int(dr.detail.llvm_version()[0])
    except Exception:  # no LLVM at all, or an old Dr.Jit without the query
        return "scalar_rgb"
    if major >= 19:
        return "llvm_ad_rgb"
    if major < 16:
        return "scalar_rgb"
    try:
        probe = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired):
        return "scalar_rgb"
    return "llvm_ad_rgb" if probe.returncode == 0 else "scalar_rgb"


class _Variant:
    """Mitsuba switched to ``name`` for the duration, and back to what it was."""

    def __init__(self, mi, name: str):
        self.mi, self.name = mi, name

    def __enter__(self):
        self.old = self.mi.variant()
        if self.old != self.name:
            self.mi.set_variant(self.name)
        return self.mi

    def __exit__(self, *exc):
        if self.old is not None and self.old != self.name:
            self.mi.set_variant(self.old)


#: Our frame (+Y up) from Mitsuba's sunsky frame (+Z up): x → x, y → −z, z → y.
TO_WORLD = ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, -1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))


class Evaluator:
    """Mitsuba's sunsky for one turbidity and albedo, as two emitters (sky alone, sun alone)
    whose sun direction is updated per frame. In the LLVM variant the direction is an opaque
    variable, so every frame reuses one compiled kernel."""

    def __init__(self, turbidity: float, albedo: float, variant_name: str | None = None):
        self.mi, self.dr = _import_mitsuba()
        self.variant = variant_name or variant()
        self.turbidity, self.albedo = float(turbidity), float(albedo)
        self.lock = threading.Lock()
        with _Variant(self.mi, self.variant) as mi:
            base = {
                "type": "sunsky",
                "sun_direction": [0.0, 1.0, 0.0],
                "turbidity": self.turbidity,
                "albedo": self.albedo,
                "sun_aperture": SUN_APERTURE_DEG,
                "to_world": mi.ScalarTransform4f([list(row) for row in TO_WORLD]),
            }
            self.sky_emitter = mi.load_dict({**base, "sun_scale": 0.0})
            self.sun_emitter = mi.load_dict({**base, "sky_scale": 0.0})
            self.params = [mi.traverse(e) for e in (self.sky_emitter, self.sun_emitter)]
        self.sun = None

    @property
    def model(self) -> str:
        import mitsuba

        return (
            f"Mitsuba {mitsuba.__version__} sunsky (Hosek-Wilkie 2012/2013 sky and sun), {self.variant}, "
            f"turbidity {self.turbidity:g}, albedo {self.albedo:g}, sun aperture {SUN_APERTURE_DEG:g} deg"
        )

    def set_sun(self, direction) -> None:
        direction = tuple(float(v) for v in np.asarray(direction, dtype=np.float64))
        if direction == self.sun:
            return
        mi, dr = self.mi, self.dr
        for params in self.params:
            value = mi.Vector3f(*direction)
            if self.variant.startswith("llvm"):
                dr.make_opaque(value)
            params["sun_direction"] = value
            params.update()
        self.sun = direction

    def emitted(self, which: str, directions: np.ndarray) -> np.ndarray:
        """Radiance (N, 3) float64 of the sky or the sun alone towards ``directions`` (N, 3) of our frame."""
        emitter = self.sky_emitter if which == "sky" else self.sun_emitter
        d = np.ascontiguousarray(directions, dtype=np.float32)
        mi, dr = self.mi, self.dr
        if not len(d):
            return np.zeros((0, 3))
        if self.variant.startswith("scalar"):
            si = dr.zeros(mi.SurfaceInteraction3f)
            out = np.empty((len(d), 3))
            for k, (x, y, z) in enumerate(d.tolist()):
                si.wi = mi.Vector3f(-x, -y, -z)
                value = emitter.eval(si)
                out[k] = (value[0], value[1], value[2])
            return out
        # Dr.Jit compiles a kernel per array size: pad to a power of two (at least 1024), so
        # that a day's frames share a handful of kernels, cached on disk after the first run.
        size = max(1024, 1 << (len(d) - 1).bit_length())
        padded = np.zeros((size, 3), dtype=np.float32)
        padded[:, 1] = 1.0
        padded[: len(d)] = d
        si = dr.zeros(mi.SurfaceInteraction3f, size)
        si.wi = mi.Vector3f(-padded[:, 0], -padded[:, 1], -padded[:, 2])
        return np.array(emitter.eval(si), dtype=np.float64).T.reshape(size, 3)[: len(d)]

    def radiance(self, which: str, directions: np.ndarray, sun) -> np.ndarray:
        with self.lock, _Variant(self.mi, self.variant):
            self.set_sun(sun)
            return self.emitted(which, directions)


@functools.lru_cache(maxsize=4)
def evaluator(turbidity: float, albedo: float) -> Evaluator:
    """The cached :class:`Evaluator` of this process for a turbidity and albedo."""
    return Evaluator(turbidity, albedo)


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


def describe_day(spec: SkySpec) -> str:
    """One line: the day's sunrise, sunset and frame count."""
    light, day = daylight(spec), frames(spec)
    rise = light.sunrise.strftime("%H:%M:%S") if light.sunrise else "(sun up at midnight)"
    fall = light.sunset.strftime("%H:%M:%S") if light.sunset else "(sun up at midnight)"
    return (
        f"{spec.latitude:g}, {spec.longitude:g} on {spec.date.isoformat()} (local time UTC{spec.utc_offset:+g}): "
        f"sunrise {rise}, sunset {fall}, {len(day)} frame(s) every {spec.step_minutes:g} min, "
        f"{2 * spec.height}x{spec.height}"
    )


def with_height(spec: SkySpec, height: int) -> SkySpec:
    return replace(spec, height=height)
