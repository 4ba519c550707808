"""``envstrata sweep rotation|viewpoint|samples|materials MAP...``: the paper's Section 4 sweeps.

Each sweep is a set of work units run by the same resumable job as ``envstrata
sequence`` (``pipeline.experiments.runner``; the sweeps are ``pipeline.experiments.sweeps``), so it writes the same ``metrics.csv`` (plus a
column for the swept variable and one for the map), lights, and ``report.html`` with the
curves against the swept variable, mean/variance and rankings per method.

- rotation (Sec. 4.2): 36 angles evenly in [0°, 350°] about +Y, as whole-pixel rolls of
  the map (the roll nearest each angle; the exact angle is recorded in ``angle``);
- viewpoint (Sec. 4.4): ``--views`` seeded random orbit views (``renderers.orbit_views``);
- samples (Sec. 4.5): N from 80 to 400 step 20, randomised methods averaged over
  ``--runs`` seeds (the paper: 10);
- materials (Sec. 4.1): diffuse and the 12 Phong settings of Table 1 on the ball.

Paper-scale settings are the defaults of the swept variable; image and ground-truth
sizes default small so that a sweep finishes on a laptop CPU — raise them with flags.
Also runnable as ``python -m cli.sweep ...``.
"""

from __future__ import annotations

import sys

from pipeline.core.errors import EnvstrataError
from pipeline.experiments.experiment import Experiment
from pipeline.experiments.gt_adequacy import check_resolution
from pipeline.experiments.spec import RunSettings, compared_methods
from pipeline.experiments.sweeps import SWEEPS, n_values, sweep_frames

from .common import (
    INPUT_HELP,
    add_gt_resolution_argument,
    add_material_arguments,
    add_method_argument,
    add_param_argument,
    add_render_size_arguments,
    add_run_arguments,
    add_sanitize_argument,
    add_scene_argument,
    add_seed_argument,
    check_image_size,
    executor_from_args,
    load_maps,
    note_seed,
    parse_gt_resolution,
    parse_methods,
    parse_params,
    resolve_device,
)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("sweep")
    p.add_argument("kind", choices=SWEEPS, help="what to sweep")
    p.add_argument("maps", metavar="MAP", nargs="+", help=INPUT_HELP + " (the first frame of each is used)")
    p.add_argument("--out", required=True, help="output folder (a rerun resumes it)")
    add_scene_argument(p, default_help=" (default: girl; ball for the materials sweep)")
    p.add_argument("-n", type=int, default=300, help="lights per map (default 300; the samples sweep varies it)")
    add_method_argument(
        p,
        "comma-separated sampler names (default: every registered method but the ground truth and the "
        "temporal ones; see `envstrata methods`)",
        many=True,
    )
    p.add_argument("--angles", type=int, default=36, help="rotation: angle count over [0, 360) (default 36)")
    p.add_argument("--views", type=int, default=20, help="viewpoint: number of random views (default 20)")
    p.add_argument("--n-range", default="80:400:20", help="samples: START:STOP:STEP, inclusive (default 80:400:20)")
    p.add_argument("--runs", type=int, default=10, help="samples: seeds averaged for randomised methods (default 10)")
    add_param_argument(p)
    add_render_size_arguments(p)
    add_gt_resolution_argument(p)
    add_material_arguments(p, "material of the non-material sweeps: diffuse or phong (default diffuse)")
    add_seed_argument(p, "seed of the randomised samplers (default 0; views are orbit_views(scene, K, seed=0))")
    add_sanitize_argument(p)
    add_run_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    methods = parse_methods(args.methods, compared_methods())
    note_seed(args, methods)
    sampler_params = parse_params(args.param, methods)
    if args.runs < 1:
        raise EnvstrataError("--runs must be at least 1")
    check_image_size(args.width, args.height)
    gt_resolution = parse_gt_resolution(args.gt_resolution)
    executor = executor_from_args(args)
    scene = args.scene or ("ball" if args.kind == "materials" else "girl")
    maps = load_maps(args.maps, args.sanitize)
    for name, radiance in maps:
        check_resolution(gt_resolution, radiance.shape, name)
    counts = n_values(args.n_range) if args.kind == "samples" else ()
    frames, x_column = sweep_frames(args.kind, maps, angles=args.angles, views=args.views, counts=counts)
    settings = RunSettings(
        scene=scene,
        n=args.n,
        methods=methods,
        width=args.width,
        height=args.height,
        gt_resolution=gt_resolution,
        material=args.material,
        ks=args.ks,
        ns=args.ns,
        view=0,
        seed=args.seed,
        jod=not args.no_jod,
        light_model=args.light_model,
        scene_aware=args.scene_aware,
        sampler_params=sampler_params,
        runs=args.runs if args.kind == "samples" else 1,
        x_column=x_column,
        temporal=False,
    )
    title = f"{args.kind} sweep — {', '.join(n for n, _ in maps)} — {scene}"
    job = Experiment("", settings, frames, title=title, unit="sweep unit").open(
        args.out, device=resolve_device(args.device), cache_dir=args.cache_dir
    )
    with executor:
        outcome = job.run(executor, progress=not args.no_progress)
    print(f"metrics: {outcome.metrics}\nreport: {outcome.report}")
    outcome.check()
    return 0


if __name__ == "__main__":
    from .main import main

    sys.exit(main(["sweep", *sys.argv[1:]]))
