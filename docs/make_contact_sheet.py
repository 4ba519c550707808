"""A contact sheet of the four scenes under one real map (their ground truth), left to right
ball, girl, tableset, tree, tone-mapped together with Eq. 4 of the paper:

    python -m docs.make_contact_sheet --map grace --out docs/scenes.png

``--map`` is a name from data_manifest.yaml (needs ENVSTRATA_DATA) or an image file.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

from pipeline.core import data, hdr_io, tonemap
from pipeline.core.errors import EnvstrataError
from renderers.ground_truth import ground_truth
from renderers.scenes import scene_names


def load_map(spec: str) -> torch.Tensor:
    """A manifest name (resolved under ENVSTRATA_DATA) or a file path, as a (3, H, W) map."""
    if spec in data.manifest() and not Path(spec).exists():
        return hdr_io.load(data.resolve(spec))
    return hdr_io.load(spec)


def contact_sheet(radiance: torch.Tensor, size: int = 192, resolution=(64, 32), device=None) -> torch.Tensor:
    """The four scenes' ground truths side by side, tone-mapped: (3, size, 4·size) in [0, 1]."""
    tiles = []
    for name in scene_names():
        image, _ = ground_truth(name, radiance, resolution=resolution, width=size, height=size, device=device)
        tiles.append(image.permute(2, 0, 1).cpu())
    return tonemap.tone_map(torch.cat(tiles, dim=2))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m docs.make_contact_sheet", description=__doc__.split("\n\n")[0])
    p.add_argument("--map", default="grace", help="manifest name or map file (default grace)")
    p.add_argument("--out", default="docs/scenes.png", help="output PNG (default docs/scenes.png)")
    p.add_argument("--size", type=int, default=192, help="pixels per scene tile (default 192)")
    p.add_argument("--gt-resolution", default="64x32", help="ground-truth light resolution WxH (default 64x32)")
    args = p.parse_args(argv)
    try:
        w, h = (int(v) for v in args.gt_resolution.lower().split("x"))
        t0 = time.perf_counter()
        sheet = contact_sheet(load_map(args.map), args.size, (w, h))
        hdr_io.save(args.out, sheet)
    except (EnvstrataError, ValueError) as exc:
        print(f"contact_sheet: error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.out}: {', '.join(scene_names())} under {args.map} ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
