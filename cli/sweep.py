"""``envstrata sweep rotation|viewpoint|samples|materials MAP...``: the paper's Section 4 sweeps.

Each sweep is a set of work units run by the same resumable job as ``envstrata
sequence`` (``pipeline.experiments.sequences``), so it writes the same ``metrics.csv`` (plus a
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

import torch

from pipeline.core.envmap import degrees_for_roll, roll_pixels_for_degrees
from pipeline.core.errors import EnvstrataError
from pipeline.experiments import gt_adequacy
from pipeline.experiments.report import write_report
from pipeline.experiments.sequences import ALL_METHODS, Frame, SequenceRun, SequenceSettings

from .common import (INPUT_HELP, add_executor_arguments, add_gt_resolution_argument, add_render_size_arguments,
                     executor_from_args, frame_sources, parse_gt_resolution, parse_methods, resolve_device)

SWEEPS = ("rotation", "viewpoint", "samples", "materials")


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("sweep", help="rotation, viewpoint, sample-count or material sweeps (paper Sec. 4)")
    p.add_argument("kind", choices=SWEEPS, help="what to sweep")
    p.add_argument("maps", metavar="MAP", nargs="+", help=INPUT_HELP + " (the first frame of each is used)")
    p.add_argument("--out", required=True, help="output folder (a rerun resumes it)")
    p.add_argument("--scene", help="scene (default: girl; ball for the materials sweep)")
    p.add_argument("-n", type=int, default=300, help="lights per map (default 300; the samples sweep varies it)")
    p.add_argument("--methods", default=",".join(ALL_METHODS), help="comma-separated sampler names")
    p.add_argument("--angles", type=int, default=36, help="rotation: angle count over [0, 360) (default 36)")
    p.add_argument("--views", type=int, default=20, help="viewpoint: number of random views (default 20)")
    p.add_argument("--n-range", default="80:400:20", help="samples: START:STOP:STEP, inclusive (default 80:400:20)")
    p.add_argument("--runs", type=int, default=10, help="samples: seeds averaged for randomised methods (default 10)")
    add_render_size_arguments(p)
    add_gt_resolution_argument(p)
    p.add_argument("--material", default="diffuse", help="material of the non-material sweeps (default diffuse)")
    p.add_argument("--ks", type=float, help="phong specular coefficient")
    p.add_argument("--ns", type=float, help="phong shininess")
    p.add_argument("--seed", type=int, default=0, help="seed of the randomised samplers (views are orbit_views(scene, K, seed=0))")
    p.add_argument("--no-jod", action="store_true", help="skip ColorVideoVDP")
    p.add_argument("--device", help="cpu or cuda (default: cuda when available)")
    p.add_argument("--sanitize", action="store_true", help="set NaN/Inf/negative pixels to 0 instead of failing")
    p.add_argument("--cache-dir", help="ground-truth cache folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_executor_arguments(p)
    p.set_defaults(func=run)


def _maps(specs: list[str], sanitize: bool) -> list[tuple[str, torch.Tensor]]:
    maps = []
    for spec in specs:
        first = frame_sources(spec, sanitize=sanitize)[0]
        maps.append((first.name, first.load()))
    names = [name for name, _ in maps]
    if len(set(names)) != len(names):
        raise EnvstrataError(f"two MAP arguments have the same name ({', '.join(names)}); rename one")
    return maps


def _n_values(text: str) -> list[int]:
    try:
        start, stop, step = (int(v) for v in text.split(":"))
    except ValueError:
        raise EnvstrataError(f"--n-range must be START:STOP:STEP, got {text!r}") from None
    if start < 1 or step < 1 or stop < start:
        raise EnvstrataError(f"--n-range {text!r}: need 1 <= START <= STOP and STEP >= 1")
    return list(range(start, stop + 1, step))


def sweep_frames(kind: str, maps: list[tuple[str, torch.Tensor]], args) -> tuple[list[Frame], str]:
    """The work units of a sweep and the column its curves are plotted against."""
    frames = []
    for map_name, radiance in maps:
        width = radiance.shape[-1]
        if kind == "rotation":
            if args.angles < 1:
                raise EnvstrataError("--angles must be at least 1")
            for k in range(args.angles):
                shift = roll_pixels_for_degrees(360.0 * k / args.angles, width)
                angle = degrees_for_roll(shift, width) % 360.0
                frames.append(Frame(f"{map_name}__rot{k:03d}", lambda x=radiance, s=shift: torch.roll(x, s, dims=-1),
                                    columns={"map": map_name, "angle": f"{angle:.4f}"}))
        elif kind == "viewpoint":
            if args.views < 1:
                raise EnvstrataError("--views must be at least 1")
            for view in range(1, args.views + 1):
                frames.append(Frame(f"{map_name}__view{view:03d}", lambda x=radiance: x, overrides={"view": view},
                                    columns={"map": map_name, "view": str(view)}))
        elif kind == "samples":
            for n in _n_values(args.n_range):
                frames.append(Frame(f"{map_name}__n{n:04d}", lambda x=radiance: x, overrides={"n": n},
                                    columns={"map": map_name}))
        else:  # materials
            from renderers import table1

            for k, mat in enumerate(table1()):
                label = "diffuse" if mat.ks == 0 else f"phong ks={mat.ks:g} ns={mat.ns:g}"
                overrides = {"material": "diffuse"} if mat.ks == 0 else {"material": "phong", "ks": mat.ks, "ns": mat.ns}
                frames.append(Frame(f"{map_name}__mat{k:02d}", lambda x=radiance: x, overrides=overrides,
                                    columns={"map": map_name, "material": label}))
    x_column = {"rotation": "angle", "viewpoint": "view", "samples": "n", "materials": "material"}[kind]
    return frames, x_column


def run(args) -> int:
    methods = parse_methods(args.methods)
    if args.runs < 1:
        raise EnvstrataError("--runs must be at least 1")
    executor = executor_from_args(args)
    scene = args.scene or ("ball" if args.kind == "materials" else "girl")
    maps = _maps(args.maps, args.sanitize)
    frames, x_column = sweep_frames(args.kind, maps, args)
    settings = SequenceSettings(
        scene=scene, n=args.n, methods=methods, width=args.width, height=args.height,
        gt_resolution=parse_gt_resolution(args.gt_resolution), material=args.material, ks=args.ks,
        ns=args.ns, view=0, seed=args.seed, jod=not args.no_jod,
        runs=args.runs if args.kind == "samples" else 1, x_column=x_column, temporal=False,
    )
    job = SequenceRun(args.out, settings, device=resolve_device(args.device), cache_dir=args.cache_dir)
    with executor:
        csv_path = job.run(frames, batch_size=1, progress=not args.no_progress, executor=executor)
    gt_adequacy.record(args.out, settings, frames, job.device, args.cache_dir)
    report = write_report(args.out, title=f"{args.kind} sweep — {', '.join(n for n, _ in maps)} — {scene}")
    print(f"metrics: {csv_path}\nreport: {report}")
    if job.failed:
        raise EnvstrataError(f"{len(job.failed)} sweep unit(s) failed (first: {job.failed[0]}); see {job.out / 'errors.log'}")
    return 0


if __name__ == "__main__":
    from .main import main

    sys.exit(main(["sweep", *sys.argv[1:]]))
