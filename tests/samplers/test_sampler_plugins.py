"""An open registry: a sampler module written at test time, found by the two public discovery
mechanisms (a folder of ``pipeline.samplers.__path__``, an ``envstrata.samplers`` entry point), shows
up in ``methods()``, the experiments' method lists, ``envstrata methods``, ``sequence``'s default
``--methods`` and the report, with no other edit."""

from __future__ import annotations

import importlib
import json
import os
import sys
import textwrap

import pytest
import torch

from pipeline import samplers
from pipeline.core import plugins
from pipeline.core.envmap import total_power
from pipeline.core.synthetic import sky_with_sun
from pipeline.experiments.paper import paper_methods, sweep_methods
from pipeline.experiments.spec import compared_methods
from pipeline.samplers import base
from tests.conftest import REPO, run_cli

NAME = "brightest"
#: A sampler module as a plug-in author writes it: the n brightest pixels, rescaled to the map's power.
SOURCE = textwrap.dedent(
    '''
    """The n brightest pixels of the map, each a light, rescaled to the map's power."""

    from pipeline.core.lights import pixel_lights
    from pipeline.samplers import NoParams, register


    def sample_brightest(batch, n, *, seed=0, params=None):
        out = []
        for frame in batch.radiance:
            every = pixel_lights(frame, method="brightest")
            keep = every.power.sum(1).argsort(descending=True)[:n]
            power = every.power[keep] * (every.power.sum(0) / every.power[keep].sum(0).clamp_min(1e-300))
            out.append(type(every)(every.directions[keep], power, method="brightest"))
        return out


    register("brightest", sample_brightest, NoParams, description="the n brightest pixels", reference="a test")
    '''
)


@pytest.fixture
def isolated_registry(monkeypatch):
    """The registry as it is, restored (and the plug-in module forgotten) after the test."""
    base.methods()
    monkeypatch.setattr(base, "_REGISTRY", dict(base._REGISTRY))
    monkeypatch.setattr(plugins, "_GROUPS_LOADED", set())  # the entry points read again, then forgotten
    yield
    for module in [m for m in sys.modules if m.endswith("brightest_plugin")]:
        del sys.modules[module]


def _entry_point_dist(root):
    """``root`` holding the module and an installed distribution whose entry point names it."""
    root.mkdir(exist_ok=True)
    (root / "brightest_plugin.py").write_text(SOURCE)
    dist = root / "brightest_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: brightest-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[{base.ENTRY_POINT_GROUP}]\n{NAME} = brightest_plugin\n")
    return root


def _check_listed_and_usable():
    assert NAME in samplers.methods() and list(samplers.methods())[-1] == NAME  # no rank: listed last
    assert compared_methods()[-1] == NAME and compared_methods(temporal=True)[-1] == NAME
    assert sweep_methods()[-1] == NAME and NAME not in paper_methods()
    x = sky_with_sun(16)
    lights = samplers.sample(x, 5, method=NAME)[0]
    assert len(lights) == 5 and lights.method == NAME
    assert torch.allclose(lights.power.sum(0), total_power(x), rtol=1e-12)


def test_a_module_in_a_folder_of_the_package_path_is_registered(tmp_path, monkeypatch, isolated_registry):
    (tmp_path / "brightest_plugin.py").write_text(SOURCE)
    assert NAME not in samplers.methods()
    monkeypatch.setattr(samplers, "__path__", [*samplers.__path__, str(tmp_path)])
    _check_listed_and_usable()


def test_an_entry_point_of_an_installed_distribution_is_registered(tmp_path, monkeypatch, isolated_registry):
    monkeypatch.syspath_prepend(str(_entry_point_dist(tmp_path)))
    importlib.invalidate_caches()
    _check_listed_and_usable()


@pytest.mark.slow  # over ~10 s on a loaded 2-core machine: not in make test-fast
def test_a_plugin_sampler_reaches_the_command_line_and_the_report(tmp_path):
    env = {"PYTHONPATH": os.pathsep.join((str(_entry_point_dist(tmp_path / "site")), str(REPO)))}
    listing = run_cli("methods", env=env)
    assert listing.returncode == 0, listing.stderr
    assert listing.stdout.splitlines()[-2].startswith(NAME)
    out = tmp_path / "run"
    small = ["synthetic:flame:8", "--frames", "1", "--scene", "ball", "-n", "4", "--width", "8", "--height", "8"]
    done = run_cli("sequence", *small, "--no-jod", "--no-progress", "--out", str(out), env=env)
    assert done.returncode == 0, done.stderr
    recorded = json.loads((out / "run.json").read_text())["methods"]
    assert recorded == list(compared_methods(temporal=True)) + [NAME]  # this process has no plug-in
    assert f"<th>{NAME}</th>" in (out / "report.html").read_text()
