"""lights_from_labels against direct sums and its fallbacks, NPZ round trip, Mitsuba / pbrt snippets."""

import re
import xml.etree.ElementTree as ET

import pytest
import torch

from pipeline.core.envmap import directions, directions_to_pixels, solid_angles, total_power
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet, lights_from_labels, read_npz, to_mitsuba_xml, to_pbrt, write_npz


def _map_and_labels():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(3, 8, 16, generator=g) * 5
    labels = torch.zeros(8, 16, dtype=torch.int32)
    labels[:, 8:] = 1
    labels[:4, 14:] = 2
    labels[:4, :2] = 2  # stratum 2 straddles the seam
    # stratum 3: a C shape whose mean direction falls outside it
    labels[5:8, 2:7] = 3
    labels[6, 3:7] = 0
    return x, labels


def test_power_and_directions_match_direct_sums():
    x, labels = _map_and_labels()
    lights = lights_from_labels(x, labels)
    om = solid_angles(8, 16)
    d = directions(8, 16, dtype=torch.float64)
    for k in range(4):
        m = labels == k
        want = (x.double() * om)[:, m].sum(1)
        assert torch.allclose(lights.power[k], want, rtol=1e-12)
        mean = (d[m] * om[m][:, None]).sum(0)
        mean = mean / mean.norm()
        row, col = directions_to_pixels(lights.directions[k], 8, 16)
        assert labels[row, col] == k  # the light sits inside its stratum
        if labels[directions_to_pixels(mean, 8, 16)] == k:
            assert torch.allclose(lights.directions[k], mean, atol=1e-12)
        else:  # outside: the stratum's pixel closest to the mean
            best = (d[m] @ mean).max()
            assert torch.isclose(lights.directions[k] @ mean, best, atol=1e-12)
    assert torch.allclose(lights.power.sum(0), total_power(x), rtol=1e-12)
    # the seam-straddling stratum's light is near φ = 0, not on the far side
    assert lights.directions[2][2] < 0


def test_whole_sphere_stratum_gets_a_finite_direction():
    x = torch.ones(3, 4, 8)
    x[:, 1, 2] = 100.0
    lights = lights_from_labels(x, torch.zeros(4, 8, dtype=torch.int32))
    assert torch.isfinite(lights.directions).all() and abs(lights.directions.norm() - 1) < 1e-12


def test_a_black_stratum_falls_back_to_its_centre_or_its_area_centroid():
    x, labels = _map_and_labels()
    x[:, labels == 3] = 0.0  # the C-shaped stratum has no energy centroid
    centre = lights_from_labels(x, labels, placement="centre")
    by_centre = lights_from_labels(x, labels, placement="energy", fallback="centre")
    by_area = lights_from_labels(x, labels, placement="energy", fallback="area")
    assert torch.equal(by_centre.directions[3], centre.directions[3])  # moved inside the stratum
    om, d = solid_angles(8, 16), directions(8, 16, dtype=torch.float64)
    mean = (d[labels == 3] * om[labels == 3][:, None]).sum(0)
    assert torch.allclose(by_area.directions[3], mean / mean.norm(), atol=1e-12)  # the mean as it is
    assert torch.equal(by_area.directions[:3], by_centre.directions[:3])  # lit strata: their energy centroid


def test_a_stratum_without_pixels_needs_an_empty_direction():
    x, labels = _map_and_labels()
    with pytest.raises(EnvstrataError, match="1 of 5 regions hold no pixel"):
        lights_from_labels(x, labels, placement="energy", fallback="area", count=5)
    up = torch.tensor([[0.0, 1.0, 0.0]] * 5, dtype=torch.float64)
    lights = lights_from_labels(x, labels, placement="energy", fallback="area", count=5, empty=up)
    assert torch.equal(lights.directions[4], up[4]) and torch.equal(
        lights.power[4], torch.zeros(3, dtype=torch.float64)
    )


def test_given_directions_are_kept_and_only_power_is_summed():
    x, labels = _map_and_labels()
    chosen = directions(8, 16, dtype=torch.float64)[0, :4]
    lights = lights_from_labels(x, labels, "structured", directions=chosen, params={"levels": 5})
    assert torch.equal(lights.directions, chosen) and lights.params == {"levels": 5}
    assert torch.equal(lights.power, lights_from_labels(x, labels).power)


def test_npz_round_trip(tmp_path):
    x, labels = _map_and_labels()
    lights = lights_from_labels(x, labels, method="tmms")
    lights.params = {"h_s": 3.0}
    lights.timing_s = {"merge": 0.1}
    write_npz(lights, tmp_path / "l.npz")
    back = read_npz(tmp_path / "l.npz")
    assert torch.equal(back.directions, lights.directions) and torch.equal(back.power, lights.power)
    assert torch.equal(back.labels, lights.labels)
    assert back.params == {"h_s": 3.0} and back.timing_s == {"merge": 0.1} and back.method == "tmms"
    assert (back.width, back.height) == (16, 8)


def test_npz_bad_file_is_a_clear_error(tmp_path):
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(EnvstrataError, match="bad.npz"):
        read_npz(tmp_path / "bad.npz")
    with pytest.raises(EnvstrataError, match="no such"):
        read_npz(tmp_path / "missing.npz")


def test_mitsuba_snippet_parses_and_points_away_from_the_light():
    lights = LightSet(
        torch.tensor([[0.0, 1.0, 0.0], [0.6, 0.0, -0.8]], dtype=torch.float64),
        torch.tensor([[1.0, 2.0, 3.0], [0.5, 0.5, 0.5]], dtype=torch.float64),
    )
    root = ET.fromstring(to_mitsuba_xml(lights))
    assert root.tag == "scene" and root.get("version") == "3.0.0"  # a file Mitsuba loads or <include>s
    emitters = root.findall("emitter")
    assert len(root) == len(emitters)  # emitters only
    assert len(emitters) == 2 and all(e.get("type") == "directional" for e in emitters)
    v = emitters[1].find("vector")
    assert [float(v.get(a)) for a in "xyz"] == [-0.6, -0.0, 0.8]
    assert emitters[0].find("rgb").get("value") == "1.0, 2.0, 3.0"


def test_pbrt_snippet():
    lights = LightSet(
        torch.tensor([[0.0, 1.0, 0.0]], dtype=torch.float64), torch.tensor([[1.0, 2.0, 3.0]], dtype=torch.float64)
    )
    lines = [line for line in to_pbrt(lights).splitlines() if line.startswith("LightSource")]
    assert len(lines) == 1
    groups = [[float(v) for v in g.split()] for g in re.findall(r"\[([^\]]*)\]", lines[0])]
    assert groups == [[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [1.0, 2.0, 3.0]]  # from, to, L
    assert '"distant"' in lines[0]


def test_pbrt_header_names_the_frame_and_the_z_up_transform():
    lights = LightSet(
        torch.tensor([[0.0, 1.0, 0.0]], dtype=torch.float64), torch.tensor([[1.0, 1.0, 1.0]], dtype=torch.float64)
    )
    text = to_pbrt(lights)
    assert "+Y up" in text
    angle, *axis = (float(v) for v in re.search(r"Rotate ([-\d.]+) ([-\d.]+) ([-\d.]+) ([-\d.]+)", text).groups())
    # Rodrigues' rotation of this frame's up (+Y) by the transform the header gives: +Z, as a +Z-up scene needs.
    k = torch.tensor(axis, dtype=torch.float64) / torch.tensor(axis, dtype=torch.float64).norm()
    v = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
    a = torch.deg2rad(torch.tensor(angle, dtype=torch.float64))
    up = v * torch.cos(a) + torch.linalg.cross(k, v) * torch.sin(a) + k * (k @ v) * (1 - torch.cos(a))
    assert torch.allclose(up, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64), atol=1e-12)


def test_json_is_versioned_and_keeps_the_strata(tmp_path):
    import json

    from pipeline.core.lights import SCHEMA, SCHEMA_VERSION

    x, labels = _map_and_labels()
    lights = lights_from_labels(x, labels, method="tmms")
    lights.params = {"h_s": 3.0}
    lights.source = {"name": "test", "pixels_sha256": "ab" * 32}
    lights.to_json(tmp_path / "l.json")
    raw = json.loads((tmp_path / "l.json").read_text())
    assert raw["schema"] == SCHEMA == "envstrata.lights" and raw["version"] == SCHEMA_VERSION == 4
    assert "towards" in raw["units"]["directions"] and "solid angle" in raw["units"]["power"]
    assert raw["map"] == {"name": "test", "pixels_sha256": "ab" * 32} and raw["method"] == "tmms"
    assert raw["params"] == {"h_s": 3.0}
    back = LightSet.from_json(tmp_path / "l.json")
    assert torch.equal(back.labels, labels.to(torch.int32))  # the strata survive JSON, as they do NPZ
    assert torch.equal(back.directions, lights.directions) and torch.equal(back.power, lights.power)
    assert back.source == lights.source
    write_npz(lights, tmp_path / "l.npz")
    assert read_npz(tmp_path / "l.npz").source == lights.source
    # run-length encoding, checked by hand on the first row: labels 2 2 0 0 0 0 0 0 1 1 1 1 1 1 2 2
    assert raw["labels"]["runs"][:6] == [2, 2, 0, 6, 1, 6]


def test_a_version_1_file_is_still_read_and_a_future_one_is_refused(tmp_path):
    import json

    legacy = {
        "method": "old",
        "n": 1,
        "width": 4,
        "height": 2,
        "directions": [[0.0, 1.0, 0.0]],
        "power": [[1.0, 1.0, 1.0]],
        "params": {},
        "timing_s": {},
    }
    (tmp_path / "v1.json").write_text(json.dumps(legacy))
    assert LightSet.from_json(tmp_path / "v1.json").method == "old"
    (tmp_path / "v5.json").write_text(json.dumps({**legacy, "schema": "envstrata.lights", "version": 5}))
    with pytest.raises(EnvstrataError, match="v5.json: lights schema version 5; this envstrata reads versions 1 to 4"):
        LightSet.from_json(tmp_path / "v5.json")
    (tmp_path / "other.json").write_text(json.dumps({**legacy, "schema": "something.else", "version": 1}))
    with pytest.raises(EnvstrataError, match="not an envstrata lights file"):
        LightSet.from_json(tmp_path / "other.json")


def test_read_lights_takes_json_and_npz_by_content(tmp_path):
    from pipeline.core.lights import read_lights

    x, labels = _map_and_labels()
    lights = lights_from_labels(x, labels, method="tmms")
    lights.to_json(tmp_path / "a.json")
    write_npz(lights, tmp_path / "b.npz")
    for name in ("a.json", "b.npz"):
        back = read_lights(tmp_path / name)
        assert torch.equal(back.power, lights.power) and torch.equal(back.labels, lights.labels)
    with pytest.raises(EnvstrataError, match="c.pbrt: an export for pbrt"):
        read_lights(tmp_path / "c.pbrt")


def test_a_version_3_map_sha256_is_read_as_pixels_sha256(tmp_path):
    """Schema 4 renamed map.sha256 (the pixels' hash, not the file's) to pixels_sha256; older files still read."""
    import json

    x, labels = _map_and_labels()
    lights = lights_from_labels(x, labels, method="tmms")
    lights.source = {"name": "test", "pixels_sha256": "cd" * 32}
    raw = lights.to_dict()
    raw.update(version=3, map={"name": "test", "sha256": "cd" * 32})
    (tmp_path / "v3.json").write_text(json.dumps(raw))
    assert LightSet.from_json(tmp_path / "v3.json").source == {"name": "test", "pixels_sha256": "cd" * 32}


def test_print_of_a_light_set_is_one_line():
    from pipeline.core.lobes import concentration

    x, labels = _map_and_labels()
    lights = lights_from_labels(x, labels, method="tmms")
    lights.source = {"name": "grace", "pixels_sha256": "ab" * 32}
    lights.sharpness = torch.tensor([2.0, float("inf"), 5.0, float(concentration(torch.tensor(0.5)))])
    text = repr(lights)
    total = ", ".join(f"{v:.4g}" for v in total_power(x).tolist())
    assert "\n" not in text and len(text) < 200
    assert text == f"LightSet(4 lights, power=({total}), map=grace, method=tmms, lobes: 3, strata 16x8)"
    assert str(lights) == text
