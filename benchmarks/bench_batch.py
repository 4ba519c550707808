"""What a batch of frames gains per frame: the samplers on (B, 3, H, W) batches, B = 1, 4, 16.

The same F frames (a 1024×512 Poly Haven map turning by whole pixels and flickering a few per
cent, so that no frame is another's at its canonical seam) are sampled in batches of B: F / B calls of ``pipeline.samplers.sample``, a
temporal method handed the last frame of the batch before (``previous=``), as ``sequence``
does. Printed per method and B: CPU seconds per frame (process time, all threads) and wall
seconds per frame, the throughput against B = 1, the machine and the load average (a busy
machine inflates wall times, and CPU seconds somewhat).

Run:  ENVSTRATA_DATA=../shared/data python benchmarks/bench_batch.py [--frames 16] [--batches 1,4,16]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.core import data, hdr_io  # noqa: E402
from pipeline.samplers import get, sample  # noqa: E402
from pipeline.samplers.tmms import clear_cache  # noqa: E402

METHODS = ("tmms", "tmms_temporal", "median_cut", "q2tree")


def frames_of(radiance: torch.Tensor, count: int, pixels_per_frame: int) -> torch.Tensor:
    """(count, 3, H, W): the map turned by ``pixels_per_frame`` whole pixels a frame, its
    brightness flickering by a few per cent (a turn alone would give tmms the same frame at its
    canonical seam, and its segmentation cache would answer every frame after the first)."""
    gain = 1.0 + 0.05 * torch.sin(torch.arange(count, dtype=torch.float64))
    return torch.stack(
        [torch.roll(radiance, i * pixels_per_frame, dims=-1) * float(gain[i]) for i in range(count)]
    ).contiguous()


def run(frames: torch.Tensor, method: str, batch: int, n: int) -> tuple[float, float]:
    """CPU and wall seconds per frame for sampling ``frames`` in batches of ``batch``."""
    clear_cache()  # no segmentation reused from another B
    temporal = get(method).temporal
    previous = None
    cpu, wall = time.process_time(), time.perf_counter()
    for lo in range(0, len(frames), batch):
        chunk = frames[lo : lo + batch]
        lights = sample(chunk, n, method=method, **({"previous": previous} if temporal else {}))
        previous = (chunk[-1], lights[-1])
    return (time.process_time() - cpu) / len(frames), (time.perf_counter() - wall) / len(frames)


def measure(args) -> list[dict]:
    """One row per (method, B): the seconds per frame and the throughput against B = 1."""
    radiance = hdr_io.load(data.resolve(args.map))  # (3, H, W)
    if args.height:
        from pipeline.core.envmap import downsample

        radiance = downsample(radiance, radiance.shape[-2] // args.height)
    frames = frames_of(radiance, args.frames, args.pixels_per_frame)
    rows = []
    for method in args.methods.split(","):
        sample(frames[:2], args.n, method=method)  # compile / load every kernel before timing
        base = None
        for b in args.batches:
            cpu, wall = run(frames, method, b, args.n)
            base = base or (cpu, wall)
            rows.append(
                dict(
                    method=method,
                    batch=b,
                    cpu_per_frame=cpu,
                    wall_per_frame=wall,
                    cpu_gain=base[0] / cpu,
                    wall_gain=base[1] / wall,
                    load=os.getloadavg()[0],
                )
            )
            r = rows[-1]
            print(
                f"{method:14s} B={b:<3d} cpu {cpu:7.3f} s/frame  wall {wall:7.3f} s/frame  "
                f"throughput x{r['cpu_gain']:.2f} (cpu) x{r['wall_gain']:.2f} (wall) of B=1  load {r['load']:.1f}",
                flush=True,
            )
    return rows


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", default="adams_place_bridge")
    ap.add_argument("--frames", type=int, default=16, help="frames sampled at every B (a multiple of each B)")
    ap.add_argument("--batches", type=lambda s: [int(b) for b in s.split(",")], default=[1, 4, 16])
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--height", type=int, default=None, help="downsample the map to this height (quick runs)")
    ap.add_argument("--pixels-per-frame", type=int, default=2)
    return ap


def main() -> int:
    args = parser().parse_args()
    if data.data_root() is None:
        print("set ENVSTRATA_DATA (e.g. ../shared/data)")
        return 2
    if any(args.frames % b for b in args.batches):
        print(f"--frames {args.frames} must be a multiple of every B in {args.batches}")
        return 2
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, torch {torch.__version__}, "
        f"torch threads {torch.get_num_threads()}, load average {os.getloadavg()[0]:.2f}; "
        f"{args.frames} frames of {args.map}, N = {args.n}"
    )
    measure(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
