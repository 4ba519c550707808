"""Seconds per unit and per worker of a run on a result folder, kept in its ``timing.json``."""

from __future__ import annotations

import json
import logging
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.core.atomic import write_text_atomic
from pipeline.core.errors import first_line

log = logging.getLogger("envstrata")


@dataclass
class Timings:
    """Seconds per unit and per worker of one run: printed at the end and kept as JSON."""

    units: list[tuple[str, str, float]] = field(default_factory=list)  # (label, worker, seconds)
    started: float = field(default_factory=time.perf_counter)

    def add(self, label: str, worker: str, seconds: float) -> None:
        self.units.append((label, worker, float(seconds)))

    def as_dict(self, executor: str) -> dict:
        wall = time.perf_counter() - self.started
        per_worker: dict[str, list[float]] = {}
        for _, worker, seconds in self.units:
            per_worker.setdefault(worker, []).append(seconds)
        times = [s for _, _, s in self.units]
        return {
            "executor": executor,
            "wall_s": round(wall, 3),
            "units": len(times),
            "unit_s": {
                "mean": _round(statistics.fmean(times)) if times else None,
                "median": _round(statistics.median(times)) if times else None,
                "max": _round(max(times)) if times else None,
            },
            "workers": {w: {"units": len(s), "busy_s": _round(sum(s))} for w, s in sorted(per_worker.items())},
            "per_unit": [{"unit": u, "worker": w, "seconds": _round(s)} for u, w, s in self.units],
        }

    def summary(self, executor: str) -> list[str]:
        d = self.as_dict(executor)
        if not d["units"]:
            return [f"{executor}: no unit computed (everything was already complete) in {d['wall_s']:.1f} s"]
        lines = [
            f"{executor}: {d['units']} unit(s) in {d['wall_s']:.1f} s wall; per unit mean "
            f"{d['unit_s']['mean']:.2f} s, median {d['unit_s']['median']:.2f} s, max {d['unit_s']['max']:.2f} s"
        ]
        for worker, w in d["workers"].items():
            lines.append(f"  {worker}: {w['units']} unit(s), {w['busy_s']:.1f} s busy")
        return lines

    def write(self, path: Path, executor: str) -> None:
        """This run's record at the top of ``path``; the records of the earlier runs on the folder
        (a killed run, then its resumptions) under ``earlier``, oldest first, so none is lost."""
        record = self.as_dict(executor)
        record["earlier"] = _earlier_runs(path)
        write_text_atomic(path, json.dumps(record, indent=1))


def _earlier_runs(path: Path) -> list[dict]:
    """The run records ``path`` holds (its own and its ``earlier``); none if it is missing or unreadable."""
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return []
    except (OSError, ValueError) as exc:
        log.warning("%s: unreadable (%s); the earlier runs' timings are not kept", path, first_line(exc))
        return []
    if not isinstance(old, dict):
        return []
    earlier = old.pop("earlier", [])
    return [*(earlier if isinstance(earlier, list) else []), old]


def _round(x: float) -> float:
    return round(float(x), 4)
