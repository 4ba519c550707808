"""Argument helpers every subcommand shares: sizes, devices, executors, and the option blocks of the
commands that run experiments (declared once here). What an INPUT may be is :mod:`cli.inputs`
(its names are taken from here by the commands too)."""

from __future__ import annotations

import re
from typing import Sequence

import torch

from pipeline.core.errors import EnvstrataError

from .inputs import (  # noqa: F401 (the commands take the INPUT helpers from here)
    INPUT_HELP,
    first_frame_size,
    frame_sources,
    input_sizes,
    load_input,
    load_maps,
)


def parse_size(text: str, what: str = "size") -> tuple[int, int]:
    """Parse ``WxH`` into (W, H) positive integers."""
    match = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", text)
    if not match or int(match.group(1)) < 1 or int(match.group(2)) < 1:
        raise EnvstrataError(f"{what} must look like WIDTHxHEIGHT (e.g. 256x128), got {text!r}")
    return int(match.group(1)), int(match.group(2))


#: The largest image a command renders: 16384 pixels a side, 64 M pixels in all (0.75 GiB of
#: float32 RGB, several times that while rendering).
MAX_IMAGE_SIDE = 16384
MAX_IMAGE_PIXELS = 8192 * 8192


def check_image_size(width: int, height: int) -> None:
    """Refuse a --width/--height that is not positive or would not fit in memory."""
    if not (1 <= width <= MAX_IMAGE_SIDE and 1 <= height <= MAX_IMAGE_SIDE) or width * height > MAX_IMAGE_PIXELS:
        raise EnvstrataError(
            f"image size {width}x{height}: each side must be 1..{MAX_IMAGE_SIDE} and the image at "
            f"most {MAX_IMAGE_PIXELS} pixels ({MAX_IMAGE_SIDE // 2}x{MAX_IMAGE_SIDE // 2})"
        )


#: One render size and ground truth for every command that renders (render, sequence,
#: sweep, bench): the paper's protocol, 256² images against every pixel of the map.
DEFAULT_RENDER_SIZE = 256
DEFAULT_GT_RESOLUTION = "full"


def add_render_size_arguments(parser) -> None:
    """--width and --height of the rendering, with the shared default."""
    for side in ("width", "height"):
        parser.add_argument(
            f"--{side}",
            type=int,
            default=DEFAULT_RENDER_SIZE,
            help=f"render {side} in pixels (default {DEFAULT_RENDER_SIZE})",
        )


def add_gt_resolution_argument(parser) -> None:
    """--gt-resolution, with the shared default (the exact full ground truth)."""
    parser.add_argument(
        "--gt-resolution",
        metavar="full|WxH",
        default=DEFAULT_GT_RESOLUTION,
        help="ground-truth lights: full (every pixel of the map a light, exact; the default) or WxH "
        "of a power-preserving downsampled map (faster, approximate)",
    )


def parse_gt_resolution(text: str) -> "str | tuple[int, int]":
    """``--gt-resolution``: ``full`` (every pixel of the map a light, exact) or ``WxH`` (a downsampled map)."""
    if text.strip().lower() == "full":
        return "full"
    try:
        return parse_size(text, "--gt-resolution")
    except EnvstrataError:
        raise EnvstrataError(
            f"--gt-resolution must be full or look like WIDTHxHEIGHT (e.g. 256x128), got {text!r}"
        ) from None


def resolve_device(name: str | None) -> torch.device:
    """``cpu``, ``cuda`` or None (CUDA when available, else CPU), with a clear error."""
    if name in (None, "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise EnvstrataError(f"--device {name}: CUDA is not available on this machine")
    try:
        device = torch.device(name)
    except RuntimeError:
        raise EnvstrataError(f"--device {name!r}: not a torch device (use cpu or cuda)") from None
    if device.type not in ("cpu", "cuda"):  # meta holds no values; other back ends have no kernels here
        raise EnvstrataError(f"--device {name}: not a device envstrata computes on (use cpu or cuda)")
    if device.type == "cuda" and device.index is not None and device.index >= torch.cuda.device_count():
        raise EnvstrataError(f"--device {name}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    return device


def add_input_arguments(parser, many: bool = False) -> None:
    """INPUT (or INPUT... with ``many``) and --sanitize."""
    parser.add_argument("input", metavar="INPUT", nargs="+" if many else None, help=INPUT_HELP)
    parser.add_argument(
        "--sanitize",
        action="store_true",
        help="set NaN, Inf and negative pixels to 0 (reporting how many) instead of failing",
    )
    parser.add_argument(
        "--layer",
        metavar="NAME",
        help="the layer of a multi-layer EXR to read (NAME.R, NAME.G, NAME.B); default: the "
        "top-level R, G, B, or the only layer that has them",
    )


def parse_methods(text: str | None, default: Sequence[str]) -> list[str]:
    """``--methods a,b``: the sampler names, every one known (checked before any input is read);
    ``default`` when the option is not given."""
    from pipeline.samplers import get as get_sampler

    if text is None:
        return list(default)
    methods = [m.strip() for m in text.split(",") if m.strip()]
    if not methods:
        raise EnvstrataError("--methods names no method")
    for method in methods:
        get_sampler(method)
    return methods


#: The help of each option of :func:`add_run_arguments`, unless a command words it its own way.
JOD_HELP = "skip ColorVideoVDP"
CACHE_DIR_HELP = "ground-truth cache folder"
PROGRESS_HELP = "no progress bar"
DEVICE_HELP = "cpu or cuda (default: cuda when available)"
SANITIZE_HELP = "set NaN/Inf/negative pixels to 0 instead of failing"


def add_device_argument(parser, default: str | None = None) -> None:
    """--device: where to compute (see :func:`resolve_device`); ``default`` None: CUDA when available."""
    help = DEVICE_HELP if default is None else f"cpu or cuda (default {default})"
    parser.add_argument("--device", default=default, help=help)


def add_cache_dir_argument(parser, help: str = CACHE_DIR_HELP) -> None:
    """--cache-dir: the ground-truth cache folder."""
    parser.add_argument("--cache-dir", help=help)


def add_sanitize_argument(parser) -> None:
    """--sanitize, for commands whose maps are not read through :func:`add_input_arguments`."""
    parser.add_argument("--sanitize", action="store_true", help=SANITIZE_HELP)


def add_scene_argument(parser, default: str | None = None, default_help: str = "", required: bool = False) -> None:
    """--scene: a registered scene (listed from the scene registry) or a mesh file; ``default_help`` says
    what is used without it, e.g. `` (default girl)``."""
    from renderers.scenes import scene_help

    parser.add_argument("--scene", default=default, required=required, help=scene_help() + default_help)


def add_material_arguments(parser, help: str = "Table 1 material: diffuse or phong (default diffuse)") -> None:
    """--material diffuse|phong (``help`` says what it applies to), --ks and --ns: one syntax for every
    command, checked by ``renderers.material`` (an unknown name is one ``envstrata: error:`` line)."""
    parser.add_argument("--material", metavar="diffuse|phong", default="diffuse", help=help)
    parser.add_argument("--ks", type=float, help="with --material phong: the specular coefficient (default 0.6)")
    parser.add_argument("--ns", type=float, help="with --material phong: the shininess (default 10)")


def add_method_argument(parser, help: str, default: str | None = None, many: bool = False) -> None:
    """``--method`` and ``--methods``, aliases of one option on every command that samples: one name
    (``many`` False, ``args.method``) or comma-separated names (``many``, ``args.methods``, read by
    :func:`parse_methods`)."""
    metavar = "NAME[,NAME...]" if many else "NAME"
    parser.add_argument(
        "--methods" if many else "--method",
        "--method" if many else "--methods",
        dest="methods" if many else "method",
        metavar=metavar,
        default=default,
        help=help,
    )


def add_seed_argument(parser, help: str = "seed of the randomised samplers (default 0)") -> None:
    """--seed (default 0); :func:`note_seed` notes one given to methods it does not change."""
    parser.add_argument("--seed", type=int, default=None, help=help)


def note_seed(args, methods: Sequence[str]) -> None:
    """A ``--seed`` given when no method run uses one: a note on stderr (not an error); then 0 if unset."""
    import logging

    from pipeline.samplers import get as get_sampler

    if args.seed is not None and not any(get_sampler(m).randomised for m in methods):
        logging.getLogger("envstrata").warning(
            "note: --seed %d changes nothing: %s %s deterministic",
            args.seed,
            ", ".join(methods),
            "is" if len(methods) == 1 else "are all",
        )
    if args.seed is None:
        args.seed = 0


def add_light_model_argument(parser) -> None:
    """--light-model: lights shaded as directions, or as their strata's lobes."""
    parser.add_argument(
        "--light-model",
        choices=("delta", "lobe"),
        default="delta",
        help="delta: every light a direction (default); lobe: each light the vMF lobe of its stratum's "
        "spread (stratifying samplers; point samplers' lights stay deltas)",
    )


def add_run_arguments(
    parser, jod_help: str = JOD_HELP, cache_help: str = CACHE_DIR_HELP, progress_help: str = PROGRESS_HELP
) -> None:
    """What every command that runs experiments takes (sequence, sweep, bench, paper): --no-jod,
    --light-model, --scene-aware, --device, --cache-dir, --no-progress, and where the units run
    (:func:`add_executor_arguments`)."""
    parser.add_argument("--no-jod", action="store_true", help=jod_help)
    add_light_model_argument(parser)
    parser.add_argument(
        "--scene-aware",
        action="store_true",
        help="sample for the scene rendered: leave out the directions none of its visible points can receive "
        "(metrics.csv gains power_dropped, the share of the map's power left out)",
    )
    add_device_argument(parser)
    add_cache_dir_argument(parser, cache_help)
    parser.add_argument("--no-progress", action="store_true", help=progress_help)
    add_executor_arguments(parser)


def add_executor_arguments(parser) -> None:
    """--scheduler and --workers: where the work units run (pipeline.experiments.executor)."""
    parser.add_argument(
        "--scheduler",
        metavar="WHERE",
        help="run the work units on Dask: 'local' (a cluster of --workers processes on this "
        "machine, started and stopped by the command) or a scheduler address such as "
        "tcp://host:8786; default: in this process",
    )
    parser.add_argument(
        "--workers", type=int, metavar="K", help="worker processes of --scheduler local (default: one per CPU core)"
    )


def executor_from_args(args):
    """The executor that --scheduler/--workers ask for, checked but not started (a context manager)."""
    from pipeline.experiments.executor import make_executor

    return make_executor(args.scheduler, args.workers)


def add_target_arguments(parser, what: str) -> None:
    """--target-error E, --lobe and --max-n (``sample``, ``sequence``): N chosen for an error, instead of -n."""
    from pipeline.experiments.target_error import DEFAULT_MAX_N

    parser.add_argument(
        "--target-error",
        type=float,
        metavar="E",
        help=f"instead of -n: {what} the fewest lights whose exact lighting error (relative RMSE of the lobe's "
        "integrals over all normals; scene-aware: of the received directions) is <= E",
    )
    parser.add_argument("--lobe", type=int, default=1, help="with --target-error: lobe cos^1 (diffuse), 20 or 100")
    parser.add_argument(
        "--max-n", type=int, help=f"with --target-error: the most lights tried (default {DEFAULT_MAX_N})"
    )


def check_target_arguments(args) -> None:
    """Exactly one of -n and --target-error; a valid target; --lobe and --max-n only with one."""
    from pipeline.experiments.target_error import check_target

    if (args.n is None) == (args.target_error is None):
        raise EnvstrataError("give either -n N or --target-error E")
    if args.target_error is not None:
        check_target(args.target_error, args.lobe, args.max_n)
    elif args.max_n is not None or args.lobe != 1:
        raise EnvstrataError("--lobe and --max-n go with --target-error")


PARAM_HELP = (
    "a sampler parameter (repeatable): METHOD.KEY=VALUE sets it for that method (e.g. tmms.h_r=0.2), "
    "KEY=VALUE for every method run that has KEY (e.g. h_r=0.2: tmms and tmms_temporal); METHOD.KEY "
    "wins over KEY, a later one over an earlier one. The parameters: the table at the top of "
    "pipeline/samplers/METHOD.py"
)


def add_param_argument(parser) -> None:
    """--param [METHOD.]KEY=VALUE, repeatable (see :func:`parse_params`)."""
    parser.add_argument("--param", action="append", default=[], metavar="[METHOD.]KEY=VALUE", help=PARAM_HELP)


def parse_params(assignments: Sequence[str], methods: Sequence[str]) -> dict[str, dict]:
    """The sampler parameters of ``--param`` assignments, per method run, validated.

    Args:
        assignments: ``METHOD.KEY=VALUE`` (that method, which must be one of ``methods``) or
            ``KEY=VALUE`` (every one of ``methods`` that has KEY; at least one must).
        methods: the methods the command runs.

    Returns:
        ``{method: {key: value}}`` for the methods that get a parameter, in ``methods`` order, each
        value of its field's type and checked by the method's dataclass (``SamplerInfo.make_params``).
    """
    from pipeline.samplers import get as get_sampler

    generic: dict[str, dict] = {}
    specific: dict[str, dict] = {}
    for text in assignments:
        name, sep, value = text.partition("=")
        method, dot, key = name.strip().rpartition(".")
        if not sep or not key:
            raise EnvstrataError(f"--param {text!r}: use METHOD.KEY=VALUE or KEY=VALUE (e.g. tmms.h_r=0.2)")
        if dot:
            if method not in methods:
                get_sampler(method)  # an unknown name lists the known ones
                raise EnvstrataError(f"--param {text}: {method} is not among the methods run ({', '.join(methods)})")
            specific.setdefault(method, {})[key] = get_sampler(method).parse_value(key, value)
            continue
        targets = [m for m in methods if key in get_sampler(m).parameter_names]
        if not targets:
            raise EnvstrataError(
                f"--param {text}: none of the methods run ({', '.join(methods)}) has a parameter {key}"
            )
        for m in targets:
            generic.setdefault(m, {})[key] = get_sampler(m).parse_value(key, value)
    params = {m: {**generic.get(m, {}), **specific.get(m, {})} for m in methods if m in generic or m in specific}
    for method, overrides in params.items():
        get_sampler(method).make_params(overrides)
    return params
