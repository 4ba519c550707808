"""Render time of lobe lights against delta lights at the paper's size (issue 29's ≤ 2× target).

Three sets of 300 lights (tmms, Q²-tree, median cut) of one map are rendered in one batched
call, 256², under ``light_model="delta"`` and ``"lobe"``, diffuse and Phong (ks 0.6, ns 100),
on the ball (no shadows: the time is the shading) and the girl (shadow rays); best of two
calls each, after a warm-up. Prints the machine and the load.

Run:  ENVSTRATA_DATA=../shared/data python benchmarks/bench_lobe_time.py [--map adams_place_bridge] [--size 256]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import renderers  # noqa: E402
from pipeline.core import data, hdr_io  # noqa: E402
from pipeline.samplers import sample  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--map", default="adams_place_bridge")
    ap.add_argument("--size", type=int, default=256)
    args = ap.parse_args()
    print(f"machine: {platform.machine()} cores={os.cpu_count()}; load average {os.getloadavg()}")
    x = hdr_io.load(data.resolve(args.map))
    lights = [sample(x[None], 300, method=m)[0] for m in ("tmms", "q2tree", "median_cut")]
    for scene in ("ball", "girl"):
        for mat in (dict(material="diffuse"), dict(material="phong", ks=0.6, ns=100)):
            times = {"delta": [], "lobe": []}
            for model in ("delta", "lobe") * 3:
                start = time.perf_counter()
                renderers.render(scene, lights, args.size, args.size, envmap=x, light_model=model, **mat)
                times[model].append(time.perf_counter() - start)
            best = {model: min(t[1:]) for model, t in times.items()}  # the first call of each warms up
            ratio = best["lobe"] / best["delta"]
            print(f"{scene} {mat['material']}: delta {best['delta']:.3f} s, lobe {best['lobe']:.3f} s, {ratio:.2f}x")
    print(f"load average at end {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
