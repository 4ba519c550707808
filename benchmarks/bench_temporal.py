"""tmms_temporal against per-frame tmms (and the baselines) on slowly changing sequences.

    python benchmarks/bench_temporal.py cost            # sampling time per frame, 1024x512
    python benchmarks/bench_temporal.py quality --out /tmp/temporal   # flicker, SSIM, RMSE

``cost`` samples N = 300 lights per frame from two slowly changing 1024×512 sequences —
the built-in flame (synthetic:flame:512) and a real map turning half a pixel per frame
(--map, default adams_place_bridge, through pipeline.core.envmap.rotate) — with per-frame tmms
(segmentation cache off, so every frame is sampled in full) and with tmms_temporal (each
frame given the previous one), and prints the median seconds per frame after the first.

``quality`` runs `envstrata sequence` (its default methods: tmms_temporal and all the others, girl, 96×96) on the
flame sequence and on a probe turning half a pixel per frame, then prints the mean SSIM,
relative RMSE and flicker per method from each metrics.csv; each folder also holds the
report (report.html) with the flicker plot. Both print the machine they ran on.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.make_rotating_sequence import turning  # noqa: E402
from cli.common import frame_sources  # noqa: E402
from pipeline.core import hdr_io  # noqa: E402
from pipeline.experiments.result_folder import ResultFolder  # noqa: E402
from pipeline.experiments.spec import compared_methods  # noqa: E402
from pipeline.samplers import sample  # noqa: E402


def machine() -> str:
    return (
        f"{platform.machine()} {platform.processor() or ''}, {os.cpu_count()} CPUs, torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads, load {os.getloadavg()[0]:.2f}"
    )


def cost(args) -> None:
    sequences = {
        "flame 1024x512": [f.load() for f in frame_sources("synthetic:flame:512")][: args.frames],
        f"{args.map} turning 0.5 px/frame": turning(frame_sources(args.map)[0].load(), args.frames, 0.5),
    }
    print(machine())
    print(f"{'sequence':<40}{'tmms s/frame':>14}{'temporal s/frame':>18}{'ratio':>8}{'kept':>8}")
    for name, frames in sequences.items():
        per_frame, temporal, kept = [], [], []
        previous = None
        for k, frame in enumerate(frames):
            start = time.perf_counter()
            sample(frame, args.n, "tmms", cache=False)
            t_tmms = time.perf_counter() - start
            start = time.perf_counter()
            lights = sample(frame, args.n, "tmms_temporal", previous=previous, cache=False)[0]
            t_temporal = time.perf_counter() - start
            previous = (frame, lights)
            if k:  # frame 0 is tmms in both
                per_frame.append(t_tmms)
                temporal.append(t_temporal)
                kept.append(lights.timing_s["kept"])
        a, b = statistics.median(per_frame), statistics.median(temporal)
        print(f"{name:<40}{a:>14.3f}{b:>18.3f}{b / a:>8.2f}{statistics.mean(kept):>8.3f}")


def quality(args) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    probe = out / f"{args.probe}_turning"
    if not probe.is_dir():
        probe.mkdir()
        for k, frame in enumerate(turning(frame_sources(args.probe)[0].load(), args.frames, 0.5)):
            hdr_io.save(probe / f"frame_{k:04d}.exr", frame)
    methods = ",".join(compared_methods(temporal=True))
    print(machine())
    for label, frames, gt in (
        ("flame (synthetic:flame:64)", "synthetic:flame:64", "128x64"),
        (f"{args.probe} turning 0.5 px/frame", str(probe), args.gt_resolution),
    ):
        folder = ResultFolder(out / ("flame" if frames.startswith("synthetic") else probe.name + "_run"))
        subprocess.run(
            [
                sys.executable,
                "-m",
                "cli",
                "sequence",
                frames,
                "--out",
                str(folder.root),
                "--methods",
                methods,
                "-n",
                str(args.n),
                "--width",
                "96",
                "--height",
                "96",
                "--gt-resolution",
                gt,
                "--frames",
                str(args.frames),
                "--no-progress",
            ],
            check=True,
            cwd=ROOT,
        )
        print(f"\n{label}: n = {args.n}, girl 96x96, GT {gt}, {args.frames} frames — {folder.report_html}")
        print(summary(folder))


def summary(folder: ResultFolder) -> str:
    """Mean SSIM, relative RMSE, flicker and sampling time per method, lowest flicker first."""
    cells = defaultdict(lambda: defaultdict(list))
    for row in folder.read_metrics():
        for key in ("ssim", "rel_rmse", "flicker", "sample_s"):
            if row.get(key):
                cells[row["method"]][key].append(float(row[key]))
    mean = {m: {k: statistics.mean(v) for k, v in c.items()} for m, c in cells.items()}
    ref = mean.get("tmms", {})
    lines = [f"{'method':<15}{'SSIM':>9}{'rel RMSE':>10}{'flicker':>10}{'sample s':>10}  vs tmms (SSIM, RMSE)"]
    for m, v in sorted(mean.items(), key=lambda kv: kv[1].get("flicker", 0.0)):
        versus = ""
        if ref and m != "tmms":
            versus = (
                f"  {100 * (v['ssim'] / ref['ssim'] - 1):+.2f}%, {100 * (v['rel_rmse'] / ref['rel_rmse'] - 1):+.2f}%"
            )
        lines.append(
            f"{m:<15}{v['ssim']:>9.5f}{v['rel_rmse']:>10.5f}{v.get('flicker', float('nan')):>10.5f}"
            f"{v['sample_s']:>10.4f}{versus}"
        )
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("what", choices=("cost", "quality"))
    parser.add_argument("-n", type=int, default=300)
    parser.add_argument("--frames", type=int, default=16)
    parser.add_argument("--map", default="adams_place_bridge", help="cost: the 1024x512 map to turn")
    parser.add_argument("--probe", default="grace", help="quality: the map to turn")
    parser.add_argument("--gt-resolution", default="128x64", help="quality: GT resolution of the turning map")
    parser.add_argument("--out", default="/tmp/envstrata_temporal", help="quality: output folder")
    args = parser.parse_args()
    cost(args) if args.what == "cost" else quality(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
