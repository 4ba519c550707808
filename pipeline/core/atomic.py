"""Atomic writes: a result file is either complete or absent, never half-written.

Each file is fsynced before its rename and its folder after it, so a power loss leaves the
old file or the new one, not an empty or truncated one under the final name."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from .errors import EnvstrataError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: mkstemp makes files private (0600); results are ordinary files, so honour the umask.
_FILE_MODE = 0o666 & ~_umask()


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` through a temp file in the same folder and a rename."""
    write_bytes_atomic(path, text.encode("utf-8"))


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    path = Path(path)
    if not path.parent.is_dir():
        raise EnvstrataError(f"{path}: output folder {path.parent} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise EnvstrataError(f"{path}: cannot write in {path.parent} ({exc.strerror})") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
        _fsync_folder(path.parent)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError):  # a full disk, a file too large, a folder in the way: one line
            raise _write_error(path, exc) from None
        raise


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike):
    """Yield a temp path beside ``path`` (same suffix) for a library to write; rename on success."""
    path = Path(path)
    if not path.parent.is_dir():
        raise EnvstrataError(f"{path}: output folder {path.parent} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    except OSError as exc:
        raise EnvstrataError(f"{path}: cannot write in {path.parent} ({exc.strerror})") from None
    os.close(fd)
    try:
        yield tmp
        _fsync_file(tmp)
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
        _fsync_folder(path.parent)
    except OSError as exc:
        raise _write_error(path, exc) from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _write_error(path: Path, exc: OSError) -> EnvstrataError:
    """A failed write as one line; the file under ``path`` is left as it was."""
    why = "it is a folder" if path.is_dir() else (exc.strerror or str(exc))
    return EnvstrataError(f"{path}: cannot write it ({why}); nothing was changed there")


def _fsync_file(path: str | os.PathLike) -> None:
    """Flush a file a library wrote (and closed) to the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_folder(folder: Path) -> None:
    """Make a rename in ``folder`` durable; a system that cannot sync folders is left as it is."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # e.g. a file system without folder sync
        pass
    finally:
        os.close(fd)


def check_writable_folder(path: str | os.PathLike, what: str) -> None:
    """Refuse, in one line naming ``what``, a folder that could not be written: a file in its place or
    in place of a folder above it, or a nearest existing folder that is read-only. Creates nothing, so
    a command refused here leaves nothing behind."""
    path = Path(path).expanduser()
    probe = path
    while not probe.exists():
        if probe.is_symlink():  # a dangling link: the folder it names cannot be made
            raise EnvstrataError(f"{what} {path}: {probe} is a link to nothing")
        if probe.parent == probe:
            return
        probe = probe.parent
    if not probe.is_dir():
        where = "" if probe == path else f" ({probe} above it)"
        raise EnvstrataError(f"{what} {path}: is a file, not a folder{where}; give a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        where = "" if probe == path else f" (in {probe})"
        raise EnvstrataError(f"{what} {path}: cannot write there{where}: read-only; give a writable folder")
