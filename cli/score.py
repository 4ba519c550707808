"""``envstrata score RENDER``: score any rendering (ours, Mitsuba's, ...) against a ground truth.

    envstrata score render.exr --against gt.exr [--mask mask.png]
    envstrata score mitsuba.exr --scene ball --envmap grace [--view K] [--no-ambient]

The metrics are those of every run's ``metrics.csv`` (the image entries of
``pipeline/experiments/metric_table.py``: SSIM, ssim_paper, RMSE, relative RMSE, JOD), computed
by the same functions over the object mask: ``--mask`` (pixels > 0 in any channel), else, with
``--scene``, the scene's own mask, else the whole frame. With ``--scene`` the ground truth is
rendered here at RENDER's size (``renderers.ground_truth``, cached as every GT is). The table
(or ``--json``) goes to stdout, what was compared to stderr.
"""

from __future__ import annotations

import json
import logging
import math

import torch

from pipeline.core import hdr_io
from pipeline.core.errors import EnvstrataError

from .common import (
    INPUT_HELP,
    add_cache_dir_argument,
    add_device_argument,
    add_gt_resolution_argument,
    add_material_arguments,
    add_sanitize_argument,
    frame_sources,
    parse_gt_resolution,
    resolve_device,
)

log = logging.getLogger("envstrata")


def add_parser(subparsers) -> None:
    from renderers.scenes import scene_help

    p = subparsers.add_parser("score")
    p.add_argument("render", metavar="RENDER", help="the rendering to score: .exr (linear) or any image file")
    gt = p.add_mutually_exclusive_group(required=True)
    gt.add_argument("--against", metavar="GT", help="the ground-truth image, of RENDER's size")
    gt.add_argument(
        "--scene", metavar="SCENE", help=f"render the ground truth of SCENE ({scene_help()}) lit by --envmap"
    )
    p.add_argument("--envmap", metavar="MAP", help="with --scene: the map lighting it: " + INPUT_HELP)
    p.add_argument(
        "--mask",
        metavar="IMAGE",
        help="the pixels scored (> 0 in any channel; of RENDER's size); default: with --scene the scene's own "
        "pixels, else the whole frame",
    )
    p.add_argument(
        "--view", type=int, default=0, help="with --scene: 0 the scene's camera (default), K the K-th orbit view"
    )
    for side in ("width", "height"):
        p.add_argument(f"--{side}", type=int, help=f"with --scene: the GT's {side} (default and only value: RENDER's)")
    add_material_arguments(p, "with --scene: the GT's Table 1 material, diffuse or phong (default diffuse)")
    p.add_argument(
        "--no-ambient",
        action="store_true",
        help="with --scene: no ambient term (ka = 0), as a plain diffuse BSDF of reflectance 0.5 (Mitsuba's) renders",
    )
    add_gt_resolution_argument(p)
    p.add_argument("--rotation", type=float, default=0.0, help="with --scene: rotate the map by degrees about +Y")
    p.add_argument("--no-cache", action="store_true", help="with --scene: neither read nor write the GT cache")
    add_cache_dir_argument(p, "ground-truth cache folder (default ~/.cache/envstrata/gt)")
    add_sanitize_argument(p)
    p.add_argument("--no-jod", action="store_true", help="skip ColorVideoVDP (JOD: n/a)")
    p.add_argument("--json", action="store_true", help="print the scores as one JSON object instead of a table")
    add_device_argument(p)
    p.set_defaults(func=run)


def _image(path: str, sanitize: bool) -> torch.Tensor:
    return hdr_io.read_image(path, sanitize=sanitize).radiance


def _check_scene_arguments(args) -> None:
    """--envmap and the GT options go with --scene only; --scene needs --envmap."""
    if args.scene is None:
        given = [
            f"--{name.replace('_', '-')}"
            for name, default in (
                ("envmap", None),
                ("view", 0),
                ("width", None),
                ("height", None),
                ("material", "diffuse"),
                ("ks", None),
                ("ns", None),
                ("rotation", 0.0),
            )
            if getattr(args, name) != default
        ]
        given += ["--no-ambient"] if args.no_ambient else []
        if given:
            raise EnvstrataError(f"{', '.join(given)} go(es) with --scene, not --against")
    elif args.envmap is None:
        raise EnvstrataError("--scene needs --envmap MAP (the map whose ground truth RENDER is scored against)")


def _ground_truth(args, size: tuple[int, int], device) -> tuple[torch.Tensor, torch.Tensor, str]:
    """(3, H, W) GT, (H, W) mask and a description, rendered for --scene at RENDER's ``size`` (W, H)."""
    import renderers
    from renderers.camera import MAX_ORBIT_VIEW
    from renderers.ground_truth import resolution_label

    width, height = size
    for side, given, have in (("width", args.width, width), ("height", args.height, height)):
        if given is not None and given != have:
            raise EnvstrataError(f"--{side} {given}: {args.render} is {width}x{height}; the GT is rendered at its size")
    if not 0 <= args.view <= MAX_ORBIT_VIEW:
        raise EnvstrataError(f"--view must be 0 or an orbit view from 1 to {MAX_ORBIT_VIEW}, got {args.view}")
    scene = renderers.get_scene(args.scene)
    frames = frame_sources(args.envmap, sanitize=args.sanitize)
    if len(frames) != 1:
        raise EnvstrataError(f"{args.envmap}: a sequence of {len(frames)} frames; score takes one map")
    radiance = frames[0].load()
    material = renderers.material(args.material, args.ks, args.ns)
    if args.no_ambient:
        import dataclasses

        material = dataclasses.replace(material, ka=0.0)
    resolution = parse_gt_resolution(args.gt_resolution)
    image, mask = renderers.ground_truth(
        scene,
        radiance.to(device),
        resolution=resolution,
        width=width,
        height=height,
        material=material,
        view=args.view,
        rotation=args.rotation,
        device=device,
        cache=not args.no_cache,
        cache_dir=args.cache_dir,
    )
    label = resolution_label(resolution, radiance.shape)
    what = f"the ground truth of {scene.name} under {frames[0].name} ({label} lights, view {args.view})"
    return image.permute(2, 0, 1).float().cpu(), mask.cpu(), what


def scores(render: torch.Tensor, reference: torch.Tensor, mask: torch.Tensor, jod: bool) -> dict:
    """{metric name: (value or None, label, note)} of every image metric of the metric table."""
    from pipeline import metrics
    from pipeline.experiments import metric_table
    from pipeline.experiments.spec import RunSettings

    scoring = metric_table.Scoring(render[None], reference, mask, None, [], RunSettings(jod=jod))
    out = {}
    for metric in metric_table.table():
        if metric.kind != "image" or metric.compute is None:
            continue
        label = f"{metric.label} ({metric.unit})" if metric.unit and metric.unit not in metric.label else metric.label
        try:
            value = metric.compute(scoring)
        except EnvstrataError as exc:  # JOD without cvvdp
            out[metric.name] = (None, label, str(exc))
            continue
        if value is None:
            window = metrics.SSIM_WINDOW
            note = {"jod": "--no-jod", "ssim_paper": f"Wang's protocol needs {window}x{window} pixels or more"}
            out[metric.name] = (None, label, note.get(metric.name, "no value"))
        else:
            out[metric.name] = (float(value[0]), label, "")
    return out


def run(args) -> int:
    _check_scene_arguments(args)
    device = resolve_device(args.device)
    render = _image(args.render, args.sanitize)
    size = (render.shape[2], render.shape[1])
    if args.scene is not None:
        reference, scene_mask, what = _ground_truth(args, size, device)
    else:
        reference, scene_mask, what = _image(args.against, args.sanitize), None, args.against
    if reference.shape != render.shape:
        raise EnvstrataError(
            f"{args.render} is {size[0]}x{size[1]}, its ground truth {reference.shape[2]}x{reference.shape[1]}: "
            "they must be the same size"
        )
    if args.mask is not None:
        mask_image = _image(args.mask, False)
        if mask_image.shape[1:] != render.shape[1:]:
            raise EnvstrataError(
                f"{args.mask}: the mask is {mask_image.shape[2]}x{mask_image.shape[1]}, {args.render} {size[0]}x{size[1]}"
            )
        mask, mask_what = mask_image.amax(0) > 0, f"the pixels > 0 of {args.mask}"
    elif scene_mask is not None:
        mask, mask_what = scene_mask, f"{args.scene}'s own pixels"
    else:
        mask, mask_what = torch.ones(render.shape[1:], dtype=torch.bool), "the whole frame"
    if not bool(mask.any()):
        raise EnvstrataError(f"the mask ({mask_what}) holds no pixel")
    log.info(
        "%s (%dx%d) against %s, over %s (%d pixels)",
        args.render,
        size[0],
        size[1],
        what,
        mask_what,
        int(mask.sum()),
    )
    result = scores(render, reference, mask, jod=not args.no_jod)
    if args.json:
        print(
            json.dumps(
                {
                    "render": args.render,
                    "against": what,
                    "mask": mask_what,
                    "mask_pixels": int(mask.sum()),
                    "scores": {name: value for name, (value, _, _) in result.items()},
                    "notes": {name: note for name, (value, _, note) in result.items() if value is None},
                }
            )
        )
        return 0
    width = max(len(label) for _, label, _ in result.values())
    for name, (value, label, note) in result.items():
        text = f"n/a ({note})" if value is None else (f"{value:.6g}" if math.isfinite(value) else str(value))
        print(f"{label:<{width}}  {text}")
    return 0
