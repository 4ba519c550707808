"""The sun's position: NOAA's solar-position formulas (after Meeus), geometric (no refraction),
and the sun's direction in the maps' frame (φ the compass azimuth: north −Z, east +X)."""

from __future__ import annotations

import datetime as dt
import math

import numpy as np

from .errors import EnvstrataError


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
