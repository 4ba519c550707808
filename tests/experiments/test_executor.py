"""Executors: in-process (the default) and Dask give the same results; Dask survives a killed
worker; an interrupted distributed run resumes; bad --scheduler / --workers are one-line errors."""

import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from cli.main import main
from pipeline.core import hdr_io
from pipeline.core.lights import read_npz
from pipeline.experiments import executor as executor_module
from tests.conftest import REPO, repeating_flame

distributed = pytest.importorskip("distributed")
psutil = pytest.importorskip("psutil")  # a dependency of distributed

TIMING = ("sample_s", "render_s")
# About 0.4 s a unit here, so that a worker can be killed while units are in flight.
SWEEP = [
    "sweep",
    "rotation",
    "synthetic:sky:32",
    "-n",
    "6",
    "--scene",
    "ball",
    "--width",
    "48",
    "--height",
    "48",
    "--gt-resolution",
    "64x32",
    "--no-jod",
    "--no-progress",
    "--methods",
    "median_cut,mcis",
    "--angles",
    "6",
]
UNITS = 6


def _rows(folder):
    with open(folder / "metrics.csv", newline="") as fh:
        rows = [{k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(fh)]
    return sorted(rows, key=lambda r: (r["frame"], r["method"]))


def _python(code: str, timeout=300, **kwargs):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout, **kwargs
    )


@pytest.fixture(scope="module")
def cluster():
    """A real two-process Dask cluster on loopback, shared by the tcp:// tests."""
    from distributed import Client, LocalCluster

    saved = dict(os.environ)  # the nannies set OMP_NUM_THREADS=1 etc. in this process's environment
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
    ) as lc:
        with Client(lc) as client:
            client.wait_for_workers(2, timeout=120)
            yield lc, client
    os.environ.clear()
    os.environ.update(saved)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The sweep in-process, the default, in a fresh interpreter: results, and that dask stayed out."""
    out = tmp_path_factory.mktemp("reference")
    args = [*SWEEP, "--out", str(out / "run"), "--cache-dir", str(out / "gt")]
    proc = _python(
        f"import sys\nfrom cli.main import main\ncode = main({args!r})\n"
        "print('dask imported' if 'distributed' in sys.modules else 'no dask')\nsys.exit(code)"
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "no dask" in proc.stdout, "the in-process default imported dask"
    timing = json.loads((out / "run" / "timing.json").read_text())
    assert timing["executor"] == "in-process" and set(timing["workers"]) == {"in-process"}
    return _rows(out / "run")


def test_killed_worker_loses_no_result(tmp_path, cluster, reference):
    lc, client = cluster
    out = tmp_path / "run"
    killed = {}

    def kill_a_busy_worker():
        deadline = time.time() + 240
        while time.time() < deadline and not list((out / "frames").glob("*.csv")):
            time.sleep(0.02)
        # A worker with a unit in flight: SIGKILL its process, as a lost machine would.
        for _ in range(500):
            busy = [w for w, keys in client.processing().items() if keys]
            if busy:
                break
            time.sleep(0.01)
        nanny = next(n for n in lc.workers.values() if busy and n.worker_address == busy[0])
        killed.update(
            pid=nanny.process.pid,
            keys=list(client.processing()[busy[0]]),
            committed=len(list((out / "frames").glob("*.csv"))),
        )
        os.kill(nanny.process.pid, signal.SIGKILL)

    killer = threading.Thread(target=kill_a_busy_worker, daemon=True)
    killer.start()
    code = main([*SWEEP, "--out", str(out), "--cache-dir", str(tmp_path / "gt"), "--scheduler", lc.scheduler_address])
    killer.join(timeout=60)
    assert code == 0
    assert killed.get("keys"), "no worker was killed mid-run; the test proves nothing"
    assert killed["committed"] < UNITS
    assert not psutil.pid_exists(killed["pid"]) or psutil.Process(killed["pid"]).status() == psutil.STATUS_ZOMBIE
    assert _rows(out) == reference  # every unit, the killed worker's included, recomputed by Dask
    assert not [p for p in out.rglob("*") if p.name.startswith(".") and p.name != ".envstrata.lock"], "temp files left"
    assert len(list((tmp_path / "gt").glob("*.npz"))) == UNITS  # one shared ground truth per unit
    timing = json.loads((out / "timing.json").read_text())
    assert timing["units"] == UNITS and all(w.startswith("tcp://127.0.0.1:") for w in timing["workers"])
    client.wait_for_workers(2, timeout=120)  # the nanny restarts the killed worker


def test_interrupted_distributed_run_resumes(tmp_path, cluster, reference):
    lc, _ = cluster
    out = tmp_path / "run"
    args = [*SWEEP, "--out", str(out), "--cache-dir", str(tmp_path / "gt"), "--scheduler", lc.scheduler_address]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(
        [sys.executable, "-m", "cli", *args], cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.time() + 240
    while not list((out / "frames").glob("*.manifest.json")) and proc.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)  # the client dies: nothing commits its results any more
    proc.wait()
    done = len(list((out / "frames").glob("*.manifest.json")))  # a frame's completion marker
    assert 0 < done < UNITS, "the run finished before it could be killed; the test proves nothing"
    assert main(args) == 0
    assert _rows(out) == reference
    assert json.loads((out / "timing.json").read_text())["units"] <= UNITS - done  # finished units are not redone


def _temporal_sequence(out, *extra):
    return main(
        [
            "sequence",
            "synthetic:flame:16",
            "--frames",
            "4",
            "--scene",
            "ball",
            "-n",
            "6",
            "--width",
            "24",
            "--height",
            "24",
            "--gt-resolution",
            "16x8",
            "--no-jod",
            "--no-progress",
            "--batch",
            "2",
            "--methods",
            "tmms_temporal,median_cut",
            "--cache-dir",
            str(out.parent / "gt"),
            "--out",
            str(out),
            *extra,
        ]
    )


def _lights(folder, method):
    out = {}
    for path in sorted((folder / "lights" / method).glob("*.npz")):
        ls = read_npz(path)
        out[path.stem] = (ls.directions.numpy(), ls.power.numpy(), ls.labels.numpy())
    return out


def test_local_cluster_sequence_with_a_temporal_method_matches_in_process(tmp_path):
    assert _temporal_sequence(tmp_path / "here") == 0
    environ = dict(os.environ)
    assert _temporal_sequence(tmp_path / "dask", "--scheduler", "local", "--workers", "2") == 0
    assert dict(os.environ) == environ  # the local cluster's worker settings did not leak into this process
    assert _rows(tmp_path / "dask") == _rows(tmp_path / "here")
    here, there = _lights(tmp_path / "here", "tmms_temporal"), _lights(tmp_path / "dask", "tmms_temporal")
    assert list(here) == [f"flame_{k:04d}" for k in range(4)] and list(there) == list(here)
    for frame in here:  # bit for bit
        assert all(np.array_equal(a, b) for a, b in zip(here[frame], there[frame])), frame
    assert not list((tmp_path / "here" / "lights" / "median_cut").glob("*.npz"))  # state of temporal methods only


@pytest.fixture
def seen(monkeypatch):
    """Every tmms_temporal call of the test, as (batch frame names, previous)."""
    from dataclasses import replace

    from pipeline import samplers

    info = samplers.get("tmms_temporal")
    calls = []

    def spy(batch, n, seed=0, *, previous=None, **params):
        calls.append((list(batch.names), previous))
        return info.fn(batch, n, seed=seed, previous=previous, **params)

    monkeypatch.setitem(samplers.base._REGISTRY, "tmms_temporal", replace(info, fn=spy))
    return calls


def test_temporal_previous_is_the_frame_before_and_survives_a_resume(tmp_path, seen):
    from pipeline.core.synthetic import FLAME_FRAMES, flame_frame

    full, resumed = tmp_path / "full", tmp_path / "resumed"
    assert _temporal_sequence(full) == 0
    assert [names for names, _ in seen] == [["flame_0000", "flame_0001"], ["flame_0002", "flame_0003"]]
    assert seen[0][1] is None
    radiance, lights = seen[1][1]  # the frame before the second batch, and its tmms_temporal lights
    assert np.array_equal(radiance.cpu().numpy(), flame_frame(16, 1 / (FLAME_FRAMES - 1)).numpy())
    stored = read_npz(full / "lights" / "tmms_temporal" / "flame_0001.npz")
    assert np.array_equal(lights.directions.cpu().numpy(), stored.directions.numpy())
    assert np.array_equal(lights.labels.cpu().numpy(), stored.labels.numpy())

    # Stop after three frames, then resume: frames 2-3 are sampled after frame 1 as read back from disk.
    assert _temporal_sequence(resumed, "--frames", "3") == 0
    (resumed / "frames" / "flame_0002.csv").unlink()  # as if killed before frame 2's marker
    seen.clear()
    assert _temporal_sequence(resumed) == 0
    assert [names for names, _ in seen] == [["flame_0002", "flame_0003"]]
    radiance, lights = seen[0][1]  # frame 1, reloaded, and its stored lights
    assert np.array_equal(radiance.cpu().numpy(), flame_frame(16, 1 / (FLAME_FRAMES - 1)).numpy())
    assert np.array_equal(lights.labels.cpu().numpy(), stored.labels.numpy())
    assert _rows(resumed) == _rows(full)
    a, b = _lights(full, "tmms_temporal"), _lights(resumed, "tmms_temporal")
    assert list(a) == list(b)
    for frame in a:
        assert all(np.array_equal(x, y) for x, y in zip(a[frame], b[frame])), frame


def _one_error_line(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("envstrata: error:")]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--scheduler", "local", "--workers", "0"], "--workers must be at least 1, got 0"),
        (["--workers", "2"], "--workers needs --scheduler local"),
        (["--scheduler", "tcp://127.0.0.1:8786", "--workers", "2"], "--workers sizes a local cluster only"),
        (["--scheduler", "somewhere"], "use 'local' or a Dask scheduler address"),
        (["--scheduler", "tcp://127.0.0.1:99999"], "port 1 to 65535"),
        (["--scheduler", "tcp://127.0.0.1:0"], "port 1 to 65535"),
    ],
)
def test_bad_executor_flags_are_one_line_errors(tmp_path, capsys, flags, message):
    line = _one_error_line(capsys, [*SWEEP, "--out", str(tmp_path / "o"), *flags])
    assert message in line
    assert not (tmp_path / "o").exists()  # refused before any work


def test_unreachable_scheduler_is_a_one_line_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(executor_module, "CONNECT_TIMEOUT_S", 1.0)
    line = _one_error_line(
        capsys,
        [
            "bench",
            "synthetic:sky:16",
            "--n",
            "4",
            "--methods",
            "median_cut",
            "--gt-resolution",
            "16x8",
            "--no-jod",
            "--no-progress",
            "--out",
            str(tmp_path / "o"),
            "--scheduler",
            "tcp://127.0.0.1:1",
        ],
    )
    assert "tcp://127.0.0.1:1: cannot reach a Dask scheduler" in line


def test_a_scheduler_that_accepts_and_never_answers_is_refused_within_the_deadline(monkeypatch):
    """A server that takes the TCP connection and then says nothing: one deadline covers the
    connection and the handshake (issue 24, item 7)."""
    import socket

    monkeypatch.setattr(executor_module, "CONNECT_TIMEOUT_S", 1.0)
    server = socket.create_server(("127.0.0.1", 0))
    accepted = []
    threading.Thread(target=lambda: accepted.append(server.accept()), daemon=True).start()
    outcome = []

    def enter():
        try:
            executor_module.DaskExecutor(f"tcp://127.0.0.1:{server.getsockname()[1]}").__enter__()
        except Exception as exc:  # noqa: BLE001 - what it raised is the outcome
            outcome.append(exc)

    import distributed  # noqa: F401 - imported before the clock starts: on a loaded machine it takes seconds

    thread = threading.Thread(target=enter, daemon=True)
    start = time.monotonic()
    thread.start()
    thread.join(90)
    try:
        assert not thread.is_alive(), "still waiting for the silent server"
        # The 1 s deadline, not the module's 20 s: well under that, with room for a loaded machine.
        assert time.monotonic() - start < 15
        assert accepted, "the server never saw the connection"
        assert "cannot reach a Dask scheduler (no answer within 1 s" in str(outcome[0])
    finally:
        server.close()


def test_a_repeated_frame_hands_its_reused_lights_to_the_next(tmp_path, seen):
    frames = repeating_flame(tmp_path / "frames")  # frame 1 repeats frame 0 exactly
    out = tmp_path / "o"
    assert (
        main(
            [
                "sequence",
                str(frames),
                "--scene",
                "ball",
                "-n",
                "6",
                "--width",
                "24",
                "--height",
                "24",
                "--gt-resolution",
                "16x8",
                "--no-jod",
                "--no-progress",
                "--batch",
                "4",
                "--methods",
                "tmms_temporal,median_cut",
                "--cache-dir",
                str(tmp_path / "gt"),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert [(names, prev is None) for names, prev in seen] == [(["frame_0000"], True), (["frame_0002"], False)]
    radiance, lights = seen[1][1]
    first = hdr_io.load(frames / "frame_0000.exr")
    assert np.array_equal(radiance.cpu().numpy(), first.numpy())  # frame 1's map (= frame 0's), with frame 0's lights
    state = out / "lights" / "tmms_temporal"
    assert (state / "frame_0001.npz").read_bytes() == (state / "frame_0000.npz").read_bytes()
    assert np.array_equal(lights.labels.cpu().numpy(), read_npz(state / "frame_0000.npz").labels.numpy())
    with open(out / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["reused_from"] for r in rows] == ["", "", "frame_0000", "frame_0000", "", ""]
    assert all(r["flicker"] != "" for r in rows if r["frame"] == "frame_0002")  # against frame 1's renders


def test_a_local_cluster_stopping_as_asked_is_not_reported_but_other_warnings_are(capsys):
    import logging

    executor = executor_module.DaskExecutor("local", 1)
    executor._quiet_dask()
    try:
        nanny = logging.getLogger("distributed.nanny")
        nanny.warning("Worker process still alive after 4.0 seconds, killing")
        nanny.warning("Restarting worker")
    finally:
        executor.__exit__(None, None, None)
    assert capsys.readouterr().err.splitlines() == ["envstrata: dask: Restarting worker"]


def _warmed():
    import pipeline.experiments.bench

    return sorted(pipeline.experiments.bench.WARMED)


def test_bench_warms_up_every_worker_before_the_timed_units(tmp_path, cluster):
    lc, client = cluster
    assert (
        main(
            [
                "bench",
                "synthetic:sky:16",
                "-n",
                "4",
                "--methods",
                "median_cut",
                "--scene",
                "ball",
                "--width",
                "8",
                "--height",
                "8",
                "--gt-resolution",
                "16x8",
                "--no-jod",
                "--no-progress",
                "--scheduler",
                lc.scheduler_address,
                "--cache-dir",
                str(tmp_path / "gt"),
                "--out",
                str(tmp_path / "b"),
            ]
        )
        == 0
    )
    warmed = client.run(_warmed)
    assert len(warmed) == 2 and all(w == [("median_cut", (3, 16, 32), 4, "cpu")] for w in warmed.values()), warmed


def test_both_executors_have_the_declared_interface():
    import inspect

    declared = {name for name, _ in inspect.getmembers(executor_module.Executor) if not name.startswith("_")}
    declared |= set(executor_module.Executor.__annotations__)
    for executor in (executor_module.InProcess(), executor_module.DaskExecutor("local", 1)):
        assert isinstance(executor, executor_module.Executor)
        assert all(hasattr(executor, name) for name in declared), type(executor).__name__
    assert {"submit", "result", "capacity", "distributed", "name"} <= declared
