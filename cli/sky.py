"""``envstrata sky SPEC --out DIR``: a day of Mitsuba's Hosek–Wilkie sun and sky as EXR frames."""

from __future__ import annotations

import csv
import io
import os
import re
import time
from pathlib import Path

from pipeline.core import envmap, hdr_io, sunsky
from pipeline.core.atomic import write_text_atomic
from pipeline.core.errors import EnvstrataError


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "sky",
        description="Write one equirectangular EXR per time step of a day, sunrise to sunset, of Mitsuba 3's "
        "sunsky emitter (needs pip install 'envstrata[sky]'). Each file's header holds the local time "
        "(capDate, utcOffset, envstrata:time) and the sun direction (envstrata:sunDirection, +Y up, "
        "phi = compass azimuth); DIR/sky.csv lists the frames.",
    )
    p.add_argument("spec", metavar="SPEC", help=f"the day: {sunsky.SPEC_HELP} (e.g. sunsky:48.14,11.58,2026-06-21,10)")
    p.add_argument("--out", required=True, help="output folder (created)")
    p.add_argument("--width", type=int, help="map width (2 x height; default: the spec's, 1024)")
    p.add_argument("--height", type=int, help="map height (default: the spec's, 512)")
    p.add_argument("--albedo", type=float, help="ground albedo in [0, 1] (default: the spec's, 0.3)")
    p.add_argument("--frames", metavar="K|A:B", help="only the first K frames, or frames A to B-1 (from 0)")
    p.set_defaults(func=run)


def _size(args, spec: sunsky.SkySpec) -> int:
    height = args.height
    if args.width is not None:
        if args.width < 2 or args.width % 2:
            raise EnvstrataError(f"--width must be an even number of pixels >= 2, got {args.width}")
        if height is not None and args.width != 2 * height:
            raise EnvstrataError(f"--width {args.width} must be twice --height {height} (an equirectangular map)")
        height = args.width // 2
    return spec.height if height is None else height


def pick_frames(text: str | None, count: int) -> range:
    """``--frames``: K (the first K) or A:B (A to B-1), within the day's ``count`` frames."""
    if text is None:
        return range(count)
    match = re.fullmatch(r"\s*(\d+)\s*(?::\s*(\d+)\s*)?", text)
    if not match:
        raise EnvstrataError(f"--frames must be K or A:B (frame numbers from 0), got {text!r}")
    start, stop = (0, int(match.group(1))) if match.group(2) is None else (int(match.group(1)), int(match.group(2)))
    if not 0 <= start < stop or start >= count:
        raise EnvstrataError(f"--frames {text}: picks no frame of the day's {count}")
    return range(start, min(stop, count))


def run(args) -> int:
    spec = sunsky.parse_spec(args.spec)
    changes = {"height": _size(args, spec)}
    if args.albedo is not None:
        changes["albedo"] = args.albedo
    spec = sunsky.SkySpec(**{**spec.__dict__, **changes})  # checked again, with the overrides
    day = sunsky.frames(spec)
    picked = pick_frames(args.frames, len(day))
    sunsky.require_mitsuba()
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise EnvstrataError(f"--out {out}: exists and is not a folder")
    print(sunsky.describe_day(spec))
    out.mkdir(parents=True, exist_ok=True)
    rows = io.StringIO()
    table = csv.writer(rows, lineterminator="\n")
    table.writerow(
        ["frame", "local_time", "utc_time", "sun_elevation_deg", "sun_azimuth_deg", "sun_x", "sun_y", "sun_z"]
        + ["power_r", "power_g", "power_b", "sun_power_r", "sun_power_g", "sun_power_b", "clamped"]
    )
    started = time.perf_counter()
    for k in picked:
        frame = day[k]
        skymap = sunsky.render_frame(spec, frame)
        hdr_io.save(out / f"{frame.name}.exr", skymap.radiance, attributes=skymap.info)
        power = envmap.total_power(skymap.radiance).tolist()
        table.writerow(
            [
                frame.name,
                frame.time.isoformat(),
                frame.utc.isoformat(),
                f"{frame.elevation:.6f}",
                f"{frame.azimuth:.6f}",
            ]
            + [f"{v:.9f}" for v in frame.direction]
            + [f"{v:.9g}" for v in power]
            + [f"{v:.9g}" for v in skymap.sun_power]
            + [skymap.clamped]
        )
    elapsed = time.perf_counter() - started
    write_text_atomic(out / "sky.csv", rows.getvalue())
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"wrote {len(picked)} frame(s) to {out}/ and {out / 'sky.csv'} "
        f"({elapsed / len(picked):.2f} s a frame, Mitsuba {sunsky.variant()}, load {load:.1f})"
    )
    return 0
