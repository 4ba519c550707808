"""Where the work units of a run (``sequence``, ``sweep``, ``bench``, ``paper``) run: here, or on Dask.

A *unit* is a pure function call (:mod:`pipeline.experiments.units`: frames in; rows, lights
and renders out, as objects; it writes nothing but the shared ground-truth cache). The
client — :class:`pipeline.experiments.runner.Runner` — submits units, then commits their
results itself, atomically and, where flicker needs it, in frame order. An
:class:`Executor` only decides where a unit runs:

- :class:`InProcess` (the default): calls it at once, in this process, on one device —
  no extra services, and dask is never imported;
- :class:`DaskExecutor`: a ``distributed.Client`` on a local cluster it starts and
  stops (``--scheduler local --workers K``) or on a running scheduler
  (``--scheduler tcp://host:8786``). A unit is a Dask task that carries its input frames,
  so when a worker dies Dask reruns its units elsewhere; nothing here retries by hand.

Handles are opaque: ``submit`` returns one, ``result`` turns it into the unit's value,
and a handle may be passed as an argument of a later ``submit`` (Dask resolves futures;
in-process the value is substituted) — that is how temporal sampling is chained.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import sys
import uuid
import warnings
from dataclasses import dataclass
from typing import Any, Callable, Protocol, runtime_checkable

from pipeline.core.errors import EnvstrataError, first_line

log = logging.getLogger("envstrata")

IN_PROCESS = "in-process"
#: Seconds to reach a scheduler, and to wait for its first worker (a module constant so tests can shorten it).
CONNECT_TIMEOUT_S = 20.0
WORKER_WAIT_S = 60.0
#: A scheduler address as ``dask scheduler`` prints it: tcp://host:port or tls://host:port.
_ADDRESS = re.compile(r"(tcp|tls)://(\[[0-9a-fA-F:.]+\]|[A-Za-z0-9_.-]+):\d{1,5}")


def current_worker() -> str:
    """The Dask worker running this code (its address), or ``in-process``."""
    if "distributed" not in sys.modules:  # never import dask just to ask
        return IN_PROCESS
    from distributed import get_worker

    try:
        return get_worker().address
    except ValueError:  # not inside a worker
        return IN_PROCESS


def prepare_worker() -> str:
    """Call at the start of a unit: on a Dask worker, one torch thread (the workers are the
    parallelism, as Dask's nanny sets OMP_NUM_THREADS=1). Returns :func:`current_worker`."""
    worker = current_worker()
    if worker != IN_PROCESS:
        import torch

        from pipeline.core.quiet import quiet_libraries

        if torch.get_num_threads() != 1:
            torch.set_num_threads(1)
        quiet_libraries()  # a worker's stderr is the user's terminal too (local cluster)
    return worker


def make_executor(scheduler: str | None = None, workers: int | None = None) -> Executor:
    """The executor for ``--scheduler`` / ``--workers``, checked, not yet started.

    ``scheduler``: None (in this process), ``local`` (a local Dask cluster of
    ``workers`` processes, default one per CPU core), or a scheduler address.
    """
    if workers is not None and workers < 1:
        raise EnvstrataError(f"--workers must be at least 1, got {workers}")
    if scheduler is None:
        if workers is not None:
            raise EnvstrataError("--workers needs --scheduler local (it sizes the local Dask cluster)")
        return InProcess()
    if scheduler == "local":
        return DaskExecutor("local", workers or os.cpu_count() or 1)
    if workers is not None:
        raise EnvstrataError(
            f"--workers sizes a local cluster only; the workers of {scheduler} are the ones "
            "started there with `dask worker`"
        )
    if not _ADDRESS.fullmatch(scheduler) or not 1 <= int(scheduler.rsplit(":", 1)[1]) <= 65535:
        raise EnvstrataError(
            f"--scheduler {scheduler!r}: use 'local' or a Dask scheduler address such as "
            "tcp://host:8786 (port 1 to 65535)"
        )
    return DaskExecutor(scheduler)


#: What ``submit`` returns: opaque to the caller (an in-process value, a Dask future).
Handle = Any


@runtime_checkable
class Executor(Protocol):
    """Where units run. A context manager: entering starts it (a cluster, a connection), leaving stops it."""

    @property
    def name(self) -> str:
        """The executor in a few words, recorded in ``timing.json``."""

    #: True when units run in other processes (they may be on other machines).
    distributed: bool

    def __enter__(self) -> "Executor": ...

    def __exit__(self, *exc) -> bool: ...

    def capacity(self) -> int:
        """How many chunks of frames the client keeps in flight."""

    def submit(self, fn: Callable, *args, label: str = "") -> Handle:
        """Run ``fn(*args)`` as a unit (handles among ``args`` stand for their values)."""

    def done(self, handle: Handle) -> bool:
        """True when ``handle``'s unit has finished."""

    def wait_any(self, handles: list[Handle]) -> None:
        """Return once one of ``handles`` has finished."""

    def result(self, handle: Handle, label: str = ""):
        """The value of ``handle``'s unit (its exception raised here); ``label`` names it in errors."""

    def run_everywhere(self, fn: Callable, *args) -> None:
        """Call ``fn(*args)`` in every process that runs units."""

    def describe(self) -> str:
        """Where the units ran, for the timing summary."""


@dataclass
class _Done:
    """An in-process handle: the value, already computed."""

    value: object


def _unwrap(arg):
    if isinstance(arg, _Done):
        return arg.value
    if isinstance(arg, list):
        return [_unwrap(a) for a in arg]
    return arg


class InProcess:
    """Runs each unit at once, here: today's behaviour, batched torch on one device."""

    name = IN_PROCESS
    distributed = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def capacity(self) -> int:
        return 1  # compute one unit, commit it, then load the next: nothing is held back

    def submit(self, fn, *args, label: str = ""):
        return _Done(fn(*(_unwrap(a) for a in args)))

    def done(self, handle) -> bool:
        return True

    def wait_any(self, handles) -> None:
        pass

    def result(self, handle, label: str = ""):
        return handle.value

    def run_everywhere(self, fn, *args) -> None:
        """Call ``fn(*args)`` in every process that runs units: here."""
        fn(*args)

    def describe(self) -> str:
        return IN_PROCESS


class DaskExecutor:
    """Units as Dask tasks on a local cluster (``"local"``) or a running scheduler."""

    distributed = True

    def __init__(self, scheduler: str, workers: int | None = None):
        self.scheduler = scheduler
        self.workers = workers
        self.client = None
        self._cluster = None
        self._saved_logging = None
        self._saved_environ = None

    @property
    def name(self) -> str:
        return f"dask {self.scheduler}" if self.workers is None else f"dask local, {self.workers} worker(s)"

    def __enter__(self):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise EnvstrataError("--scheduler needs dask.distributed: pip install 'dask[distributed]'") from None
        self._quiet_dask()
        # A local cluster's nannies run in this process and set their workers' environment
        # (OMP_NUM_THREADS=1, ...) in os.environ before spawning: put ours back at the end.
        self._saved_environ = dict(os.environ)
        try:
            if self.scheduler == "local":
                # Loopback only, no dashboard (its bare HTTP routes on a free port, not 8787): a
                # private cluster for this command, stopped by it.
                self._cluster = LocalCluster(
                    n_workers=self.workers,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
                    scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                )
                self.client = Client(self._cluster)
            else:
                _probe_scheduler(self.scheduler, CONNECT_TIMEOUT_S)
                self.client = Client(self.scheduler, timeout=CONNECT_TIMEOUT_S)
        except TimeoutError:
            self.__exit__(None, None, None)
            raise EnvstrataError(
                f"--scheduler {self.scheduler}: cannot reach a Dask scheduler (no answer within "
                f"{CONNECT_TIMEOUT_S:g} s: is it a Dask scheduler?)"
            ) from None
        except (OSError, ValueError, RuntimeError) as exc:
            self.__exit__(None, None, None)
            where = (
                "cannot start a local Dask cluster" if self.scheduler == "local" else "cannot reach a Dask scheduler"
            )
            raise EnvstrataError(f"--scheduler {self.scheduler}: {where} ({first_line(exc)})") from None
        try:
            self.client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except (TimeoutError, OSError):
            self.__exit__(None, None, None)
            raise EnvstrataError(
                f"--scheduler {self.scheduler}: no worker joined within {WORKER_WAIT_S:g} s; "
                f"start some with `dask worker {self.scheduler} --nthreads 1`"
            ) from None
        return self

    def __exit__(self, *exc):
        for thing in (self.client, self._cluster):
            if thing is not None:
                try:
                    thing.close()
                except Exception:  # a cluster that is already gone: nothing left to stop
                    pass
        self.client = self._cluster = None
        if self._saved_environ is not None:
            os.environ.clear()
            os.environ.update(self._saved_environ)
            self._saved_environ = None
        if self._saved_logging is not None:
            dask_log = logging.getLogger("distributed")
            dask_log.setLevel(self._saved_logging[0])
            dask_log.propagate, dask_log.handlers = self._saved_logging[1:]
            self._saved_logging = None
        return False

    def _quiet_dask(self) -> None:
        """Unless -v: Dask's warnings (a worker restarted, ...) as one line each, its chatter
        (cluster start, connections) and its tracebacks left out. Restored on exit."""
        if log.isEnabledFor(logging.DEBUG):
            return
        dask_log = logging.getLogger("distributed")
        self._saved_logging = (dask_log.level, dask_log.propagate, list(dask_log.handlers))
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(_OneLine())
        handler.addFilter(_shutdown_noise)
        dask_log.handlers, dask_log.propagate = [handler], False
        dask_log.setLevel(logging.WARNING)

    def capacity(self) -> int:
        # Two units per worker thread: each finishes with the next one already queued there.
        with self._talking():
            threads = sum(self.client.nthreads().values())
        return 2 * max(threads, 1)

    def run_everywhere(self, fn, *args) -> None:
        """Call ``fn(*args)`` on every worker connected now (e.g. an untimed warm-up)."""
        with self._talking():
            self.client.run(fn, *args)

    def submit(self, fn, *args, label: str = ""):
        key = f"{fn.__name__}-{label}-{uuid.uuid4().hex[:8]}"
        with self._talking(), warnings.catch_warnings():
            # Frames travel inside their task on purpose: scattered data would die with its worker,
            # an embedded argument lets Dask rerun the task elsewhere.
            warnings.filterwarnings("ignore", message="Sending large graph")
            return self.client.submit(fn, *args, key=key, pure=False)

    def done(self, handle) -> bool:
        return handle.done()

    def wait_any(self, handles) -> None:
        from distributed import wait

        with self._talking():
            wait(list(handles), return_when="FIRST_COMPLETED")

    def result(self, handle, label: str = ""):
        from distributed import KilledWorker

        try:
            with self._talking():
                return handle.result()
        except KilledWorker as exc:
            raise EnvstrataError(
                f"unit {label}: its workers died every time they ran it ({first_line(exc)}); "
                "fix the cause and rerun to resume"
            ) from None
        except EnvstrataError:
            if handle.status == "error":  # the unit itself raised: a bug, reported as in-process would be
                return handle.result()
            raise

    @contextlib.contextmanager
    def _talking(self):
        """Scheduler calls: a lost scheduler is one line, and the rerun resumes."""
        from concurrent.futures import CancelledError

        from distributed.comm.core import CommClosedError

        try:
            yield
        except (CommClosedError, CancelledError, OSError, TimeoutError) as exc:
            raise EnvstrataError(
                f"lost the Dask scheduler {self.scheduler} ({first_line(exc)}); rerun the command to resume"
            ) from None

    def describe(self) -> str:
        if self.scheduler == "local" and self.client is not None:
            return f"dask local cluster {self.client.scheduler.address}, {self.workers} worker(s)"
        return f"dask {self.scheduler}"


def _probe_scheduler(address: str, seconds: float) -> None:
    """Ask the scheduler at ``address`` who it is, connecting and waiting for the answer within
    one deadline of ``seconds`` in all: a server that accepts the connection but never answers
    would otherwise hang ``Client`` forever. Raises TimeoutError or OSError."""
    import asyncio
    from concurrent.futures import ThreadPoolExecutor

    from distributed.comm import connect

    async def identity():
        comm = await connect(address, timeout=seconds)
        try:
            await comm.write({"op": "identity"})
            return await comm.read()
        finally:
            comm.abort()

    async def bounded():
        return await asyncio.wait_for(identity(), seconds)

    # A loop of its own, in a thread of its own: the caller may already run one (a notebook).
    with ThreadPoolExecutor(1) as pool:
        answer = pool.submit(asyncio.run, bounded()).result()
    if not isinstance(answer, dict) or answer.get("type") != "Scheduler":
        raise OSError(f"{address} answered, but not as a Dask scheduler")


#: What a local cluster says while it stops as asked: the nanny kills workers slow to exit.
_SHUTDOWN_NOISE = ("Worker process still alive after",)


def _shutdown_noise(record: logging.LogRecord) -> bool:
    return not record.getMessage().startswith(_SHUTDOWN_NOISE)


class _OneLine(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        text = first_line(record.getMessage())
        exc = record.exc_info[1] if record.exc_info else None
        if exc is not None:
            detail, kind = first_line(exc), type(exc).__name__
            text = f"{text} {detail if detail == kind else f'{kind}: {detail}'}".strip()
        return f"envstrata: dask: {text}"
