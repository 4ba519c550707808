"""What ``envstrata report`` checks before it writes anything: every file of the result folder it
reads is whole, so a damaged folder is one line naming the file and the problem, and ``report.html``
is left as it was (it is replaced atomically, and only after these checks).

- ``metrics.csv``: UTF-8, ends with a newline, every row as many fields as its header
  (:meth:`ResultFolder.read_metrics`), and as many rows of each complete frame as
  ``frames/<frame>.csv`` holds (a file cut short at a line boundary loses rows silently otherwise);
- ``gt_adequacy.json``: JSON of the shape :func:`pipeline.experiments.gt_adequacy.record` writes;
- ``frames/<frame>.npz`` of every frame reported: matches its manifest (size and sha256), or, with
  no manifest to compare with, reads back whole.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from pipeline.core.errors import EnvstrataError

from . import gt_adequacy
from .result_folder import ResultFolder

_REBUILD = "rerun the command that wrote the folder to rebuild it"


def check_report_inputs(root: str | Path) -> None:
    """Raise one EnvstrataError naming the first damaged file of the result folder ``root`` that a
    report reads; return quietly when they are all whole."""
    folder = ResultFolder(root)
    if not folder.root.is_dir():
        raise EnvstrataError(f"{folder.root}: no such folder")
    rows = folder.read_metrics()
    counts = Counter(row["frame"] for row in rows)
    for frame in folder.frames_with_rows():
        if folder.file_damage(frame, folder.rows_csv(frame)) is not None:
            continue  # not complete (or damaged): its rows are not expected in metrics.csv
        try:
            stored = len(folder.read_rows(frame) or [])
        except (UnicodeDecodeError, ValueError):
            continue
        if counts.get(frame, 0) != stored:
            raise EnvstrataError(
                f"{folder.metrics_csv}: {counts.get(frame, 0)} row(s) of frame {frame}, but "
                f"{folder.rows_csv(frame).relative_to(folder.root)} holds {stored} (cut short, or left by a run that "
                f"was stopped); {_REBUILD}"
            )
    gt_adequacy.read(folder.root)
    for frame in counts:
        path = folder.renders_npz(frame)
        if not path.is_file():
            continue
        damage = folder.file_damage(frame, path)
        if damage == "":  # no manifest lists it: it must at least read back
            folder.read_renders(frame)
        elif damage is not None:
            raise EnvstrataError(f"{path}: damaged ({damage}); {_REBUILD}")
