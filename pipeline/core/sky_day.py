"""A day of sky frames: what a ``sunsky:`` spec names (see :mod:`pipeline.core.sunsky`), the day's
sunrise and sunset, and its time steps with the sun's position at each. No Mitsuba here."""

from __future__ import annotations

import datetime as dt
import math
import re
from dataclasses import dataclass, replace

import numpy as np

from .errors import EnvstrataError
from .solar import julian_day, solar_position, sun_direction

PREFIX = "sunsky:"
SPEC_HELP = "sunsky:LAT,LON,DATE[,STEP_MINUTES[,TURBIDITY]][:HEIGHT][:albedo=A][:tz=HOURS]"

DEFAULT_HEIGHT = 512
DEFAULT_STEP_MINUTES = 10.0
DEFAULT_TURBIDITY = 3.0
DEFAULT_ALBEDO = 0.3
#: Mitsuba's sunsky accepts turbidity in [1, 10] (the range of the Hosek–Wilkie data).
TURBIDITY_RANGE = (1.0, 10.0)
MAX_HEIGHT = 8192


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
