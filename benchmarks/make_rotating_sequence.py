"""Write a sequence made by slowly rotating a real map about +Y.

    python benchmarks/make_rotating_sequence.py grace --frames 12 --pixels-per-frame 2 --out /tmp/grace_rot
    python benchmarks/make_rotating_sequence.py grace --frames 16 --pixels-per-frame 0.5 --out /tmp/grace_half

A whole number of pixels per frame gives exact rolls; a fraction gives the power-preserving
linear blend of pipeline.core.envmap.rotate (every frame blurred a little differently, as a
resampled capture would be). Frames are named frame_0000.exr, ...; feed the folder to
`envstrata sequence`. Used for the rotating-map runs of the sequence and temporal issues.
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cli.common import frame_sources  # noqa: E402
from pipeline.core import hdr_io  # noqa: E402
from pipeline.core.envmap import degrees_for_roll, downsample, rotate  # noqa: E402


def turning(radiance, frames: int, pixels_per_frame: float) -> list:
    """``frames`` copies of a (3, H, W) map, the k-th turned by k · ``pixels_per_frame`` pixels."""
    step = degrees_for_roll(1, radiance.shape[-1]) * pixels_per_frame
    return [rotate(radiance, k * step) for k in range(frames)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("map", help="a map file, manifest name or synthetic:NAME")
    parser.add_argument("--frames", type=int, default=12)
    parser.add_argument("--pixels-per-frame", type=float, default=2.0)
    parser.add_argument("--downsample", type=int, default=1, help="shrink the map by this factor first")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    radiance = frame_sources(args.map)[0].load()
    if args.downsample > 1:
        radiance = downsample(radiance, args.downsample)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for k, frame in enumerate(turning(radiance, args.frames, args.pixels_per_frame)):
        hdr_io.save(out / f"frame_{k:04d}.exr", frame)
    step = degrees_for_roll(1, radiance.shape[-1]) * args.pixels_per_frame
    print(f"{args.frames} frames, {abs(step):.4f} degrees per frame, in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
