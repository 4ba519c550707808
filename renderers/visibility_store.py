"""Where the exact ground truth keeps a view's shadow-ray answers: in memory, and on disk.

A view's visibility — which occluded blocks each pixel has (their count per pixel) and
their 64 bits each — depends on the scene, the camera, the image size and the light
grid (the map's size and block sizes), never on the map's pixels, its rotation about +Y
(the grid stays, the radiance turns) or the material. It is kept in memory (an LRU
within :data:`MEMORY_BYTES`) and as one compressed ``.npz`` per view under
``cache_dir/visibility`` (the ground truths' cache folder), keyed by a versioned
description of all of that, so that every later ground truth of the view casts no ray.
"""

from __future__ import annotations

import hashlib
import io
import json
import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import warp as wp

from pipeline.core.atomic import write_bytes_atomic
from pipeline.core.errors import DAMAGED_NPZ

#: Bump when a change alters which blocks get rays or their bits: old entries are then ignored.
VISIBILITY_VERSION = 1
#: Most bytes of visibility kept in memory.
MEMORY_BYTES = 1 << 30


@dataclass
class Visibility:
    """Occluded blocks per shaded pixel (rows, (P,) int32 torch) and their bits (2 uint32
    words per row, a warp array on the same device)."""

    rows: torch.Tensor
    bits: wp.array

    @property
    def nbytes(self) -> int:
        return self.rows.numel() * 4 + self.bits.capacity


_KEPT: "OrderedDict[str, Visibility]" = OrderedDict()
_LOCK = threading.Lock()


def digest(key: dict) -> str:
    return hashlib.sha256(json.dumps({"version": VISIBILITY_VERSION, **key}, sort_keys=True).encode()).hexdigest()[:32]


def forget() -> None:
    """Drop the in-memory entries (benchmarks and tests start cold)."""
    with _LOCK:
        _KEPT.clear()


def recall(key: dict, folder: Path | None, device: torch.device, warp_device: str) -> tuple[Visibility | None, str]:
    """The kept visibility of ``key`` and where it came from (``"memory"``, ``"disk"``);
    (None, "") when there is none. One read from ``folder`` is kept in memory too."""
    name = digest(key)
    with _LOCK:
        if name in _KEPT:
            _KEPT.move_to_end(name)
            return _KEPT[name], "memory"
    if folder is None:
        return None, ""
    path = folder / f"{name}.npz"
    if not path.is_file():
        return None, ""
    try:
        with np.load(path) as data:
            if json.loads(str(data["key"])) != _stored_key(key):
                return None, ""
            rows, bits = data["rows"].astype(np.int32), data["bits"].astype(np.uint32)
    except DAMAGED_NPZ:
        return None, ""  # a damaged entry is recomputed and overwritten
    if bits.shape[0] != max(2, 2 * int(rows.astype(np.int64).sum())):
        return None, ""
    vis = Visibility(torch.from_numpy(rows).to(device), wp.array(bits, dtype=wp.uint32, device=warp_device))
    _remember(name, vis)
    return vis, "disk"


def keep(key: dict, vis: Visibility, folder: Path | None) -> None:
    """Keep ``vis`` in memory and, with a ``folder``, on disk (atomically)."""
    name = digest(key)
    _remember(name, vis)
    if folder is None:
        return
    folder.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    np.savez_compressed(buffer, rows=vis.rows.cpu().numpy(), bits=vis.bits.numpy(), key=json.dumps(_stored_key(key)))
    write_bytes_atomic(folder / f"{name}.npz", buffer.getvalue())


def _stored_key(key: dict) -> dict:
    return json.loads(json.dumps({"version": VISIBILITY_VERSION, **key}, sort_keys=True))


def _remember(name: str, vis: Visibility) -> None:
    with _LOCK:
        _KEPT[name] = vis
        _KEPT.move_to_end(name)
        while len(_KEPT) > 1 and sum(v.nbytes for v in _KEPT.values()) > MEMORY_BYTES:
            _KEPT.popitem(last=False)
