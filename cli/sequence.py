"""``envstrata sequence [FRAMES]``: every frame × every method → metrics.csv, lights, report."""

from __future__ import annotations

import logging

from pipeline.core.errors import EnvstrataError
from pipeline.experiments.experiment import Experiment
from pipeline.experiments.gt_adequacy import check_resolution
from pipeline.experiments.spec import RunSettings, compared_methods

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
    add_target_arguments,
    check_image_size,
    check_target_arguments,
    executor_from_args,
    first_frame_size,
    frame_sources,
    note_seed,
    parse_gt_resolution,
    parse_methods,
    parse_params,
    resolve_device,
)

log = logging.getLogger("envstrata")

#: With no FRAMES: the built-in flame sequence at a size that finishes in minutes on a laptop.
DEFAULT_FRAMES = "synthetic:flame:32"
DEFAULT_N = 300


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("sequence")
    p.add_argument(
        "frames",
        metavar="FRAMES",
        nargs="?",
        default=DEFAULT_FRAMES,
        help=f"{INPUT_HELP}; default: the built-in flame sequence ({DEFAULT_FRAMES})",
    )
    add_scene_argument(p, "girl", " (default girl)")
    p.add_argument("-n", type=int, help=f"lights per frame (default {DEFAULT_N}; or --target-error)")
    add_method_argument(
        p,
        "comma-separated sampler names (default: every registered method but the ground truth, "
        "tmms_temporal included; see `envstrata methods`)",
        many=True,
    )
    p.add_argument("--out", required=True, help="output folder (created; a rerun resumes it)")
    add_param_argument(p)
    add_render_size_arguments(p)
    add_target_arguments(p, "each frame and method gets")
    p.add_argument("--frames", dest="max_frames", type=int, metavar="K", help="only the first K frames")
    add_gt_resolution_argument(p)
    add_material_arguments(p)
    p.add_argument("--view", type=int, default=0, help="0: the scene's camera; k: the k-th orbit view")
    p.add_argument("--batch", type=int, default=4, help="frames sampled together (default 4)")
    add_seed_argument(p)
    p.add_argument(
        "--unchanged-tolerance",
        type=float,
        default=0.0,
        help="a frame within this relative max difference of the previous one reuses its results "
        "(default 0: only bit-identical frames)",
    )
    p.add_argument("--save-images", action="store_true", help="write every rendering as EXR and PNG")
    add_sanitize_argument(p)
    p.add_argument("--fail-fast", action="store_true", help="stop at the first bad frame instead of skipping it")
    add_run_arguments(
        p,
        jod_help="skip the ColorVideoVDP metric (the slowest one)",
        cache_help="ground-truth cache folder (default ~/.cache/envstrata/gt)",
    )
    p.set_defaults(func=run)


def run(args) -> int:
    if args.n is None and args.target_error is None:
        args.n = DEFAULT_N
    check_target_arguments(args)
    if args.n is not None and args.n < 1:
        raise EnvstrataError(f"-n must be at least 1, got {args.n}")
    check_image_size(args.width, args.height)
    gt_resolution = parse_gt_resolution(args.gt_resolution)
    executor = executor_from_args(args)
    methods = parse_methods(args.methods, compared_methods(temporal=True))
    note_seed(args, methods)
    sampler_params = parse_params(args.param, methods)
    settings = RunSettings(
        scene=args.scene,
        n=DEFAULT_N if args.n is None else args.n,  # unused with a target
        methods=methods,
        width=args.width,
        height=args.height,
        gt_resolution=gt_resolution,
        material=args.material,
        ks=args.ks,
        ns=args.ns,
        view=args.view,
        seed=args.seed,
        jod=not args.no_jod,
        light_model=args.light_model,
        scene_aware=args.scene_aware,
        sampler_params=sampler_params,
        save_images=args.save_images,
        unchanged_tolerance=args.unchanged_tolerance,
        target_error=args.target_error,
        target_lobe=args.lobe,
        target_max_n=args.max_n,
    )
    if not args.unchanged_tolerance >= 0:
        raise EnvstrataError(f"--unchanged-tolerance must be >= 0, got {args.unchanged_tolerance}")
    frames = frame_sources(args.frames, sanitize=args.sanitize)
    if (size := first_frame_size(args.frames)) is not None:  # the frames of a sequence share one size
        check_resolution(gt_resolution, size, frames[0].name)
    if args.max_frames is not None:
        if args.max_frames < 1:
            raise EnvstrataError(f"--frames must be at least 1, got {args.max_frames}")
        frames = frames[: args.max_frames]
    count = f"n = {args.n}" if args.target_error is None else f"N for lighting error <= {args.target_error:g}"
    title = f"{args.frames} — {args.scene}, {count}"
    experiment = Experiment("", settings, frames, batch_size=args.batch, title=title, unit="frame")
    job = experiment.open(
        args.out, device=resolve_device(args.device), cache_dir=args.cache_dir, fail_fast=args.fail_fast
    )
    with executor:
        outcome = job.run(executor, progress=not args.no_progress)
    print(f"metrics: {outcome.metrics}\nreport: {outcome.report}")
    outcome.check()
    return 0
