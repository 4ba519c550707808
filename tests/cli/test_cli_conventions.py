"""The conventions every subcommand keeps: help on every flag, -v/-q on both sides of the subcommand,
--method and --methods as aliases, one --material syntax, results on stdout and diagnostics on stderr
(every written path printed), a note for a --seed that changes nothing, and ``render --lights``
reading every lights format."""

from __future__ import annotations

import argparse
import logging

import numpy as np
import OpenImageIO as oiio
import pytest

from cli.main import SUBCOMMANDS, build_parser, main
from tests.conftest import run_cli


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


@pytest.fixture(scope="module")
def parser():
    return build_parser()


def test_every_flag_of_every_subcommand_has_help(parser):
    missing = []
    for name, sub in {"(top level)": parser, **_subparsers(parser)}.items():
        for action in sub._actions:
            if isinstance(action, (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)):
                continue
            if not action.help or action.help == argparse.SUPPRESS:
                missing.append(f"{name} {'/'.join(action.option_strings) or action.dest}")
    assert not missing, missing
    assert set(_subparsers(parser)) == set(SUBCOMMANDS)


@pytest.mark.parametrize("argv", [["-v", "methods"], ["methods", "-v"], ["methods", "--verbose"]])
def test_verbose_works_before_and_after_the_subcommand(parser, argv):
    args = parser.parse_args(argv)
    assert args.verbose and not args.quiet


def test_quiet_after_the_subcommand_and_neither_by_default(parser):
    args = parser.parse_args(["sequence", "--out", "x", "-q"])
    assert args.quiet and not args.verbose
    args = parser.parse_args(["sequence", "--out", "x"])
    assert not args.quiet and not args.verbose


def test_verbose_and_quiet_together_are_refused(capsys):
    assert main(["-v", "methods", "-q"]) == 2
    assert "-v and -q contradict" in capsys.readouterr().err


def test_method_and_methods_are_aliases_on_every_command_that_samples(parser):
    commands = {
        "sample": (["synthetic:sky"], "method"),
        "sequence": (["--out", "x"], "methods"),
        "sweep": (["rotation", "grace", "--out", "x"], "methods"),
        "bench": (["--out", "x"], "methods"),
    }
    for command, (rest, dest) in commands.items():
        for flag in ("--method", "--methods"):
            args = parser.parse_args([command, *rest, flag, "median_cut"])
            assert getattr(args, dest) == "median_cut", (command, flag)


def test_one_material_syntax(parser, capsys, tmp_path):
    seen = {}
    for name, sub in _subparsers(parser).items():
        for action in sub._actions:
            if "--material" in action.option_strings:
                seen[name] = (action.metavar, action.default, action.choices)
    assert {"render", "sequence", "sweep", "score"} <= set(seen)
    assert set(seen.values()) == {("diffuse|phong", "diffuse", None)}, seen
    for command in (["render", "--lights", "l.json"], ["sequence", "synthetic:flame:8"]):
        argv = [*command, "--scene", "ball", "--out", str(tmp_path / "o.exr"), "--material", "banana"]
        assert main(argv) == 2
        errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("envstrata: error:")]
        assert len(errors) == 1 and "unknown material 'banana'; use diffuse or phong" in errors[0], command


def test_a_seed_for_deterministic_methods_is_noted_not_refused(capsys, caplog, tmp_path):
    out = tmp_path / "l.json"
    with caplog.at_level(logging.WARNING, logger="envstrata"):
        assert main(["sample", "synthetic:sky:8", "-n", "4", "--seed", "3", "--out", str(out)]) == 0
    assert "--seed 3 changes nothing: tmms is deterministic" in caplog.text and out.exists()
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="envstrata"):
        assert main(["sample", "synthetic:sky:8", "-n", "4", "--seed", "3", "--method", "hsw", "--out", str(out)]) == 0
    assert "--seed" not in caplog.text


def test_sample_of_a_batch_prints_its_shared_time_once(capsys, tmp_path):
    assert (
        main(["sample", "synthetic:flame:8", "-n", "4", "--method", "median_cut", "--out", str(tmp_path / "l.json")])
        == 0
    )
    lines = capsys.readouterr().out.splitlines()
    frames = [line for line in lines if " lights -> " in line]
    assert len(frames) == 24 and not any(" s)" in line for line in frames)  # no frame claims the batch's time
    assert lines[-1].startswith("24 frames sampled together in ") and "a frame, an equal share" in lines[-1]


def test_render_prints_every_written_path_on_stdout(tmp_path):
    run = run_cli("sample", "synthetic:sky:8", "-n", "4", "--out", str(tmp_path / "l.json"))
    assert run.returncode == 0 and run.stdout.startswith("sky: 4 lights -> ")
    out = tmp_path / "r.exr"
    run = run_cli("render", "--scene", "ball", "--lights", str(tmp_path / "l.json"), "--out", str(out), "--png",
                  "--width", "16", "--height", "16")  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert run.stdout.splitlines() == [
        f"{out}: ball lit by 4 lights from {tmp_path / 'l.json'}, 16x16",
        f"{tmp_path / 'r.png'}: its tone-mapped PNG",
    ]
    assert out.exists() and (tmp_path / "r.png").exists()
    assert all(line.startswith("envstrata: ") for line in run.stderr.splitlines())


def test_render_reads_every_lights_format_to_the_same_image(capsys, tmp_path):
    from pipeline.core.light_files import read_lights, write_lights

    assert main(["sample", "synthetic:sky:8", "-n", "6", "--out", str(tmp_path / "l.json")]) == 0
    lights = read_lights(tmp_path / "l.json")
    images = {}
    for suffix in (".json", ".npz", ".xml", ".usda", ".usdc", ".gltf", ".glb"):
        path = tmp_path / f"l{suffix}"
        if suffix != ".json":
            write_lights(lights, path)
        out = tmp_path / f"r{suffix.replace('.', '_')}.exr"
        argv = [
            "render",
            "--scene",
            "ball",
            "--lights",
            str(path),
            "--out",
            str(out),
            "--width",
            "12",
            "--height",
            "12",
        ]
        assert main([*argv, "--light-model", "lobe"]) == 0, suffix
        images[suffix] = oiio.ImageBuf(str(out)).get_pixels(oiio.FLOAT)
    for suffix, image in images.items():  # USD's float32 power: a relative 1e-7
        assert np.allclose(image, images[".json"], rtol=1e-5, atol=0), suffix
