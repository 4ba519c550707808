"""``envstrata paper --out DIR``: the paper's Section 4, every table and figure, and a verdict on each claim.

Each experiment (``pipeline.experiments.paper``) runs in its own sub-folder of DIR on the sweep/sequence job
(resumable: rerun the same command and finished units are skipped; ``--only`` runs some of
them), all sharing one ground-truth cache (default ``DIR/gt_cache``). Then the tables
(``DIR/tables/*.csv``), figures (``DIR/figures/*.png``) and ``DIR/report.html`` are rebuilt from
whatever has finished. ``--quick`` is a smoke run of the whole suite (minutes, provisional).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

from pipeline.core import data
from pipeline.core.errors import EnvstrataError
from pipeline.experiments.experiment import Experiment
from pipeline.experiments.gt_adequacy import check_resolution
from pipeline.experiments.paper import (
    ABLATIONS,
    PaperConfig,
    default_maps,
    experiments,
    record_provenance,
    sweep_methods,
)
from pipeline.experiments.paper_direct import (
    ablation_settings,
    check,
    machine,
    run_ablation,
    run_timing,
    timing_settings,
)
from pipeline.experiments.paper_report import build
from pipeline.experiments.result_folder import ResultFolder
from pipeline.experiments.spec import compared_methods

from .common import (
    INPUT_HELP,
    add_param_argument,
    add_run_arguments,
    check_image_size,
    executor_from_args,
    first_frame_size,
    frame_sources,
    load_maps,
    parse_gt_resolution,
    parse_params,
    resolve_device,
)

log = logging.getLogger("envstrata")

#: Experiment names --only accepts (sub-folders of DIR).
EXPERIMENTS = ("materials", "rotation", "maps", "viewpoint", "samples", "sequence", "timing", "ablation")
#: --quick's maps when --maps gives none: built-in, so the smoke run needs no data.
QUICK_MAPS = ["synthetic:sky:32", "synthetic:studio:32"]


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("paper")
    p.add_argument("--out", required=True, help="output folder (a rerun resumes it)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="a smoke run: 2 maps, 4 rotations, 3 views, N in {80, 300}, 32x32 renders, 32x16 GT, no JOD",
    )
    p.add_argument(
        "--maps",
        nargs="+",
        metavar="MAP",
        help=INPUT_HELP + " (default: the shared maps of data_manifest.yaml; with --quick two built-in ones)",
    )
    p.add_argument("--sequence", metavar="FRAMES", help="the sequence of Fig. 12-13 (default: the built-in flame)")
    p.add_argument("--only", help=f"comma-separated experiments to run ({', '.join(EXPERIMENTS)}); default all")
    p.add_argument("--width", type=int, help="render width (default 256; --quick 32)")
    p.add_argument("--height", type=int, help="render height (default 256; --quick 32)")
    p.add_argument("--gt-resolution", help="full (every map pixel a light, the default) or WxH (--quick: 32x16)")
    add_param_argument(p)
    add_run_arguments(
        p,
        jod_help="skip ColorVideoVDP (--quick always does)",
        cache_help="the ground-truth cache all experiments share (default DIR/gt_cache)",
        progress_help="no progress bars",
    )
    p.set_defaults(func=run)


def _config(args) -> PaperConfig:
    config = PaperConfig.for_mode(args.quick)
    if args.width is not None:
        config.width = args.width
    if args.height is not None:
        config.height = args.height
    check_image_size(config.width, config.height)
    config.scene_aware = args.scene_aware
    if args.gt_resolution is not None:
        config.gt_resolution = parse_gt_resolution(args.gt_resolution)
    if args.no_jod:
        config.jod = False
    config.light_model = args.light_model
    if args.sequence:
        config.sequence, config.sequence_frames = args.sequence, None
    config.sampler_params = parse_params(args.param, compared_methods(temporal=True))
    return config


def _only(text: str | None) -> list[str]:
    if text is None:
        return list(EXPERIMENTS)
    chosen = [t.strip() for t in text.split(",") if t.strip()]
    unknown = [t for t in chosen if t not in EXPERIMENTS]
    if unknown or not chosen:
        raise EnvstrataError(f"--only {text!r}: use some of {', '.join(EXPERIMENTS)}")
    return chosen


def _map_lists(args) -> dict[str, list[str]]:
    if args.maps:
        return {key: list(args.maps) for key in ("seven", "all", "fig8", "views", "timing")}
    if args.quick:
        return {key: list(QUICK_MAPS) for key in ("seven", "all", "fig8", "views", "timing")}
    return default_maps(data.names())


def _job(experiment, out: Path, device, cache_dir: str):
    """A paper experiment bound to its sub-folder of ``out`` (its run.json checked, nothing written)."""
    batch = 4 if experiment.settings.temporal else 1
    run = Experiment(experiment.name, experiment.settings, experiment.frames, batch_size=batch)
    return run.open(out / experiment.name, device=device, cache_dir=cache_dir)


def run(args) -> int:
    started = time.perf_counter()
    only = _only(args.only)
    config = _config(args)
    executor = executor_from_args(args)
    device = resolve_device(args.device)
    tmms_params = config.sampler_params.get("tmms", {})
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise EnvstrataError(f"{out}: exists and is not a folder")
    if not out.parent.is_dir():
        raise EnvstrataError(f"{out}: parent folder {out.parent} does not exist")
    lists = _map_lists(args)
    specs = list(dict.fromkeys(s for v in lists.values() for s in v))
    pairs = dict(zip(specs, load_maps(specs, sanitize=False)))  # each map loaded once
    maps = {key: [pairs[s] for s in v] for key, v in lists.items()}
    sequence = frame_sources(config.sequence)[: config.sequence_frames]
    if set(only) - {"timing", "ablation"}:  # those two render nothing: no ground truth
        first = first_frame_size(config.sequence) if "sequence" in only else None
        for name, shape in [
            *((n, x.shape) for n, x in pairs.values()),
            *([(sequence[0].name, first)] if first else []),
        ]:
            check_resolution(config.gt_resolution, shape, name)
    cache_dir = args.cache_dir or str(out / "gt_cache")
    # DIR is held from the checks to the report (each experiment also holds its own folder while it runs),
    # so a second paper run on it is refused in every phase: the frames, the timings, the ablations, the tables.
    with ResultFolder(out).lock():
        # Every experiment's run.json is checked before any unit runs.
        jobs = [
            (e, _job(e, out, device, cache_dir))
            for e in experiments(config, maps, sequence)
            if e.name.split("_")[0] in only
        ]
        if "timing" in only:
            check(out / "timing", timing_settings(sweep_methods(), config.n, device, config.sampler_params))
        if "ablation" in only:
            check(out / "ablation", ablation_settings(ABLATIONS, config.n, config.seed, device, tmms_params))
        record_provenance(out, machine())  # the commit this run is made at
        _run_all(args, config, out, jobs, maps, only, executor, device, tmms_params)
        report = _report(out, config, maps)
    print(f"report: {report}\ntables: {out / 'tables'}\n({time.perf_counter() - started:.0f} s)")
    return 0


def _run_all(args, config: PaperConfig, out: Path, jobs, maps, only, executor, device, tmms_params) -> None:
    """Every experiment of ``only``: those that run frames on ``executor``, then the timings and ablations."""
    with executor:
        for experiment, job in jobs:
            log.info("%s (%s): %d unit(s)", experiment.name, experiment.paper, len(experiment.frames))
            job.run(executor, progress=not args.no_progress).check()
    if "timing" in only:
        log.info("timing (Table 5): %d map(s)", len(maps["timing"]))
        with ResultFolder(out / "timing").lock():
            run_timing(out / "timing", maps["timing"], sweep_methods(), config.n, device, config.sampler_params)
    if "ablation" in only:
        log.info("ablation: %d tmms variant(s) x %d map(s)", len(ABLATIONS), len(maps["all"]))
        with ResultFolder(out / "ablation").lock():
            run_ablation(out / "ablation", maps["all"], ABLATIONS, config.n, config.seed, device, tmms_params)


def _report(out: Path, config: PaperConfig, maps) -> Path:
    """The tables, figures and ``report.html`` of whatever has finished."""
    note = (
        f"{'--quick' if config.quick else 'the full protocol'}: renders {config.width}x{config.height}, GT "
        f"{config.gt_resolution if isinstance(config.gt_resolution, str) else '%dx%d' % config.gt_resolution}, "
        f"N = {config.n}, {config.angles} rotations, {config.views} views, N range {config.n_range} "
        f"({config.runs} runs), sequence {config.sequence}; maps: {', '.join(n for n, _ in maps['all'])}."
    )
    return build(out, quick=config.quick, machine=machine(), fig8_map=maps["fig8"][0][0], settings_note=note)
