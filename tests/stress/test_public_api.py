"""The public API checks what it is given (issue 24, item 8): a tensor of another shape, dtype
or kind is one clear EnvstrataError, never a silently wrong result (``rotate`` rolled the
colour channels of an (H, W, 3) image) nor a library's traceback. Property-based: hypothesis
draws shapes, dtypes and non-tensors; an independent rule says which are valid, and valid
ones are checked against brute-force values."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import pipeline
from pipeline.samplers import sample
from tests.stress import CASES, case_counter

LABEL = "public api"
_report = case_counter(LABEL)

DTYPES = [torch.float16, torch.float32, torch.float64, torch.int32, torch.uint8, torch.bool, torch.complex64]

#: name → (call, the map must be 2:1, the leading dimensions it takes: (3, 4) or None for any ≥ 3)
FUNCTIONS = {
    "rotate": (lambda x: pipeline.rotate(x, 45.0), True, (3, 4)),
    "total_power": (pipeline.total_power, True, (3, 4)),
    "downsample": (lambda x: pipeline.downsample(x, 1), True, (3, 4)),
    "tone_map": (pipeline.tone_map, False, (3, 4)),
    "luminance": (pipeline.luminance, False, None),
    "EnvMapBatch": (pipeline.EnvMapBatch, True, (3, 4)),
    "sample": (lambda x: sample(x, 1, method="median_cut"), True, (3, 4)),
}


def _valid(shape: tuple, dtype: torch.dtype, equirect: bool, dims) -> bool:
    """The rule, spelled independently of the code: float, colour channels first, non-empty."""
    ndim_ok = len(shape) >= 3 if dims is None else len(shape) in dims
    return (
        dtype in (torch.float16, torch.float32, torch.float64)
        and ndim_ok
        and shape[-3] == 3
        and math.prod(shape) > 0
        and (not equirect or shape[-1] == 2 * shape[-2])
    )


def _brute_power(x: torch.Tensor) -> torch.Tensor:
    """Σ radiance × Δω pixel by pixel, Δω = (2π / W)(cos θ_top − cos θ_bottom)."""
    h, w = x.shape[-2:]
    omega = torch.tensor(
        [2 * math.pi / w * (math.cos(math.pi * i / h) - math.cos(math.pi * (i + 1) / h)) for i in range(h)],
        dtype=torch.float64,
    )
    return (x.double() * omega[:, None]).sum(dim=(-1, -2))


shapes = st.one_of(
    st.lists(st.integers(0, 6), min_size=1, max_size=5).map(tuple),
    # Near misses of the valid layouts: (3, H, 2H), (B, 3, H, 2H) and (H, 2H, 3).
    st.tuples(st.integers(1, 4)).map(lambda t: (3, t[0], 2 * t[0])),
    st.tuples(st.integers(0, 3), st.integers(1, 4)).map(lambda t: (t[0], 3, t[1], 2 * t[1])),
    st.tuples(st.integers(1, 4)).map(lambda t: (t[0], 2 * t[0], 3)),
)


@settings(max_examples=120, deadline=None)
@given(name=st.sampled_from(sorted(FUNCTIONS)), shape=shapes, dtype=st.sampled_from(DTYPES), seed=st.integers(0, 99))
def test_every_public_function_takes_what_it_may_and_refuses_the_rest(name, shape, dtype, seed):
    CASES[LABEL] += 1
    call, equirect, dims = FUNCTIONS[name]
    x = (torch.rand(shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float64) * 4).to(dtype)
    if not _valid(shape, dtype, equirect, dims):
        with pytest.raises(pipeline.EnvstrataError) as refused:
            call(x)
        assert "\n" not in str(refused.value)
        return
    out = call(x)
    if name == "total_power":
        assert out.shape == (*shape[:-3], 3)
        assert torch.allclose(out, _brute_power(x), rtol=1e-9, atol=1e-12)
    elif name == "rotate":
        assert out.shape == x.shape and out.dtype == x.dtype
        # A turn about the vertical axis keeps every row's power (each row is one band of solid angle).
        assert torch.allclose(pipeline.total_power(out), _brute_power(x), rtol=2e-3, atol=1e-6)
    elif name == "luminance":
        assert out.shape == (*shape[:-3], *shape[-2:])
    elif name == "tone_map":
        assert out.shape == x.shape and bool(((out >= 0) & (out <= 1)).all())
    elif name == "sample":
        batch = 1 if len(shape) == 3 else shape[0]
        assert len(out) == batch and all(len(lights) == 1 for lights in out)


@pytest.mark.parametrize("thing", [np.ones((3, 4, 8), np.float32), [[1.0]], None, 5, "map"])
@pytest.mark.parametrize("name", sorted(FUNCTIONS))
def test_a_non_tensor_is_refused(name, thing):
    CASES[LABEL] += 1
    with pytest.raises(pipeline.EnvstrataError, match="expected a torch.Tensor"):
        FUNCTIONS[name][0](thing)


def test_an_hwc_image_is_refused_with_the_permute_hint():
    CASES[LABEL] += 1
    image = torch.rand(8, 16, 3)
    for call in (lambda: pipeline.rotate(image, 90.0), lambda: pipeline.total_power(image)):
        with pytest.raises(pipeline.EnvstrataError, match=r"permute\(2, 0, 1\)"):
            call()


@pytest.mark.parametrize("degrees", [float("nan"), float("inf"), None, "90", True])
def test_a_rotation_by_no_finite_angle_is_refused(degrees):
    CASES[LABEL] += 1
    with pytest.raises(pipeline.EnvstrataError, match="finite number of degrees"):
        pipeline.rotate(torch.rand(3, 4, 8), degrees)


@pytest.mark.parametrize("thing", [5, None, 2.5])
def test_load_of_no_path_is_refused(thing):
    CASES[LABEL] += 1
    with pytest.raises(pipeline.EnvstrataError, match="expected a file path"):
        pipeline.load(thing)


def test_sample_refuses_a_seed_that_is_no_integer_and_a_damaged_previous_frame():
    x = torch.rand(3, 8, 16, generator=torch.Generator().manual_seed(1))
    for seed in (None, 1.5, "0", True):
        CASES[LABEL] += 1
        with pytest.raises(pipeline.EnvstrataError, match="the seed must be an integer"):
            sample(x, 4, method="mcis", seed=seed)
    before = sample(x, 4, method="tmms_temporal")[0]
    CASES[LABEL] += 2
    with pytest.raises(pipeline.EnvstrataError, match="non-finite"):
        sample(x, 4, method="tmms_temporal", previous=(x * float("nan"), before))
    for label in (-1, len(before)):
        broken = copy.copy(before)
        broken.labels = before.labels.clone()
        broken.labels[0, 0] = label
        with pytest.raises(pipeline.EnvstrataError, match="strata labels must lie in"):
            sample(x, 4, method="tmms_temporal", previous=(x, broken))


def test_a_map_that_requires_grad_is_sampled_as_its_values():
    CASES[LABEL] += 1
    x = torch.rand(3, 8, 16, generator=torch.Generator().manual_seed(2))
    for method in ("tmms", "hsw"):
        plain = sample(x, 4, method=method)[0]
        graded = sample(x.clone().requires_grad_(), 4, method=method)[0]
        assert torch.equal(plain.directions, graded.directions) and torch.equal(plain.power, graded.power)
