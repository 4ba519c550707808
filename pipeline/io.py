"""Reading and writing HDR maps, single files and sequences of frames.

``.exr`` goes through OpenEXR; ``.hdr``, ``.pfm``, ``.tif`` and every other format
through OpenImageIO. Maps come back as (3, H, W) float32 tensors of linear radiance
(LDR formats such as PNG are returned as stored, without linearisation). Every problem
is an :class:`~pipeline.errors.InputFileError` or :class:`~pipeline.errors.SequenceError`
whose message starts with the file or sequence it is about.
"""

from __future__ import annotations

import glob as globlib
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np
import OpenEXR
import OpenImageIO as oiio
import torch

from .atomic import atomic_path
from .envmap import check_map_shape
from .errors import EnvstrataError, InputFileError, SequenceError, first_line

log = logging.getLogger("envstrata")

#: Extensions a directory sequence picks up (lower case).
HDR_EXTENSIONS = (".exr", ".hdr", ".pfm", ".tif", ".tiff")
#: Extensions written as 8-bit display images (values in [0, 1] expected).
LDR_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tga")


@dataclass
class LoadedMap:
    """A map read from disk and how many of its pixels ``sanitize`` had to change."""

    radiance: torch.Tensor  # (3, H, W) float32
    path: Path
    sanitized_pixels: int = 0


# --------------------------------------------------------------------------- reading


def _read_exr(path: Path) -> np.ndarray:
    try:
        with OpenEXR.File(str(path), separate_channels=True) as exr:
            # The channel arrays live only while the file is open: copy them out inside.
            channels = {name: np.array(channel.pixels) for name, channel in exr.channels().items()}
    except Exception as exc:  # OpenEXR raises plain RuntimeError/OSError for corrupt files
        raise InputFileError(f"{path}: not a readable OpenEXR file ({first_line(exc)})") from None
    # Accept plain R, G, B or layered names such as "beauty.R".
    by_suffix = {name.rsplit(".", 1)[-1].upper(): name for name in channels}
    if not all(c in by_suffix for c in "RGB"):
        raise InputFileError(
            f"{path}: needs R, G and B channels, found {len(channels)} channel(s): {', '.join(sorted(channels))}"
        )
    return np.stack([channels[by_suffix[c]] for c in "RGB"], axis=-1)


def _read_oiio(path: Path) -> np.ndarray:
    config = oiio.ImageSpec()
    # PFM stores rows bottom-up; this OpenImageIO release only flips them when asked.
    config.attribute("pnm:pfmflip", 1)
    image = oiio.ImageInput.open(str(path), config)
    if image is None:
        raise InputFileError(f"{path}: not a readable image ({first_line(oiio.geterror())})")
    try:
        spec = image.spec()
        pixels = image.read_image(0, 0, 0, spec.nchannels, "float")
        error = image.geterror()
    finally:
        image.close()
    if pixels is None or error:
        raise InputFileError(f"{path}: corrupt or truncated image ({first_line(error) or 'no pixels read'})")
    pixels = np.asarray(pixels).reshape(spec.height, spec.width, spec.nchannels)
    if spec.nchannels < 3:
        raise InputFileError(f"{path}: needs 3 colour channels, found {spec.nchannels}")
    return pixels[..., :3]


def count_bad_pixels(x: torch.Tensor) -> tuple[int, int]:
    """Number of pixels of a (3, H, W) map with a non-finite channel, and with a negative one."""
    non_finite = (~torch.isfinite(x)).any(dim=0)
    negative = (x < 0).any(dim=0) & ~non_finite
    return int(non_finite.sum()), int(negative.sum())


def sanitize_map(x: torch.Tensor) -> tuple[torch.Tensor, int]:
    """Replace NaN/±Inf by 0 and clamp negatives to 0; return the map and pixels changed."""
    non_finite, negative = count_bad_pixels(x)
    clean = torch.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0).clamp_min(0.0)
    return clean, non_finite + negative


def read_map(path: str | os.PathLike, sanitize: bool = False) -> LoadedMap:
    """Read one equirectangular map and validate it (3 channels, 2:1, finite, ≥ 0).

    Args:
        path: an image file; ``.exr`` via OpenEXR, anything else via OpenImageIO.
        sanitize: replace non-finite and negative pixels by 0 instead of failing.

    Returns:
        a :class:`LoadedMap` with a (3, H, W) float32 tensor.
    """
    path = Path(path)
    if not path.exists():
        raise InputFileError(f"{path}: no such file")
    if path.is_dir():
        raise InputFileError(f"{path}: is a folder, not an image (use it as a sequence instead)")
    if not os.access(path, os.R_OK):
        raise InputFileError(f"{path}: permission denied")
    pixels = _read_exr(path) if path.suffix.lower() == ".exr" else _read_oiio(path)
    radiance = torch.from_numpy(np.ascontiguousarray(pixels, dtype=np.float32)).permute(2, 0, 1).contiguous()
    try:
        check_map_shape(radiance.shape, what=str(path))
    except EnvstrataError as exc:
        raise InputFileError(str(exc)) from None
    non_finite, negative = count_bad_pixels(radiance)
    if non_finite or negative:
        if not sanitize:
            raise InputFileError(
                f"{path}: {non_finite} non-finite and {negative} negative pixel(s); "
                "pass --sanitize (sanitize=True) to set them to 0"
            )
        radiance, changed = sanitize_map(radiance)
        log.warning("%s: sanitize set %d pixel(s) to 0 (%d non-finite, %d negative)", path, changed, non_finite, negative)
        return LoadedMap(radiance, path, changed)
    return LoadedMap(radiance, path, 0)


def load(path: str | os.PathLike, sanitize: bool = False) -> torch.Tensor:
    """Read one map as a (3, H, W) float32 tensor; see :func:`read_map`."""
    return read_map(path, sanitize=sanitize).radiance


# --------------------------------------------------------------------------- sequences

_PRINTF = re.compile(r"%(0?)(\d*)d")


def sequence_files(spec: str | os.PathLike) -> list[Path]:
    """The frames of a sequence spec, sorted: a folder, a glob, or a printf pattern.

    - a folder: every file in it with an HDR extension (``HDR_EXTENSIONS``);
    - a glob (``frames/*.exr``): the matches, sorted by name with numbers compared
      as numbers (``f2`` before ``f10``);
    - a printf pattern (``frames/frame_%04d.exr``): every file whose name matches,
      sorted by frame number.
    """
    text = str(spec)
    if _PRINTF.search(Path(text).name):
        folder = Path(text).parent
        head, tail = _PRINTF.split(Path(text).name, maxsplit=1)[0], _PRINTF.split(Path(text).name, maxsplit=1)[-1]
        pattern = re.compile(re.escape(head) + r"(\d+)" + re.escape(tail) + r"$")
        if not folder.is_dir():
            raise SequenceError(f"{spec}: folder {folder} does not exist")
        numbered = [(int(m.group(1)), folder / name) for name in os.listdir(folder) if (m := pattern.match(name))]
        files = [p for _, p in sorted(numbered)]
    elif any(ch in text for ch in "*?["):
        files = sorted((Path(p) for p in globlib.glob(text)), key=natural_key)
        files = [p for p in files if p.is_file()]
    elif Path(text).is_dir():
        folder = Path(text)
        files = sorted((p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in HDR_EXTENSIONS), key=natural_key)
    elif Path(text).is_file():
        files = [Path(text)]
    else:
        raise SequenceError(f"{spec}: no such file, folder or pattern")
    if not files:
        raise SequenceError(f"{spec}: the sequence has no frames")
    return files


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
        raise SequenceError(
            f"{path}: frame is {size[1]}x{size[0]} but the sequence {spec} started at {w}x{h}"
        )


# --------------------------------------------------------------------------- writing


def save(path: str | os.PathLike, image: torch.Tensor, half: bool = False) -> None:
    """Write a (3, H, W) image atomically.

    ``.exr``: linear float32 (or float16 with ``half``) via OpenEXR, ZIP compressed.
    LDR formats (``.png``, ``.jpg``, ...): values in [0, 1] are clamped and stored as
    8-bit, as given (apply a display mapping first). Other formats via OpenImageIO as float.
    """
    path = Path(path)
    if image.dim() != 3 or image.shape[0] not in (1, 3, 4):
        raise EnvstrataError(f"{path}: expected a (3, H, W) image to write, got {tuple(image.shape)}")
    pixels = image.detach().float().cpu().permute(1, 2, 0).contiguous().numpy()
    suffix = path.suffix.lower()
    with atomic_path(path) as tmp:
        if suffix == ".exr":
            data = pixels.astype(np.float16 if half else np.float32)
            names = "RGBA"[: data.shape[-1]] if data.shape[-1] > 1 else "Y"
            channels = {name: np.ascontiguousarray(data[..., k]) for k, name in enumerate(names)}
            header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
            with OpenEXR.File(header, channels) as exr:
                exr.write(tmp)
        else:
            _write_oiio(tmp, path, pixels, ldr=suffix in LDR_EXTENSIONS)


def _write_oiio(tmp: str, path: Path, pixels: np.ndarray, ldr: bool) -> None:
    height, width, channels = pixels.shape
    out = oiio.ImageOutput.create(str(path))
    if out is None:
        raise EnvstrataError(f"{path}: no writer for this file type ({first_line(oiio.geterror())})")
    if ldr:
        data = np.clip(np.nan_to_num(pixels, nan=0.0), 0.0, 1.0)
        data = np.round(data * 255.0).astype(np.uint8)
        spec = oiio.ImageSpec(width, height, channels, "uint8")
    else:
        data = pixels.astype(np.float32)
        spec = oiio.ImageSpec(width, height, channels, "float")
    if not out.open(tmp, spec) or not out.write_image(data):
        message = first_line(out.geterror())
        out.close()
        raise EnvstrataError(f"{path}: cannot write ({message})")
    out.close()
