"""Safe parsing: YAML with safe_load, NPZ without pickles, JSON validated before use,
outputs kept inside the output folder — by audit of the source and by hostile inputs.

The source audit greps every Python file of the project for the unsafe loaders, so a
regression (``yaml.load``, ``allow_pickle=True``, ``pickle.load``, ``torch.load`` without
``weights_only=True``, ``eval``/``exec``, ``shell=True``) fails here with the file and line.
"""

from __future__ import annotations

import inspect
import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline.core import data, hdr_io
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet, read_npz, write_npz
from pipeline.experiments.runner import Runner as SequenceRun
from pipeline.experiments.spec import Frame
from pipeline.experiments.spec import RunSettings as SequenceSettings
from tests.conftest import REPO
from tests.stress import CASES, assert_clear_error, case_counter
from tests.stress.corpus import FLOAT16_MAX, write_bad_files

LABEL = "parsing"
_report = case_counter(LABEL)

SOURCE_DIRS = ("pipeline", "cli", "renderers", "benchmarks")
#: (pattern, why it is unsafe). Each is matched against code with comments and strings kept:
#: a docstring that quotes one of these must be reworded rather than the check weakened.
UNSAFE = [
    (r"\byaml\.load\s*\(", "yaml.load can build arbitrary Python objects: use yaml.safe_load"),
    (r"\byaml\.(unsafe_load|full_load|load_all)\b", "unsafe YAML loader: use yaml.safe_load"),
    (r"Loader\s*=\s*yaml\.(Loader|UnsafeLoader|FullLoader)", "unsafe YAML Loader: use yaml.safe_load"),
    (r"allow_pickle\s*=\s*True", "NPZ/NPY with pickles executes code on load: keep allow_pickle=False"),
    (r"\b(c?[Pp]ickle|marshal|dill|shelve)\.loads?\s*\(", "unpickling runs arbitrary code"),
    (r"(?<![\w.])(eval|exec)\s*\(", "eval/exec of data"),
    (r"shell\s*=\s*True", "a shell command line built from user input"),
]


def _source_files():
    for folder in SOURCE_DIRS:
        yield from sorted((REPO / folder).rglob("*.py"))


def test_source_has_no_unsafe_loaders():
    hits = []
    for path in _source_files():
        CASES[LABEL] += 1  # one case per audited file
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            for pattern, why in UNSAFE:
                if re.search(pattern, line):
                    hits.append(f"{path.relative_to(REPO)}:{number}: {why}: {line.strip()}")
    assert not hits, "unsafe parsing in the source:\n" + "\n".join(hits)


def test_torch_load_always_passes_weights_only():
    hits = []
    for path in _source_files():
        text = path.read_text(encoding="utf-8")
        for match in re.finditer(r"\btorch\.load\s*\(", text):
            CASES[LABEL] += 1
            call = text[match.start() : text.find(")", match.end()) + 1]
            if "weights_only=True" not in call:
                line = text.count("\n", 0, match.start()) + 1
                hits.append(f"{path.relative_to(REPO)}:{line}: torch.load without weights_only=True")
    assert not hits, "\n".join(hits)


def test_np_load_defaults_refuse_pickles():
    """Calls of np.load that omit allow_pickle rely on numpy's default; pin that default."""
    CASES[LABEL] += 1
    assert inspect.signature(np.load).parameters["allow_pickle"].default is False


def test_yaml_manifest_is_parsed_safely(tmp_path, monkeypatch):
    """A manifest with a python/object tag must not run it (yaml.load would)."""
    CASES[LABEL] += 1
    marker = tmp_path / "pwned"
    hostile = tmp_path / "manifest.yaml"
    hostile.write_text(f"maps: !!python/object/apply:os.system ['touch {marker}']\n")
    monkeypatch.setattr(data, "MANIFEST", hostile)
    data.manifest.cache_clear()
    try:
        with pytest.raises(Exception):
            data.manifest()
    finally:
        data.manifest.cache_clear()
    assert not marker.exists(), "the manifest's YAML tag was executed"


# --------------------------------------------------------------------------- lights files


@pytest.fixture(scope="module")
def bad(tmp_path_factory) -> dict[str, Path]:
    return write_bad_files(tmp_path_factory.mktemp("bad"), seed=0)


def test_lights_json_is_validated(bad):
    names = [k for k in bad if k.startswith("lights_") and k != "lights_valid"]
    assert len(names) >= 10
    for name in names:
        CASES[LABEL] += 1
        with pytest.raises(EnvstrataError) as info:
            LightSet.from_json(bad[name])
        message = str(info.value)
        assert bad[name].name in message and "\n" not in message, f"{name}: {message!r}"
    CASES[LABEL] += 1
    assert len(LightSet.from_json(bad["lights_valid"])) == 2


def test_npz_with_a_pickled_array_is_refused(bad):
    CASES[LABEL] += 1
    with pytest.raises(EnvstrataError, match="pickle_npz.npz"):
        read_npz(bad["pickle_npz"])


def test_truncated_npz_is_a_clear_error(bad):
    CASES[LABEL] += 1
    assert_clear_error(lambda: read_npz(bad["truncated_npz"]), "truncated_npz.npz", "read_npz of a truncated .npz")


def test_npz_round_trip_of_extreme_values(tmp_path):
    CASES[LABEL] += 1
    d = torch.tensor([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], dtype=torch.float64)
    p = torch.tensor([[1e30, 1e-30, 0.0], [4.9e-324, 1e300, 1.0]], dtype=torch.float64)
    write_npz(LightSet(d, p, method="stress"), tmp_path / "x.npz")
    back = read_npz(tmp_path / "x.npz")
    assert torch.equal(back.power, p) and torch.equal(back.directions, d)


# --------------------------------------------------------------------------- map files


def test_float16_exr_at_the_float16_maximum_round_trips(tmp_path):
    CASES[LABEL] += 1
    x = torch.full((3, 4, 8), FLOAT16_MAX)
    hdr_io.save(tmp_path / "h.exr", x, half=True)
    assert torch.equal(hdr_io.load(tmp_path / "h.exr"), x)


def test_float16_exr_overflow_is_reported_not_silently_infinite(tmp_path):
    """Values above 65504 become +Inf in a half EXR: reading it back must say so."""
    CASES[LABEL] += 1
    hdr_io.save(tmp_path / "over.exr", torch.full((3, 4, 8), 1e5), half=True)
    with pytest.raises(EnvstrataError, match=r"over\.exr: 32 non-finite"):
        hdr_io.load(tmp_path / "over.exr")
    CASES[LABEL] += 1
    clean = hdr_io.load(tmp_path / "over.exr", sanitize=True)
    assert torch.isfinite(clean).all() and float(clean.abs().max()) == 0.0


def test_denormal_exr_round_trips(tmp_path):
    CASES[LABEL] += 1
    x = torch.full((3, 4, 8), 1e-40)
    hdr_io.save(tmp_path / "d.exr", x)
    assert torch.equal(hdr_io.load(tmp_path / "d.exr"), x)


# --------------------------------------------------------------------------- output folder


def _tiny_settings() -> SequenceSettings:
    return SequenceSettings(
        scene="ball", n=2, methods=["median_cut"], width=4, height=4, gt_resolution=(8, 4), jod=False
    )


def test_corrupt_run_json_is_a_clear_error(tmp_path):
    """A half-written or hand-edited DIR/run.json must not crash a resume with a raw JSONDecodeError."""
    CASES[LABEL] += 1
    out = tmp_path / "out"
    (out / "frames").mkdir(parents=True)
    (out / "run.json").write_text('{"scene": "ball", "n": ')
    assert_clear_error(lambda: SequenceRun(out, _tiny_settings()), "run.json", "a corrupt run.json")


@pytest.mark.parametrize("name", ["../escape", "../../escape", "ABSOLUTE"])
def test_sequence_outputs_stay_inside_the_output_folder(tmp_path, name):
    """Frame names become file names; a name with path parts must be refused or contained.
    (The CLI names frames by file stem, which holds no '/'; library callers name them freely.)"""
    CASES[LABEL] += 1
    out = tmp_path / "a" / "b" / "out"
    out.parent.mkdir(parents=True)
    if name == "ABSOLUTE":  # an absolute path, still under tmp_path so nothing leaks from the test
        name = str(tmp_path / "escape_abs")
    frames = [Frame(name, lambda: torch.ones(3, 4, 8))]
    job = SequenceRun(out, _tiny_settings(), cache_dir=out / "gt")
    try:
        job.run(frames, batch_size=1, progress=False)
    except EnvstrataError:
        pass
    outside = [p for p in tmp_path.rglob("*") if p.is_file() and out not in p.parents]
    assert not outside, f"frame {name!r} wrote outside {out}: {[str(p.relative_to(tmp_path)) for p in outside]}"


def test_lights_json_writes_are_atomic(tmp_path, monkeypatch):
    """A failure while writing must leave neither a partial file nor a temp file."""
    CASES[LABEL] += 1
    lights = LightSet(torch.tensor([[0.0, 1.0, 0.0]]), torch.ones(1, 3))
    target = tmp_path / "l.json"

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(json, "dumps", boom)
    with pytest.raises(RuntimeError):
        lights.to_json(target)
    monkeypatch.undo()
    assert list(tmp_path.iterdir()) == []
