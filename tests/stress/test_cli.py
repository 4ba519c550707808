"""Bad files and arguments through the CLI: one line naming the thing, exit code 2,
nothing half-written; a sequence with a corrupt frame still processes the good ones.

Most cases call ``cli.main.main([...])`` in-process (cheap) and read stderr with capsys;
a handful go through a real subprocess (``tests.conftest.run_cli``) to prove the user's
path — process exit code 2 and no traceback — without paying ~4 s of start-up per case.
"""

from __future__ import annotations

import csv
import os
import re
from pathlib import Path

import pytest
import torch

from cli.main import main
from pipeline.core import hdr_io
from tests.conftest import run_cli
from tests.stress import CASES, case_counter
from tests.stress.corpus import write_bad_files, write_sequence

LABEL = "cli"
_report = case_counter(LABEL)

ROOT = os.geteuid() == 0
ROOT_REASON = "runs as root: permission bits do not stop root, so an unreadable/read-only case cannot be staged"

BAD_MAP_CASES = (
    "truncated_exr",
    "truncated_hdr",
    "png_as_exr",
    "empty_exr",
    "wrong_aspect",
    "nonfinite_exr",
    "text_as_hdr",
)
BAD_LIGHTS_CASES = (
    "lights_wrong_shape",
    "lights_nan",
    "lights_inf",
    "lights_missing_power",
    "lights_not_unit",
    "lights_negative_power",
    "lights_count_mismatch",
    "lights_length_mismatch",
    "lights_strings",
    "lights_top_level_list",
    "lights_invalid_json",
    "lights_huge_integer",
    "lights_infinite_n",
    "lights_deep_nesting",
    "lights_no_lights",
    "lights_string_width",
    "lights_list_height",
    "lights_future_version",
    "lights_short_labels",
    "lights_label_out_of_range",
    "lights_not_utf8",
)


@pytest.fixture(scope="module")
def bad(tmp_path_factory) -> dict[str, Path]:
    return write_bad_files(tmp_path_factory.mktemp("bad"), seed=0)


@pytest.fixture(scope="module")
def good_map(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("good") / "good.exr"
    g = torch.Generator().manual_seed(1)
    hdr_io.save(path, torch.rand((3, 8, 16), generator=g) * 10)
    return path


def snapshot(folder: Path) -> set[str]:
    """Every file and folder under ``folder``, relative, including hidden temp files."""
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def error_line(stderr: str) -> str:
    """The one ``envstrata: error:`` line of a run's stderr (asserting there is exactly one)."""
    assert "Traceback" not in stderr, f"a traceback reached the user:\n{stderr}"
    lines = [line for line in stderr.splitlines() if line.startswith("envstrata: error:")]
    assert len(lines) == 1, f"expected one error line, got:\n{stderr}"
    return lines[0]


def expect_error(capsys, argv: list[str], names: str, out_dir: Path | None = None, match: str | None = None) -> str:
    """Run ``envstrata ARGV`` in-process: exit code 2, one error line naming ``names``,
    ``out_dir`` (if given) left exactly as it was."""
    CASES[LABEL] += 1
    before = snapshot(out_dir) if out_dir is not None else None
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, f"envstrata {' '.join(argv)}: exit code {code}, stderr:\n{err}"
    line = error_line(err)
    assert names in line, f"the error does not name {names!r}: {line}"
    if match:
        assert match in line, f"the error does not say {match!r}: {line}"
    if out_dir is not None:
        assert snapshot(out_dir) == before, (
            f"envstrata {' '.join(argv)} left files behind: {snapshot(out_dir) - before}"
        )
    return line


# --------------------------------------------------------------------------- info: bad map files


def test_info_rejects_bad_map_files(capsys, bad):
    for case in BAD_MAP_CASES:
        line = expect_error(capsys, ["info", str(bad[case])], bad[case].name)
        if case == "nonfinite_exr":
            assert "--sanitize" in line
        if case == "wrong_aspect":
            assert "2:1" in line


def test_info_sanitize_accepts_nonfinite_map(capsys, caplog, bad):
    CASES[LABEL] += 1
    assert main(["info", "--sanitize", str(bad["nonfinite_exr"])]) == 0
    out = capsys.readouterr().out
    assert "nonfinite_exr" in out and not re.search(r"\b(nan|inf)\b", out.lower()), out
    assert any("sanitize set" in r.getMessage() for r in caplog.records), "sanitising must be reported"


def test_info_rejects_missing_inputs_and_empty_folders(capsys, tmp_path):
    expect_error(capsys, ["info", str(tmp_path / "nope.exr")], "nope.exr", match="no such")
    empty = tmp_path / "empty"
    empty.mkdir()
    expect_error(capsys, ["info", str(empty)], "empty", match="no frames")
    notes = tmp_path / "only_notes"
    notes.mkdir()
    (notes / "readme.txt").write_text("no frames here")
    expect_error(capsys, ["info", str(notes)], "only_notes", match="no frames")
    expect_error(capsys, ["info", str(tmp_path / "frame_%04d.exr")], "frame_%04d.exr", match="no frames")
    expect_error(capsys, ["info", "synthetic:nosuch"], "synthetic:nosuch")


@pytest.mark.skipif(ROOT, reason=ROOT_REASON)
def test_info_rejects_unreadable_file(capsys, tmp_path, good_map):  # pragma: no cover - not as root
    path = tmp_path / "secret.exr"
    path.write_bytes(good_map.read_bytes())
    path.chmod(0)
    expect_error(capsys, ["info", str(path)], "secret.exr", match="permission")


# --------------------------------------------------------------------------- sample: bad arguments


def test_sample_rejects_bad_arguments(capsys, tmp_path, good_map, bad):
    out = tmp_path / "out"
    out.mkdir()
    target = str(out / "lights.json")
    base = ["sample", str(good_map), "--out", target]
    expect_error(capsys, [*base, "-n", "-3"], "n = -3", out)
    expect_error(capsys, [*base, "-n", "0"], "n = 0", out)
    expect_error(capsys, [*base, "-n", "129"], "16x8", out, match="allows 1..128")
    expect_error(capsys, [*base, "-n", "4", "--method", "nosuch"], "nosuch", out, match="unknown method")
    expect_error(capsys, ["sample", str(bad["truncated_exr"]), "-n", "4", "--out", target], "truncated_exr.exr", out)
    expect_error(capsys, ["sample", str(bad["png_as_exr"]), "-n", "4", "--out", target], "png_as_exr.exr", out)
    expect_error(
        capsys,
        ["sample", str(good_map), "-n", "4", "--out", str(out / "missing" / "lights.json")],
        "missing",
        out,
        match="does not exist",
    )
    expect_error(
        capsys,
        ["sample", str(good_map), "-n", "4", "--out", str(out / "lights.txt")],
        "lights.txt",
        out,
        match="unknown output type",
    )
    if not torch.cuda.is_available():
        expect_error(capsys, [*base, "-n", "4", "--device", "cuda"], "cuda", out)


def test_sample_strata_into_missing_folder_leaves_no_files(capsys, tmp_path, good_map):
    """--strata into a missing folder: exit 2 before any work; the lights file is not written either."""
    out = tmp_path / "out"
    out.mkdir()
    expect_error(
        capsys,
        [
            "sample",
            str(good_map),
            "-n",
            "4",
            "--out",
            str(out / "l.json"),
            "--strata",
            str(tmp_path / "missing" / "s.png"),
        ],
        "missing",
        out,
        match="does not exist",
    )
    expect_error(
        capsys,
        ["sample", str(good_map), "-n", "4", "--out", str(out / "l.json"), "--strata", str(out / "s.txt")],
        "s.txt",
        out,
        match="unknown --strata image type",
    )


def test_sample_rejects_a_bad_output_or_method_before_loading(capsys, tmp_path, bad):
    """The output type and the method are checked before the input is read: a broken input
    file is not what the user hears about first."""
    out = tmp_path / "out"
    out.mkdir()
    broken = str(bad["truncated_exr"])
    expect_error(
        capsys, ["sample", broken, "-n", "4", "--out", str(out / "l.txt")], "l.txt", out, match="unknown output type"
    )
    expect_error(
        capsys,
        ["sample", broken, "-n", "4", "--method", "nosuch", "--out", str(out / "l.json")],
        "nosuch",
        out,
        match="unknown method",
    )


def test_sample_help_lists_the_methods(capsys):
    from pipeline.samplers import methods

    with pytest.raises(SystemExit):
        main(["sample", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert all(name in text for name in methods()), text


def test_sample_reads_the_layer_asked_for(capsys, tmp_path):
    from pipeline.core.lights import LightSet
    from tests.stress.corpus import write_layered_exrs

    files = write_layered_exrs(tmp_path / "maps")
    path, layers = files["two_layers"]
    out = tmp_path / "out"
    out.mkdir()
    expect_error(
        capsys, ["sample", str(path), "-n", "4", "--out", str(out / "l.json")], "two_layers.exr", out, match="--layer"
    )
    for layer in ("beauty", "specular"):
        CASES[LABEL] += 1
        assert (
            main(
                [
                    "sample",
                    str(path),
                    "-n",
                    "4",
                    "--method",
                    "median_cut",
                    "--layer",
                    layer,
                    "--out",
                    str(out / f"{layer}.json"),
                ]
            )
            == 0
        )
        total = LightSet.from_json(out / f"{layer}.json").total_power()
        from pipeline.core.envmap import total_power

        assert torch.allclose(total, total_power(torch.from_numpy(layers[layer])), rtol=1e-9)


def test_sample_max_memory_is_checked_from_the_header(capsys, tmp_path):
    from tests.stress.corpus import write_huge_header_exr

    out = tmp_path / "out"
    out.mkdir()
    path = write_huge_header_exr(tmp_path / "claims_4k.exr", 4096, 2048)  # 8x16 pixels stored
    expect_error(
        capsys,
        ["sample", str(path), "-n", "4", "--out", str(out / "l.json"), "--max-memory", "1G"],
        "4096x2048",
        out,
        match="over the --max-memory budget",
    )
    huge = write_huge_header_exr(tmp_path / "claims_64k.exr", 65536, 32768)
    expect_error(
        capsys,
        ["sample", str(huge), "-n", "4", "--out", str(out / "l.json")],
        "claims_64k.exr",
        out,
        match="claims 65536x32768 pixels, over the limit",
    )


@pytest.mark.skipif(ROOT, reason=ROOT_REASON)
def test_sample_into_read_only_folder(capsys, tmp_path, good_map):  # pragma: no cover - not as root
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o555)
    try:
        expect_error(capsys, ["sample", str(good_map), "-n", "4", "--out", str(out / "l.json")], "ro", out)
    finally:
        out.chmod(0o755)


def test_sample_valid_request_still_works(capsys, tmp_path, good_map):
    """The control: the same command line with good arguments succeeds (the errors above are real)."""
    CASES[LABEL] += 1
    target = tmp_path / "lights.json"
    assert main(["sample", str(good_map), "-n", "4", "--method", "median_cut", "--out", str(target)]) == 0
    assert target.is_file() and snapshot(tmp_path) == {"lights.json"}


def _sample_has_max_memory() -> bool:
    from cli.main import build_parser

    args, _ = build_parser().parse_known_args(["sample", "map.exr", "-n", "1", "--max-memory", "1G"])
    return hasattr(args, "max_memory")


@pytest.mark.skipif(
    not _sample_has_max_memory(), reason="cli/sample.py has no --max-memory option yet (see pipeline/core/memory.py)"
)
def test_sample_max_memory_budget(capsys, tmp_path, good_map):
    """A budget below the estimate: a clear error before any sampling, nothing written."""
    out = tmp_path / "out"
    out.mkdir()
    expect_error(
        capsys,
        ["sample", str(good_map), "-n", "4", "--out", str(out / "l.json"), "--max-memory", "100M"],
        "16x8",
        out,
        match="--max-memory",
    )
    expect_error(
        capsys, ["sample", str(good_map), "-n", "4", "--out", str(out / "l.json"), "--max-memory", "lots"], "lots", out
    )
    CASES[LABEL] += 1
    assert main(["sample", str(good_map), "-n", "4", "--out", str(out / "l.json"), "--max-memory", "64G"]) == 0


# --------------------------------------------------------------------------- render: bad lights and scenes


def test_render_rejects_bad_lights_files(capsys, tmp_path, bad):
    out = tmp_path / "out"
    out.mkdir()
    for case in BAD_LIGHTS_CASES:
        expect_error(
            capsys,
            [
                "render",
                "--scene",
                "ball",
                "--lights",
                str(bad[case]),
                "--out",
                str(out / "img.exr"),
                "--width",
                "4",
                "--height",
                "4",
            ],
            bad[case].name,
            out,
        )
    expect_error(
        capsys,
        ["render", "--scene", "ball", "--lights", str(tmp_path / "none.json"), "--out", str(out / "img.exr")],
        "none.json",
        out,
    )


def test_render_rejects_bad_scene_and_outputs(capsys, tmp_path, bad):
    out = tmp_path / "out"
    out.mkdir()
    lights = str(bad["lights_valid"])
    small = ["--width", "4", "--height", "4"]
    expect_error(
        capsys,
        ["render", "--scene", "nosuch", "--lights", lights, "--out", str(out / "a.exr"), *small],
        "nosuch",
        out,
        match="unknown scene",
    )
    expect_error(
        capsys,
        ["render", "--scene", str(tmp_path / "gone.obj"), "--lights", lights, "--out", str(out / "a.exr"), *small],
        "gone.obj",
        out,
    )
    expect_error(
        capsys,
        ["render", "--scene", "ball", "--lights", lights, "--out", str(out / "no" / "a.exr"), *small],
        "no",
        out,
        match="does not exist",
    )
    expect_error(
        capsys,
        ["render", "--scene", "ball", "--lights", lights, "--out", str(out / "a.exr"), "--width", "0", "--height", "4"],
        "0x4",
        out,
    )
    expect_error(
        capsys,
        [
            "render",
            "--scene",
            "ball",
            "--ground-truth",
            str(bad["truncated_hdr"]),
            "--out",
            str(out / "a.exr"),
            *small,
            "--no-cache",
        ],
        "truncated_hdr.hdr",
        out,
    )


def test_render_rejects_bad_numbers_before_any_work(capsys, tmp_path, bad):
    out = tmp_path / "out"
    out.mkdir()
    base = ["render", "--scene", "ball", "--lights", str(bad["lights_valid"]), "--out", str(out / "a.exr")]
    expect_error(
        capsys,
        [*base, "--width", "100000", "--height", "100000"],
        "100000x100000",
        out,
        match="at most 67108864 pixels",
    )
    expect_error(capsys, [*base, "--width", "8", "--height", "20000"], "8x20000", out)
    expect_error(
        capsys,
        [
            "render",
            "--scene",
            "ball",
            "--ground-truth",
            "synthetic:sky:8",
            "--out",
            str(out / "a.exr"),
            "--rotation",
            "nan",
            "--width",
            "4",
            "--height",
            "4",
        ],
        "--rotation",
        out,
        match="finite",
    )
    expect_error(
        capsys,
        [*base, "--view", "1000000000", "--width", "4", "--height", "4"],
        "--view",
        out,
        match="from 1 to 1000000",
    )
    expect_error(capsys, [*base, "--view", "-1", "--width", "4", "--height", "4"], "--view", out)
    expect_error(
        capsys,
        [
            "render",
            "--scene",
            "ball",
            "--lights",
            str(bad["lights_valid"]),
            "--out",
            str(out / "a.txt"),
            "--width",
            "4",
            "--height",
            "4",
        ],
        "a.txt",
        out,
        match="unknown image type",
    )


def test_render_reads_the_npz_that_sample_writes(capsys, tmp_path, good_map):
    """render --lights takes every lights format sample writes, and the same lights give the same image."""
    for suffix in (".json", ".npz"):
        CASES[LABEL] += 1
        assert (
            main(["sample", str(good_map), "-n", "5", "--method", "median_cut", "--out", str(tmp_path / f"l{suffix}")])
            == 0
        )
        assert (
            main(
                [
                    "render",
                    "--scene",
                    "ball",
                    "--lights",
                    str(tmp_path / f"l{suffix}"),
                    "--out",
                    str(tmp_path / f"{suffix[1:]}.exr"),
                    "--width",
                    "16",
                    "--height",
                    "8",
                ]
            )
            == 0
        )
    assert torch.equal(hdr_io.load(tmp_path / "json.exr"), hdr_io.load(tmp_path / "npz.exr"))
    (tmp_path / "l.xml").write_text("<scene/>")
    expect_error(
        capsys,
        ["render", "--scene", "ball", "--lights", str(tmp_path / "l.xml"), "--out", str(tmp_path / "x.exr")],
        "l.xml",
        match="holds no directional emitter",  # .xml is read (pipeline/core/light_files/mitsuba_xml.py); this one is empty
    )


def test_a_far_orbit_view_is_computed_directly():
    import time

    from renderers.camera import MAX_ORBIT_VIEW, orbit_view, orbit_views, view_camera
    from renderers.scenes import get_scene

    CASES[LABEL] += 1
    ball = get_scene("ball")
    assert [orbit_view(ball, k) for k in range(5)] == orbit_views(ball, 5)
    assert view_camera(ball, 3) == orbit_views(ball, 3)[2]
    start = time.process_time()  # CPU seconds: a loaded machine stretches the wall clock, not the work
    far = view_camera(ball, MAX_ORBIT_VIEW)
    assert time.process_time() - start < 0.5  # one view (under 1 ms), not a million
    assert far == orbit_view(ball, MAX_ORBIT_VIEW - 1)


def test_render_valid_lights_still_works(capsys, tmp_path, bad):
    CASES[LABEL] += 1
    target = tmp_path / "img.exr"
    assert (
        main(
            [
                "render",
                "--scene",
                "ball",
                "--lights",
                str(bad["lights_valid"]),
                "--out",
                str(target),
                "--width",
                "8",
                "--height",
                "4",
            ]
        )
        == 0
    )
    assert torch.isfinite(hdr_io.load(target)).all()  # 8x4 so that read_map's 2:1 check accepts it


# --------------------------------------------------------------------------- sequence


SEQ_ARGS = [
    "--scene",
    "ball",
    "-n",
    "7",
    "--methods",
    "median_cut",
    "--width",
    "8",
    "--height",
    "8",
    "--gt-resolution",
    "16x8",
    "--no-jod",
    "--no-progress",
    "--batch",
    "2",
]


def test_sequence_bad_output_and_empty_input(capsys, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    expect_error(capsys, ["sequence", str(empty), *SEQ_ARGS, "--out", str(tmp_path / "o1")], "empty", match="no frames")
    assert not (tmp_path / "o1").exists()
    expect_error(
        capsys,
        ["sequence", "synthetic:flame:8", *SEQ_ARGS, "--out", str(tmp_path / "a" / "b" / "o")],
        "a/b",
        match="does not exist",
    )
    expect_error(
        capsys,
        ["sequence", "synthetic:flame:8", *SEQ_ARGS, "--methods", "median_cut,nosuch", "--out", str(tmp_path / "o2")],
        "nosuch",
    )


# --------------------------------------------------------------------------- subprocesses: the user's real path


def _cli(*args, **kw):
    CASES[LABEL] += 1
    proc = run_cli(*args, timeout=300, **kw)
    return proc


def test_subprocess_bad_inputs_exit_2_without_traceback(tmp_path, bad, good_map):
    """Three representative failures as a user meets them: a truncated EXR, a negative N,
    a lights JSON holding NaN. Process exit code 2, one error line, no traceback."""
    proc = _cli("info", str(bad["truncated_exr"]))
    assert proc.returncode == 2 and "truncated_exr.exr" in error_line(proc.stderr)
    out = tmp_path / "out"
    out.mkdir()
    proc = _cli("sample", str(good_map), "-n", "-3", "--out", str(out / "l.json"))
    assert proc.returncode == 2 and "n = -3" in error_line(proc.stderr)
    proc = _cli(
        "render",
        "--scene",
        "ball",
        "--lights",
        str(bad["lights_nan"]),
        "--out",
        str(out / "i.exr"),
        "--width",
        "4",
        "--height",
        "4",
    )
    assert proc.returncode == 2 and "lights_nan.json" in error_line(proc.stderr)
    assert snapshot(out) == set()


def test_subprocess_a_cpu_user_sees_only_envstrata_lines_on_stderr(tmp_path):
    """No warp CUDA-driver warning, no torch 'No CUDA runtime' line: every stderr line is ours
    (a machine with CUDA prints neither of them anyway)."""
    with_jod = [a for a in SEQ_ARGS if a != "--no-jod"]  # ColorVideoVDP brings in torch's C++-extension helper
    runs = [
        _cli(
            "render",
            "--scene",
            "ball",
            "--ground-truth",
            "synthetic:sky:8",
            "--out",
            str(tmp_path / "gt.exr"),
            "--width",
            "8",
            "--height",
            "8",
            "--no-cache",
        ),
        _cli(
            "sequence",
            "synthetic:flame:8",
            *with_jod,
            "--frames",
            "2",
            "--out",
            str(tmp_path / "seq"),
            "--cache-dir",
            str(tmp_path / "gt"),
        ),
    ]
    for proc in runs:
        assert proc.returncode == 0, proc.stderr[-2000:]
        strange = [line for line in proc.stderr.splitlines() if not line.startswith("envstrata: ")]
        assert not strange, strange


def test_version():
    from cli.main import version

    CASES[LABEL] += 1
    proc = _cli("--version")
    assert proc.returncode == 0 and proc.stdout.strip() == f"envstrata {version()}" and version() == "0.1.0"


def test_subprocess_sequence_skips_a_corrupt_middle_frame(tmp_path):
    frames = write_sequence(tmp_path / "frames", frames=5, corrupt=2, height=8, seed=0)
    out = tmp_path / "out"
    proc = _cli("sequence", str(tmp_path / "frames"), *SEQ_ARGS, "--out", str(out), "--cache-dir", str(tmp_path / "gt"))
    assert proc.returncode == 2, proc.stderr[-2000:]
    line = error_line(proc.stderr)
    assert "1 of 5 frame(s)" in line and "errors.log" in line
    log = (out / "errors.log").read_text().splitlines()
    assert len(log) == 1 and log[0].startswith("frame_0002:") and frames[2].name in log[0]
    with open(out / "metrics.csv", newline="") as fh:
        done = [row["frame"] for row in csv.DictReader(fh)]
    assert done == ["frame_0000", "frame_0001", "frame_0003", "frame_0004"]
    for k in (0, 1, 3, 4):
        assert (out / "lights" / "median_cut" / f"frame_{k:04d}.json").is_file()
    assert not (out / "lights" / "median_cut" / "frame_0002.json").exists()
    assert not [
        p for p in out.rglob("*") if p.name.startswith(".") and p.name != ".envstrata.lock" or p.suffix == ".tmp"
    ], "temp files left"


def test_subprocess_sequence_fail_fast_stops_at_the_corrupt_frame(tmp_path):
    frames = write_sequence(tmp_path / "frames", frames=5, corrupt=2, height=8, seed=0)
    out = tmp_path / "out"
    proc = _cli(
        "sequence",
        str(tmp_path / "frames"),
        *SEQ_ARGS,
        "--fail-fast",
        "--out",
        str(out),
        "--cache-dir",
        str(tmp_path / "gt"),
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert frames[2].name in error_line(proc.stderr)
    done = sorted(p.stem for p in (out / "frames").glob("*.csv"))
    assert "frame_0002" not in done and "frame_0003" not in done and "frame_0004" not in done


def test_every_subcommand_help_ends_with_an_example(capsys):
    from cli.main import SUBCOMMANDS

    for name in SUBCOMMANDS:
        CASES[LABEL] += 1
        with pytest.raises(SystemExit):
            main([name, "--help"])
        text = capsys.readouterr().out
        assert f"example:\n  envstrata {name}" in text, text[-300:]


@pytest.mark.parametrize("command", [["sweep", "rotation"], ["sequence"]])
def test_an_unknown_method_is_refused_before_the_input_is_read(capsys, tmp_path, bad, command):
    line = expect_error(
        capsys,
        [*command, str(bad["truncated_exr"]), "--methods", "median_cut,nosuch", "--out", str(tmp_path / "o")],
        "nosuch",
        match="unknown",
    )
    assert "truncated_exr" not in line and not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "command",
    [["sample", "-n", "4"], ["sequence"], ["sweep", "rotation"], ["bench"], ["paper", "--quick", "--maps"]],
)
def test_a_bad_param_is_refused_before_the_input_is_read(capsys, tmp_path, bad, command):
    out = tmp_path / ("l.json" if command[0] == "sample" else "o")
    argv = [*command, str(bad["truncated_exr"]), "--out", str(out)]
    line = expect_error(capsys, [*argv, "--param", "tmms.placement=middle"], "placement", match="'centre' or 'energy'")
    assert "truncated_exr" not in line and not out.exists()
    line = expect_error(capsys, [*argv, "--param", "nope=1"], "nope", match="has a parameter")
    assert not out.exists()


def test_sample_h_r_alias_is_refused_for_a_method_without_it(capsys, tmp_path, good_map):
    out = tmp_path / "l.json"
    argv = ["sample", str(good_map), "-n", "4", "--method", "median_cut", "--h-r", "0.1", "--out", str(out)]
    expect_error(capsys, argv, "median_cut", match="has a parameter h_r")
    assert not out.exists()
