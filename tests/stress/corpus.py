"""A seeded adversarial corpus: the inputs that break numerics and parsers.

Users feed envstrata real HDR captures with suns at 1e5, black studios, broken files and
odd sizes. This module builds those inputs reproducibly for the stress tests
(``tests/stress``) and the memory benchmark (``benchmarks/bench_memory.py``):

- :func:`corpus`: valid (3, H, W) float32 maps that are hard on the numerics — all black,
  constant, one hot pixel at 1e3 … 1e30, a sun 1e6× its sky, float16-maximum values,
  NaN/±Inf/negative maps after sanitising, tiny and odd sizes (2×1, 4×2, 6×3, 8×4, 10×5),
  energy only at a pole or across the seam, denormals;
- :func:`dirty_map`: a map holding NaN, +Inf, −Inf and negative pixels (before sanitising);
- :func:`large_map`: a big smooth map for memory measurements (4096×2048 and friends);
- :func:`write_bad_files`: broken files on disk (truncated EXR/HDR, a PNG renamed .exr, …);
- :func:`write_sequence`: an EXR sequence with one corrupt frame in the middle;
- :func:`write_layered_exrs`: EXR files with layers, several parts, deep samples, or a
  header claiming a huge size.

Every generator takes a ``seed``; the same seed gives bit-identical maps and files.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from pipeline.core.hdr_io import sanitize_map, save

#: Radiance of the hot pixel in the ``hot_1eK`` maps.
HOT_VALUES = (1e3, 1e10, 1e20, 1e30)
#: Largest finite float16.
FLOAT16_MAX = float(torch.finfo(torch.float16).max)
#: A float32 subnormal (below the smallest normal float32, 1.18e-38).
DENORMAL = 1e-40


@dataclass(frozen=True)
class StressMap:
    """One corpus entry: a valid map (finite, ≥ 0, 2:1) that stresses the numerics."""

    name: str
    radiance: torch.Tensor  # (3, H, W) float32
    note: str

    @property
    def pixels(self) -> int:
        return self.radiance.shape[-2] * self.radiance.shape[-1]


def _generator(seed: int, salt: int) -> torch.Generator:
    # A distinct stream per map, so adding a map never changes the others.
    return torch.Generator().manual_seed(seed * 1_000_003 + salt)


def _random_map(height: int, g: torch.Generator) -> torch.Tensor:
    """Log-normal HDR noise, (3, H, 2H) float32: a generic map with a wide dynamic range."""
    return torch.exp(2.0 * torch.randn((3, height, 2 * height), generator=g, dtype=torch.float64)).float()


def _hot_pixel(height: int, value: float, g: torch.Generator) -> torch.Tensor:
    x = torch.zeros(3, height, 2 * height)
    row = int(torch.randint(height, (1,), generator=g))
    col = int(torch.randint(2 * height, (1,), generator=g))
    x[:, row, col] = value
    return x


def _sun(height: int, g: torch.Generator, ratio: float = 1e6) -> torch.Tensor:
    """A dim sky (radiance 0.5 … 1.5) with a 2×2-pixel sun ``ratio`` times brighter."""
    x = (0.5 + torch.rand((3, height, 2 * height), generator=g)).float()
    row = int(torch.randint(max(height // 2, 1), (1,), generator=g))  # upper hemisphere
    col = int(torch.randint(2 * height, (1,), generator=g))
    rows = [row, min(row + 1, height - 1)]
    cols = [col, (col + 1) % (2 * height)]
    for r in rows:
        for c in cols:
            x[:, r, c] = ratio
    return x


def dirty_map(height: int = 16, seed: int = 0) -> torch.Tensor:
    """A log-normal map with NaN, +Inf, −Inf and negative pixels (about 5 % each), (3, H, 2H).

    :func:`pipeline.core.hdr_io.read_map` rejects such a map unless ``sanitize`` is set; the corpus
    holds its sanitised version.
    """
    g = _generator(seed, 99)
    x = _random_map(height, g)
    kinds = torch.randint(20, (height, 2 * height), generator=g)
    x[:, kinds == 0] = float("nan")
    x[:, kinds == 1] = float("inf")
    x[:, kinds == 2] = float("-inf")
    x[:, kinds == 3] = -1.5
    x[1, kinds == 4] = float("nan")  # one bad channel in an otherwise good pixel
    return x


def corpus(seed: int = 0, height: int = 16) -> list[StressMap]:
    """The adversarial corpus: valid maps, most of size (3, ``height``, 2·``height``).

    ``height`` ≥ 13 keeps H·W ≥ 300, so every light count of the stress tests fits the
    full-size maps; the tiny maps (2×1 … 10×5) are fixed sizes whatever ``height`` is.
    """
    h, w = height, 2 * height
    maps: list[StressMap] = []

    def add(name: str, x: torch.Tensor, note: str) -> None:
        maps.append(StressMap(name, x.float().contiguous(), note))

    add("black", torch.zeros(3, h, w), "all black: zero power, nothing to importance-sample")
    add("constant", torch.ones(3, h, w), "constant radiance 1: every pixel ties")
    for k, value in enumerate(HOT_VALUES):
        add(
            f"hot_{value:.0e}".replace("+", ""),
            _hot_pixel(h, value, _generator(seed, 10 + k)),
            f"one hot pixel at {value:g} on black",
        )
    add("sun_1e6", _sun(h, _generator(seed, 20)), "a 2x2-pixel sun 1e6 times brighter than its sky")
    add(
        "float16_max",
        torch.full((3, h, w), FLOAT16_MAX, dtype=torch.float16),
        "every pixel at the float16 maximum 65504",
    )
    g = _generator(seed, 21)
    mixed = torch.where(torch.rand((1, h, w), generator=g) < 0.5, FLOAT16_MAX, torch.finfo(torch.float16).tiny)
    add(
        "float16_mixed",
        mixed.expand(3, h, w).to(torch.float16),
        "half the pixels at 65504, half at the smallest normal float16",
    )
    add("sanitized", sanitize_map(dirty_map(h, seed))[0], "NaN/+Inf/-Inf/negative pixels set to 0 by sanitize_map")
    for name, size in (("single_row_2x1", 1), ("tiny_4x2", 2), ("odd_6x3", 3), ("tiny_8x4", 4), ("odd_10x5", 5)):
        add(name, _random_map(size, _generator(seed, 30 + size)), f"a {2 * size}x{size} map")
    north = torch.zeros(3, h, w)
    north[:, 0, :] = 1e3
    add("pole_north", north, "all energy in the zenith row")
    south = torch.zeros(3, h, w)
    south[:, -1, :] = 1e3
    add("pole_south", south, "all energy in the nadir row")
    seam = torch.zeros(3, h, w)
    seam[:, h // 4 : 3 * h // 4, 0] = 1e2
    seam[:, h // 4 : 3 * h // 4, -1] = 1e2
    add("seam", seam, "energy in the first and last columns only (a source across the seam)")
    add("denormal", torch.full((3, h, w), DENORMAL), "every pixel a float32 subnormal (1e-40)")
    g = _generator(seed, 40)
    denormal_mix = torch.rand((3, h, w), generator=g) * 1e-38  # mostly subnormal
    denormal_mix[:, h // 2, w // 2] = 1.0
    add("denormal_mixed", denormal_mix, "subnormal noise with one pixel at 1")
    add("lognormal", _random_map(h, _generator(seed, 50)), "log-normal HDR noise (a generic busy map)")
    return maps


def large_map(height: int = 2048, seed: int = 0) -> torch.Tensor:
    """A big map for memory measurements: :func:`pipeline.core.synthetic.sky_with_sun`, (3, H, 2H)."""
    from pipeline.core.synthetic import sky_with_sun

    return sky_with_sun(height, seed=seed)


# --------------------------------------------------------------------------- broken files


def write_bad_files(folder: str | Path, seed: int = 0, height: int = 8) -> dict[str, Path]:
    """Write broken and hostile input files into ``folder``; return them by case name.

    Cases: ``truncated_exr``, ``truncated_hdr`` (the first half of valid files),
    ``png_as_exr`` (a valid PNG named .exr), ``empty_exr`` (0 bytes), ``wrong_aspect``
    (a valid 3:1 EXR), ``nonfinite_exr`` (a valid EXR holding NaN/Inf/negative pixels),
    ``text_as_hdr``, and lights files ``lights_*.json`` with a wrong shape, NaN entries,
    missing keys, a non-unit direction, a negative power, a count mismatch, a non-object
    top level, invalid JSON, a 400-digit integer, ``n`` infinite, 100 000 nested brackets,
    no lights, a string or a list for a size, a future schema version, labels that do not
    cover the map or name a missing light, bytes that are not UTF-8; ``pickle_npz`` (an .npz holding a pickled object array) and
    ``truncated_npz``.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    g = _generator(seed, 200)
    good = _random_map(height, g)
    files: dict[str, Path] = {}

    def truncated(name: str, suffix: str) -> None:
        whole = folder / f"whole_{name}{suffix}"
        save(whole, good)
        data = whole.read_bytes()
        whole.unlink()
        path = folder / f"{name}{suffix}"
        path.write_bytes(data[: len(data) // 2])
        files[name] = path

    truncated("truncated_exr", ".exr")
    truncated("truncated_hdr", ".hdr")
    png = folder / "picture.png"
    save(png, good.clamp(0, 1))
    files["png_as_exr"] = png.rename(folder / "png_as_exr.exr")
    files["empty_exr"] = folder / "empty_exr.exr"
    files["empty_exr"].write_bytes(b"")
    files["wrong_aspect"] = folder / "wrong_aspect.exr"
    save(files["wrong_aspect"], torch.ones(3, height, 3 * height))
    files["nonfinite_exr"] = folder / "nonfinite_exr.exr"
    save(files["nonfinite_exr"], dirty_map(height, seed))
    files["text_as_hdr"] = folder / "text_as_hdr.hdr"
    files["text_as_hdr"].write_text("#?RADIANCE\nthis is not a picture\n")

    valid = {
        "method": "stress",
        "n": 2,
        "width": 4,
        "height": 2,
        "directions": [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]],
        "power": [[1.0, 1.0, 1.0], [0.5, 0.5, 0.5]],
    }
    lights = {
        "lights_valid": valid,
        "lights_wrong_shape": {**valid, "directions": [[0.0, 1.0], [1.0, 0.0]]},
        "lights_nan": {**valid, "power": [[float("nan"), 1.0, 1.0], [0.5, 0.5, 0.5]]},
        "lights_inf": {**valid, "directions": [[0.0, float("inf"), 0.0], [1.0, 0.0, 0.0]]},
        "lights_missing_power": {k: v for k, v in valid.items() if k != "power"},
        "lights_not_unit": {**valid, "directions": [[0.0, 2.0, 0.0], [1.0, 0.0, 0.0]]},
        "lights_negative_power": {**valid, "power": [[-1.0, 1.0, 1.0], [0.5, 0.5, 0.5]]},
        "lights_count_mismatch": {**valid, "n": 3},
        "lights_length_mismatch": {**valid, "power": [[1.0, 1.0, 1.0]]},
        "lights_strings": {**valid, "power": [["1", "1", "1"], [0.5, 0.5, 0.5]]},
        "lights_top_level_list": [valid],
    }
    for name, payload in lights.items():
        files[name] = folder / f"{name}.json"
        # allow_nan: Python's json writes NaN/Infinity literals, which json.loads accepts.
        files[name].write_text(json.dumps(payload, allow_nan=True))
    files["lights_invalid_json"] = folder / "lights_invalid_json.json"
    files["lights_invalid_json"].write_text('{"directions": [[0, 1, 0]], "power": [[1, 1, 1]')
    hostile = {  # written as raw text: no JSON writer produces them
        "lights_huge_integer": '{"directions": [[%s, 0, 0]], "power": [[1, 1, 1]]}' % ("1" + "0" * 400),
        "lights_infinite_n": '{"n": Infinity, "directions": [[0, 1, 0]], "power": [[1, 1, 1]]}',
        "lights_deep_nesting": "[" * 100_000 + "]" * 100_000,
        "lights_no_lights": '{"n": 0, "directions": [], "power": []}',
    }
    odd_fields = {
        "lights_string_width": {**valid, "width": "wide"},
        "lights_list_height": {**valid, "height": [2]},
        "lights_future_version": {**valid, "schema": "envstrata.lights", "version": 99},
        "lights_short_labels": {**valid, "labels": {"runs": [0, 7]}},  # 7 of the 4x2 map's 8 pixels
        "lights_label_out_of_range": {**valid, "labels": {"runs": [0, 4, 2, 4]}},  # light 2 of 2
    }
    hostile.update({name: json.dumps(payload) for name, payload in odd_fields.items()})
    for name, text in hostile.items():
        files[name] = folder / f"{name}.json"
        files[name].write_text(text)
    files["lights_not_utf8"] = folder / "lights_not_utf8.json"
    files["lights_not_utf8"].write_bytes(b'{"method": "\xff\xfe", "directions": [[0, 1, 0]], "power": [[1, 1, 1]]}')

    files["pickle_npz"] = folder / "pickle_npz.npz"
    with open(files["pickle_npz"], "wb") as fh:
        np.savez(fh, directions=np.array([[0.0, 1.0, 0.0]]), power=np.array([{"evil": "object"}], dtype=object))
    whole = folder / "whole.npz"
    with open(whole, "wb") as fh:
        np.savez(fh, directions=np.zeros((50, 3)), power=np.zeros((50, 3)))
    data = whole.read_bytes()
    whole.unlink()
    files["truncated_npz"] = folder / "truncated_npz.npz"
    files["truncated_npz"].write_bytes(data[: len(data) // 2])
    return files


def write_sequence(
    folder: str | Path, frames: int = 5, corrupt: int | None = 2, height: int = 8, seed: int = 0
) -> list[Path]:
    """Write an EXR sequence ``frame_0000.exr`` … into ``folder``; frame ``corrupt`` is truncated.

    The good frames are seeded log-normal maps of size (3, ``height``, 2·``height``).
    Returns the frame paths in order.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(frames):
        path = folder / f"frame_{k:04d}.exr"
        save(path, _random_map(height, _generator(seed, 300 + k)))
        if k == corrupt:
            data = path.read_bytes()
            path.write_bytes(data[: len(data) // 3])
        paths.append(path)
    return paths


def write_layered_exrs(folder: str | Path, seed: int = 0, height: int = 8) -> dict[str, tuple[Path, dict]]:
    """EXR files whose RGB is not simply the R, G, B channels; by case name, (path, layers).

    ``layers`` maps each layer name ("" = top level) to the (3, H, 2H) map stored in it.
    Cases: ``two_layers`` (``beauty.*`` and ``specular.*``, no top level), ``top_and_layer``
    (top-level RGB beside ``specular.*``), ``one_layer`` (only ``beauty.*``), ``mixed``
    (``depth.R`` with top-level G and B), ``rgb_in_part_1`` (part 0 holds only Z, part 1 RGB),
    ``deep`` (a deep scanline file), ``huge_header`` (an 8×16 file whose header claims
    65536×32768 pixels).
    """
    import OpenEXR
    import OpenImageIO as oiio

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    g = _generator(seed, 400)
    maps = [_random_map(height, g).numpy() for _ in range(3)]
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}

    def channels(prefix: str, x: np.ndarray, components: str = "RGB") -> dict[str, np.ndarray]:
        return {prefix + c: np.ascontiguousarray(x["RGB".index(c)]) for c in components}

    files: dict[str, tuple[Path, dict]] = {}

    def write(name: str, chans: dict, layers: dict) -> None:
        path = folder / f"{name}.exr"
        OpenEXR.File(dict(header), chans).write(str(path))
        files[name] = (path, layers)

    write(
        "two_layers",
        {**channels("beauty.", maps[0]), **channels("specular.", maps[1])},
        {"beauty": maps[0], "specular": maps[1]},
    )
    write(
        "top_and_layer", {**channels("", maps[0]), **channels("specular.", maps[1])}, {"": maps[0], "specular": maps[1]}
    )
    write("one_layer", channels("beauty.", maps[2]), {"beauty": maps[2]})
    write("mixed", {**channels("depth.", maps[0], "R"), **channels("", maps[1], "GB")}, {})
    path = folder / "rgb_in_part_1.exr"
    OpenEXR.File(
        [
            OpenEXR.Part(dict(header), {"Z": np.ascontiguousarray(maps[0][0])}, name="depth"),
            OpenEXR.Part(dict(header), channels("", maps[1]), name="beauty"),
        ]
    ).write(str(path))
    files["rgb_in_part_1"] = (path, {})
    spec = oiio.ImageSpec(2 * height, height, 4, "float")
    spec.channelnames = ("R", "G", "B", "Z")
    spec.deep = True
    spec.z_channel = 3
    deep = oiio.ImageBuf(spec)
    for y in range(height):
        for x in range(2 * height):
            deep.set_deep_samples(x, y, 0, 1)
            for c in range(4):
                deep.set_deep_value(x, y, 0, c, 0, float(maps[0][min(c, 2), y, x]))
    path = folder / "deep.exr"
    if not deep.write(str(path)):
        raise RuntimeError(f"cannot write the deep EXR case: {deep.geterror()}")
    files["deep"] = (path, {})
    path = folder / "huge_header.exr"
    files["huge_header"] = (write_huge_header_exr(path, 65536, 32768, height), {})
    return files


def write_huge_header_exr(path: str | Path, width: int, height: int, stored_height: int = 8) -> Path:
    """A small valid EXR whose data and display windows are rewritten to claim width × height."""
    path = Path(path)
    save(path, torch.ones(3, stored_height, 2 * stored_height))
    data = bytearray(path.read_bytes())
    for name in (b"dataWindow", b"displayWindow"):
        tag = name + b"\x00box2i\x00" + (16).to_bytes(4, "little")
        at = data.index(tag) + len(tag)
        data[at : at + 16] = b"".join(v.to_bytes(4, "little", signed=True) for v in (0, 0, width - 1, height - 1))
    path.write_bytes(bytes(data))
    return path


def finite_relative_error(total: torch.Tensor, reference: torch.Tensor) -> float:
    """max_c |total_c − reference_c| / max_c |reference_c| (0 when both are all zero), float."""
    scale = float(reference.abs().max())
    diff = float((total - reference).abs().max())
    if scale == 0.0:
        return 0.0 if diff == 0.0 else math.inf
    return diff / scale
