"""The scene registry: a scene module written at test time, in a folder of ``renderers.scenes.__path__``
or named by an ``envstrata.scenes`` entry point, is a scene of ``get_scene`` and of ``--scene``."""

from __future__ import annotations

import os
import sys
import textwrap

import numpy as np
import OpenImageIO as oiio
import pytest

from pipeline.core import plugins
from pipeline.core.synthetic import sky_with_sun
from renderers import ground_truth, scenes
from renderers.scenes import base
from tests.conftest import REPO, run_cli

#: A scene module as a plug-in author writes it: one box standing on the ground.
SOURCE = textwrap.dedent(
    '''
    """A 1 m box on the ground."""

    from renderers.camera import Camera
    from renderers.primitives import box
    from renderers.scenes import register
    from renderers.scenes.base import scene_from_parts


    def build_crate(seed=0):
        camera = Camera(eye=(2.0, 1.5, 3.0), target=(0.0, 0.5, 0.0), fov_deg=40.0)
        return scene_from_parts("crate", [box((0.0, 0.5, 0.0), (1.0, 1.0, 1.0))], camera, seed=seed)


    register("crate", build_crate)
    '''
)


@pytest.fixture
def isolated_registry(monkeypatch):
    scenes.registered_scenes()
    monkeypatch.setattr(base, "_REGISTRY", dict(base._REGISTRY))
    monkeypatch.setattr(plugins, "_GROUPS_LOADED", set())
    base._cached.cache_clear()
    yield
    base._cached.cache_clear()
    for module in [m for m in sys.modules if m.endswith("crate_scene")]:
        del sys.modules[module]


def test_the_built_in_scenes_in_their_order():
    assert scenes.scene_names() == ("ball", "girl", "tableset", "tree")
    assert scenes.scene_help() == "ball, girl, tableset, tree or a mesh file (.obj, .ply)"


def test_a_scene_module_in_a_folder_of_the_package_path_is_a_scene(tmp_path, monkeypatch, isolated_registry):
    (tmp_path / "crate_scene.py").write_text(SOURCE)
    with pytest.raises(Exception, match="unknown scene 'crate'"):
        scenes.get_scene("crate")
    monkeypatch.setattr(scenes, "__path__", [*scenes.__path__, str(tmp_path)])
    assert scenes.scene_names()[-1] == "crate" and "crate" in scenes.scene_help()
    crate = scenes.get_scene("crate")
    assert crate.triangle_count == 12 and crate.ground
    np.testing.assert_allclose(crate.bounds()[0], (-0.5, 0.0, -0.5), atol=1e-6)


@pytest.mark.slow  # over ~10 s on a loaded 2-core machine: not in make test-fast
def test_a_scene_plugin_is_rendered_by_the_command_line(tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    (site / "crate_scene.py").write_text(SOURCE)
    dist = site / "crate_scene-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: crate-scene\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[{base.ENTRY_POINT_GROUP}]\ncrate = crate_scene\n")
    env = {"PYTHONPATH": os.pathsep.join((str(site), str(REPO)))}
    out = tmp_path / "gt.exr"
    args = ["--ground-truth", "synthetic:sky:8", "--gt-resolution", "full", "--width", "8", "--height", "8"]
    done = run_cli("render", "--scene", "crate", *args, "--out", str(out), "--cache-dir", str(tmp_path / "c"), env=env)
    assert done.returncode == 0, done.stderr
    sys.path.insert(0, str(site))
    try:
        import crate_scene

        crate = crate_scene.build_crate()
        wanted, _ = ground_truth(crate, sky_with_sun(8), resolution="full", width=8, height=8, cache=False)
    finally:
        sys.path.remove(str(site))
        del sys.modules["crate_scene"]
    image = oiio.ImageBuf(str(out)).get_pixels(oiio.FLOAT)[..., :3]
    assert wanted.max() > 0
    np.testing.assert_allclose(image, wanted.cpu().numpy(), rtol=1e-3, atol=1e-6)  # EXR: half floats
