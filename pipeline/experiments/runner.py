"""The run: every frame of a sequence, sweep or bench, resumably, into a result folder.

Work is split in two: the pure units (:mod:`pipeline.experiments.units`), which an executor
(:mod:`pipeline.experiments.executor`) runs here or on Dask, and the *commit*, here
(:class:`Runner`): flicker against the previous frame and every result file, atomically
(:class:`pipeline.experiments.result_folder.ResultFolder` owns the layout). In a time sequence
frames are committed in input order; sweeps commit as units finish. Temporal methods
(``SamplerInfo.temporal``) get the previous frame's radiance and lights from a chain of
``sample_temporal`` units, each depending on the one before.

The folder is locked for the whole run (:meth:`ResultFolder.lock`; an experiment's
``Job`` holds it on through ``gt_adequacy.json`` and the report): a second run on it is
refused at once, naming the holder. Resuming: a frame whose rows file exists (and whose lights files and input record all exist)
is skipped; anything else of a frame is redone. Before any work, every complete frame is
loaded again and its fingerprint compared with the stored one: another input under the same
frame name (another file, another synthetic size, ``--sanitize`` changing pixels) is refused,
naming the frame. Rows of complete frames that this run does not list (a rerun with a smaller
``--frames``) are kept in ``metrics.csv``. Every file is written through a temp file + rename,
so a killed run loses at most the frames in flight. ``metrics.csv`` is rebuilt from the
frames' rows after each frame.
"""

from __future__ import annotations

import enum
import logging
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import torch

from pipeline import metrics
from pipeline.core.atomic import check_writable_folder
from pipeline.core.errors import EnvstrataError
from pipeline.core.hdr_io import save
from pipeline.core.lights import read_npz, write_npz
from pipeline.samplers import get as get_sampler

from .executor import Executor, Handle, InProcess
from .fingerprint import FrameRecords, run_inputs
from .progress import NoBar, inner_bars, progress_bar
from .result_folder import ResultFolder, ensure_parent
from .spec import Frame, RunSettings, unit_label
from .target_error import check_target_run
from .temporal import FrameHistory
from .timings import Timings
from .units import FrameResult, TemporalResult, UnitSpec, compute_unit, sample_temporal

log = logging.getLogger("envstrata")


class Pending(enum.StrEnum):
    """What a frame awaiting its commit is."""

    COMPUTED = "unit"  # its unit computes it
    FAILED = "failed"  # it could not be loaded
    REPEAT = "repeat"  # it repeats the frame before it: that frame's results are reused


@dataclass
class _Unit:
    """A submitted compute_unit: its handle until the result has been fetched, then the result."""

    label: str
    handle: Handle | None
    frames: dict[str, FrameResult] | None = None


@dataclass
class _Entry:
    """A frame awaiting its commit."""

    frame: Frame
    kind: Pending
    chunk: int
    unit: _Unit | None = None
    error: Exception | None = None
    radiance: torch.Tensor | None = None
    step: Handle | None = None  # a repeat's temporal-lights handle


class Runner:
    """Runs :class:`RunSettings` over frames into a result folder, resumably."""

    def __init__(
        self,
        out_dir: str | Path,
        settings: RunSettings,
        device: torch.device | None = None,
        cache_dir: str | Path | None = None,
        fail_fast: bool = False,
    ):
        self.out = Path(out_dir)
        self.folder = ResultFolder(self.out)
        self.settings = settings
        self.device = device or torch.device("cpu")
        self.cache_dir = cache_dir
        self.fail_fast = fail_fast
        self.failed: list[str] = []  # frames of the last run() that could not be processed
        self.timings = Timings()
        self._frame_rows: dict[str, list[dict]] = {}  # the rows of each frame, once read or written
        self._bar = NoBar()
        self._fingerprints = FrameRecords([])  # the input record of each frame loaded by this run
        self._kept: list[str] = []  # complete frames in the folder that this run does not list
        self._frames: dict[str, Frame] = {}  # the frames of the current run(), by name
        self._history = FrameHistory([], settings.temporal, settings.unchanged_tolerance)
        self._chain: tuple[str, torch.Tensor, Handle] | None = None  # the last frame given to sample_temporal
        for method in settings.methods:
            get_sampler(method)  # unknown names fail before any work
        # Temporal methods carry state from frame to frame only in a time sequence.
        self._chained = tuple(m for m in settings.methods if get_sampler(m).temporal) if settings.temporal else ()
        for method in self._chained:
            if get_sampler(method).randomised and settings.runs > 1:
                raise EnvstrataError(f"{method}: a temporal method is sampled once per frame; runs must be 1")
        if settings.target_error is not None:
            check_target_run(settings)
        for method in settings.methods:
            if get_sampler(method).is_reference:  # its lights are the ground truth's, whatever N
                raise EnvstrataError(f"{method} is the reference every method is scored against; it is not compared")
        if len(set(settings.methods)) != len(settings.methods):
            repeated = sorted({m for m in settings.methods if settings.methods.count(m) > 1})
            raise EnvstrataError(f"methods {', '.join(repeated)} named twice; name each method once")
        check_writable_folder(_cache_folder(cache_dir), "the ground-truth cache (--cache-dir)")
        self._record = {**settings.to_json(), "inputs": run_inputs(settings)}  # what run.json holds
        self.folder.check_settings(self._record)

    # ------------------------------------------------------------------ inputs

    def is_complete(self, frame: str) -> bool:
        return self.folder.is_complete(frame, self.settings.methods, self._chained)

    # ------------------------------------------------------------------ work

    def run(
        self, frames: Sequence[Frame], batch_size: int = 4, progress: bool = True, executor: Executor | None = None
    ) -> Path:
        """Process every incomplete frame, ``batch_size`` frames per sampling batch (a unit).

        Args:
            frames: the frames (or sweep cells), in order.
            batch_size: frames sampled together in one unit.
            progress: show a progress bar.
            executor: where units run (:mod:`pipeline.experiments.executor`); default: here, at once.

        Returns:
            The path of ``metrics.csv``.
        """
        names = self.check_frames(frames, batch_size)
        with self.folder.lock():  # the whole run: a second run on the folder is refused, not mixed in
            self.folder.check_settings(self._record)  # another run may have begun it meanwhile
            return self._run(frames, names, batch_size, progress, executor)

    def check_frames(self, frames: Sequence[Frame], batch_size: int = 4) -> list[str]:
        """The frames' names, refused before anything is written when they cannot name files in the
        folder or repeat, or when ``batch_size`` is below 1."""
        if batch_size < 1:
            raise EnvstrataError(f"--batch must be at least 1, got {batch_size}")
        names = [f.name for f in frames]
        for name in names:
            # Frame names become file names inside the output folder: nothing that could escape it.
            if not name or name != Path(name).name or name.startswith(".") or "\\" in name:
                raise EnvstrataError(f"frame name {name!r} is not a plain file name")
        if len(set(names)) != len(names):
            raise EnvstrataError("frame names repeat in the input; give every frame a unique file name")
        return names

    def _run(self, frames: Sequence[Frame], names: list[str], batch_size: int, progress: bool, executor) -> Path:
        self.folder.create(self._record)
        if stale := self.folder.remove_stale_temps():
            log.info("%s: removed %d temp file(s) of a killed run", self.out, len(stale))
        self._history = FrameHistory(names, self.settings.temporal, self.settings.unchanged_tolerance)
        self._fingerprints = FrameRecords(frames, self._history.previous)
        self._fingerprints.check(self.folder, self.is_complete)
        listed = set(names)
        self._kept = [name for name in self.folder.frames_with_rows() if name not in listed and self.is_complete(name)]
        executor = executor if executor is not None else InProcess()
        self._frames = {f.name: f for f in frames}
        self._chain = None
        pending = [f for f in frames if not self.is_complete(f.name)]
        for frame in pending:
            if damage := self.folder.damage(frame.name, self.settings.methods, self._chained):
                log.warning("frame %s: its result files are damaged (%s); recomputing it", frame.name, damage)
        skipped = len(frames) - len(pending)
        if skipped:
            log.info("%s: %d of %d frame(s) already complete, resuming", self.out, skipped, len(frames))
        bar = self._bar = progress_bar(len(frames), skipped, enabled=progress, x_column=self.settings.x_column)
        self.failed = []
        self.timings = Timings()
        spec = self._spec(executor)
        chunks = enumerate(pending[start : start + batch_size] for start in range(0, len(pending), batch_size))
        queue: deque[_Entry] = deque()
        more = True
        try:
            with inner_bars(progress and not executor.distributed):  # in-process: the first GT of a view shows a bar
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
        self.timings.write(self.folder.timing_json, executor.name)
        for line in self.timings.summary(executor.describe()):  # in-process runs too
            log.info("%s", line)
        return self.folder.metrics_csv

    def _spec(self, executor: Executor) -> UnitSpec:
        cache = self.cache_dir
        if executor.distributed:
            # Workers may run elsewhere: hand them the client's absolute cache folder, so that a
            # shared one is shared (a ground truth is then rendered once, not once per worker).
            cache = _cache_folder(cache).resolve()
        return UnitSpec(self.settings, str(self.device), None if cache is None else str(cache), self._chained)

    def _submit(self, chunk: list[Frame], index: int, spec: UnitSpec, executor: Executor) -> list[_Entry]:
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
                entries.append(_Entry(frame, Pending.FAILED, index, error=exc))
                continue
            self._fingerprints.loaded(frame, radiance)
            repeat = self._history.loaded(frame, radiance)
            step = None
            if self._chained:
                if group and (repeat or self._history.previous.get(frame.name) != group[-1][0].name):
                    flush()
                if repeat:
                    step = self._chain_step([(frame, radiance)], spec, executor, repeat=True)
                else:
                    group.append((frame, radiance))
            if repeat:
                entries.append(_Entry(frame, Pending.REPEAT, index, radiance=radiance, step=step))
            else:
                loaded.append((frame, radiance))
                entries.append(_Entry(frame, Pending.COMPUTED, index))
        flush()
        if loaded:
            label = unit_label([f for f, _ in loaded])
            unit = _Unit(
                label, executor.submit(compute_unit, spec, [(f.detached(), x) for f, x in loaded], steps, label=label)
            )
            for entry in entries:
                if entry.kind is Pending.COMPUTED:
                    entry.unit = unit
        return entries

    def _chain_step(self, items: list, spec: UnitSpec, executor: Executor, repeat: bool = False) -> Handle:
        """Submit sample_temporal for consecutive ``items``, after the frame before them."""
        before = self._history.previous.get(items[0][0].name)
        if self._chain is not None and self._chain[0] == before:
            _, radiance, state = self._chain
        else:
            radiance, state = self._stored_state(before)
        handle = executor.submit(
            sample_temporal,
            spec,
            [(f.detached(), x) for f, x in items],
            radiance,
            before,
            state,
            repeat,
            label=unit_label([f for f, _ in items]),
        )
        self._chain = (items[-1][0].name, items[-1][1], handle)
        return handle

    def _stored_state(self, frame: str | None):
        """(radiance, TemporalResult) of a frame completed by an earlier run, else (None, None)."""
        if frame is None or not self.is_complete(frame):
            return None, None
        try:
            lights = {m: read_npz(self.folder.state_npz(m, frame)) for m in self._chained}
            radiance = self._frames[frame].load()
        except EnvstrataError as exc:
            log.warning(
                "frame %s: cannot reload it as the previous frame (%s); its successor starts afresh", frame, exc
            )
            return None, None
        return radiance, TemporalResult(lights={frame: lights})

    def _commit_ready(self, queue: deque, spec: UnitSpec, executor: Executor, names: list[str]) -> None:
        """Commit what has arrived, waiting for one unit when nothing has. A time sequence
        commits in frame order (flicker and reuse need the previous frame); a sweep commits
        whatever is done."""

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

    def _commit(self, entry: _Entry, spec: UnitSpec, executor: Executor, names: list[str]) -> None:
        if entry.kind is Pending.FAILED:
            self._frame_failed(entry.frame.name, entry.error)
            return
        if entry.kind is Pending.REPEAT:
            done = self._reuse_previous(entry, spec, executor)
        else:
            if entry.unit.frames is None:
                self._fetch(entry.unit, executor)
            done = self._commit_frame(entry.unit.frames[entry.frame.name])
        if done:
            self.write_metrics(names)
            self._bar.update(1)

    def _fetch(self, unit: _Unit, executor: Executor) -> None:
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
            flicker = self._history.flicker(
                result.name, result.renders, result.gt, result.mask, result.flat, s.methods, self.folder
            )
            for row in rows:
                picks = [k for k, (m, _) in enumerate(result.flat) if m == row["method"]]
                row["flicker"] = "" if flicker is None else f"{float(flicker[picks].mean()):.6g}"
        for method in s.methods:
            result.lights[method].to_json(ensure_parent(self.folder.lights_json(method, result.name)))
            if method in self._chained:
                write_npz(result.lights[method], self.folder.state_npz(method, result.name))
        if s.save_images:
            reference, mask = result.gt.permute(2, 0, 1), result.mask
            exposure = metrics.display_exposure(reference[None], mask[None])[0]
            saved = [(self.folder.gt_image_exr(result.name), reference)]  # the GT, at the methods' exposure
            for method in s.methods:
                image = result.renders[result.flat.index((method, 0))].permute(2, 0, 1)
                saved.append((self.folder.image_exr(method, result.name), image))
            for exr, image in saved:
                save(ensure_parent(exr), image)
                save(exr.with_suffix(".png"), metrics.display_image(image, exposure))
        self.folder.write_renders(result.name, result.npz)
        if s.temporal:
            self._history.committed(result, s.methods)
        self._write_input_record(result.name)
        self._write_rows(result.name, rows)
        return True

    def _reuse_previous(self, entry: _Entry, spec: UnitSpec, executor: Executor) -> bool:
        """Results of an unchanged frame: the previous frame's lights and renders, no work."""
        frame = entry.frame
        previous = self._history.previous[frame.name]
        if not self.is_complete(previous):  # the previous frame failed: do the work after all
            unit = _Unit(
                frame.name,
                executor.submit(
                    compute_unit,
                    spec,
                    [(frame.detached(), entry.radiance)],
                    [] if entry.step is None else [entry.step],
                    label=frame.name,
                ),
            )
            self._fetch(unit, executor)
            return self._commit_frame(unit.frames[frame.name])
        self.folder.copy_lights(previous, frame.name, self.settings.methods, self._chained)
        self.folder.write_renders(frame.name, self._history.renders_npz(previous, self.folder))
        self._history.reused(frame.name, previous)
        rows = [dict(row) for row in self._rows_of(previous)]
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
        self.folder.log_error(frame, exc)

    def _write_input_record(self, frame: str) -> None:
        self.folder.write_input_record(frame, self._fingerprints.records[frame])

    def _write_rows(self, frame: str, rows: list[dict]) -> None:
        """Write ``frame``'s rows, then its manifest: the frame is complete."""
        self._frame_rows[frame] = self.folder.write_rows(frame, rows)
        self.folder.write_manifest(frame, self.folder.frame_files(frame, self.settings.methods, self._chained))

    def _rows_of(self, frame: str) -> list[dict] | None:
        """``frame``'s rows: known once written or read, else read from the folder (None: it has none)."""
        if frame not in self._frame_rows:
            rows = self.folder.read_rows(frame)
            if rows is None:
                return None
            self._frame_rows[frame] = rows
        return self._frame_rows[frame]

    def write_metrics(self, order: Sequence[str]) -> None:
        """Rebuild ``metrics.csv`` from the frames' rows, in frame then method order; complete
        frames of an earlier run that this one does not list follow, in natural name order.

        Each frame's rows are read once (frames of this run are known from writing them), so
        a sequence of thousands of frames does not reread all of them after every frame."""
        rows = []
        for frame in [*order, *self._kept]:
            rows.extend(self._rows_of(frame) or [])
        self.folder.write_metrics(rows)


def _cache_folder(cache_dir: str | Path | None) -> Path:
    """The ground-truth cache folder a run uses: ``cache_dir``, or the renderer's default."""
    from renderers.ground_truth import default_cache_dir

    return Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
