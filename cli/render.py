"""``envstrata render``: ray-cast a scene under a lights file or its ground truth.

    envstrata render --scene girl --lights lights.json --out img.exr [--envmap MAP]
    envstrata render --scene girl --ground-truth MAP --gt-resolution 256x128 --out gt.exr [--convergence]

``--out`` takes .exr (linear float) or an LDR name such as .png (written tone-mapped);
``--png`` writes a tone-mapped PNG beside an EXR. ``--lights`` reads every lights file and export
but ``.pbrt`` (``.json``, ``.npz``, ``.xml``, ``.usda``/``.usdc``, ``.gltf``/``.glb``). What was
written is printed on stdout, one path a line; diagnostics go to stderr.
"""

from __future__ import annotations

import math
from pathlib import Path

from pipeline.core import hdr_io, tonemap
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import read_lights
from renderers.camera import MAX_ORBIT_VIEW

from .common import (
    INPUT_HELP,
    add_cache_dir_argument,
    add_device_argument,
    add_gt_resolution_argument,
    add_light_model_argument,
    add_material_arguments,
    add_render_size_arguments,
    add_sanitize_argument,
    add_scene_argument,
    check_image_size,
    load_input,
    parse_gt_resolution,
    resolve_device,
)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("render")
    add_scene_argument(p, required=True)
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--lights",
        metavar="FILE",
        help="lights written by `envstrata sample`: .json, .npz, .xml (Mitsuba 3), .usda/.usdc/.usd or .gltf/.glb",
    )
    source.add_argument("--ground-truth", metavar="MAP", help="render lit by every pixel of MAP: " + INPUT_HELP)
    p.add_argument("--out", required=True, help="output image: .exr (linear) or .png (tone-mapped)")
    p.add_argument("--png", action="store_true", help="also write a tone-mapped PNG beside the EXR")
    add_render_size_arguments(p)
    add_material_arguments(p)
    p.add_argument(
        "--view", type=int, default=0, help=f"0: the scene's camera; K from 1 to {MAX_ORBIT_VIEW}: the K-th orbit view"
    )
    p.add_argument("--envmap", metavar="MAP", help="with --lights: the map for the background and the ambient term")
    add_light_model_argument(p)
    add_gt_resolution_argument(p)
    p.add_argument(
        "--rotation", type=float, default=0.0, help="with --ground-truth: rotate the map by degrees about +Y"
    )
    p.add_argument("--convergence", action="store_true", help="with --ground-truth: print the GT convergence report")
    p.add_argument("--no-cache", action="store_true", help="with --ground-truth: neither read nor write the GT cache")
    add_cache_dir_argument(p, "ground-truth cache folder (default ~/.cache/envstrata/gt)")
    add_sanitize_argument(p)
    add_device_argument(p)
    p.set_defaults(func=run)


def _one_map(spec: str, sanitize: bool = False):
    frames = load_input(spec, sanitize=sanitize)
    try:
        name, radiance = next(frames)
    except StopIteration:
        raise EnvstrataError(f"{spec}: no map found") from None
    if next(frames, None) is not None:
        raise EnvstrataError(f"{spec}: a sequence; render takes one map (pick a frame file)")
    return name, radiance


def _write(image, out: Path, png: bool) -> list[Path]:
    """Write the rendering (and its PNG); the paths written."""
    chw = image.permute(2, 0, 1).contiguous().cpu()
    if out.suffix.lower() in hdr_io.LDR_EXTENSIONS:
        hdr_io.save(out, tonemap.tone_map(chw))
        return [out]
    hdr_io.save(out, chw)
    if not png:
        return [out]
    hdr_io.save(out.with_suffix(".png"), tonemap.tone_map(chw))
    return [out, out.with_suffix(".png")]


def run(args) -> int:
    import renderers
    from renderers.ground_truth import convergence_report, format_convergence, resolution_label

    device = resolve_device(args.device)
    out = Path(args.out)
    if not out.parent.is_dir():
        raise EnvstrataError(f"{out}: output folder {out.parent} does not exist")
    if out.suffix.lower() not in hdr_io.HDR_EXTENSIONS + hdr_io.LDR_EXTENSIONS:
        raise EnvstrataError(
            f"{out}: unknown image type {out.suffix.lower() or '(none)'!r} "
            f"(use {', '.join(hdr_io.HDR_EXTENSIONS + hdr_io.LDR_EXTENSIONS)})"
        )
    check_image_size(args.width, args.height)
    if not math.isfinite(args.rotation):
        raise EnvstrataError(f"--rotation must be a finite number of degrees, got {args.rotation}")
    if not 0 <= args.view <= MAX_ORBIT_VIEW:
        raise EnvstrataError(
            f"--view must be 0 (the scene's camera) or an orbit view from 1 to {MAX_ORBIT_VIEW}, got {args.view}"
        )
    scene = renderers.get_scene(args.scene)
    renderers.material(args.material, args.ks, args.ns)  # a bad material refused before any work
    common = dict(
        width=args.width,
        height=args.height,
        material=args.material,
        ks=args.ks,
        ns=args.ns,
        view=args.view,
        device=device,
    )
    if args.lights:
        lights = read_lights(args.lights)
        envmap = _one_map(args.envmap, args.sanitize)[1] if args.envmap else None
        image, mask = renderers.render(scene, lights.to(device), envmap=envmap, light_model=args.light_model, **common)
        what = f"{scene.name} lit by {len(lights)} lights from {args.lights}, {args.width}x{args.height}"
    else:
        name, radiance = _one_map(args.ground_truth, args.sanitize)
        resolution = parse_gt_resolution(args.gt_resolution)
        gt = dict(common, rotation=args.rotation, cache=not args.no_cache, cache_dir=args.cache_dir)
        if args.convergence:
            print(format_convergence(convergence_report(scene, radiance, **gt)))
        image, mask = renderers.ground_truth(scene, radiance, resolution=resolution, **gt)
        label = resolution_label(resolution, radiance.shape)
        what = f"{scene.name} ground truth of {name} at {label} lights, {args.width}x{args.height}"
    for path in _write(image, out, args.png):
        print(f"{path}: {what}" if path == out else f"{path}: its tone-mapped PNG")
    return 0
