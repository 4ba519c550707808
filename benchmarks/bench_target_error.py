"""The cost of a target-error search against one sample at the N it finds (issue 22).

For each map (``--maps``; the 1k maps downsampled by ``--downsample``) and target diffuse
lighting error (``--targets``), scene-aware tmms for the girl's view 0 at ``--size``² (the error over the normals it shows):
:func:`pipeline.experiments.target_error.sample_to_target` timed with tmms's segmentation
cache cleared, against the median of 3 uncached :func:`pipeline.samplers.sample` calls at
the N found (whose lights must be the search's, bit for bit). Printed per (map, E): N, the
error reached, the tries, the seconds of the search and of one sample and their ratio, in
wall time and in process CPU time (both threads; steadier than wall time on a loaded machine).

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
from pipeline.experiments.scene_aware import scene_normals  # noqa: E402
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
    print("| map | E | N | error | tries | search s | one sample s | ratio | search CPU s | sample CPU s | CPU ratio |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    ratios, cpu_ratios = [], []
    for name in args.maps.split(","):
        x = hdr_io.load(data.resolve(name))
        if x.shape[-1] >= 512 and args.downsample > 1:
            x = downsample(x, args.downsample)
        v = receptance("girl", 0, args.size, args.size, *x.shape[-2:])
        shown = scene_normals("girl", 0, args.size, args.size)
        for target in (float(t) for t in args.targets.split(",")):
            clear_cache()
            start, cpu = time.perf_counter(), time.process_time()
            found = sample_to_target(x, target, "tmms", receptance=v, normals=shown)
            search, search_cpu = time.perf_counter() - start, time.process_time() - cpu
            ones, one_cpus = [], []
            for _ in range(3):
                clear_cache()
                start, cpu = time.perf_counter(), time.process_time()
                one = sample(x, found.n, receptance=v)[0]
                ones.append(time.perf_counter() - start)
                one_cpus.append(time.process_time() - cpu)
            assert torch.equal(one.directions, found.lights.directions) and torch.equal(one.power, found.lights.power)
            ratios.append(search / statistics.median(ones))
            cpu_ratios.append(search_cpu / statistics.median(one_cpus))
            print(
                f"| {name} | {target:g} | {found.n} | {found.error:.6f} | {found.tries} | {search:.2f} "
                f"| {statistics.median(ones):.2f} | {ratios[-1]:.2f} | {search_cpu:.2f} "
                f"| {statistics.median(one_cpus):.2f} | {cpu_ratios[-1]:.2f} |",
                flush=True,
            )
    for label, values in (("wall", ratios), ("CPU", cpu_ratios)):
        print(
            f"{label} ratio median {statistics.median(values):.2f}, max {max(values):.2f}, "
            f"{sum(r <= 3 for r in values)} of {len(values)} <= 3"
        )
    print(f"load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
