"""Which SSIM variant lands in the paper's 0.85–0.99 and which separates methods (issue 15).

For each scene (default girl 256² and tableset 128²), each shared map and N = 300, every
method's lights are rendered (diffuse, the scene's camera) and scored against the exact
full-resolution ground truth (every pixel of the map a light; disk-cached, so only the
first ground truth of a view is slow). Whole-pixel rotations of the map (``--rolls``,
columns) and seeds of the randomised methods (``--seeds``: hsw, lightcuts, mcis) give the
noise: what one method's score does when nothing that should matter changes.

Variants (all against the same exact ground truth):

- ``ours``: :func:`pipeline.metrics.ssim` (kornia, luminance after the GT's 99th-percentile
  exposure, clamp, sRGB; over the object mask; the render's background from the GT).
- ``paper8 e1 frame``: :func:`pipeline.metrics.ssim_paper` — Wang et al.'s ``ssim_index.m``
  on 8-bit sRGB gray at exposure 1 (a PNG), the whole frame with its background.
- ``paper8 e1 mask`` / ``paper8 p99 mask``: the same, averaged over the object mask; at
  exposure 1 and at the GT's 99th-percentile exposure.
- ``rgb8 e1 frame (skimage)``: per-channel SSIM of the 8-bit sRGB RGB codes, by
  scikit-image's ``structural_similarity`` (a peer implementation), whole frame.
- ``hdr L=1 frame`` / ``hdr L=1 mask``: :func:`pipeline.metrics.ssim_hdr` — linear
  luminance with the constants of L = 1 (MATLAB ``ssim`` on double images).
- ``hdr L=0.1·mean mask``: linear luminance with L a tenth of the GT's mean luminance
  over the mask (what L = 1 becomes for a map 10/mean times brighter): the scale-free regime.
- ``rmse 8bit gray``: RMSE of the 8-bit gray frames / 255 (the paper's RMSE scale, 0.01–0.17
  in its Table 4), and ``rel_rmse``: :func:`pipeline.metrics.relative_rmse` (linear, mask).

Printed per variant: the range over every scored image, the spread best − worst of the
methods' means over the maps (all methods, and without mcis), the rotation noise (one
method's max − min over the rolls, mean over maps, median over methods) and the seed
noise (the same over seeds, randomised methods only), and spread / noise. The machine and
load average are printed; the machine may be shared.

Run:  ENVSTRATA_DATA=../shared/data python benchmarks/bench_ssim_variants.py
          [--scenes girl:256,tableset:128] [--maps studio_small_03,venice_sunset,...]
          [--table-maps venice_sunset,forest_slope] [--rolls 0,1] [--seeds 0,1,2] [--n 300]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import renderers  # noqa: E402
from pipeline import metrics  # noqa: E402
from pipeline.core import hdr_io  # noqa: E402
from pipeline.core.envmap import degrees_for_roll, luminance, rotate  # noqa: E402
from pipeline.samplers import get as get_sampler  # noqa: E402
from pipeline.samplers import sample

METHODS = ("tmms", "median_cut", "structured", "q2tree", "hsw", "lightcuts", "fhis", "mcis")


def machine() -> str:
    return (
        f"{platform.machine()} {platform.processor() or ''}, {os.cpu_count()} CPUs, torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads, load average {os.getloadavg()[0]:.2f}"
    )


def rgb8_skimage(render: torch.Tensor, reference: torch.Tensor) -> float:
    from skimage.metrics import structural_similarity

    a = metrics.display_8bit(render).permute(1, 2, 0).numpy()
    b = metrics.display_8bit(reference).permute(1, 2, 0).numpy()
    return float(
        structural_similarity(
            a, b, data_range=255.0, channel_axis=-1, gaussian_weights=True, sigma=1.5, use_sample_covariance=False
        )
    )


def variants(images: torch.Tensor, reference: torch.Tensor, mask: torch.Tensor) -> dict[str, np.ndarray]:
    """Every variant's score for each of the (S, 3, H, W) renderings."""
    exposure = float(metrics.display_exposure(reference[None], mask[None])[0])
    mean_lum = float(luminance(reference.double())[mask].mean())
    out = {
        "ours": metrics.ssim(images, reference, mask).score,
        "paper8 e1 frame": metrics.ssim_paper(images, reference),
        "paper8 e1 mask": metrics.ssim_paper(images, reference, mask),
        "paper8 p99 mask": metrics.ssim_paper(images, reference, mask, exposure=exposure),
        "rgb8 e1 frame (skimage)": torch.tensor([rgb8_skimage(x, reference) for x in images]),
        "hdr L=1 frame": metrics.ssim_hdr(images, reference),
        "hdr L=1 mask": metrics.ssim_hdr(images, reference, mask),
        "hdr L=0.1·mean mask": metrics.ssim_hdr(images, reference, mask, data_range=0.1 * mean_lum),
    }
    out = {k: (v.score if isinstance(v, metrics.SSIMResult) else v).double().numpy() for k, v in out.items()}
    gray = lambda x: metrics.gray_8bit(metrics.display_8bit(x))  # noqa: E731
    out["rmse 8bit gray"] = torch.sqrt(((gray(images) - gray(reference[None])) ** 2).mean(dim=(1, 2, 3))).numpy() / 255
    out["rel_rmse"] = metrics.relative_rmse(images, reference, mask).numpy()
    return out


def run_scene(scene: str, size: int, maps: list[str], rolls: list[int], seeds: list[int], n: int) -> list[dict]:
    """Rows {scene, map, roll, method, seed, variant: score}."""
    rows = []
    for name in maps:
        base = hdr_io.load(name)
        for roll in rolls:
            x = rotate(base, degrees_for_roll(roll, base.shape[-1])) if roll else base
            start = time.perf_counter()
            gt, mask = renderers.ground_truth(scene, x, resolution="full", width=size, height=size)
            gt_s = time.perf_counter() - start
            sets, labels = [], []
            start = time.perf_counter()
            for method in METHODS:
                runs = seeds if (roll == rolls[0] and get_sampler(method).randomised) else seeds[:1]
                for seed in runs:
                    sets.append(sample(x, n, method=method, seed=seed)[0])
                    labels.append((method, seed))
            sample_s = time.perf_counter() - start
            start = time.perf_counter()
            images, _ = renderers.render(scene, sets, size, size, "diffuse", view=0, envmap=x)
            render_s = time.perf_counter() - start
            scores = variants(images.permute(0, 3, 1, 2), gt.permute(2, 0, 1), mask)
            for k, (method, seed) in enumerate(labels):
                rows.append(
                    {
                        "scene": scene,
                        "map": name,
                        "roll": roll,
                        "method": method,
                        "seed": seed,
                        **{v: float(s[k]) for v, s in scores.items()},
                    }
                )
            print(
                f"  {scene} {size}² {name} roll {roll}: GT {gt_s:.1f} s, sampling {sample_s:.1f} s, "
                f"{len(sets)} renders {render_s:.1f} s ({machine()})",
                flush=True,
            )
    return rows


def summary(rows: list[dict], variant: str, rolls: list[int], seeds: list[int]) -> str:
    maps = sorted({r["map"] for r in rows})
    pick = lambda **kw: [r[variant] for r in rows if all(r[k] == v for k, v in kw.items())]  # noqa: E731
    means = {m: statistics.fmean(pick(method=m, roll=rolls[0], seed=seeds[0])) for m in METHODS}
    spread = max(means.values()) - min(means.values())
    no_mcis = [v for m, v in means.items() if m != "mcis"]
    spread_no_mcis = max(no_mcis) - min(no_mcis)
    values = [r[variant] for r in rows]
    rot = (
        [statistics.fmean(np.ptp(pick(method=m, map=x, seed=seeds[0])) for x in maps) for m in METHODS]
        if len(rolls) > 1
        else []
    )
    rand = [m for m in METHODS if get_sampler(m).randomised]
    seed = (
        [statistics.fmean(np.ptp(pick(method=m, map=x, roll=rolls[0])) for x in maps) for m in rand]
        if len(seeds) > 1
        else []
    )
    rot_n = statistics.median(rot) if rot else float("nan")
    seed_n = statistics.median(seed) if seed else float("nan")
    noise = max(v for v in (rot_n, seed_n) if not math.isnan(v)) if (rot or seed) else float("nan")
    higher_better = not variant.startswith(("rmse", "rel_rmse"))
    best = (max if higher_better else min)(means, key=means.get)
    worst = (min if higher_better else max)(means, key=means.get)
    return (
        f"| {variant:<24} | {min(values):.4f} – {max(values):.4f} | {spread:.5f} ({best} / {worst}) | "
        f"{spread_no_mcis:.5f} | {rot_n:.5f} | {seed_n:.5f} | {spread / noise:.1f} | {spread_no_mcis / noise:.1f} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenes", default="girl:256,tableset:128", help="scene:size pairs")
    parser.add_argument(
        "--maps",
        default="studio_small_03,venice_sunset,forest_slope,empty_warehouse_01",
        help="maps of the first scene",
    )
    parser.add_argument("--table-maps", default="venice_sunset,forest_slope", help="maps of the other scenes")
    parser.add_argument("--rolls", default="0,1", help="whole-pixel rotations of the first scene's maps")
    parser.add_argument("--seeds", default="0,1,2", help="seeds of the randomised methods (at the first roll)")
    parser.add_argument("--n", type=int, default=300)
    args = parser.parse_args()
    rolls = [int(v) for v in args.rolls.split(",")]
    seeds = [int(v) for v in args.seeds.split(",")]
    print(f"bench_ssim_variants: N = {args.n}, exact (full-resolution) ground truth; {machine()}")
    start = time.perf_counter()
    per_scene = []
    for k, item in enumerate(args.scenes.split(",")):
        scene, size = item.split(":")
        maps = (args.maps if k == 0 else args.table_maps).split(",")
        scene_rolls = rolls if k == 0 else rolls[:1]
        per_scene.append(
            (f"{scene} {size}²", scene_rolls, run_scene(scene, int(size), maps, scene_rolls, seeds, args.n))
        )
    keys = [k for k in per_scene[0][2][0] if k not in ("scene", "map", "roll", "method", "seed")]
    for title, scene_rolls, rows in per_scene:
        maps = sorted({r["map"] for r in rows})
        print(f"\n{title}, maps {', '.join(maps)}; rolls {scene_rolls}, seeds {seeds}")
        print(
            "| variant | range (all images) | spread of method means (best / worst) | spread w/o mcis | "
            "rotation noise | seed noise | spread / noise | w/o mcis / noise |"
        )
        print("| --- | --- | --- | --- | --- | --- | --- | --- |")
        for key in keys:
            print(summary(rows, key, scene_rolls, seeds))
        print(f"\nper-method means over the maps (roll {scene_rolls[0]}, seed {seeds[0]}):")
        print("| variant | " + " | ".join(METHODS) + " |")
        print("| --- |" + " --- |" * len(METHODS))
        for key in keys:
            means = [
                statistics.fmean(
                    r[key] for r in rows if r["method"] == m and r["roll"] == scene_rolls[0] and r["seed"] == seeds[0]
                )
                for m in METHODS
            ]
            print(f"| {key} | " + " | ".join(f"{v:.5f}" for v in means) + " |")
    print(f"\ntotal {time.perf_counter() - start:.0f} s; {machine()}")


if __name__ == "__main__":
    main()
