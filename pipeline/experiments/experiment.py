"""One experiment from its settings to its exit status: the resumable run, then the ground truth's
adequacy, the report, and what failed — what every command that runs experiments (``sequence``,
``sweep``, ``bench``, each experiment of ``paper``) does, written once.

    job = Experiment("", settings, frames, title="...").open(out, device=device, cache_dir=cache_dir)
    with executor:
        outcome = job.run(executor, progress=True)   # run.json checked at open(): nothing written before
    outcome.check()                                  # EnvstrataError (exit 2) when a unit failed
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import torch

from pipeline.core.errors import EnvstrataError

from . import gt_adequacy
from .executor import Executor
from .report import write_report
from .runner import Runner
from .spec import Frame, RunSettings


@dataclass
class Experiment:
    """What one run computes and how its result folder is finished."""

    #: What messages call it ("" for a command's only run; the sub-folder's name in ``paper``).
    name: str
    settings: RunSettings
    frames: list[Frame]
    #: Frames sampled together in one unit.
    batch_size: int = 1
    #: ``report.html``'s title; None: no report of its own (``paper`` builds one for all).
    title: str | None = None
    #: What a frame is called in the failure message ("frame", "sweep unit", ...).
    unit: str = "unit"

    def open(
        self, out: str | Path, *, device: torch.device, cache_dir: str | Path | None, fail_fast: bool = False
    ) -> "Job":
        """The experiment bound to its result folder ``out``: the settings are checked against a
        ``run.json`` there, and nothing is written yet."""
        return Job(self, Runner(out, self.settings, device=device, cache_dir=cache_dir, fail_fast=fail_fast), cache_dir)


@dataclass
class Outcome:
    """What a finished run left: its files and the units that could not be processed."""

    experiment: Experiment
    metrics: Path
    report: Path | None
    errors_log: Path
    failed: list[str] = field(default_factory=list)

    def check(self) -> None:
        """Raise the one-line error of a run in which some units failed (the others are kept)."""
        if self.failed:
            e = self.experiment
            raise EnvstrataError(
                f"{e.name + ': ' if e.name else ''}{len(self.failed)} of {len(e.frames)} {e.unit}(s) could not be "
                f"processed (first: {self.failed[0]}); see {self.errors_log} — the others are in {self.metrics}"
            )


@dataclass
class Job:
    """An :class:`Experiment` and the :class:`Runner` of its result folder (:meth:`Experiment.open`)."""

    experiment: Experiment
    runner: Runner
    cache_dir: str | Path | None

    def run(self, executor: Executor, progress: bool = True) -> Outcome:
        """Every unfinished unit on ``executor``, then ``gt_adequacy.json`` and the report."""
        e, runner = self.experiment, self.runner
        runner.check_frames(e.frames, e.batch_size)  # refused before the lock creates the folder
        with runner.folder.lock():  # all three: a second run on the folder is refused until the report is written
            metrics = runner.run(e.frames, batch_size=e.batch_size, progress=progress, executor=executor)
            gt_adequacy.record(runner.out, e.settings, e.frames, runner.device, self.cache_dir, progress=progress)
            report = write_report(runner.out, title=e.title, progress=progress) if e.title is not None else None
        return Outcome(e, metrics, report, runner.folder.errors_log, list(runner.failed))
