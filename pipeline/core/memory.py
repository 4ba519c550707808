"""Peak-memory estimate of sampling a map, and the ``--max-memory`` budget check.

A 4096×2048 map is 100 MB of float32 radiance, but sampling it holds several float64
per-pixel arrays at once (tone-mapped features, mean-shift modes, strata labels, pixel
data). Rather than be killed by the kernel's OOM killer halfway through, ``envstrata
sample --max-memory SIZE`` refuses up front, with a one-line error, a request whose
estimated peak resident memory exceeds SIZE.

The model is linear in the pixel count: peak RSS ≈ ``BASE_BYTES`` (the interpreter with
torch, warp and the pipeline imported) + ``frames · H · W · BYTES_PER_PIXEL[method]``.
The coefficients are fitted, with margin, to the peak RSS that ``benchmarks/bench_memory.py``
measures (the README's "Performance" section has the figures and the fit); rerun it to
recalibrate on another machine or after the samplers change.
"""

from __future__ import annotations

import re

from .errors import EnvstrataError

GIB = 1024**3
MIB = 1024**2

#: Resident memory of a process that has imported the pipeline (torch, warp, numpy, scipy)
#: and compiled/loaded its kernels, with margin.
BASE_BYTES = 900 * MIB
#: Measured extra peak bytes per map pixel while sampling, by method (CPU, float64 work arrays).
BYTES_PER_PIXEL = {"tmms": 320}
#: Methods not measured yet use the largest measured figure.
DEFAULT_BYTES_PER_PIXEL = max(BYTES_PER_PIXEL.values())

_UNITS = {
    "": 1,
    "b": 1,
    "k": 1024,
    "kb": 1024,
    "kib": 1024,
    "m": MIB,
    "mb": MIB,
    "mib": MIB,
    "g": GIB,
    "gb": GIB,
    "gib": GIB,
    "t": 1024 * GIB,
    "tb": 1024 * GIB,
    "tib": 1024 * GIB,
}


def estimate_peak_bytes(height: int, width: int, frames: int = 1, method: str = "tmms") -> int:
    """Estimated peak resident bytes of sampling ``frames`` maps of ``width`` × ``height``."""
    if min(height, width, frames) < 1:
        raise EnvstrataError(f"cannot estimate memory for {frames} frame(s) of {width}x{height}")
    per_pixel = BYTES_PER_PIXEL.get(method, DEFAULT_BYTES_PER_PIXEL)
    return BASE_BYTES + frames * height * width * per_pixel


def check_memory_budget(height: int, width: int, budget_bytes: int, frames: int = 1, method: str = "tmms") -> int:
    """Raise :class:`EnvstrataError` when the estimated peak exceeds ``budget_bytes``.

    Returns the estimate (bytes) when it fits, so callers may log it.
    """
    if budget_bytes <= 0:
        raise EnvstrataError(f"--max-memory must be positive, got {budget_bytes} bytes")
    need = estimate_peak_bytes(height, width, frames, method)
    if need > budget_bytes:
        what = f"{frames} frames of {width}x{height}" if frames > 1 else f"a {width}x{height} map"
        raise EnvstrataError(
            f"sampling {what} with {method} needs about {format_bytes(need)}, over the --max-memory budget of "
            f"{format_bytes(budget_bytes)}; downsample the map or raise --max-memory"
        )
    return need


def parse_bytes(text: str) -> int:
    """Parse a size such as ``2G``, ``1.5GiB``, ``512M`` or ``1000000`` (bytes) into bytes."""
    match = re.fullmatch(r"\s*(\d+(?:\.\d*)?|\.\d+)\s*([a-zA-Z]*)\s*", str(text))
    unit = match.group(2).lower() if match else ""
    if not match or unit not in _UNITS:
        raise EnvstrataError(f"--max-memory must be a size such as 2G, 512M or 1.5GiB, got {text!r}")
    value = int(float(match.group(1)) * _UNITS[unit])
    if value <= 0:
        raise EnvstrataError(f"--max-memory must be positive, got {text!r}")
    return value


def format_bytes(n: int) -> str:
    """``n`` bytes as GiB or MiB with two significant decimals."""
    return f"{n / GIB:.2f} GiB" if n >= GIB else f"{n / MIB:.0f} MiB"
