"""Light sets on a device: uploaded once, sorted by direction for the shadow rays, with the lobe table.

:func:`upload_lights` concatenates S light sets into one :class:`LightUpload` per device and
keeps it for later renders of the same sets; :func:`direction_order` gives the Hilbert-curve
order the shadow rays' packets follow; :func:`cosine_table` puts the lobe lights' cosine table
(:func:`pipeline.core.lobes.cosine_table`) on a device.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import torch
import warp as wp

from pipeline.core.lights import LightSet

_LOCK = threading.Lock()


@dataclass
class LightUpload:
    """Light sets concatenated on the device: (L, 3) directions and power, (S + 1,) offsets."""

    directions: torch.Tensor  # float32 (L, 3)
    power: torch.Tensor  # float32 (L, 3)
    set_start: torch.Tensor  # int32 (S + 1,)
    total_power: torch.Tensor  # float64 (S, 3), for the default ambient term
    sources: tuple  # the LightSet tensors, kept alive so their ids stay unique while cached
    sizes: tuple = ()  # lights per set, on the host
    lobes: torch.Tensor | None = None  # float32 (L, 4) per light :func:`lobe_terms` (light_model "lobe")
    _orders: dict = field(default_factory=dict, repr=False)

    @property
    def count(self) -> int:
        return self.set_start.shape[0] - 1

    def order(self, chunk_len: int) -> torch.Tensor:
        """(L,) int32 light indices, each set's chunks of ``chunk_len`` lights sorted by
        direction within themselves (see :func:`direction_order`); cached per chunk size."""
        if chunk_len not in self._orders:
            set_of = torch.repeat_interleave(
                torch.arange(self.count, device=self.directions.device),
                torch.as_tensor(self.sizes, device=self.directions.device),
            )
            local = torch.arange(len(set_of), device=set_of.device) - self.set_start[:-1].long()[set_of]
            self._orders[chunk_len] = direction_order(self.directions, set_of * (1 << 20) + local // chunk_len)
        return self._orders[chunk_len]


def direction_order(directions: torch.Tensor, segment: torch.Tensor) -> torch.Tensor:
    """Indices that sort unit ``directions`` (L, 3) along a Hilbert curve, within each ``segment`` id.

    The curve runs over the octahedral map of the sphere (1024² cells), so consecutive
    directions are close: a pixel's shadow rays in this order share most of their BVH
    traversal (see :mod:`renderers.bvh`). Only speed depends on the order, never a pixel.
    """
    d = directions.double()
    d = d / d.abs().sum(dim=1, keepdim=True).clamp_min(1e-300)
    x, y, z = d.unbind(1)
    u = torch.where(y >= 0, x, (1 - z.abs()) * torch.where(x >= 0, 1.0, -1.0))
    v = torch.where(y >= 0, z, (1 - x.abs()) * torch.where(z >= 0, 1.0, -1.0))
    n = 1024
    cx = ((u + 1) * 0.5 * (n - 1)).round().long().clamp(0, n - 1)
    cy = ((v + 1) * 0.5 * (n - 1)).round().long().clamp(0, n - 1)
    key = torch.zeros_like(cx)
    s = n // 2
    while s > 0:  # the classic xy → Hilbert index loop, all cells at once
        rx = (cx & s) > 0
        ry = (cy & s) > 0
        key += s * s * ((3 * rx.long()) ^ ry.long())
        flip = ~ry & rx
        cx, cy = torch.where(flip, n - 1 - cx, cx), torch.where(flip, n - 1 - cy, cy)
        cx, cy = torch.where(~ry, cy, cx), torch.where(~ry, cx, cy)
        s //= 2
    return torch.argsort(segment.long() * (n * n) + key, stable=True).int().contiguous()


#: How many times lights were copied to a device (tests check that sharing avoids copies).
UPLOAD_COUNT = 0
_UPLOADS: "OrderedDict[tuple, LightUpload]" = OrderedDict()
_UPLOAD_CACHE_SIZE = 8


def upload_lights(light_sets: Sequence[LightSet], device: torch.device) -> LightUpload:
    """Concatenate and copy light sets to ``device``, reusing an earlier copy of the same sets.

    The cache key is each tensor's identity and in-place version counter, so modifying a
    LightSet's tensors in place triggers a fresh upload.
    """
    global UPLOAD_COUNT
    key = (str(device),) + tuple(
        (id(ls.directions), ls.directions._version, id(ls.power), ls.power._version, _sharpness_key(ls))
        for ls in light_sets
    )
    with _LOCK:
        if key in _UPLOADS:
            _UPLOADS.move_to_end(key)
            return _UPLOADS[key]
    counts = [len(ls) for ls in light_sets]
    start = torch.tensor(np.concatenate([[0], np.cumsum(counts)]), dtype=torch.int32, device=device)
    dirs = torch.cat([ls.directions.to(device) for ls in light_sets]).float().contiguous()
    power = torch.cat([ls.power.to(device) for ls in light_sets])
    total = torch.stack([ls.power.to(device).sum(dim=0) for ls in light_sets])
    upload = LightUpload(
        dirs,
        power.float().contiguous(),
        start,
        total,
        tuple((ls.directions, ls.power, ls.sharpness) for ls in light_sets),
        tuple(counts),
        lobe_terms(torch.cat([_delta_or_sharpness(ls).to(device) for ls in light_sets])),
    )
    with _LOCK:
        UPLOAD_COUNT += 1
        _UPLOADS[key] = upload
        while len(_UPLOADS) > _UPLOAD_CACHE_SIZE:
            _UPLOADS.popitem(last=False)
    return upload


def _sharpness_key(ls: LightSet) -> tuple:
    return (None, 0) if ls.sharpness is None else (id(ls.sharpness), ls.sharpness._version)


def _delta_or_sharpness(ls: LightSet) -> torch.Tensor:
    """(N,) float64 lobe sharpness of a set; ∞ (deltas) for a set without lobes."""
    if ls.sharpness is None:
        return torch.full((len(ls),), float("inf"), dtype=torch.float64, device=ls.directions.device)
    return ls.sharpness


def lobe_terms(kappa: torch.Tensor) -> torch.Tensor:
    """(L, 4) float32 per lobe what the shading kernel needs of κ, computed once per light:
    κ (∞: a delta), its fractional row in the cosine table (log-spaced κ), A₃(κ), and its
    reach min(1, TABLE_REACH/√κ) (below n·μ = −reach the lobe lies wholly behind the horizon)."""
    from pipeline.core import lobes

    k = kappa.double()
    row = lobes.table_row(k)
    reach = torch.where(torch.isinf(k), torch.zeros_like(k), lobes.row_reach(k.clamp_min(1e-300)))
    return torch.stack([k, row, lobes.mean_resultant(k), reach], dim=1).float().contiguous()


_TABLES: dict = {}


def cosine_table(device: torch.device) -> list:
    """:func:`pipeline.core.lobes.cosine_table` as flat float32 device arrays (once per device)."""
    from pipeline.core.lobes import cosine_table as table

    key = str(device)
    with _LOCK:
        if key not in _TABLES:
            tensors = [t.to(device=device, dtype=torch.float32).reshape(-1).contiguous() for t in table()]
            _TABLES[key] = (tensors, [wp.from_torch(t) for t in tensors])  # the tensors kept alive with their views
        return _TABLES[key][1]
