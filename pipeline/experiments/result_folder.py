"""The result folder of a run: every path in it, and reading and writing its rows.

Layout of a result folder ``DIR``::

    DIR/.envstrata.lock               held by the run writing the folder (its pid and host
                                      inside): a second run on it is refused
    DIR/run.json                      the settings, and under ``inputs`` the scene's content and
                                      camera (a rerun must use the same ones)
    DIR/metrics.csv                   frame,method,n,ssim,ssim_paper,rmse,rel_rmse,jod,sample_s,render_s
    DIR/frames/<frame>.csv            the rows of one frame
    DIR/frames/<frame>.manifest.json  size and sha256 of every file of the frame, written
                                      last: the frame is complete when they all match
    DIR/frames/<frame>.npz            its renders (methods + GT) and mask, for plots/report
    DIR/frames/<frame>.input.json     the fingerprint of its input (content hash of the map as
                                      sampled, sweep overrides): a resume refuses another input
    DIR/lights/<method>/<frame>.json  the lights of each method
    DIR/lights/<method>/<frame>.npz   temporal methods in a time sequence: the lights with
                                      their strata, the state the next frame is sampled from
    DIR/images/<method>/<frame>.exr   renders, with --save-images (and .png)
    DIR/images/gt/<frame>.exr         the ground truth they are scored against, with --save-images (and .png)
    DIR/errors.log                    frames that could not be processed, one line each
    DIR/timing.json                   seconds per unit and per worker of the last run
    DIR/gt_adequacy.json              the ground truth's estimated error (gt_adequacy)
    DIR/report.html                   the report (pipeline.experiments.report)

The runner writes it, the reports read it; nothing else spells these paths.
"""

from __future__ import annotations

import contextlib
import csv
import io as stdio
import json
import os
import socket
import time
import zipfile
import zlib
from pathlib import Path
from typing import Sequence

import numpy as np
from filelock import FileLock, Timeout

from pipeline.core.atomic import write_bytes_atomic, write_text_atomic
from pipeline.core.errors import EnvstrataError, first_line
from pipeline.core.sequences import natural_key

from . import metric_table
from .fingerprint import changed_inputs, file_sha256


def standard_columns() -> tuple[str, ...]:
    """The fixed columns of ``metrics.csv``, in order: the frame, method and light count, then the
    metric table's standard entries; other metrics and sweep columns follow in first-seen order."""
    return ("frame", "method", "n", *metric_table.names(standard=True))


COLUMNS = standard_columns()


class ResultFolder:
    """The files of one result folder ``root`` (module docstring)."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self._lock: FileLock | None = None
        self._checked: dict[str, tuple] = {}  # frame → (methods, chained, damage) of its last check

    def __repr__(self) -> str:
        return f"ResultFolder({str(self.root)!r})"

    # ------------------------------------------------------------------ paths

    @property
    def lock_file(self) -> Path:
        return self.root / ".envstrata.lock"

    @property
    def run_json(self) -> Path:
        return self.root / "run.json"

    @property
    def metrics_csv(self) -> Path:
        return self.root / "metrics.csv"

    @property
    def frames_dir(self) -> Path:
        return self.root / "frames"

    @property
    def errors_log(self) -> Path:
        return self.root / "errors.log"

    @property
    def timing_json(self) -> Path:
        return self.root / "timing.json"

    @property
    def gt_adequacy_json(self) -> Path:
        return self.root / "gt_adequacy.json"

    @property
    def report_html(self) -> Path:
        return self.root / "report.html"

    def rows_csv(self, frame: str) -> Path:
        return self.frames_dir / f"{frame}.csv"

    def renders_npz(self, frame: str) -> Path:
        return self.frames_dir / f"{frame}.npz"

    def manifest_json(self, frame: str) -> Path:
        return self.frames_dir / f"{frame}.manifest.json"

    def input_json(self, frame: str) -> Path:
        return self.frames_dir / f"{frame}.input.json"

    def lights_json(self, method: str, frame: str) -> Path:
        return self.root / "lights" / method / f"{frame}.json"

    def state_npz(self, method: str, frame: str) -> Path:
        return self.root / "lights" / method / f"{frame}.npz"

    def image_exr(self, method: str, frame: str) -> Path:
        return self.root / "images" / method / f"{frame}.exr"

    def gt_image_exr(self, frame: str) -> Path:
        return self.root / "images" / "gt" / f"{frame}.exr"

    # ------------------------------------------------------------------ settings

    def check_settings(self, wanted: dict) -> None:
        """Refuse a folder that cannot hold a run of the settings ``wanted``; writes nothing."""
        if self.root.exists() and not self.root.is_dir():
            raise EnvstrataError(f"{self.root}: exists and is not a folder")
        if not self.root.parent.is_dir():
            raise EnvstrataError(f"{self.root}: parent folder {self.root.parent} does not exist")
        if self.run_json.exists():
            try:
                stored = json.loads(self.run_json.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError):
                stored = None
            if not isinstance(stored, dict):
                raise EnvstrataError(
                    f"{self.run_json}: not valid JSON settings; this is not a result folder of envstrata "
                    "(or it was damaged): use a new --out folder"
                ) from None
            if "inputs" in wanted and "inputs" not in stored:
                # Its scene cannot be checked, and its hsw, mcis and lightcuts were seeded by batch position.
                raise EnvstrataError(
                    f"{self.root}: a run of an older envstrata (no scene fingerprint in run.json); "
                    "it cannot be resumed safely: use a new --out folder"
                )
            if stored.get("inputs") != wanted.get("inputs"):
                raise EnvstrataError(
                    f"{self.root}: holds a run of another scene input "
                    f"({changed_inputs(stored.get('inputs') or {}, wanted.get('inputs') or {})} changed since); "
                    "use a new --out folder or the same scene"
                )
            if stored != wanted:
                changed = sorted(k for k in {*wanted, *stored} if stored.get(k) != wanted.get(k))
                raise EnvstrataError(
                    f"{self.root}: holds a run with other settings ({', '.join(changed)}); use a new --out folder"
                )

    def create(self, settings: dict) -> None:
        """Make the folder and record ``settings`` in ``run.json`` (kept when it exists)."""
        try:
            self.frames_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise EnvstrataError(f"{self.root}: cannot create the output folder ({exc.strerror})") from None
        if not self.run_json.exists():
            write_text_atomic(self.run_json, json.dumps(settings, indent=1))

    def read_settings(self) -> dict:
        """``run.json`` as a dict; empty when there is none."""
        if not self.run_json.is_file():
            return {}
        try:
            data = json.loads(self.run_json.read_text())
        except json.JSONDecodeError:
            raise EnvstrataError(f"{self.run_json}: not valid JSON") from None
        return data if isinstance(data, dict) else {}

    # ------------------------------------------------------------------ lock

    @contextlib.contextmanager
    def lock(self):
        """Hold the folder for this process (re-entrant), creating it; a folder another live
        process holds is refused at once, naming the holder. The lock is an OS file lock, so
        a holder that died released it: its stale lock file is taken over."""
        try:
            self.root.mkdir(exist_ok=True)
        except OSError as exc:
            raise EnvstrataError(f"{self.root}: cannot create the output folder ({exc.strerror})") from None
        if self._lock is None:
            self._lock = FileLock(self.lock_file)
        try:
            self._lock.acquire(timeout=0)
            if self._lock.lock_counter == 1:
                _write_holder(self.lock_file)
        except Timeout:
            raise EnvstrataError(
                f"{self.root}: in use by another run ({_read_holder(self.lock_file)}); "
                "wait for it to end or use another --out folder"
            ) from None
        except OSError as exc:
            raise EnvstrataError(f"{self.lock_file}: cannot lock the output folder ({exc.strerror})") from None
        try:
            yield self
        finally:
            self._lock.release()

    def remove_stale_temps(self) -> list[Path]:
        """Delete the temp files of atomic writes that a killed run left (``.NAME.*.tmp`` in the folder,
        ``frames/`` and ``lights/*/``; ``.NAME.*.exr|png`` in ``images/*/``), so that a resumed folder
        holds what an unbroken run leaves. Only under :meth:`lock`: no live writer owns them then."""
        patterns = [(self.root, ".*.tmp"), (self.frames_dir, ".*.tmp"), (self.root / "lights", "*/.*.tmp")]
        patterns += [(self.root / "images", f"*/.*{suffix}") for suffix in (".exr", ".png")]
        removed = [p for folder, pattern in patterns if folder.is_dir() for p in folder.glob(pattern) if p.is_file()]
        for path in removed:
            path.unlink(missing_ok=True)
        return removed

    # ------------------------------------------------------------------ frames

    def frame_files(self, frame: str, methods: Sequence[str], chained: Sequence[str] = ()) -> list[Path]:
        """The files a complete frame has: rows, renders, input record, lights of ``methods``,
        state of the ``chained`` methods."""
        return [
            self.rows_csv(frame),
            self.renders_npz(frame),
            self.input_json(frame),
            *(self.lights_json(m, frame) for m in methods),
            *(self.state_npz(m, frame) for m in chained),
        ]

    def write_manifest(self, frame: str, files: Sequence[Path]) -> None:
        """Record the size and sha256 of ``files`` as they are on disk now: the frame's
        completion marker, so written after all of them."""
        entries = {
            p.relative_to(self.root).as_posix(): {"bytes": p.stat().st_size, "sha256": file_sha256(p)} for p in files
        }
        write_text_atomic(self.manifest_json(frame), json.dumps(entries, indent=1))
        self._checked.pop(frame, None)

    def damage(self, frame: str, methods: Sequence[str], chained: Sequence[str] = ()) -> str | None:
        """None when ``frame`` is complete: its manifest lists every file it needs and each
        matches its size and sha256. Else what is wrong, in words ("" when nothing of the
        frame was written)."""
        key = (tuple(methods), tuple(chained))
        if self._checked.get(frame, (None,))[:2] != key:
            self._checked[frame] = (*key, self._damage(frame, methods, chained))
        return self._checked[frame][2]

    def _damage(self, frame: str, methods: Sequence[str], chained: Sequence[str]) -> str | None:
        manifest = self.manifest_json(frame)
        if not manifest.is_file():
            return f"{self.rows_csv(frame).name} without a manifest" if self.rows_csv(frame).is_file() else ""
        entries = self._manifest_entries(frame)
        if entries is None:
            return f"{manifest.name} is damaged"
        for path in self.frame_files(frame, methods, chained):
            if path.relative_to(self.root).as_posix() not in entries:
                return f"{path.relative_to(self.root)} is not in its manifest"
        for name, entry in entries.items():
            if (damage := self._entry_damage(name, entry)) is not None:
                return damage
        return None

    def _manifest_entries(self, frame: str) -> dict | None:
        """The entries of ``frame``'s manifest; None when it has none or it is damaged."""
        try:
            entries = json.loads(self.manifest_json(frame).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        return entries if isinstance(entries, dict) else None

    def _entry_damage(self, name: str, entry) -> str | None:
        """None when the file ``name`` (relative to the folder) matches its manifest ``entry``, else how not."""
        path = self.root / name
        try:
            size = path.stat().st_size
        except OSError:
            return f"{name} is missing"
        if not isinstance(entry, dict) or size != entry.get("bytes"):
            return f"{name} has {size} bytes, its manifest {entry.get('bytes') if isinstance(entry, dict) else '?'}"
        if file_sha256(path) != entry.get("sha256"):
            return f"{name} differs from its manifest (sha256)"
        return None

    def file_damage(self, frame: str, path: Path) -> str | None:
        """How the file ``path`` of ``frame`` differs from the frame's manifest: None when it matches,
        "" when no (readable) manifest lists it, so that it cannot be checked this way."""
        entries = self._manifest_entries(frame)
        name = path.relative_to(self.root).as_posix()
        if entries is None or name not in entries:
            return ""
        return self._entry_damage(name, entries[name])

    def is_complete(self, frame: str, methods: Sequence[str], chained: Sequence[str] = ()) -> bool:
        """True when every file of ``frame`` (:meth:`frame_files`) matches its manifest."""
        return self.damage(frame, methods, chained) is None

    def frames_with_rows(self) -> list[str]:
        """Names of the frames that have a rows file, in natural order."""
        return sorted((p.name[: -len(".csv")] for p in self.frames_dir.glob("*.csv")), key=natural_key)

    def write_rows(self, frame: str, rows: list[dict]) -> list[dict]:
        """Write ``frame``'s rows (its completion marker); returns them as reading them back gives them."""
        fieldnames = _fieldnames(rows)
        write_text_atomic(self.rows_csv(frame), _csv_text(rows, fieldnames))
        return [{key: "" if row.get(key) is None else str(row[key]) for key in fieldnames} for row in rows]

    def read_rows(self, frame: str) -> list[dict] | None:
        """``frame``'s rows, or None when it has none."""
        path = self.rows_csv(frame)
        if not path.is_file():
            return None
        with open(path, newline="", encoding="utf-8") as fh:
            return list(csv.DictReader(fh))

    def write_input_record(self, frame: str, record: dict) -> None:
        write_text_atomic(self.input_json(frame), json.dumps(record, indent=1))

    def read_input_record(self, frame: str) -> dict:
        try:
            return json.loads(self.input_json(frame).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise EnvstrataError(f"{self.input_json(frame)}: damaged input record; use a new --out folder") from None

    def write_renders(self, frame: str, npz: bytes) -> None:
        write_bytes_atomic(self.renders_npz(frame), npz)

    def read_renders(self, frame: str):
        """``frame``'s renders as (methods, renders (M, H, W, 3), gt (H, W, 3), mask (H, W)), numpy
        arrays; None when it has none."""
        path = self.renders_npz(frame)
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                return list(data["methods"]), data["renders"], data["gt"], data["mask"]
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
            raise EnvstrataError(
                f"{path}: damaged renders ({type(exc).__name__}: {first_line(exc)}); rerun the command that "
                "wrote the folder to recompute the frame"
            ) from None

    def copy_lights(self, source: str, frame: str, methods: Sequence[str], chained: Sequence[str]) -> None:
        """Give ``frame`` the lights (and chained state) files of frame ``source``."""
        for method in methods:
            write_text_atomic(self.lights_json(method, frame), self.lights_json(method, source).read_text())
            if method in chained:
                write_bytes_atomic(self.state_npz(method, frame), self.state_npz(method, source).read_bytes())

    def log_error(self, frame: str, exc: Exception) -> None:
        with open(self.errors_log, "a", encoding="utf-8") as fh:
            fh.write(f"{frame}: {exc}\n")

    def errors(self) -> str:
        """The text of ``errors.log`` ("" when there is none)."""
        return self.errors_log.read_text() if self.errors_log.is_file() else ""

    # ------------------------------------------------------------------ metrics.csv

    def write_metrics(self, rows: list[dict]) -> None:
        write_text_atomic(self.metrics_csv, _csv_text(rows, _fieldnames(rows)))

    def read_metrics(self) -> list[dict]:
        """The rows of ``metrics.csv``; a file that is not whole (not UTF-8, cut inside a row, a row of
        another field count than its header) is one EnvstrataError naming the problem."""
        if not self.metrics_csv.is_file():
            raise EnvstrataError(
                f"{self.metrics_csv}: no metrics.csv here; run `envstrata sequence` (or a sweep) first"
            )
        rebuild = "rerun the command that wrote it to rebuild it from frames/"
        try:
            text = self.metrics_csv.read_bytes().decode("utf-8")
        except UnicodeDecodeError:
            raise EnvstrataError(f"{self.metrics_csv}: not UTF-8 text (damaged); {rebuild}") from None
        if not text.endswith("\n"):  # the writer ends every row, the header included, with a newline
            what = "empty" if not text else "cut short inside a row"
            raise EnvstrataError(f"{self.metrics_csv}: {what} (damaged); {rebuild}")
        try:
            table = list(csv.reader(stdio.StringIO(text, newline="")))
        except csv.Error as exc:
            raise EnvstrataError(f"{self.metrics_csv}: not CSV ({exc}); {rebuild}") from None
        header = table[0]
        if "frame" not in header or "method" not in header:
            raise EnvstrataError(f"{self.metrics_csv}: no header of frame and method columns (damaged); {rebuild}")
        for line, row in enumerate(table[1:], start=2):
            if len(row) != len(header):
                raise EnvstrataError(
                    f"{self.metrics_csv}: line {line} has {len(row)} field(s), its header {len(header)} (damaged); "
                    f"{rebuild}"
                )
        return [dict(zip(header, row)) for row in table[1:]]


def _write_holder(path: Path) -> None:
    """Record who holds the lock in the locked file itself (what a refused run names)."""
    text = f"pid {os.getpid()} on {socket.gethostname()} since {time.strftime('%Y-%m-%d %H:%M:%S')}"
    fd = os.open(path, os.O_WRONLY)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, text.encode())
    finally:
        os.close(fd)


def _read_holder(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8", errors="replace").strip() or "holder unknown"
    except OSError:
        return "holder unknown"


def ensure_parent(path: Path) -> Path:
    """``path``, its folder created."""
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def _fieldnames(rows: list[dict]) -> list[str]:
    """The standard columns first, then any other columns in first-seen order."""
    columns = standard_columns()
    extra = [k for k in dict.fromkeys(k for row in rows for k in row) if k not in columns]
    return [*columns, *extra]


def _csv_text(rows: list[dict], fieldnames: list[str]) -> str:
    buffer = stdio.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=fieldnames, lineterminator="\n", restval="")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()
