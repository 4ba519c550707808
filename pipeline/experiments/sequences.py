"""The sequence job: sample every frame with every method, render, compare to ground truth.

Layout of an output folder ``DIR``::

    DIR/run.json                      the settings (a rerun must use the same ones)
    DIR/metrics.csv                   frame,method,n,ssim,rmse,rel_rmse,jod,sample_s,render_s
    DIR/frames/<frame>.csv            the rows of one frame: written last, atomically — the
                                      frame's completion marker
    DIR/frames/<frame>.npz            its renders (methods + GT) and mask, for plots/report
    DIR/frames/<frame>.input.json     the fingerprint of its input (content hash of the map as
                                      sampled, sweep overrides): a resume refuses another input
    DIR/lights/<method>/<frame>.json  the lights of each method
    DIR/lights/<method>/<frame>.npz   temporal methods in a time sequence: the lights with
                                      their strata, the state the next frame is sampled from
    DIR/images/<method>/<frame>.exr   renders, with --save-images (and .png)
    DIR/errors.log                    frames that could not be processed, one line each
    DIR/timing.json                   seconds per unit and per worker of the last run

Work is split in two (``pipeline.experiments.executor`` runs it here or on Dask): a *unit*
(:func:`compute_unit`: a batch of loaded frames in, rows, lights and renders out, as
objects — it writes nothing but the shared ground-truth cache) and the *commit*, on the
client (:class:`SequenceRun`): flicker against the previous frame's stored renders and
every result file, atomically. In a time sequence frames are committed in input order;
sweeps commit as units finish. Temporal methods (``SamplerInfo.temporal``) get the
previous frame's radiance and lights from :func:`sample_temporal`, a chain of small
units, each depending on the one before.

Resuming: a frame whose ``frames/<frame>.csv`` exists (and whose lights files and input
record all exist) is skipped; anything else of a frame is redone. Before any work, every
complete frame is loaded again and its fingerprint compared with the stored one: another
input under the same frame name (another file, another synthetic size, ``--sanitize``
changing pixels) is refused, naming the frame. Rows of complete frames that this run does
not list (a rerun with a smaller ``--frames``) are kept in ``metrics.csv``. Every file is
written through a temp file + rename, so a killed run loses at most the frames in flight.
``metrics.csv`` is rebuilt from the per-frame files after each frame.
"""

from __future__ import annotations

import csv
import io as stdio
import json
import logging
import time
from collections import deque
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch

from pipeline import metrics
from pipeline.core.atomic import write_bytes_atomic, write_text_atomic
from pipeline.core.envmap import EnvMapBatch, content_hash
from pipeline.core.errors import EnvstrataError
from .executor import InProcess, Timings, prepare_worker
from pipeline.core.hdr_io import natural_key, save
from pipeline.core.lights import LightSet, read_npz, write_npz
from pipeline.samplers import get as get_sampler
from pipeline.samplers import sample

log = logging.getLogger("envstrata")

COLUMNS = ("frame", "method", "n", "ssim", "rmse", "rel_rmse", "jod", "sample_s", "render_s")
ALL_METHODS = ("tmms", "median_cut", "structured", "q2tree", "hsw", "lightcuts", "fhis", "mcis")
#: A time sequence's default: every method plus tmms's temporally coherent variant (in a
#: sweep its frames are no sequence, and tmms_temporal would only repeat tmms).
SEQUENCE_METHODS = ("tmms", "tmms_temporal", *ALL_METHODS[1:])


@dataclass
class SequenceSettings:
    """What a sequence run computes; stored in ``run.json`` so a resume cannot mix runs."""

    scene: str = "girl"
    n: int = 300
    methods: list[str] = field(default_factory=lambda: list(ALL_METHODS))
    width: int = 128
    height: int = 128
    gt_resolution: "tuple[int, int] | str" = (128, 64)  # or "full": every pixel of the map a light
    material: str = "diffuse"
    ks: float | None = None
    ns: float | None = None
    view: int = 0
    seed: int = 0
    jod: bool = True
    save_images: bool = False
    #: Runs (seeds seed, seed+1, ...) averaged for randomised methods (the paper averages 10).
    runs: int = 1
    #: Column the report plots metrics against ("" = frame order).
    x_column: str = ""
    #: Extra parameters per method, e.g. {"tmms": {"cache": False}} to time every stage.
    sampler_params: dict = field(default_factory=dict)
    #: Frames are a time sequence: record the ``flicker`` of each frame against the previous
    #: one, and reuse the results of a frame that repeats the previous one (sweeps: False).
    temporal: bool = True
    #: A frame whose max |difference| to the previous frame is at most this fraction of the
    #: previous frame's max radiance counts as unchanged (0: bit-identical only).
    unchanged_tolerance: float = 0.0
    #: Also score every method's lights with the renderer-free, exact
    #: :func:`pipeline.metrics.lighting_error` (columns ``lighting_diffuse``, ``lighting_cos20``).
    lighting_error: bool = False

    def to_json(self) -> dict:
        data = asdict(self)
        data["gt_resolution"] = self.gt_resolution if isinstance(self.gt_resolution, str) else list(self.gt_resolution)
        return data


@dataclass
class Frame:
    """A frame or sweep cell: a name, a map loader (skipped frames are never read), and for sweeps
    ``overrides`` of the settings (``n``, ``view``, ``material``, ``ks``, ``ns``) and extra
    ``columns`` recorded in its rows (e.g. the rotation angle)."""

    name: str
    load: Callable[[], torch.Tensor]
    overrides: dict = field(default_factory=dict)
    columns: dict = field(default_factory=dict)

    def setting(self, settings: "SequenceSettings", key: str):
        return self.overrides.get(key, getattr(settings, key))

    def detached(self) -> "Frame":
        """This frame without its loader: what travels to a worker beside the loaded map."""
        return Frame(self.name, _not_loadable, dict(self.overrides), dict(self.columns))


def _not_loadable():
    raise RuntimeError("a detached frame travels with its radiance; it is never loaded again")


# ---------------------------------------------------------------------- units (pure)


@dataclass(frozen=True)
class UnitSpec:
    """What every unit needs besides its frames; picklable, it travels to Dask workers."""

    settings: SequenceSettings
    device: str
    #: Ground-truth cache folder (None: the renderer's default); shared by all workers.
    cache_dir: str | None
    #: Temporal methods whose ``previous`` is chained from frame to frame (empty in sweeps).
    chained: tuple[str, ...] = ()


@dataclass
class FrameResult:
    """What a unit computed for one frame; the client commits it (flicker, files)."""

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


def sample_temporal(spec: UnitSpec, items: list, previous_radiance: torch.Tensor | None, previous_name: str | None,
                    previous_result: TemporalResult | None, repeat: bool = False) -> TemporalResult:
    """Unit: the chained methods' lights for consecutive ``items`` [(Frame, radiance)].

    The frame before them is ``previous_name`` (radiance ``previous_radiance``), whose lights
    are in ``previous_result`` when its sampling succeeded (else None: no previous). With
    ``repeat``, ``items`` is one frame that repeats that previous frame and keeps its lights.
    """
    out = TemporalResult(label="temporal " + _label([f for f, _ in items]), worker=prepare_worker())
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
    if len(items) == 1 or len({(tuple(x.shape), f.setting(s, "n")) for f, x in items}) == 1:
        try:
            batch = EnvMapBatch([x for _, x in items], names=[f.name for f, _ in items]).to(torch.device(spec.device))
            if prev is not None and tuple(prev[0].shape) != tuple(items[0][1].shape):
                prev = None  # another map size: nothing to carry over
            per_method = {m: sample(batch, items[0][0].setting(s, "n"), method=m, seed=s.seed,
                                    previous=None if prev is None else (prev[0], prev[1][m]),
                                    **s.sampler_params.get(m, {}))
                          for m in spec.chained}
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
    return UnitResult([results[f.name] for f, _ in items], worker, time.perf_counter() - start,
                      [(step.label, step.worker, step.seconds) for step in temporal])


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
        per_method = {m: [sample(batch, n, method=m, seed=s.seed + r, **s.sampler_params.get(m, {}))
                          for r in range(_runs(s, m))]
                      for m in s.methods if m not in spec.chained}
    except EnvstrataError as exc:
        if len(items) > 1:  # find the culprit: retry the frames one by one
            return [r for item in items for r in _process(spec, [item], chained)]
        return [FrameResult(items[0][0].name, error=exc)]
    out = []
    for k, (frame, radiance) in enumerate(items):
        lights = {m: [chained[frame.name][m]] if m in spec.chained else [runs[k] for runs in per_method[m]]
                  for m in s.methods}
        try:
            out.append(_evaluate(spec, frame, radiance.to(device), lights))
        except EnvstrataError as exc:
            out.append(FrameResult(frame.name, error=exc))
    return out


#: Lobes of the lighting-error columns (diffuse, a Phong-like cos^20) and their names.
LIGHTING_LOBES = (1, 20)
LIGHTING_COLUMNS = ("lighting_diffuse", "lighting_cos20")


def _runs(settings: SequenceSettings, method: str) -> int:
    return settings.runs if get_sampler(method).randomised else 1


def _evaluate(spec: UnitSpec, frame: Frame, radiance: torch.Tensor, lights: dict[str, list]) -> FrameResult:
    """Render one frame under every method's lights (all runs) and score against its GT."""
    import renderers  # the renderer is only needed once there is work to do

    s = spec.settings
    device = torch.device(spec.device)
    look = {key: frame.setting(s, key) for key in ("view", "material", "ks", "ns")}
    gt, mask = renderers.ground_truth(s.scene, radiance, resolution=s.gt_resolution, width=s.width,
                                      height=s.height, device=device, cache_dir=spec.cache_dir, **look)
    flat = [(m, r) for m in s.methods for r in range(len(lights[m]))]
    start = time.perf_counter()
    images, _ = renderers.render(s.scene, [lights[m][r] for m, r in flat], s.width, s.height, look["material"],
                                 look["ks"], look["ns"], view=look["view"], device=device, envmap=radiance)
    render_s = (time.perf_counter() - start) / len(flat)
    ours = images.permute(0, 3, 1, 2)  # (S, 3, H, W)
    reference = gt.permute(2, 0, 1)
    scores = {
        "ssim": metrics.ssim(ours, reference, mask).score,
        "rmse": metrics.rmse(ours, reference, mask),
        "rel_rmse": metrics.relative_rmse(ours, reference, mask),
    }
    if s.jod:
        scores["jod"] = metrics.jod(ours, reference, mask)
    if s.lighting_error:  # the exact reference: every pixel of the frame at its full resolution
        lighting = metrics.lighting_reference(radiance, lobes=LIGHTING_LOBES)
        errors = [metrics.lighting_error(lights[m][r], radiance, lobes=LIGHTING_LOBES, reference=lighting)
                  for m, r in flat]
        scores.update({key: torch.tensor([e[lobe] for e in errors])
                       for key, lobe in zip(LIGHTING_COLUMNS, LIGHTING_LOBES)})
    rows = []
    firsts = [flat.index((m, 0)) for m in s.methods]  # the seed-`seed` run of each method
    for method in s.methods:
        picks = [k for k, (m, _) in enumerate(flat) if m == method]
        row = {"frame": frame.name, "method": method, "n": len(lights[method][0])}
        for key, fmt in (("ssim", ".6f"), ("rmse", ".6g"), ("rel_rmse", ".6g"), ("jod", ".4f"),
                         *((key, ".6g") for key in LIGHTING_COLUMNS if key in scores)):
            row[key] = format(float(scores[key][picks].mean()), fmt) if key in scores else ""
        row["sample_s"] = f"{sum(ls.timing_s.get('total', 0.0) for ls in lights[method]) / len(picks):.4f}"
        row["render_s"] = f"{render_s:.4f}"
        if s.temporal:
            row["flicker"] = ""  # the client fills it in: it needs the previous frame's renders
        row.update({key: str(value) for key, value in frame.columns.items()})
        if len(picks) > 1:
            row["runs"] = str(len(picks))
        rows.append(row)
    buffer = stdio.BytesIO()
    np.savez_compressed(buffer, methods=np.array(s.methods), renders=images[firsts].cpu().numpy(),
                        gt=gt.cpu().numpy(), mask=mask.cpu().numpy())
    # Strata are only needed where they are the next frame's state; leave the rest behind.
    first = {m: (lights[m][0] if m in spec.chained else replace(lights[m][0], labels=None)).to("cpu")
             for m in s.methods}
    keep = s.temporal or s.save_images
    return FrameResult(frame.name, rows=rows, lights=first, flat=flat, npz=buffer.getvalue(),
                       renders=images.cpu() if keep else None, gt=gt.cpu() if keep else None,
                       mask=mask.cpu() if keep else None)


# ---------------------------------------------------------------------- the client


@dataclass
class _Unit:
    """A submitted compute_unit: its handle until the result has been fetched, then the result."""

    label: str
    handle: object
    frames: dict[str, FrameResult] | None = None


@dataclass
class _Entry:
    """A pending frame awaiting its commit: computed by ``unit``, failed to load, or a repeat."""

    frame: Frame
    kind: str  # "unit", "failed" or "repeat"
    chunk: int
    unit: _Unit | None = None
    error: Exception | None = None
    radiance: torch.Tensor | None = None
    step: object = None  # a repeat's temporal-lights handle


class SequenceRun:
    """Runs :class:`SequenceSettings` over frames into an output folder, resumably."""

    def __init__(self, out_dir: str | Path, settings: SequenceSettings, device: torch.device | None = None,
                 cache_dir: str | Path | None = None, fail_fast: bool = False):
        self.out = Path(out_dir)
        self.settings = settings
        self.device = device or torch.device("cpu")
        self.cache_dir = cache_dir
        self.fail_fast = fail_fast
        self.failed: list[str] = []  # frames of the last run() that could not be processed
        self.timings = Timings()
        self._frame_rows: dict[str, list[dict]] = {}  # the rows of frames/<frame>.csv, once read or written
        self._bar = _NoBar()
        self._fingerprints: dict[str, dict] = {}  # frame → input record, of the frames loaded by this run
        self._kept: list[str] = []  # complete frames in the folder that this run does not list
        for method in settings.methods:
            get_sampler(method)  # unknown names fail before any work
        # Temporal methods carry state from frame to frame only in a time sequence.
        self._chained = tuple(m for m in settings.methods if get_sampler(m).temporal) if settings.temporal else ()
        for method in self._chained:
            if get_sampler(method).randomised and settings.runs > 1:
                raise EnvstrataError(f"{method}: a temporal method is sampled once per frame; runs must be 1")
        self._check_folder()

    # ------------------------------------------------------------------ folder

    def _check_folder(self) -> None:
        """Refuse an output folder that cannot hold this run; writes nothing (``run`` creates it)."""
        if self.out.exists() and not self.out.is_dir():
            raise EnvstrataError(f"{self.out}: exists and is not a folder")
        if not self.out.parent.is_dir():
            raise EnvstrataError(f"{self.out}: parent folder {self.out.parent} does not exist")
        run_file = self.out / "run.json"
        wanted = self.settings.to_json()
        if run_file.exists():
            try:
                stored = json.loads(run_file.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError):
                raise EnvstrataError(f"{run_file}: not valid JSON; this is not a result folder of envstrata "
                                     "(or it was damaged): use a new --out folder") from None
            if stored != wanted:
                changed = sorted(k for k in {*wanted, *stored} if stored.get(k) != wanted.get(k))
                raise EnvstrataError(
                    f"{self.out}: holds a run with other settings ({', '.join(changed)}); use a new --out folder"
                )

    def _create_folder(self) -> None:
        try:
            (self.out / "frames").mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise EnvstrataError(f"{self.out}: cannot create the output folder ({exc.strerror})") from None
        run_file = self.out / "run.json"
        if not run_file.exists():
            write_text_atomic(run_file, json.dumps(self.settings.to_json(), indent=1))

    def _input_path(self, frame: str) -> Path:
        return self.out / "frames" / f"{frame}.input.json"

    @staticmethod
    def _input_record(frame: Frame, radiance: torch.Tensor) -> dict:
        """What identifies a frame's input: the map as sampled, and a sweep cell's overrides."""
        return {"sha256": content_hash(radiance), "size": [int(radiance.shape[-1]), int(radiance.shape[-2])],
                "overrides": frame.overrides, "columns": frame.columns}

    def _check_inputs(self, frames: Sequence[Frame]) -> None:
        """Load every complete frame again and refuse one whose input is not the one it was computed from."""
        for frame in frames:
            if not self.is_complete(frame.name):
                continue
            try:
                stored = json.loads(self._input_path(frame.name).read_text(encoding="utf-8"))
            except (OSError, ValueError):
                raise EnvstrataError(f"{self._input_path(frame.name)}: damaged input record; use a new --out "
                                     "folder") from None
            now = json.loads(json.dumps(self._input_record(frame, frame.load())))  # as stored
            if now == stored:
                continue
            if now["size"] != stored.get("size"):
                what = "a {}x{} map then, {}x{} now".format(*stored.get("size", ["?", "?"]), *now["size"])
            elif now["sha256"] != stored.get("sha256"):
                what = f"map content sha256 {str(stored.get('sha256'))[:12]}… then, {now['sha256'][:12]}… now"
            else:
                what = "other sweep settings of the frame"
            raise EnvstrataError(f"{self.out}: frame {frame.name} was computed from another input ({what}: another "
                                 "file, map size or --sanitize); use a new --out folder or the same input")

    def _lights_path(self, method: str, frame: str) -> Path:
        return self.out / "lights" / method / f"{frame}.json"

    def _state_path(self, method: str, frame: str) -> Path:
        return self.out / "lights" / method / f"{frame}.npz"

    def is_complete(self, frame: str) -> bool:
        if not (self.out / "frames" / f"{frame}.csv").is_file() or not self._input_path(frame).is_file():
            return False
        return (all(self._lights_path(m, frame).is_file() for m in self.settings.methods)
                and all(self._state_path(m, frame).is_file() for m in self._chained))

    # ------------------------------------------------------------------ work

    def run(self, frames: Sequence[Frame], batch_size: int = 4, progress: bool = True, executor=None) -> Path:
        """Process every incomplete frame, ``batch_size`` frames per sampling batch (a unit).

        ``executor`` (``pipeline.experiments.executor``) says where units run; default: here, at once.
        """
        if batch_size < 1:
            raise EnvstrataError(f"--batch must be at least 1, got {batch_size}")
        names = [f.name for f in frames]
        for name in names:
            # Frame names become file names inside the output folder: nothing that could escape it.
            if not name or name != Path(name).name or name.startswith(".") or "\\" in name:
                raise EnvstrataError(f"frame name {name!r} is not a plain file name")
        if len(set(names)) != len(names):
            raise EnvstrataError("frame names repeat in the input; give every frame a unique file name")
        self._create_folder()
        self._check_inputs(frames)
        listed = set(names)
        self._kept = sorted((p.name[:-len(".csv")] for p in (self.out / "frames").glob("*.csv")
                             if p.name[:-len(".csv")] not in listed and self.is_complete(p.name[:-len(".csv")])),
                            key=natural_key)
        executor = executor if executor is not None else InProcess()
        self._previous = {b: a for a, b in zip(names, names[1:])} if self.settings.temporal else {}
        self._frames = {f.name: f for f in frames}
        self._last_loaded = None  # (name, radiance) of the last frame loaded, for unchanged-frame reuse
        self._chain = None  # (name, radiance, handle) of the last frame given to sample_temporal
        pending = [f for f in frames if not self.is_complete(f.name)]
        skipped = len(frames) - len(pending)
        if skipped:
            log.info("%s: %d of %d frame(s) already complete, resuming", self.out, skipped, len(frames))
        bar = self._bar = _progress(len(frames), skipped, enabled=progress, x_column=self.settings.x_column)
        self.failed = []
        self.timings = Timings()
        spec = self._spec(executor)
        chunks = enumerate(pending[start:start + batch_size] for start in range(0, len(pending), batch_size))
        queue: deque[_Entry] = deque()
        more = True
        try:
            while more or queue:
                # Keep `capacity` chunks in flight (in-process: one), loading frames only as room frees.
                while more and len({e.chunk for e in queue}) < executor.capacity():
                    chunk = next(chunks, None)
                    if chunk is None:
                        more = False
                    else:
                        queue.extend(self._submit(chunk[1], chunk[0], spec, executor))
                if queue:
                    self._commit_ready(queue, spec, executor, names)
        finally:
            bar.close()
        self.write_metrics(names)
        self.timings.write(self.out / "timing.json", executor.name)
        if executor.distributed:
            for line in self.timings.summary(executor.describe()):
                log.info("%s", line)
        return self.out / "metrics.csv"

    def _spec(self, executor) -> UnitSpec:
        cache = self.cache_dir
        if executor.distributed:
            # Workers may run elsewhere: hand them the client's absolute cache folder, so that a
            # shared one is shared (a ground truth is then rendered once, not once per worker).
            from renderers.ground_truth import default_cache_dir

            cache = Path(cache).expanduser().resolve() if cache is not None else default_cache_dir()
        return UnitSpec(self.settings, str(self.device), None if cache is None else str(cache), self._chained)

    def _submit(self, chunk: list[Frame], index: int, spec: UnitSpec, executor) -> list[_Entry]:
        """Load ``chunk`` here and submit its work: one compute_unit, plus the temporal chain."""
        entries: list[_Entry] = []
        loaded, steps, group = [], [], []

        def flush():  # a run of consecutive loaded frames becomes one sample_temporal step
            if group:
                steps.append(self._chain_step(list(group), spec, executor))
                group.clear()

        for frame in chunk:
            try:
                radiance = frame.load()
            except EnvstrataError as exc:
                if self.fail_fast:
                    raise
                flush()
                self._chain = None  # the frame after this one has no previous
                entries.append(_Entry(frame, "failed", index, error=exc))
                continue
            self._fingerprints[frame.name] = self._input_record(frame, radiance)
            repeat = self._repeats_previous(frame, radiance)
            self._last_loaded = (frame.name, radiance)
            step = None
            if self._chained:
                if group and (repeat or self._previous.get(frame.name) != group[-1][0].name):
                    flush()
                if repeat:
                    step = self._chain_step([(frame, radiance)], spec, executor, repeat=True)
                else:
                    group.append((frame, radiance))
            if repeat:
                entries.append(_Entry(frame, "repeat", index, radiance=radiance, step=step))
            else:
                loaded.append((frame, radiance))
                entries.append(_Entry(frame, "unit", index))
        flush()
        if loaded:
            label = _label([f for f, _ in loaded])
            unit = _Unit(label, executor.submit(compute_unit, spec, [(f.detached(), x) for f, x in loaded], steps,
                                                label=label))
            for entry in entries:
                if entry.kind == "unit":
                    entry.unit = unit
        return entries

    def _chain_step(self, items: list, spec: UnitSpec, executor, repeat: bool = False):
        """Submit sample_temporal for consecutive ``items``, after the frame before them."""
        before = self._previous.get(items[0][0].name)
        if self._chain is not None and self._chain[0] == before:
            _, radiance, state = self._chain
        else:
            radiance, state = self._stored_state(before)
        handle = executor.submit(sample_temporal, spec, [(f.detached(), x) for f, x in items], radiance, before,
                                 state, repeat, label=_label([f for f, _ in items]))
        self._chain = (items[-1][0].name, items[-1][1], handle)
        return handle

    def _stored_state(self, frame: str | None):
        """(radiance, TemporalResult) of a frame completed by an earlier run, else (None, None)."""
        if frame is None or not self.is_complete(frame):
            return None, None
        try:
            lights = {m: read_npz(self._state_path(m, frame)) for m in self._chained}
            radiance = self._frames[frame].load()
        except EnvstrataError as exc:
            log.warning("frame %s: cannot reload it as the previous frame (%s); its successor starts afresh",
                        frame, exc)
            return None, None
        return radiance, TemporalResult(lights={frame: lights})

    def _commit_ready(self, queue: deque, spec: UnitSpec, executor, names: list[str]) -> None:
        """Commit what has arrived, waiting for one unit when nothing has. A time sequence
        commits in frame order (flicker and reuse read the previous frame's files); a sweep
        commits whatever is done."""
        def ready(entry):
            return entry.unit is None or entry.unit.frames is not None or executor.done(entry.unit.handle)

        if self.settings.temporal:
            if not ready(queue[0]):
                executor.wait_any([queue[0].unit.handle])
            while queue and ready(queue[0]):
                self._commit(queue.popleft(), spec, executor, names)
            return
        done = [e for e in queue if ready(e)]
        if not done:
            executor.wait_any(list({id(e.unit): e.unit.handle for e in queue}.values()))
            done = [e for e in queue if ready(e)]
        for entry in done:
            queue.remove(entry)
            self._commit(entry, spec, executor, names)

    def _commit(self, entry: _Entry, spec: UnitSpec, executor, names: list[str]) -> None:
        if entry.kind == "failed":
            self._frame_failed(entry.frame.name, entry.error)
            return
        if entry.kind == "repeat":
            done = self._reuse_previous(entry, spec, executor)
        else:
            if entry.unit.frames is None:
                self._fetch(entry.unit, executor)
            done = self._commit_frame(entry.unit.frames[entry.frame.name])
        if done:
            self.write_metrics(names)
            self._bar.update(1)

    def _fetch(self, unit: _Unit, executor) -> None:
        value = executor.result(unit.handle, unit.label)
        unit.frames = {r.name: r for r in value.frames}
        unit.handle = None  # the result is here now: let the executor forget it
        for step in value.steps:
            self.timings.add(*step)
        self.timings.add(unit.label, value.worker, value.seconds)

    def _commit_frame(self, result: FrameResult) -> bool:
        """Write one computed frame: lights, images, renders, then its rows (the marker), atomically.
        False when the frame failed (logged instead)."""
        if result.error is not None:
            self._frame_failed(result.name, result.error)
            return False
        s = self.settings
        rows = result.rows
        if s.temporal:
            flicker = self._flicker(result.name, result.renders, result.gt, result.mask, result.flat)
            for row in rows:
                picks = [k for k, (m, _) in enumerate(result.flat) if m == row["method"]]
                row["flicker"] = "" if flicker is None else f"{float(flicker[picks].mean()):.6g}"
        for method in s.methods:
            result.lights[method].to_json(_ensure_parent(self._lights_path(method, result.name)))
            if method in self._chained:
                write_npz(result.lights[method], self._state_path(method, result.name))
        if s.save_images:
            reference, mask = result.gt.permute(2, 0, 1), result.mask
            exposure = metrics.display_exposure(reference[None], mask[None])[0]
            for method in s.methods:
                image = result.renders[result.flat.index((method, 0))].permute(2, 0, 1)
                exr = _ensure_parent(self.out / "images" / method / f"{result.name}.exr")
                save(exr, image)
                save(exr.with_suffix(".png"), metrics.display_image(image, exposure))
        write_bytes_atomic(self.out / "frames" / f"{result.name}.npz", result.npz)
        self._write_input_record(result.name)
        self._write_rows(result.name, rows)
        return True

    def _repeats_previous(self, frame: Frame, radiance: torch.Tensor) -> bool:
        """True when ``frame`` is (within tolerance) the frame before it, and that one is done."""
        previous = self._previous.get(frame.name)
        if previous is None or self._last_loaded is None or self._last_loaded[0] != previous:
            return False
        if frame.overrides:
            return False
        before = self._last_loaded[1]
        if before.shape != radiance.shape:
            return False
        limit = self.settings.unchanged_tolerance * float(before.abs().max())
        return float((radiance - before).abs().max()) <= limit

    def _reuse_previous(self, entry: _Entry, spec: UnitSpec, executor) -> bool:
        """Results of an unchanged frame: the previous frame's lights and renders, no work."""
        frame = entry.frame
        previous = self._previous[frame.name]
        if not self.is_complete(previous):  # the previous frame failed: do the work after all
            unit = _Unit(frame.name, executor.submit(compute_unit, spec, [(frame.detached(), entry.radiance)],
                                                     [] if entry.step is None else [entry.step], label=frame.name))
            self._fetch(unit, executor)
            return self._commit_frame(unit.frames[frame.name])
        for method in self.settings.methods:
            text = self._lights_path(method, previous).read_text()
            write_text_atomic(self._lights_path(method, frame.name), text)
            if method in self._chained:
                write_bytes_atomic(self._state_path(method, frame.name),
                                   self._state_path(method, previous).read_bytes())
        write_bytes_atomic(self.out / "frames" / f"{frame.name}.npz",
                           (self.out / "frames" / f"{previous}.npz").read_bytes())
        with open(self.out / "frames" / f"{previous}.csv", newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
        for row in rows:
            row.update(frame=frame.name, sample_s="0.0000", render_s="0.0000", flicker="0", reused_from=previous)
        self._write_input_record(frame.name)
        self._write_rows(frame.name, rows)
        return True

    def _frame_failed(self, frame: str, exc: Exception) -> None:
        if self.fail_fast:
            raise exc
        self.failed.append(frame)
        self._bar.update(1)
        log.warning("frame %s skipped: %s", frame, exc)
        with open(self.out / "errors.log", "a", encoding="utf-8") as fh:
            fh.write(f"{frame}: {exc}\n")

    def _flicker(self, frame: str, images: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor, flat: list):
        """Flicker of every render of ``frame`` against the previous frame's stored renders."""
        previous = self._previous.get(frame)
        path = self.out / "frames" / f"{previous}.npz"
        if previous is None or not path.is_file():
            return None
        with np.load(path, allow_pickle=False) as data:
            methods = list(data["methods"])
            if methods != list(self.settings.methods) or data["gt"].shape != tuple(gt.shape):
                return None
            prev_images = torch.from_numpy(data["renders"]).to(images.device)
            prev_gt = torch.from_numpy(data["gt"]).to(gt.device)
            prev_mask = torch.from_numpy(data["mask"]).to(mask.device)
        # ``images`` holds every (method, run) of ``flat``; the stored renders are each method's first run.
        index = [methods.index(m) for m, _ in flat]
        return metrics.flicker(images.permute(0, 3, 1, 2), prev_images[index].permute(0, 3, 1, 2),
                               gt.permute(2, 0, 1), prev_gt.permute(2, 0, 1), mask & prev_mask)

    def _write_input_record(self, frame: str) -> None:
        write_text_atomic(self._input_path(frame), json.dumps(self._fingerprints[frame], indent=1))

    def _write_rows(self, frame: str, rows: list[dict]) -> None:
        text = _csv_text(rows)
        write_text_atomic(self.out / "frames" / f"{frame}.csv", text)
        self._frame_rows[frame] = list(csv.DictReader(stdio.StringIO(text)))  # as a reread would give them

    def write_metrics(self, order: Sequence[str]) -> None:
        """Rebuild ``metrics.csv`` from the per-frame files, in frame then method order; complete
        frames of an earlier run that this one does not list follow, in natural name order.

        Each frame's file is read once (frames of this run are known from writing them), so
        a sequence of thousands of frames does not reread all of them after every frame."""
        rows = []
        for frame in [*order, *self._kept]:
            if frame not in self._frame_rows:
                path = self.out / "frames" / f"{frame}.csv"
                if not path.is_file():
                    continue
                with open(path, newline="", encoding="utf-8") as fh:
                    self._frame_rows[frame] = list(csv.DictReader(fh))
            rows.extend(self._frame_rows[frame])
        write_text_atomic(self.out / "metrics.csv", _csv_text(rows))


def _label(frames: list[Frame]) -> str:
    """A unit's name in progress and timing output: its first frame (+ how many more)."""
    return frames[0].name + (f"+{len(frames) - 1}" if len(frames) > 1 else "")


def _csv_text(rows: list[dict]) -> str:
    """CSV of ``rows``: the standard COLUMNS first, then any sweep columns in first-seen order."""
    extra = [k for k in dict.fromkeys(k for row in rows for k in row) if k not in COLUMNS]
    buffer = stdio.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=[*COLUMNS, *extra], lineterminator="\n", restval="")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def _ensure_parent(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


class _NoBar:
    def update(self, _):
        pass

    def close(self):
        pass


#: What the progress bar counts, by the column a sweep varies ("": the frames of a sequence).
_UNITS = {"": "frame", "angle": "angle", "view": "view", "n": "light count", "material": "material"}


def _progress(total: int, done: int, enabled: bool, x_column: str = ""):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    unit = _UNITS.get(x_column, "unit")
    return tqdm(total=total, initial=done, unit=" " + unit, desc=unit + "s", dynamic_ncols=True)
