"""Accuracy of every sampler against the exact reference, and tmms's ablations.

For every shared map (the eight 1024×512 Poly Haven maps and the five 256×128 probes, at
their full resolution unless ``--downsample``) and N (default 300), each method's lights
are scored with :func:`pipeline.metrics.lighting_error`: the diffuse irradiance and the
cos^20 / cos^100 lobe integrals for 256 normals, from every pixel of the map (the paper's
ground truth) against the same integrals from the N lights. Printed per method: the mean
relative error over the maps, the mean rank among the rows (1 = best) and the median
sampling time. Then tmms's ablations, each changing one thing from the default:
placement, mean-shift grid, fusion rule, pruning rule, tone mapping, range bandwidth.
Then, per map and N, how tmms and tmms_paper made their strata (``lights.stats``, a
:class:`pipeline.samplers.tmms.StageStats`): mean-shift segments, regions after pruning,
after Algorithm 1, made by the extra split (not in the paper), merged by Algorithm 2, and
the seconds of each stage. Then the mean-shift segment counts before pruning at grid 1 and 2
and their agreement (adjusted Rand index).

``--synthetic`` scores a family of maps the tuning never saw instead: the built-in sky (sun
at a seeded elevation and azimuth, seeded clouds) and studio (3–5 seeded soft boxes) at
1024×512, ``--seeds`` of each.

Run:  ENVSTRATA_DATA=../shared/data python benchmarks/bench_accuracy.py [--n 80,160,300,400]
          [--downsample 2] [--no-ablations] [--no-segments] [--no-stages] [--csv out.csv]
      python benchmarks/bench_accuracy.py --synthetic [--seeds 4] [--height 512]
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

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.core import data, hdr_io, synthetic  # noqa: E402
from pipeline.core.envmap import downsample  # noqa: E402
from pipeline.core.tonemap import tone_map  # noqa: E402
from pipeline.experiments.spec import compared_methods  # noqa: E402
from pipeline.metrics import lighting_error, lighting_reference  # noqa: E402
from pipeline.numerics.meanshift import mean_shift_segments  # noqa: E402
from pipeline.samplers import sample  # noqa: E402
from pipeline.samplers.tmms import clear_cache  # noqa: E402

LOBES = (1, 20, 100)

#: tmms variants, each one change from the default (see pipeline/samplers/tmms.py).
ABLATIONS = {
    "tmms": {},
    "placement=centre": {"placement": "centre"},
    "grid=1": {"grid": 1},
    "fusion=bounded": {"fusion": "bounded"},
    "prune=colour": {"prune": "colour"},
    "tonemap=False h_r=1": {"tonemap": False, "h_r": 1.0},
    "tonemap=False h_r=3": {"tonemap": False, "h_r": 3.0},
    "h_r=0.03 (first version)": {"h_r": 0.03},
    "h_r=0.1": {"h_r": 0.1},
    "h_r=0.3": {"h_r": 0.3},
    "h_r=10 (one segment)": {"h_r": 10.0},
}

#: tmms_paper variants: its light placement.
PAPER_ABLATIONS = {
    "tmms_paper placement=energy": {"placement": "energy"},
}

#: The samplers whose LightSets carry a StageStats.
STAGED = ("tmms", "tmms_paper")


def machine() -> str:
    return (
        f"{platform.machine()} {platform.processor() or ''}, {os.cpu_count()} CPUs, torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads, load average {os.getloadavg()[0]:.2f}"
    )


def load_maps(factor: int) -> list[tuple[str, torch.Tensor]]:
    maps = []
    for name in data.names():
        x = hdr_io.load(data.resolve(name))
        if factor > 1 and x.shape[-1] >= 512:  # the probes are small already
            x = downsample(x, factor)
        maps.append((name, x))
    return maps


def synthetic_maps(seeds: int, height: int) -> list[tuple[str, torch.Tensor]]:
    """The built-in sky and studio, ``seeds`` of each: maps no parameter was chosen on."""
    maps = []
    for seed in range(seeds):
        g = torch.Generator().manual_seed(1000 + seed)
        elevation, azimuth = 5.0 + 60.0 * float(torch.rand((), generator=g)), 360.0 * float(torch.rand((), generator=g))
        sky = synthetic.sky_with_sun(height, sun_elevation=elevation, sun_azimuth=azimuth, seed=seed)
        maps.append((f"sky seed {seed} (sun {elevation:.0f}° / {azimuth:.0f}°)", sky))
    for seed in range(seeds):
        maps.append(
            (f"studio seed {seed} ({3 + seed % 3} boxes)", synthetic.studio(height, boxes=3 + seed % 3, seed=seed))
        )
    return maps


def score(rows: dict, maps, counts, variants: dict, stages: dict | None = None) -> None:
    """rows[(label, n)] = list of (errors per lobe, seconds, map), one per map; stages[(label, n,
    map)] = the StageStats of a tmms / tmms_paper row."""
    for name, x in maps:
        reference = lighting_reference(x, lobes=LOBES)
        for n in counts:
            for label, (method, params) in variants.items():
                clear_cache()
                start = time.perf_counter()
                lights = sample(x, n, method=method, **params)[0]
                seconds = time.perf_counter() - start
                errors = lighting_error(lights, x, lobes=LOBES, reference=reference)
                rows.setdefault((label, n), []).append(([errors[e] for e in LOBES], seconds, name))
                if stages is not None and label in STAGED:
                    stages[label, n, name] = lights.stats
        print(f"  {name} done ({machine()})", flush=True)


def table(rows: dict, labels: list[str], n: int, title: str) -> list[str]:
    errs = {label: np.array([r[0] for r in rows[label, n]]) for label in labels}
    ranks = {label: [] for label in labels}
    for k in range(len(LOBES)):
        stacked = np.stack([errs[label][:, k] for label in labels])
        order = stacked.argsort(0).argsort(0) + 1
        for i, label in enumerate(labels):
            ranks[label].append(order[i].mean())
    lines = [
        f"{title}, N = {n}, {len(next(iter(errs.values())))} maps",
        f"| {'':<26} | diffuse | cos^20 | cos^100 | mean rank (diffuse / cos^20 / cos^100) | median s |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for label in sorted(labels, key=lambda lab: errs[lab][:, 0].mean()):
        e, r = errs[label].mean(0), ranks[label]
        t = statistics.median(s for _, s, _ in rows[label, n])
        lines.append(
            f"| {label:<26} | {e[0]:.5f} | {e[1]:.5f} | {e[2]:.5f} | {r[0]:.2f} / {r[1]:.2f} / {r[2]:.2f} | {t:.3f} |"
        )
    return lines


def stage_table(stages: dict, maps, n: int) -> list[str]:
    """Per map, what each stage of tmms and tmms_paper made at N = n (counts, then seconds)."""
    lines = [
        f"strata per stage, N = {n}: mean-shift segments → after pruning → after Algorithm 1, + made by the extra "
        "split (not in the paper), − merged by Algorithm 2; seconds tone map + mean-shift / prune / Alg. 1 / extra / Alg. 2",
        "| map | method | segments | pruned | Alg. 1 | extra split | Alg. 2 merged | s: ms / prune / Alg. 1 / extra / Alg. 2 |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, _ in maps:
        for label in STAGED:
            st = stages.get((label, n, name))
            if st is None:
                continue
            t = st.seconds
            lines.append(
                f"| {name} | {label} | {st.segments} | {st.pruned} | {st.split} | {st.extra_split} | {st.merged} | "
                f"{t['tonemap'] + t['meanshift']:.2f} / {t['prune']:.2f} / {t['split']:.2f} / {t['extra_split']:.2f} / "
                f"{t['merge']:.2f} |"
            )
    for label in STAGED:
        got = [stages[label, n, name] for name, _ in maps if (label, n, name) in stages]
        if got:
            merged = sum(st.merged_to_n for st in got)
            made = sum(st.extra_split for st in got) / max(sum(st.strata for st in got), 1)
            lines.append(
                f"{label}: Algorithm 2 merged down to N (no extra split) on {merged} of {len(got)} maps; "
                f"the extra split made {made:.0%} of all strata"
            )
    return lines


def adjusted_rand_index(a: np.ndarray, b: np.ndarray) -> float:
    """Adjusted Rand index of two label maps (Hubert and Arabie), from their contingency table."""
    from scipy.sparse import coo_matrix

    a = np.unique(a.ravel(), return_inverse=True)[1]
    b = np.unique(b.ravel(), return_inverse=True)[1]
    table_ = coo_matrix((np.ones(a.size), (a, b))).tocsr()
    pairs = lambda v: float((np.asarray(v, np.float64) * (np.asarray(v, np.float64) - 1) / 2).sum())  # noqa: E731
    both, left, right = pairs(table_.data), pairs(table_.sum(1)), pairs(table_.sum(0))
    expected = left * right / pairs([a.size])
    top = (left + right) / 2
    return (both - expected) / (top - expected) if top != expected else 1.0


def segments(maps) -> list[str]:
    lines = [
        "mean-shift segments before pruning (defaults; grid 2 labels per pixel vs grid 1), and seconds",
        "| map | size | grid 1 | grid 2 (blocks) | ARI | grid 1 s | grid 2 s |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, x in maps:
        features = tone_map(x)
        found = {}
        for grid in (1, 2):
            start = time.perf_counter()
            labels, _ = mean_shift_segments(features, grid=grid)
            found[grid] = (labels.numpy(), time.perf_counter() - start)
        h, w = x.shape[-2:]
        lines.append(
            f"| {name} | {w}×{h} | {found[1][0].max() + 1} | {found[2][0].max() + 1} ({h * w // 4}) | "
            f"{adjusted_rand_index(found[1][0], found[2][0]):.3f} | {found[1][1]:.2f} | {found[2][1]:.2f} |"
        )
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", default="300", help="light counts, comma-separated (default 300)")
    ap.add_argument("--downsample", type=int, default=1, help="downsample the 1k maps by this factor first")
    ap.add_argument("--no-ablations", action="store_true")
    ap.add_argument("--paper-ablations", action="store_true", help="with --no-ablations: still tmms_paper's variants")
    ap.add_argument("--no-segments", action="store_true")
    ap.add_argument("--no-stages", action="store_true", help="leave out the per-stage strata table")
    ap.add_argument("--synthetic", action="store_true", help="the built-in sky and studio family instead")
    ap.add_argument("--seeds", type=int, default=4, help="--synthetic: maps of each kind")
    ap.add_argument("--height", type=int, default=512, help="--synthetic: map height (width twice that)")
    ap.add_argument("--maps", help="only these shared maps, comma-separated")
    ap.add_argument("--csv", help="write every (variant, N, map) score here")
    args = ap.parse_args()
    counts = [int(v) for v in args.n.split(",")]
    print(machine())
    if args.synthetic:
        maps = synthetic_maps(args.seeds, args.height)
    else:
        maps = load_maps(args.downsample)
        if args.maps:
            maps = [(name, x) for name, x in maps if name in args.maps.split(",")]
    variants = {m: (m, {}) for m in compared_methods()}
    if not args.no_ablations:
        variants.update({label: ("tmms", params) for label, params in ABLATIONS.items() if label != "tmms"})
    if not args.no_ablations or args.paper_ablations:
        variants.update({label: ("tmms_paper", params) for label, params in PAPER_ABLATIONS.items()})
    rows: dict = {}
    stages: dict = {}
    start = time.perf_counter()
    score(rows, maps, counts, variants, stages)
    print(f"scored in {time.perf_counter() - start:.0f} s; {machine()}\n")
    for n in counts:
        print("\n".join(table(rows, list(compared_methods()), n, "methods")) + "\n")
        if not args.no_ablations or args.paper_ablations:
            tuned = [k for k in ABLATIONS if k != "tmms"] if not args.no_ablations else []
            labels = ["tmms", *tuned, "tmms_paper", *PAPER_ABLATIONS]
            print("\n".join(table(rows, labels, n, "tmms and tmms_paper ablations")) + "\n")
        if not args.no_stages:
            print("\n".join(stage_table(stages, maps, n)) + "\n")
    if len(counts) > 1:
        print("mean diffuse error against N:")
        for label in variants:
            print(f"  {label:<26} " + "  ".join(f"{np.mean([r[0][0] for r in rows[label, n]]):.5f}" for n in counts))
    if not args.no_segments:
        print("\n".join(segments(maps)))
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            out = csv.writer(fh)
            out.writerow(["variant", "n", "map", *[f"cos{e}" for e in LOBES], "sample_s"])
            for (label, n), entries in rows.items():
                for errors, seconds, name in entries:
                    out.writerow([label, n, name, *[f"{v:.6g}" for v in errors], f"{seconds:.4f}"])
    print(machine())


if __name__ == "__main__":
    main()
