"""Equirectangular environment maps as torch tensors.

Conventions (shared by every module of envstrata, the same as Mitsuba 3's ``envmap``):

- a map is a (3, H, W) or a batch a (B, 3, H, W) float32 tensor of linear RGB radiance;
- row 0 is the zenith; pixel (i, j) has polar angle θ = π(i + 0.5)/H and azimuth
  φ = 2π(j + 0.5)/W, and direction d = (sin θ sin φ, cos θ, −sin θ cos φ), +Y up;
- a pixel's solid angle is exact: Δω = (2π/W)(cos θ_top − cos θ_bottom), so the solid
  angles of a map sum to 4π;
- power (W/m² for a directional light, "RGB power" in the brief) = Σ radiance × Δω,
  always accumulated in float64.

Functions take plain tensors and work on whatever device the tensor lives on.
:class:`EnvMapBatch` bundles a batch with frame names for the samplers.
"""

from __future__ import annotations

import functools
import hashlib
import math
from dataclasses import dataclass, field
from typing import Sequence

import torch

from .checks import check_angle, check_radiance, check_size
from .errors import EnvstrataError

#: Rec. 709 / sRGB luminance weights for linear RGB.
REC709 = (0.2126, 0.7152, 0.0722)


def as_batch(x: torch.Tensor) -> tuple[torch.Tensor, bool]:
    """Return (B, 3, H, W) and whether the input was a single (3, H, W) map."""
    if x.dim() == 3:
        return x.unsqueeze(0), True
    if x.dim() == 4:
        return x, False
    raise EnvstrataError(f"expected a (3, H, W) map or a (B, 3, H, W) batch, got shape {tuple(x.shape)}")


def check_map_shape(shape: Sequence[int], what: str = "map") -> None:
    """Raise a clear error unless ``shape`` ends in (3, H, W) with W = 2H."""
    if len(shape) < 3 or shape[-3] != 3:
        raise EnvstrataError(f"{what}: expected 3 colour channels in (3, H, W), got shape {tuple(shape)}")
    h, w = shape[-2], shape[-1]
    if h < 1 or w != 2 * h:
        raise EnvstrataError(f"{what}: an equirectangular map must be 2:1 (W = 2H), got {w}x{h}")


# --------------------------------------------------------------------------- geometry


def pixel_angles(height: int, width: int, device=None, dtype=torch.float64) -> tuple[torch.Tensor, torch.Tensor]:
    """Polar angle θ (H,) and azimuth φ (W,) of the pixel centres, in radians."""
    theta = (torch.arange(height, device=device, dtype=dtype) + 0.5) * (math.pi / height)
    phi = (torch.arange(width, device=device, dtype=dtype) + 0.5) * (2.0 * math.pi / width)
    return theta, phi


def angles_to_directions(theta: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
    """Unit directions (..., 3) for broadcastable polar angle θ and azimuth φ."""
    st = torch.sin(theta)
    return torch.stack(torch.broadcast_tensors(st * torch.sin(phi), torch.cos(theta), -st * torch.cos(phi)), dim=-1)


def directions_to_angles(d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Inverse of :func:`angles_to_directions`: θ in [0, π], φ in [0, 2π)."""
    theta = torch.acos(d[..., 1].clamp(-1.0, 1.0))
    phi = torch.atan2(d[..., 0], -d[..., 2]) % (2.0 * math.pi)
    return theta, phi


def directions_to_pixels(d: torch.Tensor, height: int, width: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Row and column (int64) of the pixel that contains each direction (..., 3)."""
    theta, phi = directions_to_angles(d)
    row = (theta * (height / math.pi)).floor().long().clamp(0, height - 1)
    col = (phi * (width / (2.0 * math.pi))).floor().long() % width
    return row, col


def directions(height: int, width: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """Unit direction of every pixel centre, shape (H, W, 3) (a fresh tensor: callers may write to it)."""
    check_size(height, width, "directions")
    if height * width <= _CACHED_DIRECTIONS_MAX:  # samplers ask for the same grid several times a frame
        return _cached_directions(height, width, torch.device(device or "cpu"), dtype).clone()
    return _directions(height, width, device, dtype)


#: Largest map (pixels) whose direction grid is kept (4 grids of 1024×1024 float64: 100 MB).
_CACHED_DIRECTIONS_MAX = 1 << 20


def _directions(height: int, width: int, device, dtype) -> torch.Tensor:
    theta, phi = pixel_angles(height, width, device=device)
    return angles_to_directions(theta[:, None], phi[None, :]).to(dtype)


@functools.lru_cache(maxsize=4)
def _cached_directions(height: int, width: int, device: torch.device, dtype) -> torch.Tensor:
    return _directions(height, width, device, dtype)


def row_solid_angles(height: int, width: int, device=None) -> torch.Tensor:
    """Exact solid angle (sr) of one pixel in each row, float64, shape (H,)."""
    edges = torch.arange(height + 1, device=device, dtype=torch.float64) * (math.pi / height)
    cos_edges = torch.cos(edges)
    return (2.0 * math.pi / width) * (cos_edges[:-1] - cos_edges[1:])


def solid_angles(height: int, width: int, device=None) -> torch.Tensor:
    """Exact solid angle (sr) of every pixel, float64, shape (H, W); sums to 4π."""
    check_size(height, width, "solid_angles")
    return row_solid_angles(height, width, device=device)[:, None].expand(height, width)


# --------------------------------------------------------------------------- radiometry


def luminance(x: torch.Tensor) -> torch.Tensor:
    """Rec. 709 luminance of linear RGB: (..., 3, H, W) -> (..., H, W), same dtype."""
    check_radiance(x, "luminance", batch=None, equirect=False)
    w = torch.tensor(REC709, dtype=x.dtype, device=x.device)
    return torch.einsum("...chw,c->...hw", x, w)


def weighted_luminance(x: torch.Tensor) -> torch.Tensor:
    """Luminance × pixel solid angle in float64: the per-pixel power density samplers use."""
    h, w = x.shape[-2:]
    return luminance(x.double()) * row_solid_angles(h, w, device=x.device)[:, None]


def total_power(x: torch.Tensor) -> torch.Tensor:
    """Σ radiance × Δω per channel in float64: (3, H, W) -> (3,), (B, 3, H, W) -> (B, 3)."""
    check_radiance(x, "total_power")
    h, w = x.shape[-2:]
    omega = row_solid_angles(h, w, device=x.device)
    # Sum along rows first, then weight each row by its solid angle: exact and cheap.
    return (x.double().sum(dim=-1) * omega).sum(dim=-1)


# --------------------------------------------------------------------------- resampling


def rotation_matrix_y(degrees: float, dtype=torch.float64, device=None) -> torch.Tensor:
    """Right-handed rotation about +Y by ``degrees``: the 3×3 matrix R with d' = R d."""
    a = math.radians(check_angle(degrees, "rotation_matrix_y"))
    c, s = math.cos(a), math.sin(a)
    return torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=dtype, device=device)


def rotate(x: torch.Tensor, degrees: float) -> torch.Tensor:
    """Rotate the environment about +Y by ``degrees`` (right-handed).

    Content seen in direction d moves to R_y(degrees)·d (see :func:`rotation_matrix_y`).
    About +Y a rotation is a pure shift in azimuth, so it is an exact ``torch.roll`` when
    the angle is a whole number of pixels, and otherwise a linear blend of the two
    neighbouring columns (the bilinear kernel restricted to its only non-trivial axis).
    Each source column gives weights summing to one to the same row, so power is
    preserved either way. Works on (3, H, W) and (B, 3, H, W).
    """
    check_radiance(x, "rotate")
    degrees = check_angle(degrees, "rotate")
    w = x.shape[-1]
    # A right-handed turn by +a about +Y moves content towards smaller φ.
    shift = -degrees * w / 360.0
    whole = round(shift)
    if abs(shift - whole) < 1e-9:
        return torch.roll(x, shifts=int(whole) % w, dims=-1)
    base = math.floor(shift)
    frac = shift - base
    lo = torch.roll(x, shifts=base % w, dims=-1)
    hi = torch.roll(x, shifts=(base + 1) % w, dims=-1)
    out = lo.double() * (1.0 - frac) + hi.double() * frac
    return out.to(x.dtype)


def roll_pixels_for_degrees(degrees: float, width: int) -> int:
    """The whole-pixel roll nearest to a rotation of ``degrees`` (for roll-only sweeps)."""
    return round(-degrees * width / 360.0)


def degrees_for_roll(pixels: int, width: int) -> float:
    """The exact rotation angle that a roll of ``pixels`` columns performs."""
    return -pixels * 360.0 / width


def downsample_factor(width: int, height: int, resolution, what: str = "ground-truth resolution") -> int:
    """The integer factor that takes a width × height map to ``resolution`` = (W, H), or a
    clear error naming ``what`` when no integer factor does."""
    try:
        target_w, target_h = (int(v) for v in resolution)
    except (TypeError, ValueError):
        raise EnvstrataError(f"{what} must be (W, H), got {resolution!r}") from None
    if target_w < 1 or target_h < 1 or width % target_w or height % target_h or width // target_w != height // target_h:
        raise EnvstrataError(
            f"{what} {target_w}x{target_h} is not the {width}x{height} map divided by one integer factor"
        )
    return width // target_w


def downsample(x: torch.Tensor, factor: int) -> torch.Tensor:
    """Downsample by an integer ``factor`` in both axes, preserving power exactly.

    Each output pixel is the solid-angle-weighted mean radiance of its factor×factor
    block (the blocks' rows have different solid angles), so Σ radiance × Δω is the
    same before and after, up to float32 rounding of the result.
    """
    check_radiance(x, "downsample")
    if isinstance(factor, bool) or not isinstance(factor, int) or factor < 1:
        raise EnvstrataError(f"downsample factor must be a positive integer, got {factor!r}")
    batch, single = as_batch(x)
    b, c, h, w = batch.shape
    if h % factor or w % factor:
        raise EnvstrataError(f"cannot downsample a {w}x{h} map by {factor}: not a divisor of both sides")
    omega = row_solid_angles(h, w, device=x.device)  # (H,)
    weighted = batch.double() * omega[:, None]
    power = weighted.reshape(b, c, h // factor, factor, w // factor, factor).sum(dim=(3, 5))
    omega_out = row_solid_angles(h // factor, w // factor, device=x.device)
    out = (power / omega_out[:, None]).to(x.dtype)
    return out[0] if single else out


def probe_to_equirect(probe: torch.Tensor, height: int) -> torch.Tensor:
    """Convert a Debevec angular-map light probe (3, S, S) to an equirectangular (3, H, 2H) map.

    Angular map (Debevec's ``*_probe`` files): for a direction (Dx, Dy, Dz) with the
    probe's centre looking along +Dz, r = acos(Dz) / (π·sqrt(Dx² + Dy²)) and the image
    point (u, v) = (Dx·r, Dy·r) ∈ [−1, 1]², u to the right, v up. We place the probe's
    centre at φ = π (direction +Z of this project's convention, the middle of the
    lat-long map) with +Y up, and sample the probe bilinearly at each pixel centre.
    Radiance is resampled, not integrated, so power matches only up to resampling error.
    """
    check_radiance(probe, "probe_to_equirect", batch=False, equirect=False)
    check_size(height, 2 * height if isinstance(height, int) else height, "probe_to_equirect")
    if probe.shape[1] != probe.shape[2]:
        raise EnvstrataError(f"an angular light probe must be a square (3, S, S) image, got {tuple(probe.shape)}")
    d = directions(height, 2 * height, device=probe.device, dtype=torch.float64)
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    # Probe axes: right = −X of ours (so that looking along +Z, +X is on the left as seen
    # from inside the sphere, as in Debevec's files), up = +Y, forward = +Z.
    px, py, pz = -dx, dy, dz
    planar = torch.sqrt(px * px + py * py)
    r = torch.where(
        planar > 1e-12, torch.acos(pz.clamp(-1.0, 1.0)) / (math.pi * planar.clamp_min(1e-12)), torch.zeros_like(planar)
    )
    u = px * r
    v = py * r
    # grid_sample: x right, y down, both in [-1, 1] with align_corners=False.
    grid = torch.stack([u, -v], dim=-1)[None].to(probe.dtype if probe.is_floating_point() else torch.float32)
    src = probe[None].to(grid.dtype)
    out = torch.nn.functional.grid_sample(src, grid, mode="bilinear", padding_mode="border", align_corners=False)
    return out[0].to(torch.float32)


def content_hash(radiance: torch.Tensor) -> str:
    """sha256 of a map's shape and float32 pixels: the key of every per-map cache."""
    data = radiance.detach().float().cpu().contiguous().numpy()
    return hashlib.sha256(repr(tuple(data.shape)).encode() + data.tobytes()).hexdigest()


# --------------------------------------------------------------------------- batch type


@dataclass
class EnvMapBatch:
    """A batch of equirectangular frames: ``radiance`` (B, 3, H, W) float32 plus names.

    Construct from a (3, H, W) map, a (B, 3, H, W) tensor, or a list of (3, H, W) maps
    (all of one size). The tensor stays on the device it was given on.
    """

    radiance: torch.Tensor
    names: list[str] = field(default_factory=list)

    def __post_init__(self):
        if isinstance(self.radiance, (list, tuple)):
            if not self.radiance:
                raise EnvstrataError("an environment-map batch needs at least one frame")
            for frame in self.radiance:
                check_radiance(frame, "environment map", batch=False)
            shapes = {tuple(t.shape) for t in self.radiance}
            if len(shapes) != 1:
                raise EnvstrataError(f"frames of one batch must share a size, got {sorted(shapes)}")
            self.radiance = torch.stack(list(self.radiance))
        check_radiance(self.radiance, "environment map")
        batch, _ = as_batch(self.radiance)
        check_map_shape(batch.shape, what="environment map")
        if batch.dtype != torch.float32:
            batch = batch.float()
        self.radiance = batch.detach()  # lights are no differentiable function of the map
        if not self.names:
            self.names = [f"frame_{i:04d}" for i in range(batch.shape[0])]
        if len(self.names) != batch.shape[0]:
            raise EnvstrataError(f"{len(self.names)} names for a batch of {batch.shape[0]} frames")

    @classmethod
    def of(cls, x) -> "EnvMapBatch":
        """Accept an EnvMapBatch, a tensor or a list of tensors."""
        return x if isinstance(x, cls) else cls(x)

    def __len__(self) -> int:
        return self.radiance.shape[0]

    def __getitem__(self, index: int) -> torch.Tensor:
        return self.radiance[index]

    @property
    def height(self) -> int:
        return self.radiance.shape[-2]

    @property
    def width(self) -> int:
        return self.radiance.shape[-1]

    @property
    def device(self) -> torch.device:
        return self.radiance.device

    def to(self, device) -> "EnvMapBatch":
        return EnvMapBatch(self.radiance.to(device), list(self.names))

    def directions(self, dtype=torch.float32) -> torch.Tensor:
        return directions(self.height, self.width, device=self.device, dtype=dtype)

    def solid_angles(self) -> torch.Tensor:
        return solid_angles(self.height, self.width, device=self.device)

    def luminance(self) -> torch.Tensor:
        return luminance(self.radiance)

    def total_power(self) -> torch.Tensor:
        return total_power(self.radiance)

    def rotate(self, degrees: float) -> "EnvMapBatch":
        return EnvMapBatch(rotate(self.radiance, degrees), list(self.names))

    def downsample(self, factor: int) -> "EnvMapBatch":
        return EnvMapBatch(downsample(self.radiance, factor), list(self.names))
