"""Sequences of map files: which files a spec names (a folder, a glob, a printf pattern), in
which order, and their maps one frame at a time, every frame the size of the first."""

from __future__ import annotations

import glob as globlib
import logging
import os
import re
from pathlib import Path
from typing import Iterator

import torch

from .errors import SequenceError
from .hdr_io import HDR_EXTENSIONS, load

log = logging.getLogger("envstrata")

_PRINTF = re.compile(r"%(0?)(\d*)d")


def sequence_files(spec: str | os.PathLike) -> list[Path]:
    """The frames of a sequence spec, sorted: a file, a folder, a glob, or a printf pattern.
    A file or folder that exists is taken as itself, even when its name looks like a
    pattern (``map[1].exr``, ``take[2]``).

    - a folder: every file in it with an HDR extension (``HDR_EXTENSIONS``);
    - a glob (``frames/*.exr``): the matches, sorted by name with numbers compared
      as numbers (``f2`` before ``f10``);
    - a printf pattern (``frames/frame_%04d.exr``): every file whose name is the pattern
      printed with some number (``%04d`` takes ``frame_0003``, not ``frame_3`` nor
      ``frame_00003``), sorted by frame number; gaps in the numbers are logged.

    A dangling or looping link among them is a frame too: loading it fails, naming it.
    """
    text = str(spec)
    if Path(text).is_file():
        return [Path(text)]
    if Path(text).is_dir():
        folder = Path(text)
        files = sorted(
            (p for p in folder.iterdir() if _is_frame_file(p) and p.suffix.lower() in HDR_EXTENSIONS), key=natural_key
        )
    elif _PRINTF.search(Path(text).name):
        folder = Path(text).parent
        fmt = _PRINTF.search(Path(text).name).group(0)
        head, tail = _PRINTF.split(Path(text).name, maxsplit=1)[0], _PRINTF.split(Path(text).name, maxsplit=1)[-1]
        pattern = re.compile(re.escape(head) + r"( *\d+)" + re.escape(tail) + r"$")
        if not folder.is_dir():
            raise SequenceError(f"{spec}: folder {folder} does not exist")
        # The width exactly as printf prints it: one file per number, never two spellings of one frame.
        numbered = sorted(
            (int(m.group(1)), folder / name)
            for name in os.listdir(folder)
            if (m := pattern.match(name)) and fmt % int(m.group(1)) == m.group(1)
        )
        _log_gaps(spec, [k for k, _ in numbered])
        files = [p for _, p in numbered]
    elif any(ch in text for ch in "*?["):
        files = sorted((Path(p) for p in globlib.glob(text)), key=natural_key)
        files = [p for p in files if _is_frame_file(p)]
    else:
        raise SequenceError(f"{spec}: no such file, folder or pattern")
    if not files:
        raise SequenceError(f"{spec}: the sequence has no frames")
    return files


def _is_frame_file(path: Path) -> bool:
    """A file, or a link that leads nowhere or to itself: kept as a frame, so that loading it
    fails naming the link and a run logs it as a bad frame instead of dropping it unseen."""
    return path.is_file() or (path.is_symlink() and not path.exists())


def _log_gaps(spec, numbers: list[int]) -> None:
    """Warn when consecutive frame numbers of a printf sequence jump (3 → 5: a frame missing?)."""
    jumps = [(a, b) for a, b in zip(numbers, numbers[1:]) if b - a > 1]
    if jumps:
        shown = ", ".join(f"{a} → {b}" for a, b in jumps[:3]) + (", ..." if len(jumps) > 3 else "")
        missing = sum(b - a - 1 for a, b in jumps)
        log.warning("%s: the frame numbers jump (%s): %d number(s) missing", spec, shown, missing)


def natural_key(name: str | os.PathLike) -> list:
    """Sort key of a file name that compares the numbers in it as numbers (``f2`` before ``f10``)."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", Path(name).name)]


def load_sequence(spec: str | os.PathLike, sanitize: bool = False) -> Iterator[tuple[str, torch.Tensor]]:
    """Yield ``(frame_name, (3, H, W) tensor)`` lazily, one frame at a time, in order.

    The frame name is the file's stem. Every frame must have the size of the first.
    """
    first_size: list = []
    for path in sequence_files(spec):
        radiance = load(path, sanitize=sanitize)
        check_same_size(path, radiance, first_size, spec)
        yield path.stem, radiance


def check_same_size(path: Path, radiance: torch.Tensor, first_size: list, spec) -> None:
    """Record the first frame's size in ``first_size``; later frames must match it."""
    size = tuple(radiance.shape[1:])
    if not first_size:
        first_size.append(size)
    elif size != first_size[0]:
        h, w = first_size[0]
        raise SequenceError(f"{path}: frame is {size[1]}x{size[0]} but the sequence {spec} started at {w}x{h}")
