"""Bad arguments of the commands that run experiments, refused up front (issue 24, items 9, 10, 16
and the Low items): one ``envstrata: error:`` line naming the problem, exit code 2, before any work
and with nothing written — a ground-truth resolution the map cannot give, a --cache-dir that is a
file or read-only, a map or image too large to allocate, a device that computes nothing or is
absent, a --scheduler that is no Dask scheduler, a method named twice or the reference itself."""

from __future__ import annotations

import http.server
import os
import threading
import time
from pathlib import Path

import pytest
import torch

from cli.main import main
from pipeline.core import atomic
from pipeline.core.errors import EnvstrataError
from pipeline.experiments import executor as executor_module
from tests.stress import CASES, case_counter
from tests.stress.test_cli import error_line, snapshot

LABEL = "cli arguments"
_report = case_counter(LABEL)

#: A run of 8² images of the ball from a 16×8 map; the cases below change one thing of it.
RUN = ["-n", "4", "--scene", "ball", "--width", "8", "--height", "8", "--methods", "median_cut", "--no-jod"]
RUN += ["--no-progress", "--gt-resolution", "16x8"]


def refused(capsys, tmp_path: Path, argv: list[str], *needles: str) -> str:
    """``envstrata ARGV`` exits 2 with one error line holding every needle and writes nothing in ``tmp_path``."""
    CASES[LABEL] += 1
    before = snapshot(tmp_path)
    capsys.readouterr()
    code = main(argv)
    line = error_line(capsys.readouterr().err)
    assert code == 2, line
    for needle in needles:
        assert needle in line, f"{needle!r} not in {line!r}"
    assert snapshot(tmp_path) == before, f"left behind: {snapshot(tmp_path) - before}"
    return line


def _gt(argv: list[str], resolution: str) -> list[str]:
    at = argv.index("--gt-resolution") + 1
    return [*argv[:at], resolution, *argv[at + 1 :]]


COMMANDS = {
    "sequence": lambda out: ["sequence", "synthetic:sky:8", *RUN, "--out", out],
    "sweep": lambda out: ["sweep", "rotation", "synthetic:sky:8", "--angles", "2", *RUN, "--out", out],
    "bench": lambda out: ["bench", "synthetic:sky:8", *RUN, "--out", out],  # -n 4: bench's list of one count
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize(
    "resolution, needle",
    [("32x16", "finer than the 16x8 map sky"), ("16x16", "finer than"), ("12x6", "not the 16x8 map divided")],
)
def test_a_ground_truth_resolution_the_map_cannot_give_is_refused_up_front(
    capsys, tmp_path, command, resolution, needle
):
    argv = _gt(COMMANDS[command](str(tmp_path / "o")), resolution)
    refused(capsys, tmp_path, argv, f"--gt-resolution {resolution}", needle)


def test_paper_checks_the_ground_truth_resolution_of_its_maps_up_front(capsys, tmp_path):
    argv = ["paper", "--quick", "--only", "maps", "--maps", "synthetic:sky:8", "--out", str(tmp_path / "p")]
    refused(capsys, tmp_path, argv, "--gt-resolution 32x16 is finer than the 16x8 map sky")


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_cache_dir_that_is_a_file_is_refused_before_anything_is_written(capsys, tmp_path, command):
    (tmp_path / "cache").write_text("not a folder")
    argv = COMMANDS[command](str(tmp_path / "o"))
    refused(capsys, tmp_path, [*argv, "--cache-dir", str(tmp_path / "cache")], "cache", "is a file, not a folder")
    refused(capsys, tmp_path, [*argv, "--cache-dir", str(tmp_path / "cache" / "gt")], "is a file, not a folder")


def test_a_read_only_cache_dir_is_refused_before_anything_is_written(capsys, tmp_path, monkeypatch):
    argv = COMMANDS["sequence"](str(tmp_path / "o"))
    (tmp_path / "ro").mkdir()
    if os.geteuid() != 0:  # the real thing: permission bits
        (tmp_path / "ro").chmod(0o555)
        try:
            refused(capsys, tmp_path, [*argv, "--cache-dir", str(tmp_path / "ro" / "gt")], "read-only")
        finally:
            (tmp_path / "ro").chmod(0o755)
    # As root permission bits stop nothing: a folder the system reports unwritable (a read-only mount).
    real = os.access
    monkeypatch.setattr(atomic.os, "access", lambda p, mode: False if Path(p).name == "ro" else real(p, mode))
    refused(capsys, tmp_path, [*argv, "--cache-dir", str(tmp_path / "ro" / "gt")], "--cache-dir", "read-only")
    refused(capsys, tmp_path, [*argv, "--cache-dir", str(tmp_path / "ro")], "read-only")


def test_a_map_too_large_to_allocate_is_refused_at_once(capsys, tmp_path):
    start = time.monotonic()
    refused(capsys, tmp_path, ["info", "synthetic:sky:99999999"], "synthetic:sky:99999999", "over the largest")
    refused(capsys, tmp_path, ["sequence", "synthetic:flame:20000", *RUN, "--out", str(tmp_path / "o")], "over the")
    assert time.monotonic() - start < 5.0  # no 43 s of allocation first


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("size", [("100000", "100000"), ("16385", "1"), ("9000", "9000"), ("0", "8")])
def test_an_image_too_large_or_empty_is_refused_before_anything_is_allocated(capsys, tmp_path, command, size):
    argv = COMMANDS[command](str(tmp_path / "o"))
    at = argv.index("--width")
    argv[at + 1], argv[at + 3] = size
    refused(capsys, tmp_path, argv, f"image size {size[0]}x{size[1]}")


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("device", ["meta", "cpu:x", "banana"])
def test_a_device_that_computes_nothing_is_refused(capsys, tmp_path, command, device):
    argv = COMMANDS[command](str(tmp_path / "o"))
    line = refused(capsys, tmp_path, [*argv, "--device", device], "--device")
    assert device in line


@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is available here")
@pytest.mark.parametrize("device", ["cuda", "cuda:0", "cuda:3"])
def test_cuda_on_a_machine_without_it_is_one_line(capsys, tmp_path, device):
    argv = COMMANDS["sequence"](str(tmp_path / "o"))
    refused(capsys, tmp_path, [*argv, "--device", device], "CUDA is not available")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA here")
def test_a_cuda_device_past_the_last_one_is_refused(capsys, tmp_path):
    argv = COMMANDS["sequence"](str(tmp_path / "o"))
    refused(capsys, tmp_path, [*argv, "--device", f"cuda:{torch.cuda.device_count()}"], "CUDA device(s)")


class _Http(http.server.BaseHTTPRequestHandler):
    def do_GET(self):  # noqa: N802 - the http.server name
        self.send_response(200)
        self.end_headers()
        self.wfile.write(b"<html>not dask</html>")

    def log_message(self, *args):
        pass


def test_a_scheduler_address_of_an_http_server_is_refused_within_its_deadline(capsys, tmp_path, monkeypatch):
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _Http)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    monkeypatch.setattr(executor_module, "CONNECT_TIMEOUT_S", 2.0)
    try:
        port = server.server_address[1]
        argv = COMMANDS["sequence"](str(tmp_path / "o"))
        start = time.monotonic()
        refused(capsys, tmp_path, [*argv, "--scheduler", f"tcp://127.0.0.1:{port}"], f"127.0.0.1:{port}", "Dask")
        assert time.monotonic() - start < 15.0
        refused(capsys, tmp_path, [*argv, "--scheduler", f"http://127.0.0.1:{port}"], "--scheduler")
    finally:
        server.shutdown()
        server.server_close()


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize(
    "methods, needle",
    [("median_cut,median_cut", "median_cut named twice"), ("median_cut,ground_truth", "ground_truth is the reference")],
)
def test_a_method_named_twice_or_the_reference_is_refused(capsys, tmp_path, command, methods, needle):
    argv = COMMANDS[command](str(tmp_path / "o"))
    argv[argv.index("--methods") + 1] = methods
    refused(capsys, tmp_path, argv, needle)


@pytest.mark.parametrize("rho", ["nan", "inf", "-inf"])
def test_info_refuses_a_rho_that_is_no_number_before_it_describes_anything(capsys, tmp_path, rho):
    line = refused(capsys, tmp_path, ["info", "synthetic:sky:8", f"--rho={rho}", "--preview", str(tmp_path / "p.png")])
    assert "--rho" in line
    assert capsys.readouterr().out == ""


def test_the_sanitize_count_is_said_once_per_frame_in_a_run_and_its_resume(capsys, tmp_path, caplog):
    from pipeline.core import hdr_io

    x = torch.rand(3, 8, 16, generator=torch.Generator().manual_seed(0))
    x[0, 1, 1], x[1, 2, 2] = float("nan"), -1.0
    hdr_io.save(tmp_path / "dirty.exr", x)
    argv = ["sequence", str(tmp_path / "dirty.exr"), "--sanitize", *RUN, "--out", str(tmp_path / "o")]
    argv += ["--cache-dir", str(tmp_path / "gt")]
    for _ in ("run", "resume"):
        CASES[LABEL] += 1
        caplog.clear()
        with caplog.at_level("WARNING", logger="envstrata"):
            assert main(argv) == 0
        said = [r for r in caplog.records if "sanitize set 2 pixel(s)" in r.getMessage()]
        assert len(said) == 1, [r.getMessage() for r in said]


def test_render_takes_the_sanitize_it_suggests(capsys, tmp_path):
    """A map with NaN pixels is refused with the --sanitize hint, and render then accepts --sanitize."""
    from pipeline.core.hdr_io import save
    from pipeline.core.synthetic import sky_with_sun

    dirty = sky_with_sun(8)
    dirty[:, 0, 0] = float("nan")
    save(tmp_path / "dirty.exr", dirty)
    argv = ["render", "--scene", "ball", "--ground-truth", str(tmp_path / "dirty.exr"), "--width", "8", "--height", "8"]
    refused(capsys, tmp_path, [*argv, "--out", str(tmp_path / "gt.exr")], "dirty.exr", "--sanitize")
    assert main([*argv, "--sanitize", "--no-cache", "--out", str(tmp_path / "gt.exr")]) == 0
    assert (tmp_path / "gt.exr").is_file()


def test_int64_labels_out_of_range_are_refused_not_wrapped(capsys, tmp_path):
    """An int64 label 2^32 would wrap to 0, a valid light, if it were cast before the check."""
    import numpy as np

    from pipeline.core.light_files import read_lights, write_lights
    from pipeline.core.synthetic import sky_with_sun
    from pipeline.samplers import sample

    path = tmp_path / "lights.npz"
    write_lights(sample(sky_with_sun(8), 4, "median_cut")[0], path)
    with np.load(path) as data:
        arrays = dict(data)
    arrays["labels"] = arrays["labels"].astype(np.int64)
    arrays["labels"][0, 0] = 1 << 32
    with open(tmp_path / "wrapped.npz", "wb") as fh:
        np.savez(fh, **arrays)
    CASES[LABEL] += 1
    with pytest.raises(EnvstrataError, match="'labels' is not a 16x8 map of light indices"):
        read_lights(tmp_path / "wrapped.npz")


def test_an_obj_with_index_zero_is_named_as_such(capsys, tmp_path):
    (tmp_path / "zero.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 0 1 2\nf 1 2 3\n")
    argv = ["render", "--scene", str(tmp_path / "zero.obj"), "--ground-truth", "synthetic:sky:8"]
    refused(capsys, tmp_path, [*argv, "--out", str(tmp_path / "o.exr")], "zero.obj", "OBJ counts vertices from 1")
