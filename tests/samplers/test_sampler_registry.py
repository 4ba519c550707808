"""The sampler registry: one interface, validated once for every method."""

import pytest
import torch

from pipeline.core.errors import EnvstrataError
from pipeline.samplers import methods, sample
from pipeline.core.synthetic import sky_with_sun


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
