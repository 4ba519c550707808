"""The bookkeeping of a time sequence: which frame comes before which, unchanged frames, flicker.

Kept in memory while a run commits its frames in order: the frame loaded last (an unchanged
frame reuses its results) and the renders of the frame committed last (the next frame's
flicker is measured against them). Only the first frame after a resume, whose predecessor
was committed by an earlier run, reads that predecessor's renders back from the folder.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import torch

from pipeline import metrics

from .result_folder import ResultFolder
from .spec import Frame
from .units import FrameResult


@dataclass
class _Renders:
    """The renders a frame stored: each method's first run (M, H, W, 3), gt (H, W, 3), mask (H, W)."""

    name: str
    methods: list[str]
    renders: torch.Tensor
    gt: torch.Tensor
    mask: torch.Tensor
    npz: bytes


class FrameHistory:
    """Which frame precedes which in a time sequence, and what the run remembers of them."""

    def __init__(self, names: Sequence[str], temporal: bool, unchanged_tolerance: float):
        #: frame → the frame before it (empty outside a time sequence: sweep cells have none).
        self.previous: dict[str, str] = {b: a for a, b in zip(names, names[1:])} if temporal else {}
        self.unchanged_tolerance = unchanged_tolerance
        self._last_loaded: tuple[str, torch.Tensor] | None = None  # (name, radiance)
        self._last_committed: _Renders | None = None

    def loaded(self, frame: Frame, radiance: torch.Tensor) -> bool:
        """Record that ``frame`` was loaded; True when it repeats (within the tolerance) the
        frame before it, loaded just before."""
        repeat = self._repeats_previous(frame, radiance)
        self._last_loaded = (frame.name, radiance)
        return repeat

    def _repeats_previous(self, frame: Frame, radiance: torch.Tensor) -> bool:
        previous = self.previous.get(frame.name)
        if previous is None or self._last_loaded is None or self._last_loaded[0] != previous:
            return False
        if frame.overrides:
            return False
        before = self._last_loaded[1]
        if before.shape != radiance.shape:
            return False
        limit = self.unchanged_tolerance * float(before.abs().max())
        return float((radiance - before).abs().max()) <= limit

    def committed(self, result: FrameResult, methods: Sequence[str]) -> None:
        """Remember the renders ``result`` stored (``frames/<frame>.npz``), for the next frame."""
        firsts = [result.flat.index((m, 0)) for m in methods]
        self._last_committed = _Renders(
            result.name, list(methods), result.renders[firsts], result.gt, result.mask, result.npz
        )

    def reused(self, frame: str, source: str) -> None:
        """``frame`` stored the renders of ``source`` (an unchanged frame)."""
        last = self._last_committed
        if last is not None and last.name == source:
            self._last_committed = _Renders(frame, last.methods, last.renders, last.gt, last.mask, last.npz)

    def renders_npz(self, frame: str, folder: ResultFolder) -> bytes:
        """The ``frames/<frame>.npz`` bytes of ``frame``, from memory when it was committed last."""
        last = self._last_committed
        if last is not None and last.name == frame:
            return last.npz
        return folder.renders_npz(frame).read_bytes()

    def flicker(
        self,
        frame: str,
        images: torch.Tensor,
        gt: torch.Tensor,
        mask: torch.Tensor,
        flat: list,
        methods: Sequence[str],
        folder: ResultFolder,
    ) -> torch.Tensor | None:
        """Flicker of every render of ``frame`` against the previous frame's stored renders.

        Args:
            images: (S, H, W, 3) the renders of every (method, run) of ``flat``.
            gt: (H, W, 3) ``frame``'s ground truth; mask: (H, W) its object mask.

        Returns:
            (S,) the flicker of each render, or None when there is no previous frame to compare with.
        """
        previous = self.previous.get(frame)
        if previous is None:
            return None
        last = self._last_committed
        if last is not None and last.name == previous:
            stored = (last.methods, last.renders, last.gt, last.mask)
        else:  # committed by an earlier run
            stored = folder.read_renders(previous)
            if stored is None:
                return None
            stored = (stored[0], *(torch.from_numpy(a).to(t.device) for a, t in zip(stored[1:], (images, gt, mask))))
        prev_methods, prev_images, prev_gt, prev_mask = stored
        if prev_methods != list(methods) or tuple(prev_gt.shape) != tuple(gt.shape):
            return None
        # ``images`` holds every (method, run) of ``flat``; the stored renders are each method's first run.
        index = [prev_methods.index(m) for m, _ in flat]
        return metrics.flicker(
            images.permute(0, 3, 1, 2),
            prev_images[index].permute(0, 3, 1, 2),
            gt.permute(2, 0, 1),
            prev_gt.permute(2, 0, 1),
            mask & prev_mask,
        )
