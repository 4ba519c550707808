"""pipeline/experiments/result_folder.py: the layout of a result folder and its rows."""

import csv

import numpy as np
import pytest

from pipeline.core.errors import EnvstrataError
from pipeline.experiments.result_folder import COLUMNS, ResultFolder


def test_rows_as_written_are_the_rows_as_read_back(tmp_path):
    folder = ResultFolder(tmp_path / "run")
    folder.create({"scene": "ball"})
    rows = [
        {"frame": "a,b", "method": "tmms", "n": 4, "ssim": "0.5", "flicker": None, "map": "sky"},
        {"frame": "a,b", "method": "mcis", "n": 5, "angle": "10.0000"},
    ]
    written = folder.write_rows("a,b", rows)
    assert written == folder.read_rows("a,b")
    assert list(written[0]) == [*COLUMNS, "flicker", "map", "angle"]


def test_metrics_csv_puts_the_standard_columns_first_and_fills_gaps(tmp_path):
    folder = ResultFolder(tmp_path)
    folder.write_metrics([{"map": "sky", "frame": "f", "method": "m", "n": "3"}, {"frame": "g", "extra": "x"}])
    text = folder.metrics_csv.read_text()
    assert text.splitlines()[0] == ",".join([*COLUMNS, "map", "extra"])
    assert text.splitlines()[2] == "g" + "," * (len(COLUMNS) + 1) + "x"
    assert folder.read_metrics() == list(csv.DictReader(open(folder.metrics_csv, newline="")))


def test_a_frame_is_complete_only_when_its_manifest_matches_all_its_files(tmp_path):
    folder = ResultFolder(tmp_path)
    folder.create({})
    folder.write_rows("f", [{"frame": "f"}])
    folder.write_renders("f", b"npz")
    folder.write_input_record("f", {"sha256": "0"})
    folder.lights_json("tmms", "f").parent.mkdir(parents=True)
    folder.lights_json("tmms", "f").write_text("{}")
    assert not folder.is_complete("f", ["tmms"])  # every file there, but no manifest yet
    assert "without a manifest" in folder.damage("f", ["tmms"])
    folder.write_manifest("f", folder.frame_files("f", ["tmms"]))
    assert folder.is_complete("f", ["tmms"]) and not folder.is_complete("f", ["tmms"], chained=["tmms"])
    folder.state_npz("tmms", "f").write_bytes(b"")
    folder.write_manifest("f", folder.frame_files("f", ["tmms"], chained=["tmms"]))
    assert folder.is_complete("f", ["tmms"], chained=["tmms"])
    assert folder.frames_with_rows() == ["f"]
    folder.lights_json("tmms", "f").write_text("[]")  # same size, other bytes
    assert ResultFolder(tmp_path).damage("f", ["tmms"]) == "lights/tmms/f.json differs from its manifest (sha256)"
    assert ResultFolder(tmp_path).damage("g", ["tmms"]) == ""  # nothing of it written


def test_renders_round_trip_and_a_frame_without_them_has_none(tmp_path):
    import io

    folder = ResultFolder(tmp_path)
    folder.create({})
    buffer = io.BytesIO()
    renders, gt, mask = np.ones((2, 3, 4, 3), np.float32), np.zeros((3, 4, 3), np.float32), np.eye(3, 4, dtype=bool)
    np.savez_compressed(buffer, methods=np.array(["a", "b"]), renders=renders, gt=gt, mask=mask)
    folder.write_renders("f", buffer.getvalue())
    methods, r, g, m = folder.read_renders("f")
    assert methods == ["a", "b"] and np.array_equal(r, renders) and np.array_equal(g, gt) and np.array_equal(m, mask)
    assert folder.read_renders("other") is None


def test_other_settings_and_a_damaged_run_json_are_refused(tmp_path):
    folder = ResultFolder(tmp_path / "run")
    folder.check_settings({"n": 1})  # nothing there yet: fine, and nothing written
    assert not folder.root.exists()
    folder.create({"n": 1})
    folder.check_settings({"n": 1})
    with pytest.raises(EnvstrataError, match=r"other settings \(n\)"):
        folder.check_settings({"n": 2})
    # A run.json of an older envstrata, without the scene's fingerprint, cannot be checked.
    with pytest.raises(EnvstrataError, match="older envstrata"):
        folder.check_settings({"n": 1, "inputs": {"scene": "ball-0"}})
    folder.run_json.write_text("{")
    with pytest.raises(EnvstrataError, match="not valid JSON"):
        folder.check_settings({"n": 1})
