"""The pure compute units of a run: loaded frames in; rows, lights and renders out, as objects.

A unit writes nothing but the shared ground-truth cache, so it may run anywhere
(:mod:`pipeline.experiments.executor`); the runner commits what it returns. Two kinds:

- :func:`compute_unit`: sample a batch of frames with every method, render and score each
  frame against its ground truth;
- :func:`sample_temporal`: the lights of the temporal methods (``SamplerInfo.temporal``) for
  consecutive frames, a chain of small units each given the one before.
"""

from __future__ import annotations

import io as stdio
import time
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from pipeline.core.envmap import EnvMapBatch
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet
from pipeline.metrics import lighting_error
from pipeline.samplers import get as get_sampler
from pipeline.samplers import sample

from . import metric_table
from .executor import prepare_worker
from .progress import gt_progress
from .scene_aware import dropped_fraction, run_normals, run_receptance
from .spec import Frame, RunSettings, unit_label
from .target_error import sample_batch_to_target


@dataclass(frozen=True)
class UnitSpec:
    """What every unit needs besides its frames; picklable, it travels to Dask workers."""

    settings: RunSettings
    device: str
    #: Ground-truth cache folder (None: the renderer's default); shared by all workers.
    cache_dir: str | None
    #: Temporal methods whose ``previous`` is chained from frame to frame (empty in sweeps).
    chained: tuple[str, ...] = ()


@dataclass
class FrameResult:
    """What a unit computed for one frame; the runner commits it (flicker, files)."""

    name: str
    error: Exception | None = None
    rows: list[dict] = field(default_factory=list)
    #: The seed-``seed`` lights of every method (strata kept for chained methods only).
    lights: dict[str, LightSet] = field(default_factory=dict)
    #: (method, run) of every render; renders (S, H, W, 3), gt (H, W, 3) and mask (H, W) on
    #: the CPU, kept only when flicker or --save-images needs them.
    flat: list[tuple[str, int]] = field(default_factory=list)
    renders: torch.Tensor | None = None
    gt: torch.Tensor | None = None
    mask: torch.Tensor | None = None
    #: frames/<frame>.npz, ready to write.
    npz: bytes = b""


@dataclass
class UnitResult:
    frames: list[FrameResult]
    worker: str
    seconds: float
    #: (label, worker, seconds) of the sample_temporal steps it was given, for the timings.
    steps: list[tuple[str, str, float]] = field(default_factory=list)


@dataclass
class TemporalResult:
    """The chained methods' lights of some consecutive frames: frame → method → LightSet."""

    lights: dict[str, dict[str, LightSet]] = field(default_factory=dict)
    errors: dict[str, Exception] = field(default_factory=dict)
    label: str = ""
    worker: str = ""
    seconds: float = 0.0


def sample_temporal(
    spec: UnitSpec,
    items: list,
    previous_radiance: torch.Tensor | None,
    previous_name: str | None,
    previous_result: TemporalResult | None,
    repeat: bool = False,
) -> TemporalResult:
    """Unit: the chained methods' lights for consecutive ``items`` [(Frame, radiance)].

    The frame before them is ``previous_name`` (radiance ``previous_radiance``), whose lights
    are in ``previous_result`` when its sampling succeeded (else None: no previous). With
    ``repeat``, ``items`` is one frame that repeats that previous frame and keeps its lights.
    """
    out = TemporalResult(label="temporal " + unit_label([f for f, _ in items]), worker=prepare_worker())
    start = time.perf_counter()
    prev = None
    if previous_result is not None and previous_name in previous_result.lights:
        prev = (previous_radiance, previous_result.lights[previous_name])
    if repeat and prev is not None:
        out.lights[items[0][0].name] = prev[1]
    else:
        _sample_chained(spec, items, prev, out)
    out.seconds = time.perf_counter() - start
    return out


def _sample_chained(spec: UnitSpec, items: list, prev, out: TemporalResult) -> None:
    s = spec.settings
    # With a target error each frame's N is searched after the frame before it (frame by frame).
    if len(items) == 1 or (
        s.target_error is None and len({(tuple(x.shape), f.setting(s, "n")) for f, x in items}) == 1
    ):
        try:
            batch = EnvMapBatch([x for _, x in items], names=[f.name for f, _ in items]).to(torch.device(spec.device))
            if prev is not None and tuple(prev[0].shape) != tuple(items[0][1].shape):
                prev = None  # another map size: nothing to carry over
            receptance = run_receptance(s, [f for f, _ in items], batch)
            normals = _target_normals(s, [f for f, _ in items])
            per_method = {
                m: _sample(
                    s,
                    batch,
                    items[0][0].setting(s, "n"),
                    m,
                    s.seed,
                    receptance,
                    normals,
                    previous=None if prev is None else (prev[0], prev[1][m]),
                )
                for m in spec.chained
            }
        except EnvstrataError as exc:
            if len(items) == 1:
                out.errors[items[0][0].name] = exc
                return
        else:
            for k, (frame, _) in enumerate(items):
                out.lights[frame.name] = {m: per_method[m][k].to("cpu") for m in spec.chained}
            return
    for frame, radiance in items:  # find the culprit: frame by frame, each after the one before
        _sample_chained(spec, [(frame, radiance)], prev, out)
        prev = (radiance, out.lights[frame.name]) if frame.name in out.lights else None


def compute_unit(spec: UnitSpec, items: list, temporal: list[TemporalResult]) -> UnitResult:
    """Unit: sample ``items`` [(Frame, radiance)] with every method — the chained methods'
    lights come from ``temporal`` — then render and score each frame against its ground
    truth. Pure: nothing is written but the shared ground-truth cache; a bad frame fails alone."""
    worker = prepare_worker()
    start = time.perf_counter()
    chained, errors = {}, {}
    for step in temporal:
        chained.update(step.lights)
        errors.update(step.errors)
    results = {name: FrameResult(name, error=exc) for name, exc in errors.items()}
    for result in _process(spec, [(f, x) for f, x in items if f.name not in errors], chained):
        results[result.name] = result
    return UnitResult(
        [results[f.name] for f, _ in items],
        worker,
        time.perf_counter() - start,
        [(step.label, step.worker, step.seconds) for step in temporal],
    )


def _process(spec: UnitSpec, items: list, chained: dict) -> list[FrameResult]:
    """Results of one batch of loaded frames, in order."""
    if not items:
        return []
    s = spec.settings
    # Frames of one batch must share a size and a light count to be sampled together.
    if len({(tuple(x.shape), f.setting(s, "n")) for f, x in items}) != 1:
        return [r for item in items for r in _process(spec, [item], chained)]
    n = items[0][0].setting(s, "n")
    device = torch.device(spec.device)
    try:
        batch = EnvMapBatch([x for _, x in items], names=[f.name for f, _ in items]).to(device)
        receptance = run_receptance(s, [f for f, _ in items], batch)
        normals = _target_normals(s, [f for f, _ in items])
        per_method = {
            m: [_sample(s, batch, n, m, s.seed + r, receptance, normals) for r in range(_runs(s, m))]
            for m in s.methods
            if m not in spec.chained
        }
    except EnvstrataError as exc:
        if len(items) > 1:  # find the culprit: retry the frames one by one
            return [r for item in items for r in _process(spec, [item], chained)]
        return [FrameResult(items[0][0].name, error=exc)]
    out = []
    for k, (frame, radiance) in enumerate(items):
        lights = {
            m: [chained[frame.name][m]] if m in spec.chained else [runs[k] for runs in per_method[m]] for m in s.methods
        }
        try:
            out.append(_evaluate(spec, frame, radiance.to(device), lights))
        except EnvstrataError as exc:
            out.append(FrameResult(frame.name, error=exc))
    return out


def _sample(
    s: RunSettings, batch: EnvMapBatch, n: int, method: str, seed: int, receptance, normals=None, **kwargs
) -> list:
    """One LightSet per frame of ``batch``: ``n`` lights, or with ``s.target_error`` the N that
    frame needs for it (searched per frame and per method: every method its own N; its error
    over ``normals``, one set per frame, or the Fibonacci sphere's when None)."""
    params = {**s.sampler_params.get(method, {}), **kwargs}
    if s.target_error is None:
        return sample(batch, n, method=method, seed=seed, receptance=receptance, **params)
    found = sample_batch_to_target(
        batch, s.target_error, method, s.target_lobe, s.target_max_n, receptance, normals, seed=seed, **params
    )
    return [f.lights for f in found]


def _target_normals(s: RunSettings, frames: list[Frame]):
    """Per frame, the normals a scene-aware target error is taken over (those its view shows); else None."""
    return run_normals(s, frames) if s.target_error is not None else None


def _runs(settings: RunSettings, method: str) -> int:
    return settings.runs if get_sampler(method).randomised else 1


def _evaluate(spec: UnitSpec, frame: Frame, radiance: torch.Tensor, lights: dict[str, list]) -> FrameResult:
    """Render one frame under every method's lights (all runs) and score against its GT."""
    import renderers  # the renderer is only needed once there is work to do

    s = spec.settings
    device = torch.device(spec.device)
    look = {key: frame.setting(s, key) for key in ("view", "material", "ks", "ns")}
    gt, mask = renderers.ground_truth(
        s.scene,
        radiance,
        resolution=s.gt_resolution,
        width=s.width,
        height=s.height,
        device=device,
        cache_dir=spec.cache_dir,
        progress=gt_progress(),
        **look,
    )
    flat = [(m, r) for m in s.methods for r in range(len(lights[m]))]
    # Under the lobe model a point sampler's lights (no strata, so no lobes) stay deltas.
    shaded = [lights[m][r].as_lobes() if s.light_model == "lobe" else lights[m][r] for m, r in flat]
    start = time.perf_counter()
    images, _ = renderers.render(
        s.scene,
        shaded,
        s.width,
        s.height,
        look["material"],
        look["ks"],
        look["ns"],
        view=look["view"],
        device=device,
        envmap=radiance,
        light_model=s.light_model,
    )
    render_s = (time.perf_counter() - start) / len(flat)
    seen = radiance  # scene-aware: the directions the scene cannot receive left out of the lighting errors' sums
    if s.scene_aware and (s.lighting_error or s.target_error is not None):
        seen = radiance * (run_receptance(s, [frame], EnvMapBatch(radiance))[0] > 0)
    scoring = metric_table.Scoring(
        ours=images.permute(0, 3, 1, 2),  # (S, 3, H, W)
        reference=gt.permute(2, 0, 1),
        mask=mask,
        radiance=seen,
        lights=shaded,
        settings=s,
    )
    table = metric_table.table()
    scores = {m.name: v for m in table if m.compute is not None and (v := m.compute(scoring)) is not None}
    rows = []
    firsts = [flat.index((m, 0)) for m in s.methods]  # the seed-`seed` run of each method
    # the normals the search measured its error over: the view's (scene-aware) or the Fibonacci sphere's
    target_normals = (_target_normals(s, [frame]) or [256])[0] if s.target_error is not None else None
    for method in s.methods:
        picks = [k for k, (m, _) in enumerate(flat) if m == method]
        row = {"frame": frame.name, "method": method, "n": len(lights[method][0])}
        for metric in table:
            if metric.name in scores:
                row[metric.name] = format(float(scores[metric.name][picks].mean()), metric.fmt)
            elif metric.standard:
                row[metric.name] = ""  # filled in below (times) or none for this run
        sample_s = sum(ls.timing_s.get("total", 0.0) for ls in lights[method]) / len(picks)
        row["sample_s"] = format(sample_s, metric_table.get("sample_s").fmt)
        row["render_s"] = format(render_s, metric_table.get("render_s").fmt)
        if s.scene_aware:  # share of the map's power in directions the scene cannot receive
            row["power_dropped"] = format(dropped_fraction(lights[method][0], radiance), ".6g")
        if s.target_error is not None:  # the error the N chosen reached (the search's measure, delta lights)
            reached = lighting_error(lights[method][0], seen, target_normals, lobes=(s.target_lobe,))[s.target_lobe]
            row["target_reached"] = format(reached, ".6g")
        if s.temporal:
            row["flicker"] = ""  # the runner fills it in: it needs the previous frame's renders
        row.update({key: str(value) for key, value in frame.columns.items()})
        if len(picks) > 1:
            row["runs"] = str(len(picks))
        rows.append(row)
    buffer = stdio.BytesIO()
    np.savez_compressed(
        buffer,
        methods=np.array(s.methods),
        renders=images[firsts].cpu().numpy(),
        gt=gt.cpu().numpy(),
        mask=mask.cpu().numpy(),
    )
    # Strata are only needed where they are the next frame's state; leave the rest behind.
    first = {
        m: (lights[m][0] if m in spec.chained else replace(lights[m][0], labels=None)).to("cpu") for m in s.methods
    }
    keep = s.temporal or s.save_images
    return FrameResult(
        frame.name,
        rows=rows,
        lights=first,
        flat=flat,
        npz=buffer.getvalue(),
        renders=images.cpu() if keep else None,
        gt=gt.cpu() if keep else None,
        mask=mask.cpu() if keep else None,
    )
