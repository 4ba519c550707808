"""Scene-aware sampling against scene-blind sampling and a horizon cut, rendered (issue 22).

For each shared map (the eight 1024×512 Poly Haven maps and the five 256×128 probes,
``--downsample`` shrinks the 1k maps first) the girl (``--scene``) is rendered at
``--size``² against the exact full ground truth (every pixel of the map a light). For
tmms and the two best baselines (Q²-tree, median cut; ``--methods``) and each N
(``--n``, default 100 and 300), three variants of the lights are rendered:

- ``blind``: today's sampling of the whole map;
- ``horizon``: the map zeroed more than 7° below the horizon first (the crude cut, the
  baseline to beat);
- ``aware``: ``sample(..., receptance=V)`` with V the scene's receptance for the view;
- with ``--weighting 0.25,...``, ``aware^γ``: the method stratifies L × (V / max V)^γ (its
  importance weighted by V, not only cut at V = 0), each stratum's power then Σ L Δω over
  its received pixels (the alternative to the cut that ``sample`` does not take).

Printed per (method, N, variant): the mean relative RMSE and SSIM over the maps (JOD with
``--jod``), the change of the mean relative RMSE against ``blind``, on how many maps the
variant is worse, the lights more than 7° below the horizon and the share of the power
they carry; then the receptance's cost against one render at the largest N and against the
first exact ground truth of the view; then, with ``--targets``, N chosen for each target
diffuse lighting error (scene-aware tmms) per map, the error reached and the time, against
one sample at that N.

Run:  ENVSTRATA_DATA=../shared/data python benchmarks/bench_scene_aware.py
          [--downsample 4] [--size 64] [--maps grace,pisa] [--n 100,300] [--jod] [--targets 0.002,0.0005]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import renderers  # noqa: E402
from benchmarks.bench_accuracy import load_maps, machine  # noqa: E402
from pipeline import metrics  # noqa: E402
from pipeline.core.envmap import pixel_angles, total_power  # noqa: E402
from pipeline.core.lights import LightSet, stratum_power  # noqa: E402
from pipeline.core.scene_cut import place_received  # noqa: E402
from pipeline.experiments.scene_aware import scene_normals  # noqa: E402
from pipeline.experiments.target_error import sample_to_target  # noqa: E402
from pipeline.samplers import sample  # noqa: E402
from pipeline.samplers.tmms import clear_cache  # noqa: E402
from renderers import receptance as receptance_module  # noqa: E402

#: The horizon cut's angle below the horizon, degrees (issue 22's crude baseline).
CUT_DEG = 7.0
VARIANTS = ["blind", "horizon", "aware"]


def horizon_mask(height: int, width: int) -> torch.Tensor:
    """(H, W) 1 where a pixel is at most CUT_DEG below the horizon, 0 below that."""
    theta, _ = pixel_angles(height, width)
    keep = (theta <= math.radians(90.0 + CUT_DEG)).double()
    return keep[:, None].expand(height, width).contiguous()


def below(lights, radiance: torch.Tensor) -> tuple[int, float]:
    """Lights more than CUT_DEG below the horizon and the share of the map's power they carry."""
    low = lights.directions[:, 1] < -math.sin(math.radians(CUT_DEG))
    total = float(total_power(radiance).sum())
    return int(low.sum()), float(lights.power[low].sum()) / total if total > 0 else 0.0


def weighted(x: torch.Tensor, n: int, method: str, v: torch.Tensor, gamma: float) -> LightSet:
    """Lights of ``method`` stratifying L × (V / max V)^γ; power Σ L Δω of each stratum's received pixels."""
    strata = sample(x * (v / v.max()).pow(gamma).float(), n, method=method)[0]
    lights = LightSet(strata.directions.clone(), stratum_power(x * (v > 0), strata.labels, n), strata.labels)
    place_received(lights, v > 0)
    return lights


def run_map(name, x, args, rows, costs) -> None:
    h, w = x.shape[-2:]
    size = args.size
    start = time.perf_counter()
    gt, mask = renderers.ground_truth(args.scene, x, resolution="full", width=size, height=size, cache=False)
    gt_s = time.perf_counter() - start
    receptance_module.forget()
    start = time.perf_counter()
    v = receptance_module.receptance(args.scene, 0, size, size, h, w)
    costs.append((name, time.perf_counter() - start, gt_s))
    weights = {"blind": None, "horizon": horizon_mask(h, w), "aware": v}
    reference = gt.permute(2, 0, 1)
    for method in args.methods:
        for n in args.n:
            sets = [sample(x, n, method=method, receptance=weights[k])[0] for k in VARIANTS[:3]]
            sets += [weighted(x, n, method, v, gamma) for gamma in args.weighting]
            start = time.perf_counter()
            images, _ = renderers.render(args.scene, sets, size, size, envmap=x)
            costs.append((f"render {name} {method} {n}", (time.perf_counter() - start) / len(sets), None))
            ours = images.permute(0, 3, 1, 2)
            rel = metrics.relative_rmse(ours, reference, mask)
            ssim = metrics.ssim(ours, reference, mask).score
            jod = metrics.jod(ours, reference, mask) if args.jod else torch.full((len(sets),), float("nan"))
            for k, variant in enumerate(VARIANTS):
                rows.append(
                    (method, n, variant, name, float(rel[k]), float(ssim[k]), float(jod[k]), *below(sets[k], x))
                )
    print(f"  {name} ({w}x{h}) done: GT {gt_s:.1f} s; {machine()}", flush=True)


def report(rows, costs, args) -> None:
    print(f"\n{args.scene} {args.size}², exact full GT, {len({r[3] for r in rows})} maps")
    print("| method | N | variant | rel. RMSE | vs blind | worse on | SSIM | JOD | lights > 7° below | their power |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for method in args.methods:
        for n in args.n:
            blind = {r[3]: r[4] for r in rows if r[:3] == (method, n, "blind")}
            for variant in VARIANTS:
                sel = [r for r in rows if r[:3] == (method, n, variant)]
                rel = np.mean([r[4] for r in sel])
                change = rel / np.mean(list(blind.values())) - 1.0
                worse = sum(r[4] > blind[r[3]] for r in sel)
                print(
                    f"| {method} | {n} | {variant} | {rel:.5f} | {100 * change:+.1f} % | {worse}/{len(sel)} | "
                    f"{np.mean([r[5] for r in sel]):.4f} | {np.mean([r[6] for r in sel]):.3f} | "
                    f"{np.mean([r[7] for r in sel]):.1f} | {100 * np.mean([r[8] for r in sel]):.1f} % |"
                )
    rec = [c for c in costs if c[2] is not None]
    render = np.median([c[1] for c in costs if c[2] is None and c[0].split()[-1] == str(max(args.n))])
    print(
        f"\nreceptance: median {np.median([c[1] for c in rec]):.2f} s per map size (uncached), against "
        f"one render at N = {max(args.n)} {render:.3f} s and the first exact GT of the view {rec[0][2]:.1f} s"
    )


def targets(maps, args) -> None:
    print("\ntarget error (diffuse), scene-aware tmms: N found, error reached, seconds, one sample at N")
    print("| map | E | N | error | s | one sample s |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, x in maps:
        v = receptance_module.receptance(args.scene, 0, args.size, args.size, *x.shape[-2:])
        shown = scene_normals(args.scene, 0, args.size, args.size)
        for target in args.targets:
            start = time.perf_counter()
            try:
                found = sample_to_target(x, target, "tmms", receptance=v, normals=shown, max_n=args.max_n)
            except Exception as exc:  # a target out of reach is a result here, not a failure
                print(f"| {name} | {target:g} | — | {exc} | | |")
                continue
            seconds = time.perf_counter() - start
            clear_cache()
            one = time.perf_counter()
            sample(x, found.n, receptance=v)
            one = time.perf_counter() - one
            print(f"| {name} | {target:g} | {found.n} | {found.error:.6f} | {seconds:.2f} | {one:.2f} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="girl")
    ap.add_argument("--size", type=int, default=256, help="render width and height")
    ap.add_argument("--downsample", type=int, default=1, help="downsample the 1k maps by this factor first")
    ap.add_argument("--maps", help="comma-separated map names (default: every shared map)")
    ap.add_argument("--methods", default="tmms,q2tree,median_cut")
    ap.add_argument("--n", default="100,300")
    ap.add_argument("--jod", action="store_true", help="also score ColorVideoVDP's JOD (slow)")
    ap.add_argument("--targets", default="", help="target diffuse lighting errors, e.g. 0.002,0.0005")
    ap.add_argument("--max-n", type=int, default=2000)
    ap.add_argument("--weighting", default="", help="exponents γ of the V-weighted variants, e.g. 0.125,0.25,0.5")
    args = ap.parse_args()
    args.methods = args.methods.split(",")
    args.n = [int(v) for v in args.n.split(",")]
    args.targets = [float(v) for v in args.targets.split(",") if v]
    args.weighting = [float(v) for v in args.weighting.split(",") if v]
    VARIANTS.extend(f"aware^{gamma:g}" for gamma in args.weighting)
    print(machine())
    maps = load_maps(args.downsample)
    if args.maps:
        wanted = args.maps.split(",")
        maps = [(name, x) for name, x in maps if name in wanted]
    rows, costs = [], []
    for name, x in maps:
        run_map(name, x, args, rows, costs)
    report(rows, costs, args)
    if args.targets:
        targets(maps, args)
    print(machine())


if __name__ == "__main__":
    main()
