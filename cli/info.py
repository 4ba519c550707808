"""``envstrata info INPUT``: what a map holds, and its tone-mapped preview."""

from __future__ import annotations

import math

import torch

from pipeline.core import envmap, hdr_io, tonemap
from pipeline.core.errors import EnvstrataError

from .common import add_input_arguments, load_input


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("info")
    add_input_arguments(p, many=True)
    p.add_argument("--preview", metavar="PNG", help="write the tone-mapped map (Eq. 4) as an image")
    p.add_argument("--rho", type=float, default=-2.0, help="tone-mapping rho (default -2)")
    p.set_defaults(func=run)


def describe(name: str, radiance: torch.Tensor, rho: float = -2.0) -> str:
    """A human-readable summary of one (3, H, W) map."""
    _, h, w = radiance.shape
    lum = envmap.luminance(radiance.double())
    positive = lum[lum > 0]
    power = envmap.total_power(radiance)
    peak = int(torch.argmax(lum))
    row, col = divmod(peak, w)
    theta, phi = envmap.pixel_angles(h, w)
    direction = envmap.angles_to_directions(theta[row], phi[col])
    lines = [f"{name}: {w}x{h} equirectangular"]
    if positive.numel():
        lo, hi = float(positive.min()), float(positive.max())
        lines.append(
            f"  luminance: min>0 {lo:.4g}, max {hi:.4g}, dynamic range {hi / lo:.3g}:1 "
            f"({math.log2(hi / lo):.1f} stops); {int((lum <= 0).sum())} black pixel(s)"
        )
    else:
        lines.append("  luminance: all black")
    lines.append(f"  total power (RGB, radiance x sr): {power[0]:.6g} {power[1]:.6g} {power[2]:.6g}")
    lines.append(
        f"  peak: pixel (row {row}, col {col}), theta {math.degrees(theta[row]):.2f} deg, "
        f"phi {math.degrees(phi[col]):.2f} deg, direction ({direction[0]:.4f}, {direction[1]:.4f}, {direction[2]:.4f})"
    )
    params = tonemap.tone_map_params(radiance[None], rho=rho)
    lines.append(f"  tone mapping (Eq. 4, rho={rho}):")
    lines += ["    " + row_text for row_text in params.describe().splitlines()]
    return "\n".join(lines)


def run(args) -> int:
    if not math.isfinite(args.rho):  # a NaN rho tone-maps every pixel to NaN: a black preview
        raise EnvstrataError(f"--rho must be a finite number, got {args.rho}")
    first = None
    for spec in args.input:
        for name, radiance in load_input(spec, sanitize=args.sanitize, layer=args.layer):
            print(describe(name, radiance, rho=args.rho))
            first = radiance if first is None else first
    if args.preview:
        hdr_io.save(args.preview, tonemap.tone_map(first, rho=args.rho))
        print(f"preview of the first frame: {args.preview}")
    return 0
