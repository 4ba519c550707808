"""``envstrata sample INPUT -n N``: environment map(s) → N directional lights per frame."""

from __future__ import annotations

import time
from pathlib import Path

import torch

from pipeline.core import envmap, hdr_io, tonemap
from pipeline.core.errors import EnvstrataError
from pipeline.core.light_files import check_lights_output, write_lights
from pipeline.core.lights import LightSet
from pipeline.core.memory import check_memory_budget, parse_bytes
from pipeline.experiments import target_error
from pipeline.experiments.scene_aware import scene_normals, scene_receptance
from pipeline.samplers import methods, sample
from renderers.scenes import scene_help

from .common import (
    add_device_argument,
    add_input_arguments,
    add_method_argument,
    add_param_argument,
    add_render_size_arguments,
    add_seed_argument,
    add_target_arguments,
    check_image_size,
    check_target_arguments,
    input_sizes,
    load_input,
    note_seed,
    parse_params,
    resolve_device,
)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("sample")
    add_input_arguments(p)
    p.add_argument("-n", type=int, help="lights per frame (or --target-error)")
    add_method_argument(
        p,
        f"sampler: {', '.join(methods())} (default tmms, the paper's method; `envstrata methods` says what each is)",
        default="tmms",
    )
    p.add_argument(
        "--out",
        default="lights.json",
        help="output (default lights.json): .json or .npz (lights files), .xml (Mitsuba 3), .pbrt (pbrt-v4), "
        ".usda/.usdc/.usd (UsdLux DistantLights) or .gltf/.glb (KHR_lights_punctual); a sequence writes "
        "NAME_<frame>.EXT",
    )
    p.add_argument("--strata", metavar="PNG", help="write the strata over the tone-mapped map (paper Fig. 5)")
    add_device_argument(p, default="cpu")
    add_param_argument(p)
    p.add_argument("--h-s", type=float, help="tmms spatial bandwidth sigma (pixels): --param h_s=VALUE")
    p.add_argument("--h-r", type=float, help="tmms range bandwidth sigma (tone-mapped units): --param h_r=VALUE")
    add_seed_argument(p, "seed of randomised methods (default 0; `envstrata methods` says which are)")
    p.add_argument(
        "--for-scene",
        metavar="SCENE",
        help=f"sample for what SCENE ({scene_help()}) shows: directions none of its "
        "visible points can receive get no light; their power is the lights file's power_dropped",
    )
    p.add_argument(
        "--view",
        type=int,
        help="with --for-scene: 0 the scene's camera (default), K >= 1 the K-th orbit view",
    )
    add_render_size_arguments(p)
    add_target_arguments(p, "each frame gets")
    p.add_argument(
        "--max-memory",
        metavar="SIZE",
        help="refuse maps whose estimated peak memory exceeds SIZE (e.g. 2G) instead of risking an OOM kill",
    )
    p.set_defaults(func=run)


def strata_image(radiance: torch.Tensor, lights: LightSet, seed: int = 0) -> torch.Tensor:
    """(3, H, W) in [0, 1]: random stratum colours blended 50/50 over the tone-mapped map,
    stratum borders darkened, each light marked by a white dot."""
    tm = tonemap.tone_map(radiance).cpu()
    if lights.labels is None:
        out = tm.clone()
    else:
        labels = lights.labels.cpu().long()
        g = torch.Generator().manual_seed(seed)
        palette = torch.rand(int(labels.max()) + 1, 3, generator=g)
        out = 0.5 * tm + 0.5 * palette[labels].permute(2, 0, 1)
        border = (labels != torch.roll(labels, 1, dims=1)) | torch.cat(
            [torch.zeros(1, labels.shape[1], dtype=torch.bool), labels[1:] != labels[:-1]]
        )
        out[:, border] *= 0.3
    h, w = tm.shape[1:]
    row, col = envmap.directions_to_pixels(lights.directions.cpu(), h, w)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            out[:, (row + dr).clamp(0, h - 1), (col + dc) % w] = 1.0
    return out.clamp(0, 1)


def _check_output(path: Path, what: str, suffixes) -> None:
    """Refuse, before any work, an output whose type is unknown or whose folder is missing."""
    if path.suffix.lower() not in suffixes:
        raise EnvstrataError(
            f"{path}: unknown {what} type {path.suffix.lower() or '(none)'!r} (use {', '.join(suffixes)})"
        )
    if not path.parent.is_dir():
        raise EnvstrataError(f"{path}: output folder {path.parent} does not exist")


def _numbered(path: Path, name: str, many: bool) -> Path:
    return path.with_name(f"{path.stem}_{Path(name).stem}{path.suffix}") if many else path


def _check_scene(args):
    """The --for-scene scene (None without it), its --view and image size checked."""
    if args.for_scene is None:
        if args.view is not None:
            raise EnvstrataError("--view goes with --for-scene")
        return None
    import renderers  # only for a scene: the renderer is slow to import
    from renderers.camera import MAX_ORBIT_VIEW

    scene = renderers.get_scene(args.for_scene)
    if args.view is not None and not 0 <= args.view <= MAX_ORBIT_VIEW:
        raise EnvstrataError(
            f"--view must be 0 (the scene's camera) or an orbit view from 1 to {MAX_ORBIT_VIEW}, got {args.view}"
        )
    check_image_size(args.width, args.height)
    return scene


def run(args) -> int:
    if "," in args.method:
        raise EnvstrataError(
            f"--method {args.method}: sample takes one method (sequence, sweep and bench take several)"
        )
    if args.method not in methods():
        raise EnvstrataError(f"unknown method {args.method!r}; known methods: {', '.join(methods())}")
    resolve_device(args.device)  # cuda without CUDA, or not a device: refused before any work
    note_seed(args, [args.method])
    aliases = [f"{key}={value!r}" for key, value in (("h_s", args.h_s), ("h_r", args.h_r)) if value is not None]
    params = parse_params(aliases + args.param, [args.method]).get(args.method, {})
    scene = _check_scene(args)
    check_target_arguments(args)
    out = Path(args.out)
    check_lights_output(out)
    if not out.parent.is_dir():
        raise EnvstrataError(f"{out}: output folder {out.parent} does not exist")
    if args.strata:
        _check_output(Path(args.strata), "--strata image", hdr_io.LDR_EXTENSIONS + (".exr",))
    if args.max_memory:
        # From the file headers, before a single frame is loaded.
        budget = parse_bytes(args.max_memory)
        sizes = input_sizes(args.input)
        check_memory_budget(*max(sizes, key=lambda hw: hw[0] * hw[1]), budget, frames=len(sizes), method=args.method)
    frames = list(load_input(args.input, sanitize=args.sanitize, layer=args.layer))
    if not frames:
        raise EnvstrataError(f"{args.input}: no frames")
    names = [name for name, _ in frames]
    batch = envmap.EnvMapBatch([t for _, t in frames], names).to(args.device)
    receptance, normals = None, 256
    if scene is not None:
        receptance = scene_receptance(
            scene, args.view or 0, args.width, args.height, batch.height, batch.width, batch.device
        )
        if args.target_error is not None:  # the error over the normals the scene shows
            normals = scene_normals(scene, args.view or 0, args.width, args.height, batch.device)
    found = {}
    started = time.perf_counter()
    if args.target_error is None:
        results = sample(batch, args.n, method=args.method, seed=args.seed, receptance=receptance, **params)
    else:  # every frame's N first, so that a target missed on any frame writes nothing
        for name, radiance in zip(names, batch.radiance):
            start = time.perf_counter()
            found[name] = target_error.sample_to_target(
                radiance,
                args.target_error,
                args.method,
                args.lobe,
                args.max_n,
                receptance,
                normals,
                seed=args.seed,
                **params,
            )
            found[name].lights.timing_s["total"] = time.perf_counter() - start  # the whole search
        results = [found[name].lights for name in names]
    batch_s = time.perf_counter() - started
    many = len(results) > 1
    # Frames sampled together share one time: it is printed once, not as each frame's own.
    shared = many and args.target_error is None
    for name, radiance, lights in zip(names, batch.radiance, results):
        target = _numbered(out, name, many)
        lights.source = {"name": name, "pixels_sha256": envmap.content_hash(radiance)}
        write_lights(lights, target)
        line = f"{name}: {len(lights)} lights -> {target}"
        if not shared:
            line += f" ({lights.timing_s.get('total', 0.0):.2f} s)"
        if name in found:
            line += f", lighting error {found[name].error:.6g} <= {args.target_error:g} (lobe {args.lobe})"
        if lights.power_dropped is not None:
            share = float(lights.power_dropped.sum() / envmap.total_power(radiance).sum().clamp_min(1e-300))
            line += f", {100 * share:.1f} % of the power where {args.for_scene} receives nothing"
        if args.strata:
            png = _numbered(Path(args.strata), name, many)
            hdr_io.save(png, strata_image(radiance, lights, args.seed))
            line += f", strata -> {png}"
        print(line)
    if shared:
        print(
            f"{len(results)} frames sampled together in {batch_s:.2f} s ({batch_s / len(results):.2f} s a frame, an equal share)"
        )
    return 0
