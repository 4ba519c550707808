"""Lobe lights against delta lights: render error against the exact ground truth, and render time.

For every map (the 13 shared maps at full resolution by default), N, scene and Table 1
material, each method's lights (tmms and the two best baselines, Q²-tree and median cut)
are rendered twice, ``light_model="delta"`` and ``"lobe"``, and scored against the exact
ground truth (every pixel of the map a light, ``--gt-resolution full``) with the relative
RMSE and SSIM of :mod:`pipeline.metrics`. Printed: the mean over the maps per material,
method and model, and the render time of lobes against deltas (the same lights, one batched
call per model, best of ``--repeats``).

Run:  ENVSTRATA_DATA=../shared/data python benchmarks/bench_lobes.py
          [--maps grace,ennis] [--scenes ball,girl] [--size 256] [--n 100,300]
          [--materials all|diffuse,phong:0.6:100,...] [--methods tmms,q2tree,median_cut]
          [--csv out.csv]
The ground truths go to the usual cache (~/.cache/envstrata/gt), so a rerun only renders.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import renderers  # noqa: E402
from pipeline import metrics  # noqa: E402
from pipeline.core import data, hdr_io  # noqa: E402
from pipeline.samplers import sample  # noqa: E402
from renderers.materials import table1  # noqa: E402


def parse_materials(text: str):
    if text == "all":
        return table1()
    out = []
    for item in text.split(","):
        if item == "diffuse":
            out.append(renderers.material("diffuse"))
        else:
            _, ks, ns = item.split(":")
            out.append(renderers.material("phong", float(ks), float(ns)))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--maps", help="comma-separated manifest names (default: all shared maps)")
    ap.add_argument("--scenes", default="ball,girl")
    ap.add_argument("--size", type=int, default=256, help="render width = height")
    ap.add_argument("--n", default="100,300")
    ap.add_argument("--materials", default="all", help="all (Table 1) or e.g. diffuse,phong:0.6:100")
    ap.add_argument("--methods", default="tmms,q2tree,median_cut")
    ap.add_argument("--repeats", type=int, default=2, help="render-time repeats (best of)")
    ap.add_argument("--csv", help="write every row here")
    args = ap.parse_args()

    names = args.maps.split(",") if args.maps else data.names()
    counts = [int(n) for n in args.n.split(",")]
    methods = args.methods.split(",")
    materials = parse_materials(args.materials)
    print(
        f"machine: {platform.machine()} {platform.processor() or ''} cores={os.cpu_count()} torch {torch.__version__}"
    )
    print(f"load average at start: {os.getloadavg()}")
    rows, times = [], {"delta": [], "lobe": []}
    for name in names:
        radiance = hdr_io.load(data.resolve(name))
        for n in counts:
            lights = [sample(radiance[None], n, method=m)[0] for m in methods]
            for scene in args.scenes.split(","):
                for mat in materials:
                    gt, mask = renderers.ground_truth(
                        scene, radiance, resolution="full", width=args.size, height=args.size, material=mat
                    )
                    reference = gt.permute(2, 0, 1)
                    for model in ("delta", "lobe"):
                        best = float("inf")
                        for _ in range(args.repeats):
                            start = time.perf_counter()
                            images, _ = renderers.render(
                                scene, lights, args.size, args.size, mat, envmap=radiance, light_model=model
                            )
                            best = min(best, time.perf_counter() - start)
                        times[model].append(best)
                        ours = images.permute(0, 3, 1, 2)
                        rel = metrics.relative_rmse(ours, reference, mask)
                        ssim = metrics.ssim(ours, reference, mask).score
                        for k, method in enumerate(methods):
                            rows.append(
                                dict(
                                    map=name,
                                    n=n,
                                    scene=scene,
                                    material=mat.name,
                                    method=method,
                                    model=model,
                                    rel_rmse=float(rel[k]),
                                    ssim=float(ssim[k]),
                                    render_s=best,
                                )
                            )
        print(f"{name}: done (load {os.getloadavg()[0]:.1f})", flush=True)
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    print(f"\nmean relative RMSE (SSIM) over {len(names)} maps, {args.size}x{args.size}, exact full GT")
    print("| scene | material | N | " + " | ".join(f"{m} delta | {m} lobe" for m in methods) + " |")
    print("|" + " --- |" * (3 + 2 * len(methods)))
    for scene in args.scenes.split(","):
        for mat in materials:
            for n in counts:
                cells = []
                for method in methods:
                    for model in ("delta", "lobe"):
                        pick = [
                            r
                            for r in rows
                            if (r["scene"], r["material"], r["n"], r["method"], r["model"])
                            == (scene, mat.name, n, method, model)
                        ]
                        rel = statistics.mean(r["rel_rmse"] for r in pick)
                        ssim = statistics.mean(r["ssim"] for r in pick)
                        cells.append(f"{100 * rel:.2f} % ({ssim:.3f})")
                print(f"| {scene} | {mat.name} | {n} | " + " | ".join(cells) + " |")
    ratio = [lobe / delta for lobe, delta in zip(times["lobe"], times["delta"])]
    print(
        f"\nrender time, lobe / delta (same lights, best of {args.repeats}): median {statistics.median(ratio):.2f}, "
        f"max {max(ratio):.2f} over {len(ratio)} renders; load average at end {os.getloadavg()}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
