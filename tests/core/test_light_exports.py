"""The USD, glTF and Mitsuba exports of pipeline/core/light_files/: written, read back, and read
independently (pxr, pygltflib, scipy's rotations) to check orientation, units and power."""

import math
import sys

import pytest
import torch

from pipeline.core.envmap import solid_angles, total_power
from pipeline.core.errors import EnvstrataError
from pipeline.core.light_files import (
    check_lights_output,
    export_angles_deg,
    light_rotation,
    read_lights,
    to_mitsuba_xml,
    write_lights,
)
from pipeline.core.lights import LightSet, lights_from_labels
from pipeline.core.lobes import half_power_angle
from pipeline.core.synthetic import sky_with_sun

scipy_rotation = pytest.importorskip("scipy.spatial.transform").Rotation


@pytest.fixture(scope="module")
def sky():
    return sky_with_sun(16)


@pytest.fixture(scope="module")
def tmms_lights(sky):
    """A stratifying sampler's lights: lobes (some finite, as the sun's stays sharp) and strata."""
    from pipeline.samplers import sample

    lights = sample(sky, 12, method="tmms")[0]
    lights.source = {"name": "sky", "pixels_sha256": "ab" * 32}
    assert lights.sharpness is not None and torch.isfinite(lights.sharpness).any()
    return lights


def _extreme_lights() -> LightSet:
    """Directions along and against every axis, and near −Z where the rotation is hardest, one black light."""
    d = torch.tensor(
        [[0, 0, 1], [0, 0, -1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [1e-9, 0, -1], [0.6, 0.0, -0.8]],
        dtype=torch.float64,
    )
    d = d / d.norm(dim=1, keepdim=True)
    power = torch.rand(len(d), 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64) * 4
    power[3] = 0.0
    return LightSet(d, power, method="point")


def test_light_rotation_turns_minus_z_along_minus_d():
    for d in _extreme_lights().directions.tolist():
        x, y, z, w = light_rotation(d)
        shines = scipy_rotation.from_quat([x, y, z, w]).apply([0.0, 0.0, -1.0])  # scipy: (x, y, z, w)
        assert torch.allclose(torch.tensor(shines), -torch.tensor(d, dtype=torch.float64), atol=1e-12), d


@pytest.mark.parametrize("suffix", [".usda", ".usdc", ".gltf", ".glb", ".xml"])
def test_every_export_reads_back_to_the_written_lights(tmp_path, tmms_lights, suffix):
    for lights in (tmms_lights, _extreme_lights()):
        path = tmp_path / f"lights{suffix}"
        write_lights(lights, path)
        back = read_lights(path)
        assert len(back) == len(lights) and back.method == lights.method
        assert torch.allclose(back.directions, lights.directions, rtol=0, atol=1e-12)
        # USD stores intensity and colour as 32-bit floats; glTF and Mitsuba's XML as decimal doubles
        rtol = 1e-6 if suffix.startswith(".usd") else 1e-14
        assert torch.allclose(back.power, lights.power, rtol=rtol, atol=0)
        if lights.sharpness is None:
            assert back.sharpness is None
        else:
            assert torch.allclose(back.sharpness, lights.sharpness, rtol=1e-14)
        if suffix != ".xml":  # the map and sampler parameters travel in the USD layer data and the glTF extras
            assert back.source == lights.source and back.params == lights.params


def test_usd_stage_read_with_pxr_has_one_distant_light_per_light_along_minus_d(tmp_path, sky, tmms_lights):
    from pxr import Gf, Usd, UsdGeom, UsdLux

    write_lights(tmms_lights, tmp_path / "l.usda")
    stage = Usd.Stage.Open(str(tmp_path / "l.usda"))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    prims = [p for p in stage.Traverse() if p.IsA(UsdLux.DistantLight)]
    assert len(prims) == len(tmms_lights) == len(list(stage.Traverse())) - 1  # and /Lights, nothing else
    irradiance = torch.zeros(3, dtype=torch.float64)
    for prim, d, kappa in zip(prims, tmms_lights.directions, tmms_lights.sharpness):
        light = UsdLux.DistantLight(prim)
        shines = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
        shines = shines.TransformDir(Gf.Vec3d(0, 0, -1))
        assert torch.allclose(torch.tensor(list(shines), dtype=torch.float64), -d, atol=1e-12)
        assert light.GetNormalizeAttr().Get() and (light.GetExposureAttr().Get() or 0.0) == 0.0
        colour = torch.tensor(list(light.GetColorAttr().Get()), dtype=torch.float64)
        assert float(colour.max()) == 1.0  # the intensity carries the scale
        irradiance += light.GetIntensityAttr().Get() * colour
        assert light.GetAngleAttr().Get() == pytest.approx(float(half_power_angle(kappa)), rel=1e-6)
    # tmms stratifies: the lights' irradiance adds up to the map's power (float32 attributes)
    assert torch.allclose(irradiance, total_power(sky), rtol=1e-6)


def test_gltf_parsed_with_pygltflib_holds_directional_lights_in_lux(tmp_path, tmms_lights):
    import pygltflib

    write_lights(tmms_lights, tmp_path / "l.glb")
    gltf = pygltflib.GLTF2().load(str(tmp_path / "l.glb"))
    assert "KHR_lights_punctual" in gltf.extensionsUsed
    defs = gltf.extensions["KHR_lights_punctual"]["lights"]
    assert len(defs) == len(gltf.nodes) == len(gltf.scenes[gltf.scene].nodes) == len(tmms_lights)
    for node, d, p in zip(gltf.nodes, tmms_lights.directions, tmms_lights.power):
        light = defs[node.extensions["KHR_lights_punctual"]["light"]]
        assert light["type"] == "directional" and max(light["color"]) == 1.0
        assert torch.allclose(light["intensity"] * torch.tensor(light["color"], dtype=torch.float64), p, rtol=1e-14)
        shines = scipy_rotation.from_quat(node.rotation).apply([0.0, 0.0, -1.0])
        assert torch.allclose(torch.tensor(shines, dtype=torch.float64), -d, atol=1e-12)


def test_gltf_reader_composes_the_node_hierarchy(tmp_path):
    """A light under a parent turned 90° about +X (matrix form), itself turned by a quaternion."""
    import pygltflib

    half = math.sqrt(0.5)
    rx90 = [1, 0, 0, 0, 0, 0, 1, 0, 0, -1, 0, 0, 0, 0, 0, 1]  # column-major: y -> z, z -> -y
    gltf = pygltflib.GLTF2(
        scene=0,
        scenes=[pygltflib.Scene(nodes=[0])],
        nodes=[
            pygltflib.Node(matrix=rx90, children=[1]),
            pygltflib.Node(rotation=[0, half, 0, half], extensions={"KHR_lights_punctual": {"light": 0}}),
        ],
        extensions={"KHR_lights_punctual": {"lights": [{"type": "directional", "intensity": 2.0}]}},
    )
    gltf.save_json(str(tmp_path / "h.gltf"))
    lights = read_lights(tmp_path / "h.gltf")
    # the child's +Z turns to +X about +Y, which the parent's turn about +X leaves; white at intensity 2
    want = scipy_rotation.from_matrix([[1, 0, 0], [0, 0, -1], [0, 1, 0]]) * scipy_rotation.from_quat([0, half, 0, half])
    assert torch.allclose(lights.directions[0], torch.tensor(want.apply([0, 0, 1.0]), dtype=torch.float64), atol=1e-12)
    assert torch.equal(lights.power[0], torch.tensor([2.0, 2.0, 2.0], dtype=torch.float64))
    gltf.extensions["KHR_lights_punctual"]["lights"][0]["type"] = "point"
    gltf.save_json(str(tmp_path / "p.gltf"))
    with pytest.raises(EnvstrataError, match="p.gltf: light 0 is a point light"):
        read_lights(tmp_path / "p.gltf")


def test_a_z_up_usd_stage_is_turned_into_y_up(tmp_path):
    from pxr import Usd, UsdGeom, UsdLux

    stage = Usd.Stage.CreateNew(str(tmp_path / "z.usda"))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    light = UsdLux.DistantLight.Define(stage, "/Sun")  # no transform: shines along −Z, down in a Z-up stage
    light.CreateIntensityAttr(3.0)
    light.CreateExposureAttr(1.0)
    stage.Save()
    back = read_lights(tmp_path / "z.usda")
    assert torch.allclose(back.directions[0], torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64), atol=1e-15)
    assert torch.equal(back.power[0], torch.tensor([6.0, 6.0, 6.0], dtype=torch.float64))  # 3 × 2^1 × white
    assert back.sharpness is None


def test_export_angle_of_lights_without_lobes_is_their_stratum_cone():
    """Two hemispheres: each stratum spans 2π sr, a cone 180° across; point lights are deltas."""
    x = torch.rand(3, 8, 16, generator=torch.Generator().manual_seed(0))
    labels = torch.zeros(8, 16, dtype=torch.int32)
    labels[4:] = 1
    lights = lights_from_labels(x, labels)
    assert export_angles_deg(lights) == pytest.approx(half_power_angle(lights.sharpness).tolist())
    lights.sharpness = None  # as a file before schema 3
    assert float(solid_angles(8, 16)[:4].sum()) == pytest.approx(2 * math.pi)
    assert export_angles_deg(lights) == pytest.approx([180.0, 180.0], abs=1e-6)
    assert export_angles_deg(_extreme_lights()) == [0.0] * len(_extreme_lights())


def test_mitsuba_xml_of_another_tool_reads_its_directional_emitters(tmp_path):
    (tmp_path / "s.xml").write_text(
        '<scene version="3.0.0"><shape type="sphere"/>'
        '<emitter type="directional"><vector name="direction" value="0, -2, 0"/>'
        '<rgb name="irradiance" value="0.5"/></emitter></scene>'
    )
    lights = read_lights(tmp_path / "s.xml")
    assert torch.equal(lights.directions, torch.tensor([[0.0, 1.0, 0.0]], dtype=torch.float64))
    assert torch.equal(lights.power, torch.full((1, 3), 0.5, dtype=torch.float64))
    (tmp_path / "e.xml").write_text('<scene version="3.0.0"><emitter type="envmap"/></scene>')
    with pytest.raises(EnvstrataError, match="e.xml: emitter 0 is of type 'envmap'"):
        read_lights(tmp_path / "e.xml")
    (tmp_path / "bad.xml").write_text("<scene>")
    with pytest.raises(EnvstrataError, match="bad.xml: not a readable Mitsuba scene file"):
        read_lights(tmp_path / "bad.xml")
    assert to_mitsuba_xml(lights).count("<emitter") == 1


def test_an_export_without_its_package_is_refused_in_one_line(tmp_path, monkeypatch, tmms_lights):
    monkeypatch.setitem(sys.modules, "pxr", None)  # import pxr now raises ImportError
    monkeypatch.setitem(sys.modules, "pygltflib", None)
    for name, package in (("l.usda", "usd-core"), ("l.gltf", "pygltflib")):
        with pytest.raises(EnvstrataError, match=f"{name}: .* files need {package}: pip install") as info:
            check_lights_output(tmp_path / name)
        assert "\n" not in str(info.value)
        with pytest.raises(EnvstrataError, match=package):
            write_lights(tmms_lights, tmp_path / name)
        assert not (tmp_path / name).exists()
    with pytest.raises(EnvstrataError, match="unknown output type '.txt'"):
        check_lights_output(tmp_path / "l.txt")


@pytest.mark.parametrize("name, message", [
    ("bad.usda", "not a readable USD stage (.*is not a valid usda layer)"),
    ("bad.gltf", "not a readable glTF file"),
    ("bad.glb", "not a readable glTF file"),
    ("none.usda", "holds no UsdLux DistantLight"),
])  # fmt: skip
def test_a_damaged_or_empty_export_is_one_line_naming_it(tmp_path, name, message):
    (tmp_path / name).write_text("#usda 1.0\n" if name == "none.usda" else "garbage")
    with pytest.raises(EnvstrataError, match=f"{name}: {message}") as info:
        read_lights(tmp_path / name)
    assert "\n" not in str(info.value)
