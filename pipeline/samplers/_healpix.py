"""HEALPix in the NESTED scheme (Górski et al. 2005, ApJ 622:759), vectorised in torch.

The sphere is cut into 12 equal-area base quadrilaterals; each is split into 4 equal-area
children, recursively, so level (order) k has 12·4^k cells of solid angle 4π/(12·4^k).
In NESTED numbering the children of cell p at level k are 4p … 4p+3 at level k+1, so a
cell at level k covers the contiguous range [p·4^(K−k), (p+1)·4^(K−k)) of level-K cells:
the hierarchy the spherical Q²-tree needs, with tree sums as reshapes.

Angles are this project's (θ polar from +Y, φ azimuth); HEALPix's z is cos θ. Formulas
follow healpix_base.cc (``loc2pix`` / ``pix2loc`` and ``xyf2nest`` / ``nest2xyf``).
"""

from __future__ import annotations

import math

import torch

_JRLL = (2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4)  # ring of each face's southernmost corner, in units of nside
_JPLL = (1, 3, 5, 7, 0, 2, 4, 6, 1, 3, 5, 7)  # longitude of each face's centre, in units of π/4


_SPREAD = (
    (16, 0x0000FFFF0000FFFF),
    (8, 0x00FF00FF00FF00FF),
    (4, 0x0F0F0F0F0F0F0F0F),
    (2, 0x3333333333333333),
    (1, 0x5555555555555555),
)


def _spread_bits(v: torch.Tensor) -> torch.Tensor:
    """Interleave zeros between the low 32 bits of v (int64): bit i moves to bit 2i."""
    for shift, mask in _SPREAD:
        v = (v | (v << shift)) & mask
    return v


def _compress_bits(v: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`_spread_bits`: bit 2i moves to bit i (odd bits are dropped)."""
    v = v & _SPREAD[-1][1]
    for shift, mask in (
        (1, _SPREAD[3][1]),
        (2, _SPREAD[2][1]),
        (4, _SPREAD[1][1]),
        (8, _SPREAD[0][1]),
        (16, 0xFFFFFFFF),
    ):
        v = (v | (v >> shift)) & mask
    return v


def ang2pix_nest(order: int, theta: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
    """NESTED index (int64) at level ``order`` of the cell containing each direction (θ, φ)."""
    nside = 1 << order
    z = torch.cos(theta.double())
    za = z.abs()
    tt = torch.remainder(phi.double(), 2.0 * math.pi) / (0.5 * math.pi)  # in [0, 4)

    # Equatorial belt |z| ≤ 2/3.
    t1 = nside * (0.5 + tt)
    t2 = nside * (z * 0.75)
    jp = (t1 - t2).floor().long()  # index of the ascending edge line
    jm = (t1 + t2).floor().long()  # index of the descending edge line
    ifp, ifm = jp // nside, jm // nside
    face_eq = torch.where(ifp == ifm, ifp | 4, torch.where(ifp < ifm, ifp, ifm + 8))
    ix_eq = jm & (nside - 1)
    iy_eq = nside - (jp & (nside - 1)) - 1

    # Polar caps |z| > 2/3.
    ntt = tt.floor().long().clamp_max(3)
    tp = tt - ntt
    tmp = nside * torch.sqrt(3.0 * (1.0 - za))
    jp_p = (tp * tmp).floor().long().clamp_max(nside - 1)
    jm_p = ((1.0 - tp) * tmp).floor().long().clamp_max(nside - 1)
    north = z >= 0
    face_p = torch.where(north, ntt, ntt + 8)
    ix_p = torch.where(north, nside - jm_p - 1, jp_p)
    iy_p = torch.where(north, nside - jp_p - 1, jm_p)

    equatorial = za <= 2.0 / 3.0
    face = torch.where(equatorial, face_eq, face_p)
    ix = torch.where(equatorial, ix_eq, ix_p)
    iy = torch.where(equatorial, iy_eq, iy_p)
    return (face << (2 * order)) + _spread_bits(ix) + (_spread_bits(iy) << 1)


def pix2ang_nest(order: int, pix: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Centre (θ, φ) of NESTED cells ``pix`` (int64) at level ``order``."""
    nside = 1 << order
    npface = nside * nside
    face = pix // npface
    local = pix & (npface - 1)
    ix = _compress_bits(local)
    iy = _compress_bits(local >> 1)
    jrll = torch.tensor(_JRLL, device=pix.device)[face]
    jpll = torch.tensor(_JPLL, device=pix.device)[face]
    jr = jrll * nside - ix - iy - 1  # ring index, 1 … 4·nside − 1

    north, south = jr < nside, jr > 3 * nside
    nr = torch.where(north, jr, torch.where(south, 4 * nside - jr, torch.full_like(jr, nside)))
    nr_d = nr.double()
    z = torch.where(
        north,
        1.0 - nr_d**2 / (3.0 * npface),
        torch.where(south, nr_d**2 / (3.0 * npface) - 1.0, (2 * nside - jr).double() * (2.0 / (3.0 * nside))),
    )
    tmp = jpll * nr + ix - iy
    tmp = torch.where(tmp < 0, tmp + 8 * nr, tmp)
    phi = (math.pi / 4.0) * tmp.double() / nr_d
    return torch.acos(z.clamp(-1.0, 1.0)), torch.remainder(phi, 2.0 * math.pi)
