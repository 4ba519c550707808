"""Benchmark of the paper's sampler (tmms) on the 1024×512 Poly Haven maps, N = 300.

Prints per-stage times (tone map, mean-shift, prune, split (Algorithm 1), extra_split (the
split to N), merge, lights), the total and the mean-shift segment count before pruning per
map, the scaling with resolution (512×256, 1024×512, 2048×1024: the 1k map
power-preservingly downsampled ×2, as is, and nearest-neighbour upsampled ×2), and, as a
peer for the filtering stage, OpenCV's ``pyrMeanShiftFiltering`` on the same 8-bit
tone-mapped input (opencv-python-headless, a benchmark-only dependency).

Run:  ENVSTRATA_DATA=../shared/data python benchmarks/bench_tmms.py [--maps K] [--repeat R]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.core import data, hdr_io  # noqa: E402
from pipeline.core.envmap import downsample  # noqa: E402
from pipeline.core.tonemap import tone_map  # noqa: E402
from pipeline.numerics.meanshift import DEFAULT_H_R, DEFAULT_H_S, mean_shift_segments  # noqa: E402
from pipeline.samplers import sample  # noqa: E402
from pipeline.samplers.tmms import clear_cache  # noqa: E402

STAGES = ("tonemap", "meanshift", "prune", "split", "extra_split", "merge", "lights")


def run_once(x: torch.Tensor, n: int) -> dict:
    clear_cache()
    cpu = time.process_time()
    timing = dict(sample(x, n, method="tmms")[0].timing_s)
    timing["cpu"] = time.process_time() - cpu  # process CPU seconds, all threads
    return timing


def best_of(x, n, repeat):
    runs = [run_once(x, n) for _ in range(repeat)]
    return min(runs, key=lambda t: t["total"])


def opencv_peer(x: torch.Tensor, sp: float, sr: float, repeat: int) -> float | None:
    try:
        import cv2
    except ImportError:
        return None
    img = (tone_map(x).permute(1, 2, 0).numpy() * 255 + 0.5).astype(np.uint8)[:, :, ::-1].copy()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        cv2.pyrMeanShiftFiltering(img, sp, sr)
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--maps", type=int, default=8, help="how many of the 1k maps")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--threads", type=int, default=None, help="torch (and warp CPU launch) threads")
    ap.add_argument("--no-scaling", action="store_true", help="skip the resolution scaling (its 2048x1024 is slow)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    if data.data_root() is None:
        print("set ENVSTRATA_DATA (e.g. ../shared/data)")
        return 2
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, torch {torch.__version__}, "
        f"torch threads {torch.get_num_threads()}, load average {os.getloadavg()[0]:.2f}"
    )
    names = data.names((1024, 512))[: args.maps]
    from pipeline.core.synthetic import sky_with_sun

    sample(sky_with_sun(64), 40)  # compile / load every warp kernel before timing
    print(f"\ntmms, N = {args.n}, 1024x512 (seconds, best of {args.repeat})")
    print(
        f"{'map':28s}" + "".join(f"{s:>12s}" for s in STAGES) + f"{'total':>10s}{'cpu':>10s}{'opencv':>10s}"
        f"{'segments':>10s}"
    )
    totals, cpus = [], []
    for name in names:
        x = hdr_io.load(data.resolve(name))
        t = best_of(x, args.n, args.repeat)
        # OpenCV's spatial/colour window radii on the 8-bit scale: 3σ of our h_s, h_r defaults
        cv = opencv_peer(x, sp=3 * DEFAULT_H_S, sr=3 * DEFAULT_H_R * 255, repeat=args.repeat)
        segments = int(mean_shift_segments(tone_map(x))[0].max()) + 1  # before pruning (untimed)
        totals.append(t["total"])
        cpus.append(t["cpu"])
        print(
            f"{name:28s}"
            + "".join(f"{t[s]:12.3f}" for s in STAGES)
            + f"{t['total']:10.3f}{t['cpu']:10.3f}"
            + (f"{cv:10.3f}" if cv is not None else f"{'n/a':>10s}")
            + f"{segments:10d}"
        )
    print(
        f"median total {statistics.median(totals):.3f} s, max {max(totals):.3f} s wall, median "
        f"{statistics.median(cpus):.3f} s CPU per frame (target <= 0.3 s idle); "
        f"load average now {os.getloadavg()[0]:.2f} (other processes inflate wall times)"
    )
    if args.no_scaling:
        return 0

    print(f"\nscaling on {names[0]} (N = {args.n})")
    x = hdr_io.load(data.resolve(names[0]))
    sizes = {
        "512x256": downsample(x, 2),
        "1024x512": x,
        "2048x1024": x.repeat_interleave(2, dim=1).repeat_interleave(2, dim=2),
    }
    base = None
    for label, m in sizes.items():
        t = best_of(m, args.n, args.repeat)
        base = base or t["total"] / m[0].numel()
        print(
            f"  {label:10s} total {t['total']:7.3f} s  meanshift {t['meanshift']:6.3f} s  "
            f"per-pixel cost x{t['total'] / m[0].numel() / base:.2f} of 512x256"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
