"""The renderer-free experiments of ``envstrata paper``: Table 5's timings and the tmms ablations.

Both loop over maps and commit one map at a time (``DIR/<experiment>/maps/<map>.csv``, written
atomically: a killed run loses at most the map in flight), under a ``run.json`` of their
settings that a resume must match, like :class:`pipeline.experiments.runner.Runner`.
"""

from __future__ import annotations

import csv
import io as stdio
import json
import os
import platform
import statistics
import time
from pathlib import Path

import torch

from pipeline.core.atomic import write_text_atomic
from pipeline.core.envmap import content_hash
from pipeline.core.errors import EnvstrataError
from pipeline.metrics import lighting_error, lighting_reference
from pipeline.samplers import sample

from .bench import warm_up
from .metric_table import LIGHTING_COLUMNS, LIGHTING_LOBES
from .result_folder import ResultFolder
from .spec import merge_sampler_params

#: Timed samplings per (method, map) after the untimed warm-up; the median is kept.
TIMING_REPEATS = 3


def machine() -> str:
    """The machine timings are measured on, in words."""
    gpu = f", CUDA {torch.cuda.get_device_name()}" if torch.cuda.is_available() else ", no GPU"
    return (
        f"{platform.machine()} {platform.processor() or platform.system()}, {os.cpu_count()} CPU cores{gpu}, "
        f"torch {torch.__version__}"
    )


def timing_settings(methods: list[str], n: int, device: torch.device, sampler_params: dict | None = None) -> dict:
    """The ``run.json`` of Table 5's timings (``sampler_params``: ``--param``'s, recorded only when given)."""
    settings = {"methods": list(methods), "n": n, "device": str(device), "repeats": TIMING_REPEATS}
    return {**settings, "sampler_params": sampler_params} if sampler_params else settings


def ablation_settings(
    variants: dict[str, dict], n: int, seed: int, device: torch.device, tmms_params: dict | None = None
) -> dict:
    """The ``run.json`` of the tmms ablations (``tmms_params``: ``--param``'s, under every variant's change,
    recorded only when given)."""
    settings = {"variants": variants, "n": n, "seed": seed, "device": str(device)}
    return {**settings, "tmms_params": tmms_params} if tmms_params else settings


def check(folder: Path, settings: dict) -> None:
    """Refuse a ``folder`` that holds a run of other ``settings``; writes nothing (as every result folder)."""
    ResultFolder(folder).check_settings(settings)


def _open(folder: Path, settings: dict) -> Path:
    """Create ``folder`` (or check that it holds a run of the same ``settings``)."""
    check(folder, settings)
    if not (folder / "run.json").is_file():
        (folder / "maps").mkdir(parents=True, exist_ok=True)
        write_text_atomic(folder / "run.json", json.dumps(settings, indent=1))
    return folder


def _commit(folder: Path, name: str, rows: list[dict]) -> None:
    buffer = stdio.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(folder / "maps" / f"{name}.csv", buffer.getvalue())


def _done(folder: Path, name: str, radiance: torch.Tensor) -> bool:
    """True when the map's rows exist and were computed from this very map (else an error)."""
    path = folder / "maps" / f"{name}.csv"
    if not path.is_file():
        return False
    with open(path, newline="", encoding="utf-8") as fh:
        stored = {r["sha256"] for r in csv.DictReader(fh)}
    if stored != {content_hash(radiance)}:
        raise EnvstrataError(f"{folder}: map {name} was computed from another input; use a new --out folder")
    return True


def gather(folder: Path, names: list[str]) -> list[dict]:
    """Every committed row of ``folder``, map by map in ``names`` order."""
    rows = []
    for name in names:
        path = folder / "maps" / f"{name}.csv"
        if path.is_file():
            with open(path, newline="", encoding="utf-8") as fh:
                rows.extend(csv.DictReader(fh))
    return rows


def _time_map(name: str, radiance: torch.Tensor, methods: list[str], n: int, device: str, params: dict) -> list[dict]:
    """One map's Table 5 rows (runs in a fresh process: see :func:`run_timing`)."""
    x = radiance.to(device)
    warm_up(x, n, methods, params, device)
    rows = []
    for method in methods:
        seconds, cpu, stages = [], [], []
        for _ in range(TIMING_REPEATS):
            start, start_cpu = time.perf_counter(), time.process_time()
            lights = sample(x, n, method=method, **params.get(method, {}))[0]
            seconds.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
            if lights.stats is not None and hasattr(lights.stats, "seconds"):
                stages.append(lights.stats.seconds)
        keep = seconds.index(statistics.median(seconds))  # the median run's own stage times
        stage_s = ""
        if stages:
            stage_s = " ".join(f"{k}={v:.3f}" for k, v in stages[keep].items() if k != "total")
        rows.append(
            {
                "map": name,
                "method": method,
                "size": f"{x.shape[-1]}x{x.shape[-2]}",
                "sample_s": f"{statistics.median(seconds):.4f}",
                "cpu_s": f"{statistics.median(cpu):.4f}",
                "threads": str(torch.get_num_threads()),
                "stage_s": stage_s,
                "sha256": content_hash(radiance),
                "load_average": f"{os.getloadavg()[0]:.2f}",
            }
        )
    return rows


def run_timing(
    folder: Path,
    maps: list[tuple[str, torch.Tensor]],
    methods: list[str],
    n: int,
    device: torch.device,
    sampler_params: dict | None = None,
) -> list[dict]:
    """Table 5: seconds per method to sample ``n`` lights from each map, after one untimed warm-up
    (the median of :data:`TIMING_REPEATS`; tmms without its segmentation cache, unless
    ``sampler_params``, ``{method: {key: value}}``, says otherwise).

    Each map is timed in a fresh process (spawned; torch's default threads), so nothing the long
    run did before — its renders' threads and memory, warm caches — weighs on the timings. Each row
    records the wall and process CPU seconds (all threads; CPU / wall above 1 is parallel work),
    the thread count, the machine's load average and, for samplers that account for their stages
    (tmms, tmms_paper: ``lights.stats``), each stage's seconds in the median run."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    timed = {"tmms": {"cache": False}, "tmms_paper": {"cache": False}, "tmms_temporal": {"cache": False}}
    params = merge_sampler_params(timed, sampler_params or {})
    folder = _open(folder, timing_settings(methods, n, device, sampler_params))
    for name, radiance in maps:
        if _done(folder, name, radiance):
            continue
        with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as fresh:
            rows = fresh.submit(_time_map, name, radiance.cpu(), list(methods), n, str(device), params).result()
        _commit(folder, name, rows)
    return gather(folder, [name for name, _ in maps])


def run_ablation(
    folder: Path,
    maps: list[tuple[str, torch.Tensor]],
    variants: dict[str, dict],
    n: int,
    seed: int,
    device: torch.device,
    tmms_params: dict | None = None,
) -> list[dict]:
    """tmms variants × maps, scored with the exact lighting error only (no renders); each variant's change
    is made to tmms with ``tmms_params`` (``--param``'s; default: tmms's defaults)."""
    folder = _open(folder, ablation_settings(variants, n, seed, device, tmms_params))
    for name, radiance in maps:
        if _done(folder, name, radiance):
            continue
        x = radiance.to(device)
        reference = lighting_reference(x, lobes=LIGHTING_LOBES)
        rows = []
        for label, params in variants.items():
            lights = sample(x, n, method="tmms", seed=seed, **{**(tmms_params or {}), **params})[0]
            error = lighting_error(lights, x, lobes=LIGHTING_LOBES, reference=reference)
            rows.append(
                {
                    "map": name,
                    "variant": label,
                    **{key: f"{error[e]:.6g}" for key, e in zip(LIGHTING_COLUMNS, LIGHTING_LOBES)},
                    "sha256": content_hash(radiance),
                }
            )
        _commit(folder, name, rows)
    return gather(folder, [name for name, _ in maps])
