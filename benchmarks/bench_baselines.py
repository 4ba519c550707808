"""Time per comparison method at 1024×512, N = 300, beside the paper's Table 5.

Usage: python benchmarks/bench_baselines.py [--map NAME_OR_FILE] [--repeats R] [--device cpu|cuda]

The map is a manifest name (needs ENVSTRATA_DATA) or a file; without one a synthetic
1024×512 sky is used. Each method is run once to warm caches, then timed ``repeats``
times; the median is printed. Target: every baseline under 1 s per frame.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.core import data, hdr_io, synthetic  # noqa: E402
from pipeline.samplers import sample  # noqa: E402

#: Table 5 of the paper: seconds for 300 samples of a 1024×512 map, 4-core 3.0 GHz i5.
PAPER = {
    "structured": (5.303, "Matlab"),
    "hsw": (10.287, "Matlab"),
    "q2tree": (0.387, "C/C++"),
    "lightcuts": (52.916, "C/C++"),
    "fhis": (1.997, "C/C++"),
}
METHODS = ["median_cut", "structured", "q2tree", "hsw", "lightcuts", "fhis", "mcis", "ground_truth"]


def load(spec: str | None, device: str) -> tuple[str, torch.Tensor]:
    if spec is None:
        return "synthetic sky 1024x512", synthetic.sky_with_sun(512).to(device)
    path = Path(spec) if Path(spec).exists() else data.resolve(spec)
    return path.name, hdr_io.load(path).to(device)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", default=None)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--methods", nargs="*", default=METHODS)
    args = ap.parse_args()
    name, radiance = load(args.map, args.device)
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPU(s), "
        f"torch {torch.__version__}, device {args.device}"
    )
    print(f"map: {name} ({radiance.shape[2]}x{radiance.shape[1]}), N = 300, median of {args.repeats} run(s)")
    print("load average (1, 5, 15 min) before: %.2f %.2f %.2f" % os.getloadavg())
    print(f"{'method':<14}{'ours (s)':>10}{'cpu (s)':>9}{'paper (s)':>11}  paper impl.")
    for method in args.methods:
        sample(radiance, 300, method=method)  # warm-up (caches, allocator)
        times, cpu = [], []
        for _ in range(args.repeats):
            if args.device == "cuda":
                torch.cuda.synchronize()
            t, c = time.perf_counter(), time.process_time()
            sample(radiance, 300, method=method, seed=len(times))
            if args.device == "cuda":
                torch.cuda.synchronize()
            times.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
        paper, impl = PAPER.get(method, (None, ""))
        paper_s = f"{paper:>11.3f}" if paper is not None else f"{'-':>11}"
        print(f"{method:<14}{statistics.median(times):>10.3f}{statistics.median(cpu):>9.3f}{paper_s}  {impl}")
    print("load average (1, 5, 15 min) after: %.2f %.2f %.2f" % os.getloadavg())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
