"""data_manifest.yaml and pipeline.core.data.resolve."""

import hashlib
import shutil

import pytest

from pipeline.core import data
from pipeline.core.errors import DataError

from tests.conftest import require_data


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
