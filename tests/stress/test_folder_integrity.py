"""A result folder that cannot be mixed, dropped or left hanging (issue 24): one run at a time
on a folder, results independent of the batch layout and of where a run stopped, every input
fingerprinted, frames complete only when all their files are valid."""

from __future__ import annotations

import csv
import json
import logging
import os
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from benchmarks import resume_identity
from cli.common import frame_sources
from cli.main import main
from pipeline.core import hdr_io
from pipeline.core.atomic import atomic_path, write_text_atomic
from pipeline.experiments.runner import Runner
from pipeline.experiments.spec import RunSettings, compared_methods
from tests.stress import CASES, case_counter
from tests.stress.test_cli import error_line
from tests.stress.test_resume import TINY

LABEL = "folder integrity"
_report = case_counter(LABEL)
_results = resume_identity.results  # metrics.csv without timing columns, lights files without timings


def _sequence(tmp_path, *extra: str) -> list[str]:
    return [
        "sequence",
        "synthetic:flame:8",
        *TINY,
        "--frames",
        "2",
        "--out",
        str(tmp_path / "o"),
        "--cache-dir",
        str(tmp_path / "gt"),
        *extra,
    ]


def test_a_second_run_on_a_held_folder_is_refused_at_once_naming_the_holder(tmp_path, capsys):
    CASES[LABEL] += 1
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            textwrap.dedent(
                f"""
                import sys, time
                from pipeline.experiments.result_folder import ResultFolder
                with ResultFolder({str(tmp_path / "o")!r}).lock():
                    print("held", flush=True)
                    time.sleep(60)
                """
            ),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        capsys.readouterr()
        start = time.monotonic()
        code = main(_sequence(tmp_path))
        seconds = time.monotonic() - start
        line = error_line(capsys.readouterr().err)
        assert code == 2, line
        assert seconds < 30  # refused at once, not after waiting out the holder's 60 s (a loaded machine is slow)
        assert "in use by another run" in line and f"pid {holder.pid} " in line, line
        assert not (tmp_path / "o" / "metrics.csv").exists()  # nothing of the second run was written
    finally:
        holder.kill()
        holder.wait()
    # The holder died without releasing anything by hand: its lock file is stale, and is taken over.
    assert (tmp_path / "o" / ".envstrata.lock").exists()
    assert main(_sequence(tmp_path)) == 0
    assert (tmp_path / "o" / "metrics.csv").exists()


def test_results_do_not_depend_on_the_batch_layout_or_where_a_run_stopped(tmp_path):
    """Every method of a time sequence, unbroken in batches of 1, unbroken in batches of 3, and
    stopped after 2 frames (batches of 2) then resumed in batches of 3: the same results."""
    results = {}
    for name, runs in {"batch1": [(4, 1)], "batch3": [(4, 3)], "resumed": [(2, 2), (4, 3)]}.items():
        for count, batch in runs:
            CASES[LABEL] += 1
            resume_identity.child(str(tmp_path / name), count, batch)  # the benchmark's run, at 4 frames
        results[name] = _results(tmp_path / name)
    assert len(results["batch1"]["lights"]) == 4 * len(compared_methods(temporal=True))
    for name in ("batch3", "resumed"):
        assert _differences(results[name], results["batch1"]) == [], name


def _differences(a: dict, b: dict) -> list[str]:
    """What differs between two _results: (frame, method) of rows, names of lights files."""
    rows = [f"{x['frame']} {x['method']}" for x, y in zip(a["rows"], b["rows"]) if x != y]
    if len(a["rows"]) != len(b["rows"]):
        rows.append(f"{len(a['rows'])} rows against {len(b['rows'])}")
    return rows + [k for k in sorted({*a["lights"], *b["lights"]}) if a["lights"].get(k) != b["lights"].get(k)]


_TETRAHEDRON = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 {z}\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"


def test_a_resume_after_the_mesh_file_was_rewritten_is_refused(tmp_path, capsys):
    mesh = tmp_path / "thing.obj"
    mesh.write_text(_TETRAHEDRON.format(z=1))
    settings = RunSettings(
        scene=str(mesh), n=4, methods=["median_cut"], width=16, height=16, gt_resolution=(16, 8), jod=False
    )
    frames = frame_sources("synthetic:flame:8")[:1]
    Runner(tmp_path / "o", settings, cache_dir=tmp_path / "gt").run(frames, progress=False)
    before = (tmp_path / "o" / "metrics.csv").read_text()
    mesh.write_text(_TETRAHEDRON.format(z=2))  # the same file name, another shape
    CASES[LABEL] += 1
    args = ["sequence", "synthetic:flame:8", "--scene", str(mesh), "-n", "4", "--methods", "median_cut"]
    args += ["--width", "16", "--height", "16", "--gt-resolution", "16x8", "--no-jod", "--no-progress"]
    capsys.readouterr()
    code = main([*args, "--frames", "2", "--out", str(tmp_path / "o"), "--cache-dir", str(tmp_path / "gt")])
    line = error_line(capsys.readouterr().err)
    assert code == 2, line
    assert "another scene input" in line and "mesh file's content" in line, line
    assert (tmp_path / "o" / "metrics.csv").read_text() == before


def test_a_frame_inserted_before_a_computed_one_is_refused(tmp_path, capsys):
    """f_2's flicker (and tmms_temporal's lights) were measured after f_0: with f_1 inserted
    between them they would be stale, so the resume is refused naming f_2."""
    frames = tmp_path / "frames"
    frames.mkdir()
    x = torch.rand((3, 8, 16), generator=torch.Generator().manual_seed(5))
    for k in (0, 2, 4):
        hdr_io.save(frames / f"f_{k}.exr", x * (k + 1))
    args = ["sequence", str(frames), *TINY, "--out", str(tmp_path / "o"), "--cache-dir", str(tmp_path / "gt")]
    assert main(args) == 0
    before = (tmp_path / "o" / "metrics.csv").read_text()
    hdr_io.save(frames / "f_1.exr", x * 7)
    CASES[LABEL] += 1
    capsys.readouterr()
    code = main(args)
    line = error_line(capsys.readouterr().err)
    assert code == 2, line
    assert "frame f_2" in line and "f_0 then, f_1 now" in line and "inserted" in line, line
    assert (tmp_path / "o" / "metrics.csv").read_text() == before
    # The frames in their old neighbourhood resume as before; a frame removed is refused too.
    (frames / "f_1.exr").unlink()
    assert main(args) == 0
    (frames / "f_2.exr").unlink()
    CASES[LABEL] += 1
    capsys.readouterr()
    assert main(args) == 2
    assert "frame f_4" in capsys.readouterr().err


def _tiny_run(tmp_path, count: int) -> Runner:
    settings = RunSettings(
        scene="ball", n=4, methods=["median_cut", "tmms"], width=16, height=16, gt_resolution=(16, 8), jod=False
    )
    runner = Runner(tmp_path / "o", settings, cache_dir=tmp_path / "gt")
    runner.run(frame_sources("synthetic:flame:8")[:count], progress=False)
    return runner


@pytest.mark.parametrize(
    "damage",
    [
        lambda out: (out / "frames" / "flame_0001.csv").write_bytes(b""),
        lambda out: (out / "frames" / "flame_0001.csv").write_text("frame,method\n"),
        lambda out: (out / "lights" / "tmms" / "flame_0001.json").write_text('{"directions": [[0, 0, 1]]'),
        lambda out: (out / "frames" / "flame_0001.npz").unlink(),
    ],
    ids=["empty rows", "rows cut short", "truncated lights", "renders gone"],
)
def test_a_frame_with_a_damaged_file_is_recomputed_with_a_warning(tmp_path, caplog, damage):
    _tiny_run(tmp_path, 2)
    before = _results(tmp_path / "o")
    damage(tmp_path / "o")
    CASES[LABEL] += 1
    with caplog.at_level(logging.WARNING, logger="envstrata"):
        _tiny_run(tmp_path, 2)
    assert "frame flame_0001: its result files are damaged" in caplog.text
    assert "flame_0000" not in caplog.text  # the intact frame is kept as it is
    assert _results(tmp_path / "o") == before


def test_result_files_and_their_folder_are_synced_to_disk(tmp_path, monkeypatch):
    synced = []
    real = os.fsync

    def fsync(fd):
        info = os.fstat(fd)
        synced.append((info.st_ino, stat.S_ISDIR(info.st_mode)))
        real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    CASES[LABEL] += 1
    write_text_atomic(tmp_path / "a.txt", "text")
    with atomic_path(tmp_path / "b.bin") as tmp:
        Path(tmp).write_bytes(b"library output")
    for name in ("a.txt", "b.bin"):
        assert ((tmp_path / name).stat().st_ino, False) in synced  # the file, under its final name
    assert (tmp_path.stat().st_ino, True) in synced  # and the rename in its folder


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--scene", "girll"], "unknown scene 'girll'"),
        (["--width", "0"], "image size 0x16: each side must be 1.."),  # the CLI's check, before the Runner's
        (["--view", "-1"], "view"),
        (["--material", "banana"], "unknown material 'banana'"),
        (["--ks", "0.5"], "material diffuse takes no ks"),
        (["--material", "phong", "--ns", "nan"], "ns (Phong shininess) must be a finite number"),
    ],
)
def test_a_bad_argument_is_refused_before_anything_is_written(tmp_path, capsys, extra, needle):
    CASES[LABEL] += 1
    capsys.readouterr()
    code = main([*_sequence(tmp_path), *extra])
    line = error_line(capsys.readouterr().err)
    assert code == 2 and needle in line, line
    assert not (tmp_path / "o").exists()  # no folder to block the corrected run


def test_a_sweep_of_no_lights_is_refused_before_anything_is_written(tmp_path, capsys):
    CASES[LABEL] += 1
    capsys.readouterr()
    args = ["sweep", "rotation", "synthetic:sky:8", "--angles", "2", "--scene", "ball", "-n", "0", *TINY[4:]]
    args += ["--out", str(tmp_path / "o")]
    code = main([*args, "--cache-dir", str(tmp_path / "gt")])
    line = error_line(capsys.readouterr().err)
    assert code == 2 and "positive" in line, line
    assert not (tmp_path / "o").exists()


def _flips(path: Path):
    """Every single-bit damage of a file: yields after each flip (the file restored after)."""
    data = path.read_bytes()
    for k in range(len(data)):
        path.write_bytes(data[:k] + bytes([data[k] ^ 0x10]) + data[k + 1 :])
        yield k
    path.write_bytes(data)


def test_a_damaged_ground_truth_cache_entry_is_recomputed(tmp_path):
    from renderers.ground_truth import _read_cache, ground_truth_entry

    CASES[LABEL] += 1
    x = frame_sources("synthetic:flame:8")[0].load()
    kwargs = dict(width=16, height=16, cache_dir=tmp_path / "gt")
    image, mask, stats = ground_truth_entry("ball", x, (16, 8), **kwargs)
    (entry,) = (tmp_path / "gt").rglob("*.npz")
    assert not stats.cached
    with np.load(entry) as data:
        key = json.loads(str(data["key"]))
    # A bit flipped anywhere: the entry reads as absent (to recompute) or as what was stored, never as other data.
    for _ in _flips(entry):
        CASES[LABEL] += 1
        read = _read_cache(entry, key)
        assert read is None or (torch.equal(read[0], image.cpu()) and torch.equal(read[1], mask.cpu()))
    entry.write_bytes(entry.read_bytes()[: entry.stat().st_size // 2])  # truncated: recomputed and rewritten
    again, again_mask, stats = ground_truth_entry("ball", x, (16, 8), **kwargs)
    assert not stats.cached and torch.equal(again, image) and torch.equal(again_mask, mask)
    assert ground_truth_entry("ball", x, (16, 8), **kwargs)[2].cached  # rewritten whole: read from the cache again


def test_a_damaged_visibility_entry_is_ignored_so_it_is_recomputed(tmp_path):
    from renderers import visibility_store

    CASES[LABEL] += 1
    key = {"test": "issue 24"}
    rows = torch.tensor([1, 0, 2], dtype=torch.int32)
    bits = np.arange(6, dtype=np.uint32)
    vis = visibility_store.Visibility(rows, visibility_store.wp.array(bits, dtype=visibility_store.wp.uint32))
    visibility_store.keep(key, vis, tmp_path)
    (entry,) = tmp_path.glob("*.npz")
    entry.write_bytes(entry.read_bytes()[:-40])  # truncated
    visibility_store.forget()
    assert visibility_store.recall(key, tmp_path, torch.device("cpu"), "cpu") == (None, "")
    visibility_store.keep(key, vis, tmp_path)
    for _ in _flips(entry):
        CASES[LABEL] += 1
        visibility_store.forget()
        read, _ = visibility_store.recall(key, tmp_path, torch.device("cpu"), "cpu")
        assert read is None or (torch.equal(read.rows, rows) and np.array_equal(read.bits.numpy(), bits))
    visibility_store.forget()


def test_dangling_and_looping_links_in_a_sequence_folder_are_logged_as_bad_frames(tmp_path, capsys):
    frames = tmp_path / "frames"
    frames.mkdir()
    x = torch.rand((3, 8, 16), generator=torch.Generator().manual_seed(6))
    for k in (0, 1):
        hdr_io.save(frames / f"f_{k}.exr", x * (k + 1))
    (frames / "f_2.exr").symlink_to(tmp_path / "gone.exr")
    (frames / "f_3.exr").symlink_to(frames / "f_3.exr")
    CASES[LABEL] += 1
    args = ["sequence", str(frames), *TINY, "--out", str(tmp_path / "o"), "--cache-dir", str(tmp_path / "gt")]
    capsys.readouterr()
    code = main(args)
    line = error_line(capsys.readouterr().err)
    assert code == 2 and "2 of 4 frame(s) could not be processed" in line, line
    log = (tmp_path / "o" / "errors.log").read_text()
    assert "f_2: " in log and "a symbolic link to a missing file" in log
    assert "f_3: " in log and "a symbolic link loop" in log
    with open(tmp_path / "o" / "metrics.csv", newline="") as fh:
        assert {row["frame"] for row in csv.DictReader(fh)} == {"f_0", "f_1"}


def test_a_failed_write_is_one_line_and_leaves_the_old_file(tmp_path, monkeypatch):
    import errno

    from pipeline.core.errors import EnvstrataError

    CASES[LABEL] += 2
    (tmp_path / "a folder").mkdir()
    with pytest.raises(EnvstrataError, match="cannot write it \\(it is a folder\\)"):
        write_text_atomic(tmp_path / "a folder", "text")
    write_text_atomic(tmp_path / "f.txt", "old")

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(EnvstrataError, match="cannot write it \\(No space left on device\\)"):
        write_text_atomic(tmp_path / "f.txt", "new")
    with pytest.raises(EnvstrataError, match="No space left on device"):
        with atomic_path(tmp_path / "g.bin") as tmp:
            Path(tmp).write_bytes(b"library output")
    assert (tmp_path / "f.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a folder", "f.txt"]  # no temp file left


@pytest.mark.parametrize("text", ["[]", '"settings"', "17", "null"])
def test_a_run_json_of_the_wrong_type_is_refused_in_one_line(tmp_path, text):
    from pipeline.core.errors import EnvstrataError

    CASES[LABEL] += 1
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "run.json").write_text(text)
    settings = RunSettings(scene="ball", n=4, methods=["median_cut"], width=16, height=16, gt_resolution=(16, 8))
    with pytest.raises(EnvstrataError, match="not valid JSON settings"):
        Runner(tmp_path / "o", settings)


def test_a_metrics_csv_that_is_not_utf8_is_refused_in_one_line(tmp_path):
    from pipeline.core.errors import EnvstrataError
    from pipeline.experiments.result_folder import ResultFolder

    CASES[LABEL] += 1
    (tmp_path / "metrics.csv").write_bytes(b"frame,method\n\xff\xfe,tmms\n")
    with pytest.raises(EnvstrataError, match="not UTF-8 text"):
        ResultFolder(tmp_path).read_metrics()
