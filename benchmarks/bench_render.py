"""Ray-caster throughput: shadow rays per second for ``girl`` at 256×256 with 300 lights,
ground-truth render times at each GT resolution, and the exact full-resolution ground truth.

    python benchmarks/bench_render.py [--device cuda] [--repeats 7] [--gt-levels 64x32,128x64,256x128]
                                      [--max-gt-seconds 120] [--full 1024x512 | --full none] [--only-full]
                                      [--no-phong-first]

Targets (issue 5): ≥ 15 M shadow rays/s on the 2-core CPU machine; a 256×256 girl
render with 300 lights in ≤ 1 s. Shadow rays are counted exactly as the renderer casts
them: one per (scene pixel, light) above both the shading and the geometric horizon,
with non-zero power (whether the mesh's box, the BVH or the ground answers it). Rates
are given per wall second of the whole render (primary rays, shadow rays, shading) and
of the shadow pass alone (the visibility kernel); times are the median of the repeats.
The machine may be shared: the load average is printed beside every figure.

Ground truth: "first" is the first GT of the view (it casts every shadow ray), "again"
a GT of another map at the same resolution, which reuses those rays' answers.

Full ground truth (issue 14; every pixel of a 1024×512 map a light, girl 256², with
shadows; targets on the 2-core CPU: first of a view ≤ 150 s (goal 60 s), a later one of
the same view ≤ 20 s (goal 10 s), peak memory ≤ 4 GiB): the first GT of the view (cold: no
kept visibility), later ones — another map, a whole-pixel rotation, Phong, and Phong in a
fresh process reading the view's visibility from the disk cache — the shadow rays cast
against those a ray per (pixel, light above both horizons) would cast, and the process'
peak resident memory. Each time is also given in CPU seconds of this process (all its
threads): on a busy machine that figure, halved, approaches the wall time of an idle one.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import renderers  # noqa: E402
from pipeline.core import (
    synthetic,  # noqa: E402
    warp_runtime,  # noqa: E402
)
from pipeline.core.envmap import degrees_for_roll, rotate  # noqa: E402
from pipeline.core.lights import LightSet  # noqa: E402
from renderers import exact, kernels, raycaster, visibility_store  # noqa: E402
from renderers.ground_truth import ground_truth_entry  # noqa: E402
from renderers.materials import ambient_of_map  # noqa: E402
from renderers.materials import material as make_material


def random_lights(n: int, seed: int = 0) -> LightSet:
    g = torch.Generator().manual_seed(seed)
    d = torch.randn(n, 3, generator=g, dtype=torch.float64)
    d = d / d.norm(dim=1, keepdim=True)
    return LightSet(d, torch.rand(n, 3, generator=g, dtype=torch.float64) * (4 * torch.pi / n))


def count_shadow_rays(scene, lights: LightSet, width: int, height: int, device) -> int:
    """(pixel, light) pairs that need a visibility answer: the pixel sees the scene,
    n_s·ω > 0, n_g·ω > 0 and the light's power is not zero."""
    _, hit, _, ns, ng = raycaster.trace_primary(scene, scene.camera, width, height, device)
    m = hit.bool()
    d = lights.directions.to(device).float()
    ok = (lights.power.to(device).sum(dim=1) > 0)[None, :]
    return int((((ns[m] @ d.T) > 0) & ((ng[m] @ d.T) > 0) & ok).sum())


def load() -> str:
    return "load avg %.2f %.2f %.2f" % os.getloadavg() if hasattr(os, "getloadavg") else "load n/a"


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


class ShadowPassTimer:
    """Wall time spent in the visibility kernel's launches (the shadow pass)."""

    def __init__(self):
        self.seconds = 0.0
        self._launch = warp_runtime.launch_tiled

    def __enter__(self):
        def timed(kernel, *args, **kwargs):
            if kernel is not kernels.visibility:
                return self._launch(kernel, *args, **kwargs)
            t0 = time.perf_counter()
            self._launch(kernel, *args, **kwargs)
            self.seconds += time.perf_counter() - t0

        warp_runtime.launch_tiled = timed
        return self

    def __exit__(self, *exc):
        warp_runtime.launch_tiled = self._launch


def timed_renders(render, repeats: int, sync) -> tuple[list[float], list[float]]:
    """Wall seconds of each whole render and of its shadow pass."""
    whole, shadow = [], []
    for _ in range(repeats):
        sync()
        with ShadowPassTimer() as timer:
            t0 = time.perf_counter()
            render()
            sync()
            whole.append(time.perf_counter() - t0)
        shadow.append(timer.seconds)
    return whole, shadow


def cpu_seconds() -> float:
    """User + system CPU time of this process (all threads) so far: on a shared machine, the
    wall time stretches with the other jobs, the CPU time much less."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def peak_rss_gib() -> float:
    """Peak resident memory of this process so far, GiB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / (1 << 20)


def full_ground_truth(scene, size: int, map_w: int, device, sync, phong_first: bool = True) -> None:
    """The exact full-resolution ground truth: first of a view, later ones, rays, memory."""
    h = map_w // 2
    maps = [synthetic.sky_with_sun(h), synthetic.sky_with_sun(h, sun_elevation=20.0)]
    turn = degrees_for_roll(37, map_w)  # a whole-pixel rotation
    cache = Path(tempfile.mkdtemp(prefix="envstrata-bench-gt-"))

    def one(label, env, mat, rotation=0.0):
        cpu0 = cpu_seconds()
        t0 = time.perf_counter()
        radiance = rotate(env.to(device), rotation) if rotation else env.to(device)
        _, _, stats = exact.exact_render(
            scene,
            radiance,
            scene.camera,
            size,
            size,
            make_material(mat),
            ambient_of_map(radiance),
            radiance,
            device,
            cache_dir=cache,
        )
        sync()
        seconds = time.perf_counter() - t0
        cpu = cpu_seconds() - cpu0
        rays = (
            f"; {stats.rays / 1e6:.0f} M shadow rays cast of {stats.brute_rays / 1e6:.0f} M for a ray per "
            f"(pixel, light above both horizons) = {stats.rays / max(stats.brute_rays, 1):.1%}"
            if stats.visibility == "traced"
            else ""
        )
        print(
            f"  {label}: {seconds:.1f} s, {cpu:.0f} CPU s (visibility {stats.visibility}{rays}) [{load()}]", flush=True
        )

    print(
        f"full ground truth girl {size}x{size} at {map_w}x{h} = {map_w * h} lights, with shadows "
        f"(targets: first <= 150 s, later <= 20 s; goal 60 s / 10 s):"
    )
    visibility_store.forget()
    one("diffuse, first of the view", maps[0], "diffuse")
    one("diffuse, another map", maps[1], "diffuse")
    one(f"diffuse, the map turned {turn:g} degrees (37 px)", maps[0], "diffuse", turn)
    one("phong ks 0.6 ns 10, same view", maps[1], "phong")
    visibility_store.forget()  # as a fresh process: the view's visibility comes from the disk cache
    one("phong, fresh process (visibility from disk)", maps[0], "phong")
    if phong_first:  # the visibility traced again, then shaded with Phong
        visibility_store.forget()
        for path in cache.rglob("*.npz"):
            path.unlink()
        one("phong, first of the view", maps[0], "phong")
    print(
        f"  peak resident memory of this process: {peak_rss_gib():.2f} GiB (target <= 4 GiB)"
        + (
            f"; CUDA peak (torch) {torch.cuda.max_memory_allocated(device) / (1 << 30):.2f} GiB"
            if device.type == "cuda"
            else ""
        )
        + f" [{load()}]"
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--lights", type=int, default=300)
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--gt-levels", default="64x32,128x64,256x128", help="also 512x256 (minutes on a CPU)")
    p.add_argument("--max-gt-seconds", type=float, default=120.0)
    p.add_argument("--full", default="1024x512", help="map size of the exact full GT (WxH), or none")
    p.add_argument("--only-full", action="store_true", help="only the exact full GT")
    p.add_argument(
        "--no-phong-first",
        action="store_true",
        help="leave out the full GT's Phong first of a view (a second trace of the view)",
    )
    args = p.parse_args()
    device = torch.device(args.device)
    sync = (lambda: torch.cuda.synchronize(device)) if device.type == "cuda" else (lambda: None)
    print(
        f"machine: {cpu_name()}, {os.cpu_count()} CPUs ({warp_runtime.cpu_workers()} used), "
        f"torch {torch.__version__}, warp {wp.__version__}, device {device}"
        + (f" ({torch.cuda.get_device_name(device)})" if device.type == "cuda" else "")
        + f" [{load()}]"
    )
    scene = renderers.get_scene("girl")
    lights = random_lights(args.lights).to(device)
    size = args.size
    if args.full != "none":
        if args.only_full:  # compile / load the kernels, build the BVHs: not part of a GT's time
            exact.exact_render(
                scene,
                synthetic.sky_with_sun(8),
                scene.camera,
                8,
                8,
                make_material("phong"),
                torch.zeros(3, dtype=torch.float64),
                None,
                device,
            )
            full_ground_truth(scene, size, int(args.full.split("x")[0]), device, sync, not args.no_phong_first)
            return 0
    renderers.render(scene, lights, size, size, device=device)  # compile / load kernels, build the BVHs
    rays = count_shadow_rays(scene, lights, size, size, device)
    print(f"girl {size}x{size}, {args.lights} lights: {rays / 1e6:.2f} M shadow rays per render")
    for material in ("diffuse", "phong"):
        whole, shadow = timed_renders(
            lambda: renderers.render(scene, lights, size, size, material=material, device=device), args.repeats, sync
        )
        w, s = statistics.median(whole), statistics.median(shadow)
        print(
            f"  {material}: render {w:.3f} s (best {min(whole):.3f}) = {rays / w / 1e6:.1f} M shadow rays/s; "
            f"shadow pass {s:.3f} s = {rays / s / 1e6:.1f} M shadow rays/s "
            f"(median of {args.repeats}; target >= 15 M/s, render <= 1 s) [{load()}]"
        )
    if device.type == "cpu" and warp_runtime.cpu_workers() > 1:  # for scale: the same on one core
        workers = warp_runtime.cpu_workers
        warp_runtime.cpu_workers = lambda device=None: 1
        try:
            whole, shadow = timed_renders(lambda: renderers.render(scene, lights, size, size, device=device), 3, sync)
        finally:
            warp_runtime.cpu_workers = workers
        print(
            f"  diffuse on 1 core: render {statistics.median(whole):.3f} s = "
            f"{rays / statistics.median(whole) / 1e6:.1f} M shadow rays/s; shadow pass "
            f"{statistics.median(shadow):.3f} s [{load()}]"
        )
    maps = [synthetic.sky_with_sun(256), synthetic.sky_with_sun(256, sun_elevation=20.0)]  # 512x256, every level fits
    per_light = None  # seconds per GT light at the last level run
    for level in args.gt_levels.split(","):
        w, h = (int(v) for v in level.split("x"))
        label = f"ground truth girl {size}x{size} at {w}x{h} = {w * h} lights"
        if per_light is not None and per_light * w * h > args.max_gt_seconds:
            print(
                f"{label}: ESTIMATE {per_light * w * h:.0f} s (extrapolated from the previous level, not run; "
                f"--max-gt-seconds {args.max_gt_seconds:g})"
            )
            continue
        raycaster.forget_visibility()  # a cold start: no kept shadow rays
        times = []
        for env in maps:
            t0 = time.perf_counter()
            ground_truth_entry(scene, env, resolution=(w, h), width=size, height=size, device=device, cache=False)
            sync()
            times.append(time.perf_counter() - t0)
        per_light = times[0] / (w * h)
        print(f"{label}: first {times[0]:.2f} s, again (another map) {times[1]:.2f} s [{load()}]")
    if args.full != "none":
        full_ground_truth(scene, size, int(args.full.split("x")[0]), device, sync, not args.no_phong_first)
    return 0


if __name__ == "__main__":
    sys.exit(main())
