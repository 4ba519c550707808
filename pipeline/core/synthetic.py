"""Synthetic environment maps: the built-in data for ``make run`` and the tests.

All generators are seeded and resolution-independent: they are defined by directions on
the sphere, so a map made at 64×32 and one made at 1024×512 show the same scene, and a
light's power (radiance × solid angle) does not depend on the resolution.
"""

from __future__ import annotations

import math

import torch

from .envmap import angles_to_directions, directions, row_solid_angles


def _unit(elevation_deg: float, azimuth_deg: float, dtype=torch.float64) -> torch.Tensor:
    """Direction for an elevation above the horizon and an azimuth φ (degrees)."""
    theta = torch.tensor(math.radians(90.0 - elevation_deg), dtype=dtype)
    phi = torch.tensor(math.radians(azimuth_deg), dtype=dtype)
    return angles_to_directions(theta, phi)


def _disc_coverage(height: int, centre: torch.Tensor, radius: float) -> torch.Tensor:
    """Fraction (H, W) of each pixel inside a spherical cap, normalised to the cap's solid angle.

    Edges are anti-aliased linearly over one pixel's angular size; the result is then
    scaled so that Σ coverage × Δω equals the cap's exact solid angle 2π(1 − cos r),
    which keeps the source's power independent of resolution even when it is sub-pixel.
    """
    width = 2 * height
    d = directions(height, width, dtype=torch.float64)
    angle = torch.acos((d @ centre).clamp(-1.0, 1.0))
    pixel_size = math.pi / height
    coverage = ((radius - angle) / pixel_size + 0.5).clamp(0.0, 1.0)
    if coverage.sum() == 0:  # sub-pixel and between centres: light the nearest pixel
        coverage.view(-1)[int(torch.argmin(angle))] = 1.0
    omega = row_solid_angles(height, width)[:, None]
    cap = 2.0 * math.pi * (1.0 - math.cos(radius))
    return coverage * (cap / float((coverage * omega).sum()))


def sky_with_sun(
    height: int = 64,
    sun_elevation: float = 35.0,
    sun_azimuth: float = 120.0,
    sun_diameter: float = 0.53,
    sun_radiance: float = 5.0e4,
    seed: int = 0,
) -> torch.Tensor:
    """An outdoor sky: blue gradient above the horizon, brown ground below, a sun disc.

    Args:
        height: map height H (width 2H).
        sun_elevation, sun_azimuth: sun direction in degrees (elevation above the
            horizon, azimuth φ of this project's convention).
        sun_diameter: angular diameter of the disc in degrees (the real sun: 0.53°).
        sun_radiance: RGB-white radiance inside the disc (a real sun is ~1e5 × the sky).
        seed: seeds the faint cloud texture.

    Returns:
        (3, H, 2H) float32 radiance.
    """
    g = torch.Generator().manual_seed(seed)
    d = directions(height, 2 * height, dtype=torch.float64)
    up = d[..., 1]
    sky_colour = torch.tensor([0.35, 0.55, 1.0], dtype=torch.float64)
    horizon_colour = torch.tensor([0.9, 0.9, 0.95], dtype=torch.float64)
    ground_colour = torch.tensor([0.12, 0.09, 0.06], dtype=torch.float64)
    t = up.clamp(0.0, 1.0)[..., None]
    sky = horizon_colour * (1.0 - t) + sky_colour * t
    # Clouds: low-frequency noise, resolution-independent through bilinear upsampling.
    noise = torch.rand((1, 1, 8, 16), generator=g, dtype=torch.float64)
    noise = torch.nn.functional.interpolate(noise, size=(height, 2 * height), mode="bilinear", align_corners=False)[
        0, 0
    ]
    sky = sky * (0.8 + 0.4 * noise[..., None])
    image = torch.where((up >= 0)[..., None], sky, ground_colour.expand_as(sky))
    sun = _unit(sun_elevation, sun_azimuth)
    # Forward scattering glow around the sun.
    glow = torch.exp(-((1.0 - d @ sun) / 0.02)).clamp(max=1.0) * 20.0
    image = image + glow[..., None] * torch.tensor([1.0, 0.9, 0.7], dtype=torch.float64)
    coverage = _disc_coverage(height, sun, math.radians(sun_diameter / 2.0))
    image = image + coverage[..., None] * sun_radiance * torch.tensor([1.0, 0.95, 0.85], dtype=torch.float64)
    return image.permute(2, 0, 1).float().contiguous()


def studio(height: int = 64, boxes: int = 3, seed: int = 0, intensity: float = 200.0) -> torch.Tensor:
    """A studio: a few rectangular soft boxes (in θ, φ) on black, plus a faint grey floor.

    Returns:
        (3, H, 2H) float32 radiance.
    """
    g = torch.Generator().manual_seed(seed)
    width = 2 * height
    theta = (torch.arange(height, dtype=torch.float64) + 0.5) * (180.0 / height)
    phi = (torch.arange(width, dtype=torch.float64) + 0.5) * (360.0 / width)
    image = torch.zeros(3, height, width, dtype=torch.float64)
    image[:, theta > 100.0, :] = 0.02  # floor well below the horizon
    for _ in range(boxes):
        centre_theta = 30.0 + 50.0 * float(torch.rand((), generator=g, dtype=torch.float64))
        centre_phi = 360.0 * float(torch.rand((), generator=g, dtype=torch.float64))
        half_t = 5.0 + 10.0 * float(torch.rand((), generator=g, dtype=torch.float64))
        half_p = 8.0 + 20.0 * float(torch.rand((), generator=g, dtype=torch.float64))
        tint = 0.8 + 0.2 * torch.rand(3, generator=g, dtype=torch.float64)
        dphi = (phi - centre_phi + 180.0) % 360.0 - 180.0  # wraps across the seam
        inside_t = (theta - centre_theta).abs() <= half_t
        inside_p = dphi.abs() <= half_p
        box = inside_t[:, None] & inside_p[None, :]
        if not box.any():  # too small for this resolution: light the centre pixel
            box[min(int(centre_theta / 180.0 * height), height - 1), int(centre_phi / 360.0 * width) % width] = True
        image[:, box] = intensity * tint[:, None]
    return image.float()


def flame_frame(height: int, t: float, seed: int = 0) -> torch.Tensor:
    """Frame at time ``t`` ∈ [0, 1] of :func:`flame_sequence` (see there)."""
    g = torch.Generator().manual_seed(seed)
    width = 2 * height
    d = directions(height, width, dtype=torch.float64)
    up = d[..., 1]
    # A warm room: brighter walls near the horizon, a dim ceiling, a darker floor.
    wall = torch.tensor([0.45, 0.35, 0.25], dtype=torch.float64)
    ceiling = torch.tensor([0.25, 0.22, 0.2], dtype=torch.float64)
    floor = torch.tensor([0.12, 0.08, 0.05], dtype=torch.float64)
    w_ceiling = up.clamp(0, 1)[..., None] ** 2
    w_floor = (-up).clamp(0, 1)[..., None] ** 0.5
    base = wall * (1 - w_ceiling - w_floor).clamp_min(0) + ceiling * w_ceiling + floor * w_floor
    texture = torch.rand((1, 1, 6, 12), generator=g, dtype=torch.float64)
    texture = torch.nn.functional.interpolate(texture, size=(height, width), mode="bilinear", align_corners=False)[0, 0]
    base = base * (0.7 + 0.6 * texture[..., None])
    # A window patch: a steady, moderately bright rectangle.
    theta_deg = torch.rad2deg(torch.acos(up.clamp(-1, 1)))
    phi_deg = torch.rad2deg(torch.atan2(d[..., 0], -d[..., 2])) % 360.0
    window = ((theta_deg - 60.0).abs() < 12.0) & (((phi_deg - 300.0 + 180.0) % 360.0 - 180.0).abs() < 15.0)
    base = base + window[..., None].double() * torch.tensor([4.0, 4.5, 5.0], dtype=torch.float64)
    # The flame: drifts slowly in azimuth and height; flickers in brightness and size.
    phases = torch.rand(3, generator=g, dtype=torch.float64) * 2 * math.pi
    flicker = (
        1.0
        + 0.35 * math.sin(2 * math.pi * 7.0 * t + float(phases[0]))
        + 0.2 * math.sin(2 * math.pi * 13.0 * t + float(phases[1]))
    )
    azimuth = 150.0 + 40.0 * t + 3.0 * math.sin(2 * math.pi * 3.0 * t + float(phases[2]))
    elevation = 8.0 + 4.0 * math.sin(2 * math.pi * 2.0 * t)  # above the floor plane of the scenes
    diameter = 6.0 * (0.85 + 0.15 * flicker)
    flame = _disc_coverage(height, _unit(elevation, azimuth), math.radians(diameter / 2.0))
    image = base + flame[..., None] * (800.0 * flicker) * torch.tensor([1.0, 0.6, 0.25], dtype=torch.float64)
    return image.permute(2, 0, 1).float().contiguous()


#: Frames of the built-in flame sequence.
FLAME_FRAMES = 24


def flame_sequence(frames: int = FLAME_FRAMES, height: int = 64, seed: int = 0) -> torch.Tensor:
    """An indoor scene lit by a small, flickering, drifting flame: (F, 3, H, 2H) float32.

    The stand-in for the paper's ``grace_flame`` sequence: a warm room with a steady
    window and a bright flame near the horizon whose brightness flickers quickly and
    whose position drifts slowly over the ``frames`` frames.
    """
    times = [k / max(frames - 1, 1) for k in range(frames)]
    return torch.stack([flame_frame(height, t, seed=seed) for t in times])


#: Built-in maps by name, as the CLI accepts them (``synthetic:sky`` ...).
SYNTHETIC = {
    "sky": lambda height: sky_with_sun(height),
    "studio": lambda height: studio(height),
    "flame": lambda height: flame_frame(height, 0.0),
}
