"""In-process against a local Dask cluster: a 64-unit rotation sweep, wall time of each.

    python benchmarks/bench_executor.py [--workers 2] [--angles 64] [--map synthetic:sky:128]
                                        [--methods tmms,median_cut] [--size 64]

Each run is a fresh ``envstrata sweep rotation`` process with its own empty ground-truth
cache, so both do the same work (sampling, ground truth, renders, scores); the figures are
the whole command, start-up and cluster start included, and the units' own wall time from
``DIR/timing.json``. In-process, torch and the renderer use every core already; each Dask
worker runs one torch thread, so on a small machine the speed-up can be small. The two
``metrics.csv`` are checked to be equal (timing columns aside).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from pipeline.experiments.result_folder import ResultFolder  # noqa: E402


def load() -> str:
    return "load avg %.2f" % os.getloadavg()[0] if hasattr(os, "getloadavg") else "load n/a"


def rows(folder: Path) -> list[dict]:
    found = [
        {k: v for k, v in r.items() if k not in ("sample_s", "render_s")} for r in ResultFolder(folder).read_metrics()
    ]
    return sorted(found, key=lambda r: (r["frame"], r["method"]))


def sweep(args, out: Path, extra: list[str]) -> tuple[float, float]:
    """Run the sweep into ``out``: (seconds of the whole command, seconds of its units)."""
    command = [
        sys.executable,
        "-m",
        "cli",
        "sweep",
        "rotation",
        args.map,
        "--angles",
        str(args.angles),
        "-n",
        str(args.n),
        "--methods",
        args.methods,
        "--scene",
        args.scene,
        "--width",
        str(args.size),
        "--height",
        str(args.size),
        "--gt-resolution",
        args.gt_resolution,
        "--no-jod",
        "--no-progress",
        "--out",
        str(out / "run"),
        "--cache-dir",
        str(out / "gt"),
        *extra,
    ]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    out.mkdir(parents=True)
    start = time.perf_counter()
    proc = subprocess.run(command, cwd=REPO, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        sys.exit(f"sweep failed ({' '.join(extra) or 'in-process'}):\n{proc.stderr[-3000:]}")
    return wall, json.loads(ResultFolder(out / "run").timing_json.read_text())["wall_s"]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--angles", type=int, default=64, help="units of the sweep (default 64)")
    p.add_argument("--map", default="synthetic:sky:128", help="default: the built-in sky at 256x128")
    p.add_argument("--methods", default="tmms,median_cut")
    p.add_argument("-n", type=int, default=100)
    p.add_argument("--scene", default="girl")
    p.add_argument("--size", type=int, default=64, help="render width and height (default 64)")
    p.add_argument("--gt-resolution", default="64x32")
    args = p.parse_args()
    print(
        f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"torch {torch.__version__} ({torch.get_num_threads()} threads in-process), python "
        f"{platform.python_version()}"
    )
    print(
        f"work: sweep rotation {args.map} --angles {args.angles} -n {args.n} --methods {args.methods} "
        f"--scene {args.scene} {args.size}x{args.size}, GT {args.gt_resolution}, no JOD"
    )
    with tempfile.TemporaryDirectory() as tmp:
        here, there = Path(tmp) / "here", Path(tmp) / "dask"
        print(f"in-process ...  ({load()})", flush=True)
        t_here, u_here = sweep(args, here, [])
        print(f"  {t_here:.1f} s command, {u_here:.1f} s units", flush=True)
        print(f"--scheduler local --workers {args.workers} ...  ({load()})", flush=True)
        t_there, u_there = sweep(args, there, ["--scheduler", "local", "--workers", str(args.workers)])
        print(f"  {t_there:.1f} s command, {u_there:.1f} s units", flush=True)
        same = rows(here / "run") == rows(there / "run")
    print(
        f"speed-up (command): {t_here / t_there:.2f}x; (units only): {u_here / u_there:.2f}x; "
        f"metrics identical: {'yes' if same else 'NO'}  ({load()})"
    )
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
