"""``ENVSTRATA_TINY=1``: every command at a tiny size, so that the README's examples run under test."""

from __future__ import annotations

from . import inputs
from .common import parse_size

#: ``ENVSTRATA_TINY=1``: every command at a tiny size (the README's examples under test, tests/test_readme_examples.py).
TINY_ENV = "ENVSTRATA_TINY"
#: The caps it sets: render side, lights, frames, sweep cells and seeds, the GT and a built-in map's height.
TINY = {"width": 16, "height": 16, "n": 8, "max_frames": 3, "angles": 2, "views": 2, "runs": 1}
TINY_GT = (32, 16)
TINY_N_RANGE = "8:16:8"
#: The least target error: a tiny map's every method (MCIS too) reaches it within its pixels.
TINY_TARGET_ERROR = 0.05


def apply_tiny(args) -> None:
    """Cap the sizes of a parsed command line in place (:data:`TINY`): ints above their cap come
    down to it, a sequence's frames to 3, a WxH GT to 32x16, bench's and the samples sweep's light
    counts to 8 and 16, a built-in map to 32x16, a target error up to 0.05, and JOD is left out. Nothing else changes, so a
    command that runs tiny runs at its real size too."""
    inputs.DEFAULT_SYNTHETIC_HEIGHT = TINY_GT[1]
    for key, cap in TINY.items():
        value = getattr(args, key, None)
        if key == "max_frames" and hasattr(args, key) and value is None:
            setattr(args, key, cap)
        elif isinstance(value, int) and not isinstance(value, bool) and value > cap:
            setattr(args, key, cap)
    if isinstance(getattr(args, "n", None), str):  # bench: "80,160,300"
        args.n = ",".join(dict.fromkeys(str(min(int(v), 16)) for v in args.n.split(",") if v.strip()))
    if getattr(args, "n_range", None):
        args.n_range = TINY_N_RANGE
    gt = getattr(args, "gt_resolution", None)
    if isinstance(gt, str) and gt.strip().lower() != "full":
        w, h = parse_size(gt, "--gt-resolution")
        args.gt_resolution = f"{min(w, TINY_GT[0])}x{min(h, TINY_GT[1])}"
    if hasattr(args, "no_jod"):
        args.no_jod = True
    if getattr(args, "target_error", None) is not None:
        args.target_error = max(args.target_error, TINY_TARGET_ERROR)
