"""Table 5's question in one process: does other work done before in the process slow a sampler?

    ENVSTRATA_DATA=../shared/data python docs/paper_run/timing_in_process.py [MAP] [--renders K] [--repeats R]

The full run's Table 5 (before each map got a fresh process) timed the samplers in the process
that had rendered for hours. This times tmms and lightcuts on MAP (default adams_place_bridge,
N = 300) after a warm-up, then renders girl at 128² under tmms's lights K times (the work a paper
run does before its timing), then times them again — the two phases interleaved method by
method, so the load weighs on both alike. Per phase and method: the median wall and process CPU
seconds of R samplings, torch's threads and the process's OS threads (``/proc/self/status``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import renderers  # noqa: E402
from pipeline.core import data, hdr_io  # noqa: E402
from pipeline.samplers import sample  # noqa: E402

METHODS = ("tmms", "lightcuts")
PARAMS = {"tmms": {"cache": False}}  # as envstrata paper's timing: the whole sampler each time


def os_threads() -> int:
    """The process's OS threads (torch's pool, warp's, Python's), from /proc; 0 where there is none."""
    try:
        text = Path("/proc/self/status").read_text()
    except OSError:
        return 0
    return int(next(line.split()[1] for line in text.splitlines() if line.startswith("Threads:")))


def timed(x: torch.Tensor, n: int, method: str, repeats: int) -> tuple[float, float]:
    """(median wall s, median process CPU s) of ``repeats`` samplings."""
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        sample(x, n, method=method, **PARAMS.get(method, {}))
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return statistics.median(wall), statistics.median(cpu)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("map", nargs="?", default="adams_place_bridge")
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--renders", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    if data.data_root() is None:
        print("set ENVSTRATA_DATA (e.g. ../shared/data)", file=sys.stderr)
        return 2
    x = hdr_io.load(data.resolve(args.map))
    for method in METHODS:  # warm-up: kernels compiled and loaded
        sample(x, args.n, method=method, **PARAMS.get(method, {}))
    print(f"{args.map}, N = {args.n}, torch threads {torch.get_num_threads()}, {os.cpu_count()} CPUs")
    rows = []
    phases = [("fresh (after a warm-up)", None), (f"after {args.renders} renders", args.renders)]
    for phase, renders in phases:
        if renders:
            lights = sample(x, args.n, method="tmms")[0]
            start_cpu = time.process_time()
            for _ in range(renders):
                renderers.render("girl", lights, 128, 128, envmap=x)
            print(f"  {renders} renders of girl 128²: {time.process_time() - start_cpu:.1f} CPU s")
        for method in METHODS:
            wall, cpu = timed(x, args.n, method, args.repeats)
            load = os.getloadavg()[0]
            rows.append((phase, method, wall, cpu, torch.get_num_threads(), os_threads(), load))
    print("| phase | method | wall s | CPU s | torch threads | OS threads | load |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for phase, method, wall, cpu, threads, os_count, load in rows:
        print(f"| {phase} | {method} | {wall:.3f} | {cpu:.3f} | {threads} | {os_count} | {load:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
