"""``envstrata bench [MAP...]``: sampling time against error for every method and N.

For N ∈ {80, 160, 300, 400} (``-n``, also spelt ``--n``) every method samples every map (default: the
eight 1024×512 Poly Haven maps of the manifest) and the girl scene is rendered and
scored against its ground truth; the report plots error against time, one curve per
method with MCIS as the reference line, and the table is printed. Timings are of the
sampling only, on this machine (printed with the table). Before the first unit, every method
samples the first map once, untimed, in every process that runs units (this one, or each Dask
worker), so that no unit's time includes warm-up (kernel compilation and loading, first
allocations).
"""

from __future__ import annotations

import os
import platform
from collections import defaultdict

import numpy as np
import torch

from pipeline.core import data
from pipeline.core.errors import EnvstrataError
from pipeline.experiments import metric_table
from pipeline.experiments.bench import bench_frames, timed_sampler_params, warm_up
from pipeline.experiments.experiment import Experiment
from pipeline.experiments.gt_adequacy import check_resolution
from pipeline.experiments.result_folder import ResultFolder
from pipeline.experiments.spec import RunSettings, compared_methods, merge_sampler_params

from .common import (
    add_gt_resolution_argument,
    add_method_argument,
    add_param_argument,
    add_render_size_arguments,
    add_run_arguments,
    add_scene_argument,
    check_image_size,
    executor_from_args,
    load_maps,
    parse_gt_resolution,
    parse_methods,
    parse_params,
    resolve_device,
)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("bench")
    p.add_argument("maps", metavar="MAP", nargs="*", help="maps (default: the 1024x512 maps of data_manifest.yaml)")
    p.add_argument("--out", required=True, help="output folder (a rerun resumes it)")
    p.add_argument(
        "-n", "--n", dest="n", default="80,160,300,400", help="light counts, comma-separated (default 80,160,300,400)"
    )
    add_method_argument(
        p,
        "comma-separated sampler names (default: every registered method but the ground truth and the "
        "temporal ones; see `envstrata methods`)",
        many=True,
    )
    add_scene_argument(p, "girl", " (default girl)")
    add_param_argument(p)
    add_render_size_arguments(p)
    add_gt_resolution_argument(p)
    add_run_arguments(p)
    p.set_defaults(func=run)


#: The summary's metrics (of the metric table) and the width of each one's column.
SUMMARY_COLUMNS = (("sample_s", 11), ("rel_rmse", 11), ("ssim", 9), ("lighting_diffuse", 12), ("lighting_cos20", 12))


def summary(folder: ResultFolder) -> str:
    """Mean sampling time, relative RMSE, SSIM and the exact lighting errors per (method, N), as a table."""
    rows = folder.read_metrics()
    shown = [(metric_table.get(key), width) for key, width in SUMMARY_COLUMNS]
    cells = defaultdict(lambda: {m.name: [] for m, _ in shown})
    for r in rows:
        bucket = cells[r["method"], int(r["n"])]
        for m, _ in shown:
            if r.get(m.name):
                bucket[m.name].append(float(r[m.name]))
    lines = [
        f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} CPUs, "
        f"torch {torch.__version__}, {'CUDA ' + torch.cuda.get_device_name() if torch.cuda.is_available() else 'CPU'}",
        f"{'method':<13}{'N':>5}" + "".join(f"{m.short:>{width}}" for m, width in shown),
    ]
    for (method, n), c in sorted(cells.items(), key=lambda kv: (kv[0][0], kv[0][1])):
        mean = [f"{np.mean(c[m.name]):.{m.decimals}f}" if c[m.name] else "-" for m, _ in shown]
        lines.append(f"{method:<13}{n:>5}" + "".join(f"{text:>{width}}" for text, (_, width) in zip(mean, shown)))
    return "\n".join(lines)


def run(args) -> int:
    try:
        counts = [int(v) for v in args.n.split(",") if v.strip()]
    except ValueError:
        raise EnvstrataError(f"--n must be comma-separated integers, got {args.n!r}") from None
    if not counts or min(counts) < 1:
        raise EnvstrataError(f"--n needs positive light counts, got {args.n!r}")
    methods = parse_methods(args.methods, compared_methods())  # an unknown name fails before any map is loaded
    sampler_params = merge_sampler_params(timed_sampler_params(), parse_params(args.param, methods))
    check_image_size(args.width, args.height)
    gt_resolution = parse_gt_resolution(args.gt_resolution)
    executor = executor_from_args(args)
    specs = args.maps or data.names((1024, 512))
    maps = load_maps(specs, sanitize=False)
    for name, radiance in maps:
        check_resolution(gt_resolution, radiance.shape, name)
    frames = bench_frames(maps, counts)
    settings = RunSettings(
        scene=args.scene,
        n=counts[0],
        methods=methods,
        width=args.width,
        height=args.height,
        gt_resolution=gt_resolution,
        jod=not args.no_jod,
        light_model=args.light_model,
        scene_aware=args.scene_aware,
        x_column="n",
        temporal=False,
        lighting_error=True,
        sampler_params=sampler_params,
    )
    title = f"run time against error — {args.scene}"
    job = Experiment("", settings, frames, title=title).open(
        args.out, device=resolve_device(args.device), cache_dir=args.cache_dir
    )
    with executor:
        device = str(job.runner.device)
        executor.run_everywhere(warm_up, maps[0][1], min(counts), methods, settings.sampler_params, device)
        outcome = job.run(executor, progress=not args.no_progress)
    print(summary(job.runner.folder))
    print(f"metrics: {outcome.metrics}\nreport: {outcome.report}")
    outcome.check()
    return 0
