"""The pipeline on a real day sky: Mitsuba 3's Hosek–Wilkie sun and sky over a June and a December
day (``sunsky:`` frames, pipeline.core.sunsky), every method plus tmms_temporal, girl against the
exact full ground truth.

    python benchmarks/bench_day_sky.py --out /tmp/day_sky                       # the issue's setup (slow)
    python benchmarks/bench_day_sky.py --out /tmp/day_sky_small --map-height 128 --size 64 --step 60 -n 100

The full setup — 1024×512 maps in 10-minute steps (~100 frames a day), girl 256², N = 300 — is
hours of CPU on 2 cores; the flags shrink it. Each day runs ``envstrata sequence`` in-process
(its default methods: all, tmms_temporal included) into OUT/<day>/ (resumable; report.html there
shows the per-frame flicker curve), then prints, per method, the mean flicker, relative RMSE,
SSIM (and JOD with --jod) and sampling time, and how the sun is represented: the lights within
SUN_DEG of the sun (mean count) and the share of the solar disc's power in the strongest of them.
OUT/<day>/per_frame.csv has the per-frame values, OUT/summary.txt the printout. The target of
the issue: tmms_temporal's flicker ≤ 1/10 of tmms's with relative RMSE within 5 % of it.

The sequence commits every frame to OUT/<day>/metrics.csv as it goes, so a run that is stopped
can be resumed (the same command) or summarised as it stands: ``--summarise-only`` runs
nothing and summarises the frames done so far, marked PARTIAL with their range when they are
fewer than asked for. ``--first-frame A`` starts a day at its frame A (a window, e.g. around noon):
the frames A to A+K−1 are written as float32 EXR to OUT/<day>/maps/ (as ``envstrata sky`` writes
them) and the sequence runs on that folder. Days run in the order given (``--days 2026-12-21,2026-06-21`` puts the
shorter December day first). Per method the summary also gives the largest ratio of a frame's
flicker to the mean of its two neighbours' (a spike: one frame's jump) and, where the sun's
pixel changed on some frames and not on others, the mean flicker on each kind of frame.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import os
import platform
import statistics
import sys
import time
from collections import defaultdict
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cli.main import main as envstrata  # noqa: E402
from pipeline.core import hdr_io, sunsky  # noqa: E402
from pipeline.core.envmap import directions_to_pixels  # noqa: E402
from pipeline.core.light_files import read_lights  # noqa: E402
from pipeline.experiments.result_folder import ResultFolder  # noqa: E402

#: Lights within this angle of the sun's centre (or 1.5 map pixels, if more) share the sun.
SUN_DEG = 3.0


def machine() -> str:
    return (
        f"{platform.machine()}, {os.cpu_count()} CPUs, torch {torch.__version__}, {torch.get_num_threads()} threads, "
        f"load {os.getloadavg()[0]:.1f}, Mitsuba {sunsky.variant()}"
    )


def day_spec(args, day: str) -> str:
    return f"sunsky:{args.lat:g},{args.lon:g},{day},{args.step:g}:{args.map_height}" + (
        f":tz={args.tz:g}" if args.tz is not None else ""
    )


def day_frames(args, spec: str) -> list:
    """The frames of the day that the run covers: from --first-frame, at most --max-frames."""
    start, day = args.first_frame, sunsky.frames(spec)
    if not 0 <= start < len(day):
        print(f"bench_day_sky: --first-frame {start} is outside {spec}'s frames 0 to {len(day) - 1}", file=sys.stderr)
        raise SystemExit(2)
    return day[start : start + args.max_frames if args.max_frames else None]


def window_maps(spec: str, frames: list, folder: Path) -> Path:
    """The frames written as EXR to ``folder/maps`` (those already there are kept: resumable)."""
    maps = folder / "maps"
    maps.mkdir(parents=True, exist_ok=True)
    for frame in frames:
        path = maps / f"{frame.name}.exr"
        if not path.is_file():
            skymap = sunsky.render_frame(spec, frame)
            hdr_io.save(path, skymap.radiance, attributes=skymap.info)
    return maps


def run_day(args, day: str) -> tuple[str, ResultFolder, list]:
    spec = day_spec(args, day)
    folder = ResultFolder(Path(args.out) / day)
    frames = day_frames(args, spec)
    source = str(window_maps(spec, frames, folder.root)) if args.first_frame else spec
    argv = ["sequence", source, "--out", str(folder.root), "-n", str(args.n), "--width", str(args.size)]
    argv += ["--height", str(args.size), "--gt-resolution", "full", "--no-progress"]
    if args.methods:
        argv += ["--methods", args.methods]
    if args.max_frames and not args.first_frame:
        argv += ["--frames", str(args.max_frames)]
    if not args.jod:
        argv.append("--no-jod")
    started = time.perf_counter()
    code = envstrata(argv)
    if code:
        raise SystemExit(f"envstrata sequence failed with code {code}")
    print(f"{spec}: {time.perf_counter() - started:.0f} s for the sequence ({machine()})", flush=True)
    return spec, folder, frames


def sun_share(folder: ResultFolder, method: str, frame, sun_power: float, radius: float) -> tuple[int, float]:
    """Lights within ``radius`` degrees of the sun and the share of the disc's power in the strongest."""
    lights = read_lights(folder.lights_json(method, frame.name))
    sun = torch.tensor(frame.direction, dtype=torch.float64)
    angle = torch.rad2deg(torch.acos((lights.directions.double() @ sun).clamp(-1, 1)))
    near = angle <= radius
    luminance = lights.power.double() @ torch.tensor([0.2126, 0.7152, 0.0722], dtype=torch.float64)
    strongest = float(luminance[near].max()) if near.any() else 0.0
    return int(near.sum()), strongest / sun_power if sun_power > 0 else math.nan


def sun_pixel(frame, height: int) -> tuple[int, int]:
    row, col = directions_to_pixels(torch.tensor(frame.direction, dtype=torch.float64), height, 2 * height)
    return int(row), int(col)


def spikes_and_crossings(flicker: dict[str, float], frames: list, height: int) -> tuple[float, float, float]:
    """Over consecutive frames: the largest flicker / mean of the two neighbours' flicker, and the mean
    flicker on frames whose sun pixel changed from the frame before and on those where it did not."""
    names = [f.name for f in frames]
    spike = math.nan
    for before, now, after in zip(names, names[1:], names[2:]):
        if all(n in flicker for n in (before, now, after)):
            around = (flicker[before] + flicker[after]) / 2
            if around > 0:
                spike = max(spike, flicker[now] / around) if not math.isnan(spike) else flicker[now] / around
    crossed, stayed = [], []
    for before, now in zip(frames, frames[1:]):
        if now.name in flicker:
            moved = sun_pixel(now, height) != sun_pixel(before, height)
            (crossed if moved else stayed).append(flicker[now.name])
    mean = lambda v: statistics.mean(v) if v else math.nan  # noqa: E731
    return spike, mean(crossed), mean(stayed)


def summarise(spec: str, folder: ResultFolder, frames: list, jod: bool) -> str:
    height = sunsky.parse_spec(spec).height
    radius = max(SUN_DEG, 1.5 * 180.0 / height)
    done = {row["frame"] for row in folder.read_metrics()} if folder.metrics_csv.is_file() else set()
    asked = len(frames)
    frames = [f for f in frames if f.name in done]
    if not frames:
        return f"{spec}: no frame done yet in {folder.root}"
    sun_lum = {}
    for frame in frames:
        power = sunsky.sky_map(frame.direction, 8).sun_power  # the disc's power does not depend on the grid
        sun_lum[frame.name] = float(power[0] * 0.2126 + power[1] * 0.7152 + power[2] * 0.0722)
    per_frame = []
    cells = defaultdict(lambda: defaultdict(list))
    flicker_of = defaultdict(dict)
    by_name = {f.name: f for f in frames}
    keys = ("flicker", "rel_rmse", "ssim", "sample_s") + (("jod",) if jod else ())
    for row in folder.read_metrics():
        frame = by_name.get(row["frame"])
        if frame is None:
            continue
        count, share = sun_share(folder, row["method"], frame, sun_lum[frame.name], radius)
        record = {"frame": frame.name, "method": row["method"], "sun_elevation": f"{frame.elevation:.3f}"}
        for key in keys:
            if row.get(key) not in (None, ""):
                record[key] = row[key]
                cells[row["method"]][key].append(float(row[key]))
        if row.get("flicker") not in (None, ""):
            flicker_of[row["method"]][frame.name] = float(row["flicker"])
        record.update(lights_near_sun=count, sun_share_strongest=f"{share:.4f}")
        cells[row["method"]]["near"].append(count)
        cells[row["method"]]["share"].append(share)
        per_frame.append(record)
    buffer = io.StringIO()
    columns = ["frame", "method", "sun_elevation", *keys, "lights_near_sun", "sun_share_strongest"]
    writer = csv.DictWriter(buffer, fieldnames=columns, restval="")
    writer.writeheader()
    writer.writerows(per_frame)
    (folder.root / "per_frame.csv").write_text(buffer.getvalue())

    mean = {m: {k: statistics.mean(v) for k, v in c.items() if v} for m, c in cells.items()}
    span = f"{frames[0].name} to {frames[-1].name}"
    partial = f"PARTIAL: {len(frames)} of {asked} frames, " if len(frames) < asked else f"{len(frames)} frames, "
    lines = [
        f"{spec}: {partial}{span}; {folder.report_html}",
        f"{'method':<15}{'flicker':>10}{'rel RMSE':>10}{'SSIM':>9}"
        + (f"{'JOD':>7}" if jod else "")
        + f"{'sample s':>10}{'lights<' + format(radius, '.3g') + 'deg':>16}{'sun in 1':>10}"
        + f"{'spike':>8}{'fl. sun px moved':>18}{'fl. stayed':>12}",
    ]
    for method, v in sorted(mean.items(), key=lambda kv: kv[1].get("flicker", 0.0)):
        spike, crossed, stayed = spikes_and_crossings(flicker_of[method], frames, height)
        lines.append(
            f"{method:<15}{v.get('flicker', math.nan):>10.5f}{v['rel_rmse']:>10.5f}{v['ssim']:>9.5f}"
            + (f"{v.get('jod', math.nan):>7.3f}" if jod else "")
            + f"{v['sample_s']:>10.4f}{v['near']:>16.2f}{v['share']:>10.3f}"
            + f"{spike:>8.2f}{crossed:>18.5f}{stayed:>12.5f}"
        )
    if "tmms" in mean and "tmms_temporal" in mean:
        a, b = mean["tmms"], mean["tmms_temporal"]
        flicker_ratio = b.get("flicker", math.nan) / a.get("flicker", math.nan)
        rmse_change = b["rel_rmse"] / a["rel_rmse"] - 1
        verdict = "met" if flicker_ratio <= 0.1 and rmse_change <= 0.05 else "missed"
        lines.append(
            f"tmms_temporal vs tmms: flicker x{flicker_ratio:.3f} (target <= 0.1), rel RMSE {100 * rmse_change:+.1f} % "
            f"(target within +5 %), sampling time x{b['sample_s'] / a['sample_s']:.2f}: target {verdict}"
        )
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True)
    parser.add_argument("--lat", type=float, default=48.14, help="latitude (default Munich)")
    parser.add_argument("--lon", type=float, default=11.58, help="longitude")
    parser.add_argument("--tz", type=float, default=None, help="local time's hours from UTC (default nominal)")
    parser.add_argument("--days", default="2026-06-21,2026-12-21")
    parser.add_argument("--step", type=float, default=10.0, help="minutes between frames (default 10)")
    parser.add_argument("--map-height", type=int, default=512, help="map height (default 512: 1024x512)")
    parser.add_argument("--size", type=int, default=256, help="girl render size (default 256)")
    parser.add_argument("-n", type=int, default=300, help="lights per frame (default 300)")
    parser.add_argument("--max-frames", type=int, help="only K frames of each day (the first K: sequence --frames)")
    parser.add_argument("--first-frame", type=int, default=0, help="start each day at its frame A (default 0)")
    parser.add_argument("--methods", help="comma-separated (default: every method, tmms_temporal included)")
    parser.add_argument("--jod", action="store_true", help="also ColorVideoVDP's JOD (slow)")
    parser.add_argument(
        "--summarise-only", action="store_true", help="run nothing: summarise the frames OUT holds (PARTIAL if short)"
    )
    args = parser.parse_args()
    for day in args.days.split(","):  # a bad --first-frame stops the run before anything is written
        day_frames(args, day_spec(args, day.strip()))
    Path(args.out).mkdir(parents=True, exist_ok=True)
    text = [machine(), f"girl {args.size}², N = {args.n}, exact full GT, maps {2 * args.map_height}x{args.map_height}"]
    for day in args.days.split(","):
        if args.summarise_only:
            spec = day_spec(args, day.strip())
            folder, frames = ResultFolder(Path(args.out) / day.strip()), day_frames(args, spec)
        else:
            spec, folder, frames = run_day(args, day.strip())
        text.append(summarise(spec, folder, frames, args.jod))
        print(text[-1], flush=True)
    name = "summary_partial.txt" if args.summarise_only else "summary.txt"
    (Path(args.out) / name).write_text("\n\n".join(text) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
