"""The cost of a target-error search against one sample at the N it finds (issue 22).

For each map (``--maps``; the 1k maps downsampled by ``--downsample``) and target diffuse
lighting error (``--targets``), scene-aware tmms for the girl's view 0 at ``--size``²:
:func:`pipeline.experiments.target_error.sample_to_target` timed with tmms's segmentation
cache cleared, against the median of 3 uncached :func:`pipeline.samplers.sample` calls at
the N found (whose lights must be the search's, bit for bit). Printed per (map, E): N, the
error reached, the tries, the seconds of the search and of one sample, and their ratio.

Run:  ENVSTRATA_DATA=../shared/data python benchmarks/bench_target_error.py
          [--maps grace,pisa] [--targets 0.002,0.0005] [--downsample 4] [--size 64]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.core import data, hdr_io  # noqa: E402
from pipeline.core.envmap import downsample  # noqa: E402
from pipeline.experiments.target_error import sample_to_target  # noqa: E402
from pipeline.samplers import sample  # noqa: E402
from pipeline.samplers.tmms import clear_cache  # noqa: E402
from renderers.receptance import receptance  # noqa: E402

MAPS = "grace,pisa,lebombo,adams_place_bridge,venice_sunset,forest_slope"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", default=MAPS)
    ap.add_argument("--targets", default="0.002,0.0005")
    ap.add_argument("--downsample", type=int, default=4, help="downsample the 1k maps by this factor first")
    ap.add_argument("--size", type=int, default=64, help="the girl's render width and height (the receptance's)")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f}")
    print("| map | E | N | error | tries | search s | one sample s | ratio |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    ratios = []
    for name in args.maps.split(","):
        x = hdr_io.load(data.resolve(name))
        if x.shape[-1] >= 512 and args.downsample > 1:
            x = downsample(x, args.downsample)
        v = receptance("girl", 0, args.size, args.size, *x.shape[-2:])
        for target in (float(t) for t in args.targets.split(",")):
            clear_cache()
            start = time.perf_counter()
            found = sample_to_target(x, target, "tmms", receptance=v)
            search = time.perf_counter() - start
            ones = []
            for _ in range(3):
                clear_cache()
                start = time.perf_counter()
                one = sample(x, found.n, receptance=v)[0]
                ones.append(time.perf_counter() - start)
            assert torch.equal(one.directions, found.lights.directions) and torch.equal(one.power, found.lights.power)
            ratios.append(search / statistics.median(ones))
            print(
                f"| {name} | {target:g} | {found.n} | {found.error:.6f} | {found.tries} | {search:.2f} "
                f"| {statistics.median(ones):.2f} | {ratios[-1]:.2f} |",
                flush=True,
            )
    print(
        f"ratio median {statistics.median(ratios):.2f}, {sum(r <= 3 for r in ratios)} of {len(ratios)} <= 3; "
        f"load average {os.getloadavg()[0]:.1f}"
    )


if __name__ == "__main__":
    main()
