"""data_manifest.yaml and pipeline.core.data.resolve."""

import hashlib
import os
import shutil
import subprocess
import sys
import zipfile

import pytest

from pipeline.core import data
from pipeline.core.errors import DataError
from tests.conftest import REPO, require_data


def test_manifest_lists_every_shared_map_with_licence_and_source():
    entries = data.manifest()
    assert len(entries) == 13
    for entry in entries.values():
        assert len(entry.sha256) == 64 and entry.licence and entry.source.startswith("http")
    assert len(data.names((1024, 512))) == 8 and len(data.names((256, 128))) == 5


def test_resolve_finds_and_verifies_every_map():
    root = require_data()
    for name, entry in data.manifest().items():
        path = data.resolve(name)
        assert path == root / entry.file
        assert hashlib.sha256(path.read_bytes()).hexdigest() == entry.sha256


def test_missing_variable_says_what_to_set(monkeypatch):
    monkeypatch.delenv(data.ENV_VAR, raising=False)
    with pytest.raises(DataError, match="set ENVSTRATA_DATA"):
        data.resolve("grace")


def test_missing_file_and_wrong_checksum(tmp_path, monkeypatch):
    monkeypatch.setenv(data.ENV_VAR, str(tmp_path))
    with pytest.raises(DataError, match="missing; download it from"):
        data.resolve("grace")
    entry = data.manifest()["grace"]
    (tmp_path / entry.file).parent.mkdir(parents=True)
    (tmp_path / entry.file).write_bytes(b"not the map")
    with pytest.raises(DataError, match="sha256"):
        data.resolve("grace")


def test_unknown_name():
    with pytest.raises(DataError, match="not in data_manifest.yaml"):
        data.resolve("nowhere")


@pytest.mark.slow  # over ~10 s on a loaded 2-core machine: not in make test-fast
def test_a_wheel_carries_the_manifest_and_the_bvh_source(tmp_path):
    """Build the wheel from a copy of the sources, and read the manifest from the installed copy."""
    source = tmp_path / "source"
    source.mkdir()
    for name in ("pyproject.toml", "README.md", "data_manifest.yaml"):
        shutil.copy2(REPO / name, source / name)
    for package in ("pipeline", "renderers", "cli"):
        shutil.copytree(REPO / package, source / package, symlinks=True, ignore=shutil.ignore_patterns("__pycache__"))
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path),
            str(source),
        ],
        check=True,
        capture_output=True,
        timeout=300,
    )
    (wheel,) = tmp_path.glob("envstrata-*.whl")
    installed = tmp_path / "installed"
    with zipfile.ZipFile(wheel) as archive:
        assert archive.read("pipeline/core/data_manifest.yaml") == (REPO / "data_manifest.yaml").read_bytes()
        assert archive.read("renderers/bvh_packet.cpp") == (REPO / "renderers" / "bvh_packet.cpp").read_bytes()
        archive.extractall(installed)
    code = (
        "from pipeline.core import data; import renderers.bvh; "
        "print(data.MANIFEST.is_relative_to(sys.argv[1]), len(data.manifest()))"
    )
    env = dict(os.environ, PYTHONPATH=str(installed))  # ahead of the editable install's finder
    out = subprocess.run(
        [sys.executable, "-c", "import sys; " + code, str(installed)],
        cwd=tmp_path,
        env=env,
        check=True,
        capture_output=True,
        text=True,
        timeout=300,
    ).stdout.split()
    assert out == ["True", str(len(data.manifest()))]
