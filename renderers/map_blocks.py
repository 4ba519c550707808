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
        """(S, ...) float64: per-block sums (:meth:`block_sums`, :meth:`lobe_moments`) added up over each superblock."""
        counts = torch.diff(self.super_first.long()).to(block_sums.device)
        owner = torch.repeat_interleave(torch.arange(len(counts), device=block_sums.device), counts)
        out = torch.zeros(len(counts), *block_sums.shape[1:], dtype=torch.float64, device=block_sums.device)
        return out.index_add_(0, owner, block_sums).contiguous()

    def lobe_moments(self, power: torch.Tensor, degree: int, chunk: int = 1 << 15) -> torch.Tensor:
        """(B, M, 3) float64 moments Σ_k E_k ω_k^α over each block of the (L, 3) light ``power``,
        for the M monomials ω^α = x^a y^b z^c of ``degree`` (:func:`monomial_exponents`' order)."""
        dirs = self.directions.to(power.device)
        sizes = torch.diff(self.block_first.long())
        out = torch.zeros(self.blocks, (degree + 1) * (degree + 2) // 2, 3, dtype=torch.float64, device=power.device)
        if bool((sizes == sizes[0]).all()):  # equal blocks: one batched product per chunk of blocks
            size = int(sizes[0])
            for first in range(0, self.blocks, max(1, chunk // size)):
                last = min(self.blocks, first + max(1, chunk // size))
                lights = slice(first * size, last * size)
                mono = monomials(dirs[lights].double(), degree).view(last - first, size, -1)
                out[first:last] = torch.bmm(mono.transpose(1, 2), power[lights].view(last - first, size, 3))
            return out
        block_of = self.block_of.to(power.device)
        for first in range(0, dirs.shape[0], chunk):  # in chunks: (lights, M, 3) would not fit for big maps
            mono = monomials(dirs[first : first + chunk].double(), degree)
            out.index_add_(0, block_of[first : first + chunk], mono[:, :, None] * power[first : first + chunk, None, :])
        return out


def monomial_exponents(degree: int) -> torch.Tensor:
    """(M, 3) int64 exponents (a, b, c) with a + b + c = ``degree``: M = (degree + 1)(degree + 2)/2 monomials."""
    return torch.tensor(
        [(a, b, degree - a - b) for a in range(degree, -1, -1) for b in range(degree - a, -1, -1)], dtype=torch.int64
    )


def monomials(points: torch.Tensor, degree: int) -> torch.Tensor:
    """(N, M) float64 x^a y^b z^c of (N, 3) ``points``, in the order of :func:`monomial_exponents`."""
    ones = torch.ones(points.shape[0], 3, 1, dtype=points.dtype, device=points.device)
    powers = torch.cumprod(torch.cat([ones, points[:, :, None].expand(-1, -1, degree)], dim=2), dim=2)
    x, y_down, z = powers[:, 0], powers[:, 1].flip(1), powers[:, 2]  # y_down: y^degree .. y^0
    # For each a (degree down to 0): x^a · y^b z^c with b = degree − a .. 0 and c = 0 .. degree − a.
    return torch.cat([x[:, a : a + 1] * y_down[:, a:] * z[:, : degree - a + 1] for a in range(degree, -1, -1)], dim=1)


def lobe_coefficients(mirror: torch.Tensor, normal: torch.Tensor, shininess: int) -> torch.Tensor:
    """(P, M) float64 c_α with (m·ω)^ns (n·ω) = Σ_α c_α ω^α over the M monomials of degree ns + 1
    (:func:`monomial_exponents`' order), for each point's mirror direction m and normal n (P, 3).

    By the multinomial theorem (m·ω)^ns = Σ_{|β| = ns} ns!/β! m^β ω^β; the factor (n·ω) =
    Σ_j n_j ω_j moves each term up one degree: c_{β + e_j} += n_j ns!/β! m^β.
    """
    lower = monomial_exponents(shininess)
    terms = monomials(mirror, shininess) * torch.tensor(
        [math.factorial(shininess) / math.prod(math.factorial(e) for e in row) for row in lower.tolist()],
        dtype=torch.float64,
        device=mirror.device,
    )
    index = {tuple(row): k for k, row in enumerate(monomial_exponents(shininess + 1).tolist())}
    out = torch.zeros(mirror.shape[0], len(index), dtype=torch.float64, device=mirror.device)
    for j in range(3):
        step = [0, 0, 0]
        step[j] = 1
        target = torch.tensor(
            [index[tuple(b + s for b, s in zip(row, step))] for row in lower.tolist()], device=mirror.device
        )
        out.index_add_(1, target, terms * normal[:, j : j + 1])
    return out


def _cones(dirs: torch.Tensor, member: torch.Tensor, count: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Bounding cone of the unit ``dirs`` of each of ``count`` sets: (count, 4) axis + sin, (count,) cos."""
    d = dirs.double()
    axis = torch.zeros(count, 3, dtype=torch.float64, device=d.device).index_add_(0, member, d)
    axis = axis / axis.norm(dim=1, keepdim=True).clamp_min(1e-300)
    cos = (d * axis[member]).sum(dim=1).clamp(-1.0, 1.0)
    angle = torch.zeros(count, dtype=torch.float64, device=d.device).scatter_reduce_(
        0, member, torch.acos(cos), reduce="amax", include_self=True
    )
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
    nbj = -(-width // block)
    si, sj = bi // group, bj // group
    nsj = -(-nbj // group)
    # Sort pixels by (superblock, block inside it, row, column).
    sort_key = (
        ((si * nsj + sj) * (group * group) + (bi % group) * group + (bj % group)) * (block * block)
        + (rows % block) * block
        + (cols % block)
    )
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
    out = MapBlocks(
        height,
        width,
        block,
        group,
        order.to(device),
        dirs.contiguous().to(device),
        block_first.to(device),
        super_first.to(device),
        block_cone.to(device),
        block_cos.to(device),
        super_cone.to(device),
        super_cos.to(device),
        block_of.to(device),
    )
    with _LOCK:
        _CACHE[key] = out
    return out


_LOCK = threading.Lock()
_CACHE: dict = {}
