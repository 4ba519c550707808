"""The sampler registry: one interface, validated once for every method; documented parameters."""

import ast
import dataclasses
import pkgutil
import re
import sys
from pathlib import Path

import pytest
import torch

from pipeline import samplers
from pipeline.core.errors import EnvstrataError
from pipeline.core.synthetic import sky_with_sun
from pipeline.samplers import methods, sample
from pipeline.samplers.tmms import Segmentation, TmmsParams


def test_every_method_of_the_paper_is_registered_with_a_reference():
    registry = methods()
    for name in ("tmms", "median_cut", "structured", "q2tree", "hsw", "lightcuts", "fhis", "mcis", "ground_truth"):
        assert name in registry and registry[name].description and registry[name].reference


@pytest.mark.parametrize("n", [0, -3, 8 * 16 + 1])
def test_light_count_outside_one_to_pixels_is_a_clear_error(n):
    with pytest.raises(EnvstrataError, match="allows 1..128"):
        sample(sky_with_sun(8), n, method="median_cut")


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -1.0])
def test_non_finite_or_negative_radiance_names_the_frame(bad):
    x = sky_with_sun(8)
    x[1, 2, 3] = bad
    with pytest.raises(EnvstrataError, match="frame frame_0000: "):
        sample(x, 4, method="median_cut")


def test_unknown_method_lists_the_known_ones():
    with pytest.raises(EnvstrataError, match="known methods: tmms"):
        sample(torch.ones(3, 4, 8), 2, method="nope")


def test_methods_are_listed_by_rank_then_name_from_the_discovered_modules():
    registry = methods()
    assert list(registry) == sorted(registry, key=lambda m: (registry[m].rank, m))
    # The built-in samplers' order is the row order of every metrics.csv (a plug-in may come in between).
    built_in = ["tmms", "tmms_temporal", "median_cut", "structured", "q2tree", "hsw", "lightcuts", "fhis", "mcis"]
    assert [m for m in registry if m in built_in + ["ground_truth"]] == built_in + ["ground_truth"]
    modules = {info.fn.__module__ for info in registry.values()}
    package = Path(samplers.__file__).parent
    # every public module registers a method (private ones, "_name", are helpers, as discovery skips them)
    found = {m.name for m in pkgutil.iter_modules([str(package)]) if not m.name.startswith("_")} - {"base"}
    assert {f"pipeline.samplers.{m}" for m in found} <= modules


def _parameter_table(doc: str) -> dict[str, tuple[str, str]]:
    """name → (type, default) of the parameter table(s) of a module docstring."""
    lines = doc.splitlines()
    borders = [i for i, line in enumerate(lines) if line.strip().startswith("====")]
    rows = {}
    for top, head, bottom in zip(borders[0::3], borders[1::3], borders[2::3]):
        spans = [m.span() for m in re.finditer(r"=+", lines[top])]
        assert lines[head - 1].split() == ["name", "type", "default", "meaning"]
        for line in lines[head + 1 : bottom]:
            cells = [line[a:b].strip() for a, b in spans[:3]]
            if cells[0]:
                rows[cells[0]] = (cells[1], cells[2])
    return rows


@pytest.mark.parametrize("name", list(methods()))
def test_every_parameter_is_in_its_module_table_with_its_type_and_default(name):
    info = methods()[name]
    for field in dataclasses.fields(info.params):
        # a field is documented by the module of the class that last declares it (a subclass
        # that changes a default documents the new default)
        owner = next(c for c in info.params.__mro__ if field.name in c.__dict__.get("__annotations__", {}))
        table = _parameter_table(sys.modules[owner.__module__].__doc__)
        assert field.name in table, f"{name}: {field.name} is not in {owner.__module__}'s table"
        kind, default = table[field.name]
        assert kind == field.type and ast.literal_eval(default) == field.default, field.name
    documented = _parameter_table(sys.modules[info.fn.__module__].__doc__)
    assert set(documented) <= {f.name for f in dataclasses.fields(info.params)}


@pytest.mark.parametrize("name", list(methods()))
def test_unknown_parameter_names_are_refused_for_every_method(name):
    with pytest.raises(EnvstrataError, match=f"{name}: unknown parameter\\(s\\) nope"):
        methods()[name].make_params({"nope": 1})


def test_dict_overrides_become_the_frozen_parameters():
    params = methods()["tmms"].make_params({"h_r": 0.1, "placement": "centre"})
    assert params == TmmsParams(h_r=0.1, placement="centre")
    with pytest.raises(dataclasses.FrozenInstanceError):
        params.h_r = 0.2
    with pytest.raises(EnvstrataError, match="tmms parameter h_r must be a positive number"):
        methods()["tmms"].make_params({"h_r": -1})


def test_the_segment_cache_key_holds_every_parameter_of_the_segmentation():
    steps_3_4 = {"a", "b", "zeta", "alpha", "epsilon", "cache", "placement", "prune", "split", "extra_split", "merge"}
    keyed = {f.name for f in dataclasses.fields(Segmentation)}
    assert keyed | steps_3_4 == {f.name for f in dataclasses.fields(TmmsParams)} and not keyed & steps_3_4
    other = {
        "h_s": 2.0,
        "h_r": 0.1,
        "truncation": 2.0,
        "tolerance": 0.2,
        "max_iter": 5,
        "grid": 1,
        "tonemap": False,
        "rho": -1.0,
        "canonical_seam": False,
        "fusion": "bounded",
        "meanshift": False,
    }
    for name, value in other.items():
        assert TmmsParams(**{name: value}).segmentation() != TmmsParams().segmentation(), name
