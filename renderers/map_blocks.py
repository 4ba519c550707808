"""The lat-long map cut into blocks of pixels, each with a bounding cone, for the exact ground truth.

Every pixel of an H×W map is a light at its centre (:func:`pipeline.core.lights.pixel_lights`).
The exact ground truth (:mod:`renderers.exact`) visits the lights block by block: a
*block* is ``block``×``block`` pixels, a *superblock* ``group``×``group`` blocks. Each
holds the unit directions of its pixel centres inside a cone (axis a, half-angle α,
padded by :data:`CONE_MARGIN`), so one test decides for all of its lights whether they
are below a horizon, or outside an occluder's cone. Lights are stored block after block
(blocks superblock after superblock), so a block's lights are one contiguous range.

A cone of half-angle ≥ 90° − 0.06° says nothing: its sine and cosine are stored as the
sentinels 2 and −2, which make every test "undecided" (see :mod:`renderers.exact_kernels`).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import torch

from pipeline.core.envmap import directions, row_solid_angles

#: Pixels per block side (64 lights per block: two 32-bit visibility words).
BLOCK = 8
#: Blocks per superblock side.
GROUP = 8
#: Angle (radians) added to every cone: float32 rounding in the kernels' tests is far below it.
CONE_MARGIN = 1e-4
#: Largest usable padded half-angle; wider cones get the "undecided" sentinels.
WIDEST = math.pi / 2 - 1e-3


@dataclass(frozen=True)
class MapBlocks:
    """The light grid of an H×W map in blocks (see the module docstring); tensors on one device.

    Attributes:
        pixel: (L,) int64 flat pixel index i·W + j of each stored light.
        directions: (L, 3) float32 unit direction of each stored light (pixel centres).
        block_first: (B + 1,) int32, block b holds lights block_first[b] .. block_first[b+1] − 1.
        super_first: (S + 1,) int32, superblock s holds blocks super_first[s] .. super_first[s+1] − 1.
        block_cone, super_cone: (B, 4) / (S, 4) float32 axis xyz and sin α, then cos α in
            ``block_cos`` / ``super_cos`` (sentinels 2 / −2 for too wide a cone).
        block_of: (L,) int64 block of each stored light.
    """

    height: int
    width: int
    block: int
    group: int
    pixel: torch.Tensor
    directions: torch.Tensor
    block_first: torch.Tensor
    super_first: torch.Tensor
    block_cone: torch.Tensor
    block_cos: torch.Tensor
    super_cone: torch.Tensor
    super_cos: torch.Tensor
    block_of: torch.Tensor

    @property
    def blocks(self) -> int:
        return self.block_first.shape[0] - 1

    def power(self, radiance: torch.Tensor) -> torch.Tensor:
        """(L, 3) float64 power (radiance × solid angle) of each stored light of a (3, H, W) map."""
        omega = row_solid_angles(self.height, self.width, device=radiance.device)
        flat = (radiance.double() * omega[:, None]).reshape(3, -1).T
        return flat[self.pixel.to(radiance.device)]

    def block_sums(self, power: torch.Tensor) -> torch.Tensor:
        """(B, 3, 3) float64 Σ_k E_k ω_kᵀ over each block: row c is channel c, so that a
        block fully above the horizon of n gives Σ_k E_k (n·ω_k) = sums[b] @ n."""
        terms = power.double()[:, :, None] * self.directions.double().to(power.device)[:, None, :]
        out = torch.zeros(self.blocks, 3, 3, dtype=torch.float64, device=power.device)
        return out.index_add_(0, self.block_of.to(power.device), terms).contiguous()


    def super_sums(self, block_sums: torch.Tensor) -> torch.Tensor:
        """(S, 3, 3) float64: :meth:`block_sums` added up over each superblock."""
        counts = torch.diff(self.super_first.long()).to(block_sums.device)
        owner = torch.repeat_interleave(torch.arange(len(counts), device=block_sums.device), counts)
        out = torch.zeros(len(counts), 3, 3, dtype=torch.float64, device=block_sums.device)
        return out.index_add_(0, owner, block_sums).contiguous()


def _cones(dirs: torch.Tensor, member: torch.Tensor, count: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Bounding cone of the unit ``dirs`` of each of ``count`` sets: (count, 4) axis + sin, (count,) cos."""
    d = dirs.double()
    axis = torch.zeros(count, 3, dtype=torch.float64, device=d.device).index_add_(0, member, d)
    axis = axis / axis.norm(dim=1, keepdim=True).clamp_min(1e-300)
    cos = (d * axis[member]).sum(dim=1).clamp(-1.0, 1.0)
    angle = torch.zeros(count, dtype=torch.float64, device=d.device).scatter_reduce_(
        0, member, torch.acos(cos), reduce="amax", include_self=True)
    angle = angle + CONE_MARGIN
    too_wide = angle >= WIDEST
    sin_a = torch.where(too_wide, 2.0, torch.sin(angle))
    cos_a = torch.where(too_wide, -2.0, torch.cos(angle))
    cone = torch.cat([axis, sin_a[:, None]], dim=1).float().contiguous()
    return cone, cos_a.float().contiguous()


def map_blocks(height: int, width: int, device, block: int = BLOCK, group: int = GROUP) -> MapBlocks:
    """The blocks of an H×W light grid on ``device`` (cached: they depend only on the sizes)."""
    key = (height, width, block, group, str(torch.device(device)))
    with _LOCK:
        if key in _CACHE:
            return _CACHE[key]
    if block < 1 or block > 8 or group < 1:
        raise ValueError(f"block must be 1..8 pixels (64 lights at most) and group >= 1, got {block}, {group}")
    rows, cols = torch.meshgrid(torch.arange(height), torch.arange(width), indexing="ij")
    bi, bj = rows // block, cols // block
    nbi, nbj = -(-height // block), -(-width // block)
    si, sj = bi // group, bj // group
    nsj = -(-nbj // group)
    # Sort pixels by (superblock, block inside it, row, column).
    sort_key = (((si * nsj + sj) * (group * group) + (bi % group) * group + (bj % group)) * (block * block)
                + (rows % block) * block + (cols % block))
    order = torch.argsort(sort_key.reshape(-1))
    block_id = (bi * nbj + bj).reshape(-1)[order]
    super_id = (si * nsj + sj).reshape(-1)[order]
    # Renumber blocks in storage order.
    change = torch.ones_like(block_id, dtype=torch.bool)
    change[1:] = block_id[1:] != block_id[:-1]
    block_of = torch.cumsum(change.long(), 0) - 1
    n_blocks = int(block_of[-1]) + 1
    first_light = torch.nonzero(change).squeeze(1)
    block_first = torch.cat([first_light, torch.tensor([height * width])]).int()
    super_of_block = super_id[first_light]
    s_change = torch.ones_like(super_of_block, dtype=torch.bool)
    s_change[1:] = super_of_block[1:] != super_of_block[:-1]
    super_index = torch.cumsum(s_change.long(), 0) - 1
    super_first = torch.cat([torch.nonzero(s_change).squeeze(1), torch.tensor([n_blocks])]).int()
    dirs = directions(height, width, dtype=torch.float64).reshape(-1, 3).float()[order]  # as the lights upload them
    block_cone, block_cos = _cones(dirs, block_of, n_blocks)
    super_cone, super_cos = _cones(dirs, super_index[block_of], int(super_index[-1]) + 1)
    device = torch.device(device)
    out = MapBlocks(height, width, block, group, order.to(device), dirs.contiguous().to(device),
                    block_first.to(device), super_first.to(device), block_cone.to(device), block_cos.to(device),
                    super_cone.to(device), super_cos.to(device), block_of.to(device))
    with _LOCK:
        _CACHE[key] = out
    return out


_LOCK = threading.Lock()
_CACHE: dict = {}
