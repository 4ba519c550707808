"""The ``sunsky:`` source: its spec, the sun's position against an independent formula, and its
maps against Mitsuba's own evaluation and sampling of the sunsky emitter (small maps)."""

from __future__ import annotations

import ast
import datetime as dt
import math

import numpy as np
import pytest
import torch

from pipeline.core import envmap, mitsuba_sky, sunsky
from pipeline.core.errors import EnvstrataError
from tests.conftest import REPO

MUNICH_JUNE = "sunsky:48.14,11.58,2026-06-21,30:32:tz=2"


# --------------------------------------------------------------------------- an independent sun


def almanac_sun(latitude: float, longitude: float, when: dt.datetime) -> tuple[float, float]:
    """Elevation and compass azimuth (degrees) by the Astronomical Almanac's low-precision
    formulas (sidereal time and right ascension; NOAA's code uses the equation of time):
    about 0.01° over 1950-2050. Written here independently of pipeline.core.sunsky."""
    jd = (when - dt.datetime(2000, 1, 1, 12, tzinfo=dt.timezone.utc)).total_seconds() / 86400.0
    mean_longitude = (280.460 + 0.9856474 * jd) % 360.0
    g = math.radians((357.528 + 0.9856003 * jd) % 360.0)
    ecliptic = math.radians(mean_longitude + 1.915 * math.sin(g) + 0.020 * math.sin(2 * g))
    obliquity = math.radians(23.439 - 0.0000004 * jd)
    ra = math.atan2(math.cos(obliquity) * math.sin(ecliptic), math.cos(ecliptic))
    dec = math.asin(math.sin(obliquity) * math.sin(ecliptic))
    gmst = math.radians((280.46061837 + 360.98564736629 * jd) % 360.0)
    hour_angle = gmst + math.radians(longitude) - ra
    lat = math.radians(latitude)
    elevation = math.asin(math.sin(lat) * math.sin(dec) + math.cos(lat) * math.cos(dec) * math.cos(hour_angle))
    azimuth = math.atan2(-math.sin(hour_angle), math.tan(dec) * math.cos(lat) - math.sin(lat) * math.cos(hour_angle))
    return math.degrees(elevation), math.degrees(azimuth) % 360.0


PLACES = [(48.14, 11.58), (-33.92, 18.42), (64.15, -21.94), (1.29, 103.85), (40.71, -74.01)]


@pytest.mark.parametrize("latitude, longitude", PLACES)
def test_solar_position_matches_the_almanac(latitude, longitude):
    for day in ("2026-03-20", "2026-06-21", "2026-12-21"):
        for hour in range(0, 24, 3):
            when = dt.datetime.fromisoformat(f"{day}T{hour:02d}:17:00+00:00")
            elevation, azimuth = sunsky.solar_position(latitude, longitude, sunsky.julian_day(when))
            want_el, want_az = almanac_sun(latitude, longitude, when)
            assert abs(float(elevation) - want_el) < 0.03, (day, hour)
            if abs(want_el) < 85:  # azimuth is undefined at the zenith
                assert abs((float(azimuth) - want_az + 180) % 360 - 180) < 0.05, (day, hour)


def test_solar_position_matches_astropy():
    coordinates = pytest.importorskip("astropy.coordinates")
    from astropy import units as u
    from astropy.time import Time
    from astropy.utils import iers

    iers.conf.auto_download = False
    when = dt.datetime(2026, 6, 21, 10, 30, tzinfo=dt.timezone.utc)
    place = coordinates.EarthLocation(lat=48.14 * u.deg, lon=11.58 * u.deg, height=0 * u.m)
    frame = coordinates.AltAz(obstime=Time(when), location=place, pressure=0)  # no refraction
    sun = coordinates.get_sun(Time(when)).transform_to(frame)
    elevation, azimuth = sunsky.solar_position(48.14, 11.58, sunsky.julian_day(when))
    assert abs(float(elevation) - sun.alt.deg) < 0.02 and abs(float(azimuth) - sun.az.deg) < 0.02


def test_sunrise_and_sunset_are_where_the_sun_crosses_the_horizon():
    spec = sunsky.parse_spec(MUNICH_JUNE)
    light = sunsky.daylight(spec)
    for when in (light.sunrise, light.sunset):
        elevation, _ = almanac_sun(spec.latitude, spec.longitude, when)
        assert abs(elevation) < 0.03, when
    # Munich on 21 June: sunrise 05:12 and sunset 21:17 CEST with refraction; the centre's
    # geometric crossing comes about 7 minutes later in the morning and earlier at night.
    assert dt.time(5, 15) < light.sunrise.time() < dt.time(5, 25)
    assert dt.time(21, 5) < light.sunset.time() < dt.time(21, 15)
    frames = sunsky.frames(spec)
    assert frames[0].name == "sunsky_2026-06-21T05:30" and frames[-1].name == "sunsky_2026-06-21T21:00"
    assert all(f.elevation >= 0 for f in frames) and len(frames) == 32
    # the morning sun is in the east (+X), the noon sun in the south (+Z)
    assert frames[0].direction[0] > 0.7 and max(frames, key=lambda f: f.elevation).direction[2] > 0.3


def test_spec_defaults_and_options():
    spec = sunsky.parse_spec("sunsky:48.14,11.58,2026-06-21")
    assert (spec.step_minutes, spec.turbidity, spec.albedo, spec.height, spec.utc_offset) == (10, 3, 0.3, 512, 1)
    spec = sunsky.parse_spec("sunsky:48.14,11.58,2026-06-21,7.5,4:64:albedo=0.1:tz=2")
    assert (spec.step_minutes, spec.turbidity, spec.albedo, spec.height, spec.utc_offset) == (7.5, 4, 0.1, 64, 2)
    assert sunsky.parse_spec(spec.text()) == spec
    names = [f.name for f in sunsky.frames(spec)[:2]]
    assert names == ["sunsky_2026-06-21T05:22:30", "sunsky_2026-06-21T05:30"]  # seconds shown when not 0


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("sunsky:95,11.58,2026-06-21", "latitude 95 is out of range [-90, 90]"),
        ("sunsky:48,200,2026-06-21", "longitude 200 is out of range [-180, 180]"),
        ("sunsky:48,11,2026-02-30", "date '2026-02-30' does not parse"),
        ("sunsky:48,11,21.06.2026", "does not parse"),
        ("sunsky:48,11,2026-06-21,0", "STEP_MINUTES must be > 0"),
        ("sunsky:48,11,2026-06-21,-10", "STEP_MINUTES must be > 0"),
        ("sunsky:48,11,2026-06-21,10,11", "turbidity 11 is out of range [1, 10]"),
        ("sunsky:48,11,2026-06-21,10,3:albedo=2", "albedo 2 is out of range [0, 1]"),
        ("sunsky:48,11,2026-06-21:colour=red", "unknown option"),
        ("sunsky:48,north,2026-06-21", "longitude 'north' is not a number"),
        ("sunsky:48,11", "expected sunsky:LAT,LON,DATE"),
        ("sunsky:78.2,15.6,2026-12-21", "polar night"),
        ("sunsky:65,11,2026-12-21,600", "no time step of 600 min"),
    ],
)
def test_bad_specs_are_one_line(text, fragment):
    with pytest.raises(EnvstrataError) as caught:
        sunsky.frames(text)
    message = str(caught.value)
    assert fragment in message and "\n" not in message, message


def test_midnight_sun_covers_the_whole_day():
    frames = sunsky.frames("sunsky:78.2,15.6,2026-06-21,60")
    assert len(frames) == 24 and frames[0].name.endswith("T00:00") and min(f.elevation for f in frames) > 0


def test_without_mitsuba_the_source_refuses_in_one_line(monkeypatch):
    monkeypatch.setattr(mitsuba_sky.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(EnvstrataError) as caught:
        sunsky.require_mitsuba()
    assert str(caught.value) == "sunsky: needs Mitsuba 3 (pip install 'envstrata[sky]')"


def test_nothing_else_imports_mitsuba():
    importers = []
    for package in ("pipeline", "renderers", "cli"):
        for path in sorted((REPO / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                names = (
                    [a.name for a in node.names]
                    if isinstance(node, ast.Import)
                    else [node.module or ""]
                    if isinstance(node, ast.ImportFrom)
                    else []
                )
                if any(n.split(".")[0] in ("mitsuba", "drjit") for n in names):
                    importers.append(str(path.relative_to(REPO)))
    assert set(importers) == {"pipeline/core/mitsuba_sky.py"}, importers
    # and that module only inside functions
    tree = ast.parse((REPO / "pipeline/core/mitsuba_sky.py").read_text(encoding="utf-8"))
    top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    assert not any("mitsuba" in ast.dump(n) or "drjit" in ast.dump(n) for n in top)


# --------------------------------------------------------------------------- against Mitsuba


@pytest.fixture(scope="module")
def mi():
    mitsuba = pytest.importorskip("mitsuba")
    sunsky.variant()
    return mitsuba


def mitsuba_eval_z_up(mi, sun, directions, **params) -> np.ndarray:
    """Mitsuba's sunsky in its own +Z-up frame, no to_world: our (x, y, z) is its (x, −z, y)."""
    import drjit as dr

    def z_up(d):
        d = np.atleast_2d(d)
        return np.stack([d[:, 0], -d[:, 2], d[:, 1]], axis=1).astype(np.float32)

    d = z_up(directions)
    variant = sunsky.variant()
    with mitsuba_sky._Variant(mi, variant):
        emitter = mi.load_dict({"type": "sunsky", "sun_direction": z_up(sun)[0].tolist(), **params})
        if variant.startswith("llvm"):
            si = dr.zeros(mi.SurfaceInteraction3f, len(d))
            si.wi = mi.Vector3f(-d[:, 0], -d[:, 1], -d[:, 2])
            return np.array(emitter.eval(si), dtype=np.float64).T
        si = dr.zeros(mi.SurfaceInteraction3f)
        out = []
        for x, y, z in d.tolist():
            si.wi = mi.Vector3f(-x, -y, -z)
            value = emitter.eval(si)
            out.append((value[0], value[1], value[2]))
    return np.array(out, dtype=np.float64)


def test_the_convention_against_mitsuba_in_its_own_frame(mi):
    height = 16
    sun = sunsky.sun_direction(25.0, 130.0)
    skymap = sunsky.sky_map(sun, height)
    centres = envmap.directions(height, 2 * height, dtype=torch.float64).reshape(-1, 3).numpy()
    far = np.flatnonzero(centres @ sun < math.cos(math.radians(60)))[::7]  # no sub-sampling there
    want = mitsuba_eval_z_up(mi, sun, centres[far], turbidity=3.0, albedo=0.3)
    got = skymap.radiance.permute(1, 2, 0).reshape(-1, 3).double().numpy()[far]
    assert np.abs(got - want).max() <= 1e-5 * np.abs(want).max()
    assert (got[centres[far, 1] < 0] == 0).all() and (got[centres[far, 1] > 0.05] > 0).all()


@pytest.mark.parametrize("height", [32, 64])
def test_the_brightest_pixel_is_where_an_independent_formula_puts_the_sun(mi, height):
    spec = sunsky.parse_spec(f"sunsky:48.14,11.58,2026-06-21,90:{height}:tz=2")
    for frame in sunsky.frames(spec)[::2]:
        radiance = sunsky.render_frame(spec, frame).radiance
        row, col = divmod(int(torch.argmax(envmap.luminance(radiance))), 2 * height)
        elevation, azimuth = almanac_sun(spec.latitude, spec.longitude, frame.time)
        want = torch.tensor(sunsky.sun_direction(elevation, azimuth))
        want_row, want_col = (int(v) for v in envmap.directions_to_pixels(want, height, 2 * height))
        assert abs(row - want_row) <= 1 and min((col - want_col) % (2 * height), (want_col - col) % (2 * height)) <= 1


def mitsuba_sampled_power(mi, sun, samples: int = 256, **params) -> np.ndarray:
    """∫ L dω by Mitsuba's own importance sampling of the emitter (sample_direction's
    weight L/pdf), on a stratified samples × samples grid of random numbers."""
    import drjit as dr

    u = (
        np.stack(np.meshgrid(np.arange(samples), np.arange(samples), indexing="ij"), -1).reshape(-1, 2) + 0.5
    ) / samples
    variant = sunsky.variant()
    with mitsuba_sky._Variant(mi, variant):
        emitter = mi.load_dict(
            {
                "type": "sunsky",
                "sun_direction": [float(v) for v in sun],
                "turbidity": 3.0,
                "albedo": 0.3,
                "to_world": mi.ScalarTransform4f([list(r) for r in sunsky.TO_WORLD]),
                **params,
            }
        )
        if variant.startswith("llvm"):
            it = dr.zeros(mi.Interaction3f, len(u))
            _, weight = emitter.sample_direction(it, mi.Point2f(u[:, 0].astype(np.float32), u[:, 1].astype(np.float32)))
            return np.array(weight, dtype=np.float64).mean(axis=1)
        it = dr.zeros(mi.Interaction3f)
        total = np.zeros(3)
        for a, b in u.tolist():
            _, weight = emitter.sample_direction(it, mi.Point2f(a, b))
            total += (weight[0], weight[1], weight[2])
        return total / len(u)


def test_frame_power_matches_mitsubas_own_integral(mi):
    sun = sunsky.sun_direction(35.0, 100.3)
    skymap = sunsky.sky_map(sun, 32)
    power = envmap.total_power(skymap.radiance).numpy()
    sky = mitsuba_sampled_power(mi, sun, sun_scale=0.0)
    disc = mitsuba_sampled_power(mi, sun, 16, sky_scale=0.0)
    # the sky within 1 % at 64×32 (0.3 % measured; exact at 1024×512), the disc within 0.3 %
    # (Mitsuba's cone pdf rounds 1 − cos 0.27° in float32: 0.2 % low), the frame within 0.5 %
    assert np.abs(power - skymap.sun_power - sky).max() < 0.01 * sky.max()
    assert np.abs(skymap.sun_power / disc - 1).max() < 0.003
    assert np.abs(power / (sky + disc) - 1).max() < 0.005


def naive_power(mi, sun, height) -> np.ndarray:
    """The map as a pixel-centre evaluation of the whole emitter would make it: the sun is in
    a pixel only when a centre falls inside its 0.5° disc."""
    centres = envmap.directions(height, 2 * height, dtype=torch.float64).reshape(-1, 3).numpy()
    values = mitsuba_eval_z_up(mi, sun, centres, turbidity=3.0, albedo=0.3).reshape(height, 2 * height, 3)
    return envmap.total_power(torch.from_numpy(values).permute(2, 0, 1)).numpy()


def test_power_does_not_move_with_the_pixel_grid(mi):
    """The sun swept across two pixel columns and across a row boundary in sub-pixel steps:
    the frame's power stays put (a pixel-centre map's would not)."""
    height = 32
    pixel = 180.0 / height
    for elevation in (8.0, 40.0):
        powers = [
            envmap.total_power(sunsky.sky_map(sunsky.sun_direction(elevation, 100 + k * pixel / 5), height).radiance)
            for k in range(11)
        ]
        powers = torch.stack(powers).numpy()
        assert (np.ptp(powers, axis=0) / powers.mean(axis=0)).max() < 2e-4, elevation
    # the test can fail: evaluated at pixel centres, the sun is all there or not at all
    row, col = 2, 5  # of an 8-row map
    at_centre = sunsky.sun_direction(90 - (row + 0.5) * 180 / 8, (col + 0.5) * 360 / 16)
    beside = sunsky.sun_direction(90 - (row + 0.5) * 180 / 8, (col + 1.0) * 360 / 16)
    assert naive_power(mi, at_centre, 8)[1] > 1.5 * naive_power(mi, beside, 8)[1]


def test_power_is_smooth_over_the_day(mi):
    """Frame power over a day at 64×32 against the same frames at 192×96, a different pixel
    grid: their ratio (the coarse sky's pixel-centre error, 0.1-0.5 %) changes by < 0.2 % from
    frame to frame once the disc is clear of the horizon, and the second differences of the
    power (the day's own curvature, up to 45 % of it at sunrise in hourly steps) agree to
    0.1 % of the power: none comes from the grid. A pixel-centre sun would jump by ~70 %."""
    spec = sunsky.parse_spec("sunsky:48.14,11.58,2026-06-21,60:32:tz=2")
    frames = sunsky.frames(spec)
    coarse = np.array([envmap.total_power(sunsky.render_frame(spec, f).radiance).numpy() for f in frames])
    fine = np.array([envmap.total_power(sunsky.render_frame(spec, f, 96).radiance).numpy() for f in frames])
    ratio = coarse / fine - 1
    clear = np.array([f.elevation > 1 for f in frames])
    assert np.abs(ratio).max() < 0.006 and np.abs(np.diff(ratio[clear], axis=0)).max() < 2e-3

    def second(p):
        return (p[2:] - 2 * p[1:-1] + p[:-2]) / p[1:-1]

    assert np.abs(second(coarse[clear]) - second(fine[clear])).max() < 1e-3


def test_every_disc_sample_is_inside_mitsubas_sun(mi):
    rng = np.random.default_rng(3)
    model = sunsky.evaluator(3.0, 0.3)
    for _ in range(40):
        sun = sunsky.sun_direction(float(rng.uniform(4, 89)), float(rng.uniform(0, 360)))
        disc, _ = sunsky.sun_quadrature(sun)
        assert (model.radiance("sun", disc, sun)[:, 0] > 0).all()


def test_frames_are_bit_identical_from_run_to_run(mi):
    spec = sunsky.parse_spec(MUNICH_JUNE)
    frame = sunsky.frames(spec)[9]
    first = sunsky.render_frame(spec, frame).radiance
    fresh = sunsky.sky_map(frame.direction, spec.height, model=sunsky.Evaluator(spec.turbidity, spec.albedo))
    assert torch.equal(first, sunsky.render_frame(spec, frame).radiance) and torch.equal(first, fresh.radiance)


def test_render_gives_a_named_batch_and_the_albedo_counts(mi):
    batch = sunsky.render("sunsky:48.14,11.58,2026-06-21,60:16:tz=2", indices=[3, 4])
    assert batch.radiance.shape == (2, 3, 16, 32) and batch.radiance.dtype == torch.float32
    assert batch.names == ["sunsky_2026-06-21T09:00", "sunsky_2026-06-21T10:00"]
    assert (batch.radiance[:, :, 8:] == 0).all() and (batch.radiance >= 0).all()
    dark = sunsky.render("sunsky:48.14,11.58,2026-06-21,60:16:tz=2:albedo=0", indices=[3]).radiance
    bright = sunsky.render("sunsky:48.14,11.58,2026-06-21,60:16:tz=2:albedo=1", indices=[3]).radiance
    assert envmap.total_power(bright)[0, 1] > 1.05 * envmap.total_power(dark)[0, 1]
