"""What an INPUT may be — an image file, a sequence, a manifest name, a built-in map or a
``sunsky:`` day — and its frames, sizes and maps, read lazily."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Iterator

import torch

from pipeline.core import data, hdr_io, sequences, sunsky, synthetic
from pipeline.core.errors import EnvstrataError
from pipeline.experiments.spec import Frame

#: Height of a built-in synthetic map when the spec gives none.
DEFAULT_SYNTHETIC_HEIGHT = 128
INPUT_HELP = (
    "an image file, a sequence (folder, glob or printf pattern such as frame_%%04d.exr), "
    "a name from data_manifest.yaml (e.g. grace), a built-in map synthetic:sky|studio|flame[:HEIGHT], "
    "or a day of Mitsuba's sun and sky sunsky:LAT,LON,DATE[,STEP_MINUTES[,TURBIDITY]][:HEIGHT][:albedo=A][:tz=HOURS]"
)


def frame_sources(spec: str, sanitize: bool = False, layer: str | None = None) -> list[Frame]:
    """The frames of any INPUT the CLI accepts (see INPUT_HELP), in order, not yet loaded."""
    if spec.startswith("synthetic:"):
        return _synthetic(spec)
    if spec.startswith(sunsky.PREFIX):
        return _sunsky(spec)
    files = _input_files(spec)
    if len(files) == 1:
        name = spec if spec in data.manifest() and not Path(spec).exists() else files[0].stem
        return [Frame(name, lambda: hdr_io.load(files[0], sanitize=sanitize, layer=layer))]
    # Several files: load through load_sequence's checks, one frame at a time.
    first_size: list = []

    def loader(path):
        def load() -> torch.Tensor:
            radiance = hdr_io.load(path, sanitize=sanitize, layer=layer)
            sequences.check_same_size(path, radiance, first_size, spec)
            return radiance

        return load

    return [Frame(path.stem, loader(path)) for path in files]


def _input_files(spec: str) -> list[Path]:
    """The files of a file, sequence or manifest-name INPUT."""
    if spec in data.manifest() and not Path(spec).exists():
        return [data.resolve(spec)]
    return sequences.sequence_files(spec)


def load_maps(specs: list[str], sanitize: bool) -> list[tuple[str, torch.Tensor]]:
    """(name, map) of the first frame of each INPUT in ``specs``, loaded; the names must differ."""
    maps = []
    for spec in specs:
        first = frame_sources(spec, sanitize=sanitize)[0]
        maps.append((first.name, first.load()))
    names = [name for name, _ in maps]
    if len(set(names)) != len(names):
        raise EnvstrataError(f"two MAP arguments have the same name ({', '.join(names)}); rename one")
    return maps


def input_sizes(spec: str) -> list[tuple[int, int]]:
    """(H, W) of every frame of INPUT, from the file headers: no pixel is read."""
    if spec.startswith("synthetic:"):
        name, height = _synthetic_name(spec)
        return [(height, 2 * height)] * (synthetic.FLAME_FRAMES if name == "flame" else 1)
    if spec.startswith(sunsky.PREFIX):
        day = sunsky.parse_spec(spec)
        return [(day.height, 2 * day.height)] * len(sunsky.frames(day))
    return [hdr_io.image_size(path)[::-1] for path in _input_files(spec)]


def first_frame_size(spec: str) -> tuple[int, int] | None:
    """(H, W) of the first frame of INPUT whose header reads (None when none does; such frames fail
    in the run, naming themselves), from the header only."""
    if spec.startswith(("synthetic:", sunsky.PREFIX)):  # built-in frames: their size is in the spec
        return input_sizes(spec)[0]
    for path in _input_files(spec):
        try:
            return hdr_io.image_size(path)[::-1]
        except EnvstrataError:
            continue
    return None


def load_input(spec: str, sanitize: bool = False, layer: str | None = None) -> Iterator[tuple[str, torch.Tensor]]:
    """Yield ``(frame_name, (3, H, W) map)`` for any INPUT, loading lazily in order."""
    for source in frame_sources(spec, sanitize=sanitize, layer=layer):
        yield source.name, source.load()


def _synthetic_name(spec: str) -> tuple[str, int]:
    match = re.fullmatch(r"synthetic:(\w+)(?::(\d+))?", spec)
    name = match.group(1) if match else spec
    if not match or name not in synthetic.SYNTHETIC:
        raise EnvstrataError(f"{spec}: unknown built-in map; use synthetic:{'|'.join(synthetic.SYNTHETIC)}[:HEIGHT]")
    height = int(match.group(2) or DEFAULT_SYNTHETIC_HEIGHT)
    if height < 1:
        raise EnvstrataError(f"{spec}: height must be at least 1")
    if 2 * height * height > hdr_io.MAX_PIXELS:  # refused before anything is allocated, as a file's header
        largest = int((hdr_io.MAX_PIXELS // 2) ** 0.5)
        raise EnvstrataError(f"{spec}: a {2 * height}x{height} map is over the largest one read (height {largest})")
    return name, height


def _synthetic(spec: str) -> list[Frame]:
    name, height = _synthetic_name(spec)
    if name == "flame":
        count = synthetic.FLAME_FRAMES
        return [
            Frame(f"flame_{k:04d}", lambda k=k: synthetic.flame_frame(height, k / (count - 1))) for k in range(count)
        ]
    return [Frame(name, lambda: synthetic.SYNTHETIC[name](height))]


def _sunsky(spec: str) -> list[Frame]:
    """The frames of a ``sunsky:`` day, named by local time; each map computed when loaded."""
    day = sunsky.parse_spec(spec)
    sunsky.require_mitsuba()  # refused now, not at the first frame of a long run
    return [Frame(f.name, lambda f=f: sunsky.render_frame(day, f).radiance) for f in sunsky.frames(day)]
