"""Reading and writing HDR map files (sequences of them: :mod:`pipeline.core.sequences`).

``.exr`` goes through OpenEXR; ``.hdr``, ``.pfm``, ``.tif`` and every other format
through OpenImageIO. Maps come back as (3, H, W) float32 tensors of linear radiance
(8- and 16-bit formats such as PNG are linearised from sRGB, with a warning: they hold
display values, not radiance). Every problem is an :class:`~pipeline.core.errors.InputFileError`
whose message starts with the file it is about.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import OpenEXR
import OpenImageIO as oiio
import torch

from .atomic import atomic_path
from .envmap import check_map_shape
from .errors import EnvstrataError, InputFileError, first_line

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


def _exr_rgb(path: Path, names: list[str], layer: str | None) -> dict[str, str] | None:
    """The channel names holding R, G and B: the top-level ones, those of ``layer``, or those of
    the only layer that has all three; None when there are none. Refuses an ambiguous file."""
    layers: dict[str, dict[str, str]] = {}
    for name in names:
        prefix, _, component = name.rpartition(".")
        if component.upper() in ("R", "G", "B"):
            layers.setdefault(prefix, {})[component.upper()] = name
    complete = {prefix: found for prefix, found in layers.items() if len(found) == 3}
    listed = ", ".join(sorted(p or "(top level)" for p in complete)) or "none"
    if layer is not None:
        if layer not in complete:
            raise InputFileError(f"{path}: no layer {layer!r} with R, G and B channels; layers with RGB: {listed}")
        return complete[layer]
    if "" in complete:
        return complete[""]
    if len(complete) == 1:
        return next(iter(complete.values()))
    if len(complete) > 1:
        raise InputFileError(
            f"{path}: no top-level R, G, B channels and {len(complete)} layers hold RGB "
            f"({listed}); pick one with --layer NAME"
        )
    return None


def _read_exr(path: Path, layer: str | None = None, max_pixels: int | None = None) -> np.ndarray:
    try:
        # The header first: nothing is allocated for pixels until the file has passed every check.
        parts = OpenEXR.File(str(path), header_only=True).parts
        headers = [part.header for part in parts]
    except Exception as exc:  # OpenEXR raises plain RuntimeError/OSError for corrupt files
        raise InputFileError(f"{path}: not a readable OpenEXR file ({first_line(exc)})") from None
    header = headers[0]
    if header.get("type") in (OpenEXR.deepscanline, OpenEXR.deeptile):
        raise InputFileError(
            f"{path}: a deep OpenEXR file (several samples per pixel); flatten it to a scanline or tiled image first"
        )
    (x0, y0), (x1, y1) = (tuple(int(v) for v in corner) for corner in header["dataWindow"])
    check_pixel_count(path, x1 - x0 + 1, y1 - y0 + 1, max_pixels)
    names = [channel.name for channel in header.get("channels", [])]
    picked = _exr_rgb(path, names, layer)
    if picked is None:
        for k, other in enumerate(headers[1:], start=1):
            if _exr_rgb(path, [c.name for c in other.get("channels", [])], None) is not None:
                raise InputFileError(
                    f"{path}: part 0 has no R, G, B channels but part {k} "
                    f"({other.get('name', 'unnamed')!r}) has; this reader takes part 0 only: "
                    "write the map as the file's first part"
                )
        raise InputFileError(
            f"{path}: needs R, G and B channels, found {len(names)} channel(s): {', '.join(sorted(names))}"
        )
    try:
        with OpenEXR.File(str(path), separate_channels=True) as exr:
            # The channel arrays live only while the file is open: copy them out inside.
            channels = {c: np.array(exr.channels()[picked[c]].pixels) for c in "RGB"}
    except Exception as exc:
        raise InputFileError(f"{path}: not a readable OpenEXR file ({first_line(exc)})") from None
    if any(channels[c].dtype.kind in "iu" for c in "RGB"):
        log.warning("%s: integer (UINT) colour channels, read as radiance as they are", path)
    return np.stack([channels[c] for c in "RGB"], axis=-1)


def _read_oiio(path: Path, max_pixels: int | None = None) -> np.ndarray:
    config = oiio.ImageSpec()
    # PFM stores rows bottom-up; this OpenImageIO release only flips them when asked.
    config.attribute("pnm:pfmflip", 1)
    image = oiio.ImageInput.open(str(path), config)
    if image is None:
        raise InputFileError(f"{path}: not a readable image ({first_line(oiio.geterror())})")
    try:
        spec = image.spec()
        if spec.deep:
            raise InputFileError(f"{path}: a deep image (several samples per pixel); flatten it first")
        check_pixel_count(path, spec.width, spec.height, max_pixels)
        pixels = image.read_image(0, 0, 0, spec.nchannels, "float")
        error = image.geterror()
    finally:
        image.close()
    if pixels is None or error:
        raise InputFileError(f"{path}: corrupt or truncated image ({first_line(error) or 'no pixels read'})")
    pixels = np.asarray(pixels).reshape(spec.height, spec.width, spec.nchannels)
    if spec.nchannels < 3:
        raise InputFileError(f"{path}: needs 3 colour channels, found {spec.nchannels}")
    pixels = pixels[..., :3]
    if spec.format.basetype not in (oiio.FLOAT, oiio.HALF, oiio.DOUBLE):
        colour_space = spec.get_string_attribute("oiio:ColorSpace", "").lower()
        linear = "linear" in colour_space or "lin_" in colour_space
        log.warning(
            "%s: a %s image holds display values, not radiance (a dynamic range of at most %d:1)%s; "
            "an HDR map (EXR, HDR) gives real radiance",
            path,
            spec.format,
            2 ** (8 * spec.format.size()) - 1,
            "" if linear else ", linearised from sRGB",
        )
        if not linear:
            pixels = srgb_to_linear(pixels)
    return pixels


def srgb_to_linear(values: np.ndarray) -> np.ndarray:
    """The sRGB transfer function undone (IEC 61966-2-1): display values in [0, 1] to linear."""
    values = np.asarray(values, dtype=np.float32)
    return np.where(values <= 0.04045, values / 12.92, ((values + 0.055) / 1.055) ** 2.4).astype(np.float32)


#: The largest map read, in pixels (16384 × 8192: 1.5 GiB of float32 RGB). A header that claims
#: more is refused before any pixel is allocated; ``read_map(max_pixels=...)`` sets another bound.
MAX_PIXELS = 16384 * 8192


def check_pixel_count(path: Path, width: int, height: int, max_pixels: int | None = None) -> None:
    """Refuse a header whose size is empty, or larger than ``max_pixels`` (default MAX_PIXELS)."""
    limit = MAX_PIXELS if max_pixels is None else max_pixels
    if width < 1 or height < 1:
        raise InputFileError(f"{path}: the header claims an empty {width}x{height} image")
    if width * height > limit:
        raise InputFileError(
            f"{path}: the header claims {width}x{height} pixels, over the limit of {limit} pixels "
            f"({width * height * 12 / 2**30:.1f} GiB of float32 RGB); refused before reading"
        )


def image_size(path: str | os.PathLike) -> tuple[int, int]:
    """(width, height) of an image file, read from its header only (no pixels)."""
    path = _readable(Path(path))
    if path.suffix.lower() == ".exr":
        try:
            (x0, y0), (x1, y1) = (
                tuple(int(v) for v in corner)
                for corner in OpenEXR.File(str(path), header_only=True).parts[0].header["dataWindow"]
            )
        except Exception as exc:
            raise InputFileError(f"{path}: not a readable OpenEXR file ({first_line(exc)})") from None
        return x1 - x0 + 1, y1 - y0 + 1
    image = oiio.ImageInput.open(str(path))
    if image is None:
        raise InputFileError(f"{path}: not a readable image ({first_line(oiio.geterror())})")
    try:
        return image.spec().width, image.spec().height
    finally:
        image.close()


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


def _readable(path: Path) -> Path:
    """``path`` if it is a readable file, else a one-line error saying why not."""
    if not path.exists():
        if path.is_symlink():
            try:
                path.resolve(strict=True)
            except RuntimeError:
                raise InputFileError(f"{path}: a symbolic link loop") from None
            except OSError:
                pass
            raise InputFileError(f"{path}: a symbolic link to a missing file ({os.readlink(path)})")
        raise InputFileError(f"{path}: no such file")
    if path.is_dir():
        raise InputFileError(f"{path}: is a folder, not an image (use it as a sequence instead)")
    if not os.access(path, os.R_OK):
        raise InputFileError(f"{path}: permission denied")
    return path


def read_map(
    path: str | os.PathLike, sanitize: bool = False, layer: str | None = None, max_pixels: int | None = None
) -> LoadedMap:
    """Read one equirectangular map and validate it (3 channels, 2:1, finite, ≥ 0).

    Args:
        path: an image file; ``.exr`` via OpenEXR, anything else via OpenImageIO. An EXR is
            read from its top-level R, G, B channels, or those of its only RGB layer.
        sanitize: replace non-finite and negative pixels by 0 instead of failing.
        layer: the EXR layer to read (``beauty`` for ``beauty.R`` …) in a file with several.
        max_pixels: refuse, from the header alone, a larger image (default :data:`MAX_PIXELS`).

    Returns:
        a :class:`LoadedMap` with a (3, H, W) float32 tensor.
    """
    return read_image(path, sanitize, layer, max_pixels, equirectangular=True)


def read_image(
    path: str | os.PathLike,
    sanitize: bool = False,
    layer: str | None = None,
    max_pixels: int | None = None,
    equirectangular: bool = False,
) -> LoadedMap:
    """Read one RGB image (a rendering, of any size) as :func:`read_map` reads a map: finite and
    ≥ 0 unless ``sanitize``; ``equirectangular`` also requires 2:1 (what :func:`read_map` does)."""
    path = _readable(Path(path))
    if path.suffix.lower() == ".exr":
        pixels = _read_exr(path, layer, max_pixels)
    elif layer is not None:
        raise InputFileError(f"{path}: layer {layer!r} asked for, but only OpenEXR files have layers")
    else:
        pixels = _read_oiio(path, max_pixels)
    radiance = torch.from_numpy(np.ascontiguousarray(pixels, dtype=np.float32)).permute(2, 0, 1).contiguous()
    if equirectangular:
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
        log.warning(
            "%s: sanitize set %d pixel(s) to 0 (%d non-finite, %d negative)", path, changed, non_finite, negative
        )
        return LoadedMap(radiance, path, changed)
    return LoadedMap(radiance, path, 0)


def load(path: str | os.PathLike, sanitize: bool = False, layer: str | None = None) -> torch.Tensor:
    """Read one map as a (3, H, W) float32 torch tensor; see :func:`read_map`.

    ``path`` may also be a name from ``data_manifest.yaml`` (``load("grace")``), found under
    ``ENVSTRATA_DATA`` and checksum-verified, as on the command line. For numpy's (H, W, 3)
    layout: ``load(path).permute(1, 2, 0).numpy()``.
    """
    from . import data

    if not isinstance(path, (str, os.PathLike)):
        raise EnvstrataError(f"load: expected a file path or a data set name, got {type(path).__name__}")
    if not Path(path).exists() and str(path) in data.manifest():
        path = data.resolve(str(path))
    return read_map(path, sanitize=sanitize, layer=layer).radiance


# --------------------------------------------------------------------------- writing


def save(path: str | os.PathLike, image: torch.Tensor, half: bool = False, attributes: dict | None = None) -> None:
    """Write a (3, H, W) image atomically.

    ``.exr``: linear float32 (or float16 with ``half``) via OpenEXR, ZIP compressed, with
    ``attributes`` (name → str, int, float or a float32 array of 2 or 3: V2f/V3f) added to its
    header. LDR formats (``.png``, ``.jpg``, ...): values in [0, 1] are clamped and stored as
    8-bit, as given (apply a display mapping first). Other formats via OpenImageIO as float.
    """
    path = Path(path)
    if attributes and path.suffix.lower() != ".exr":
        raise EnvstrataError(f"{path}: header attributes are written to .exr files only")
    reserved = {"channels", "compression", "type", "dataWindow", "displayWindow"} & set(attributes or ())
    if reserved:
        raise EnvstrataError(f"{path}: header attribute(s) {sorted(reserved)} are set by the writer")
    if not isinstance(image, torch.Tensor) or image.dtype.is_complex:
        raise EnvstrataError(f"{path}: expected a real (3, H, W) torch.Tensor to write, got {type(image).__name__}")
    if image.dim() != 3 or image.shape[0] not in (1, 3, 4):
        raise EnvstrataError(f"{path}: expected a (3, H, W) image to write, got {tuple(image.shape)}")
    pixels = image.detach().float().cpu().permute(1, 2, 0).contiguous().numpy()
    suffix = path.suffix.lower()
    with atomic_path(path) as tmp:
        if suffix == ".exr":
            data = pixels.astype(np.float16 if half else np.float32)
            names = "RGBA"[: data.shape[-1]] if data.shape[-1] > 1 else "Y"
            channels = {name: np.ascontiguousarray(data[..., k]) for k, name in enumerate(names)}
            header = {**(attributes or {}), "compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
            with OpenEXR.File(header, channels) as exr:
                exr.write(tmp)
        else:
            _write_oiio(tmp, path, pixels, ldr=suffix in LDR_EXTENSIONS)


def read_attributes(path: str | os.PathLike) -> dict:
    """The header of an OpenEXR file (its first part) as a dict, no pixel read: the
    attributes :func:`save` wrote beside OpenEXR's own (``dataWindow``, ``channels``, …)."""
    path = _readable(Path(path))
    try:
        return dict(OpenEXR.File(str(path), header_only=True).parts[0].header)
    except Exception as exc:
        raise InputFileError(f"{path}: not a readable OpenEXR file ({first_line(exc)})") from None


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
