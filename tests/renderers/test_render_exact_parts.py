"""The exact ground truth's parts: block cones hold their lights, occluder spheres hold their triangles."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pipeline.core.envmap import directions
from pipeline.core.synthetic import sky_with_sun
from renderers import exact, raycaster
from renderers.bvh import build_bvh
from renderers.map_blocks import CONE_MARGIN, lobe_coefficients, map_blocks, monomial_exponents, monomials
from renderers.materials import Material
from renderers.occluder_spheres import MAX_SPHERES, occluder_spheres
from renderers.scenes import get_scene


@pytest.mark.parametrize("h,block,group", [(16, 8, 8), (18, 4, 2), (64, 8, 8), (9, 2, 3)])
def test_every_light_lies_in_its_block_and_superblock_cone(h, block, group):
    b = map_blocks(h, 2 * h, "cpu", block, group)
    assert sorted(b.pixel.tolist()) == list(range(2 * h * h))  # every pixel once
    expected = directions(h, 2 * h, dtype=torch.float64).reshape(-1, 3).float()[b.pixel]
    assert torch.equal(b.directions, expected)
    super_of_block = torch.repeat_interleave(torch.arange(len(b.super_first) - 1), torch.diff(b.super_first.long()))
    for cone, cos, owner in (
        (b.block_cone, b.block_cos, b.block_of),
        (b.super_cone, b.super_cos, super_of_block[b.block_of]),
    ):
        ok = cos[owner] >= -1.0  # undecided cones (sentinels) claim nothing
        axis = cone[owner, :3].double()
        along = (axis * b.directions.double()).sum(1)
        angle = torch.acos(along.clamp(-1, 1))
        half = torch.acos(cos[owner].double().clamp(-1, 1))
        assert (angle[ok] <= half[ok] - 0.5 * CONE_MARGIN).all()
        assert torch.allclose(
            cone[owner, 3][ok].double() ** 2 + cos[owner][ok].double() ** 2,
            torch.ones(int(ok.sum()), dtype=torch.float64),
            atol=1e-6,
        )
    # Block sums: the 3x3 product equals the sum of the block's lights' cosine-weighted power.
    power = torch.rand(len(b.pixel), 3, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    n = torch.tensor([0.3, 0.8, -0.52], dtype=torch.float64)
    sums = b.block_sums(power)
    k = int(torch.argmax(torch.bincount(b.block_of)))
    members = b.block_of == k
    direct = (power[members] * (b.directions[members].double() @ n)[:, None]).sum(0)
    torch.testing.assert_close(sums[k] @ n, direct, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(b.super_sums(sums).sum(0), sums.sum(0), rtol=1e-12, atol=1e-12)


@pytest.mark.slow  # over ~10 s on a loaded 2-core machine: not in make test-fast
@pytest.mark.parametrize("name", ["girl", "tableset", "tree"])
def test_occluder_spheres_hold_their_triangles(name):
    scene = get_scene(name)
    groups = raycaster.scene_mesh(scene, "cpu").groups
    flat = build_bvh(scene.vertices, scene.faces, groups)
    spheres, sphere_group = occluder_spheres(flat)
    assert len(spheres) <= MAX_SPHERES and set(sphere_group) == set(np.unique(groups))
    tri = flat.triangles.reshape(-1, 3, 3).astype(np.float64)
    tri_group = groups[flat.face]
    centre, radius = spheres[:, :3].astype(np.float64), spheres[:, 3].astype(np.float64)
    inside = (np.linalg.norm(tri[:, :, None, :] - centre[None, None], axis=-1) <= radius).all(axis=1)  # (F, K)
    same = tri_group[:, None] == sphere_group[None, :]
    assert (inside & same).any(axis=1).all()  # every triangle wholly inside a sphere of its own group
    # The enclosing sphere the kernels test first holds every sphere.
    gpu_spheres, _, count = exact.scene_spheres(scene, "cpu")
    outer = gpu_spheres.numpy()[count]
    assert count == len(spheres)
    assert (np.linalg.norm(centre - outer[:3], axis=1) + radius <= outer[3] * (1 + 1e-6)).all()
    assert math.isfinite(float(outer[3]))


def test_monomials_follow_their_exponents():
    points = torch.randn(7, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    for degree in (0, 1, 5):
        exponents = monomial_exponents(degree)
        want = (points[:, None, :] ** exponents[None].double()).prod(dim=2)
        assert torch.allclose(monomials(points, degree), want, rtol=1e-13, atol=0)


@pytest.mark.parametrize("shininess, h, w", [(1, 16, 32), (10, 16, 32), (20, 16, 32), (10, 18, 36)])
def test_lobe_moments_sum_the_phong_lobe_of_every_block(shininess, h, w):
    """Σ_α c_α M_α over a block = Σ_k E_k (m·ω_k)^ns (n·ω_k) summed light by light (the
    polynomial form the exact ground truth uses for open blocks), for random m, n; an
    18×36 map has blocks cut short at its edges."""
    blocks = map_blocks(h, w, "cpu", 4, 2)
    g = torch.Generator().manual_seed(shininess)
    power = torch.rand(h * w, 3, generator=g, dtype=torch.float64)
    m = torch.nn.functional.normalize(torch.randn(5, 3, generator=g, dtype=torch.float64), dim=1)
    n = torch.nn.functional.normalize(torch.randn(5, 3, generator=g, dtype=torch.float64), dim=1)
    exponents = monomial_exponents(shininess + 1)
    assert exponents.shape[0] == (shininess + 2) * (shininess + 3) // 2
    assert (exponents.sum(1) == shininess + 1).all() and len({tuple(e) for e in exponents.tolist()}) == len(exponents)
    moments = blocks.lobe_moments(power, shininess + 1, chunk=100)  # several chunks
    got = torch.einsum("pa,bac->pbc", lobe_coefficients(m, n, shininess), moments)
    w = blocks.directions.double()
    term = (w @ m.T).T ** shininess * (w @ n.T).T  # (points, lights)
    want = torch.zeros(5, blocks.blocks, 3, dtype=torch.float64).index_add_(
        1, blocks.block_of, term[:, :, None] * power[None]
    )
    assert torch.allclose(got, want, rtol=1e-10, atol=1e-12 * float(want.abs().max()))
    super_got = blocks.super_sums(moments)
    assert torch.allclose(super_got.sum(0), moments.sum(0), rtol=1e-12)


def test_exact_phong_with_moments_equals_light_by_light(monkeypatch):
    """The Phong ground truth with open blocks summed as polynomials agrees with the same
    ground truth summed light by light (moments switched off) to float64 rounding."""
    scene, env = get_scene("girl"), sky_with_sun(16)
    args = (scene, env, scene.camera, 12, 12, Material(ks=0.6, ns=10.0), torch.zeros(3), env, "cpu")
    fast, mask, _ = exact.exact_render(*args, block=4, group=2)
    monkeypatch.setattr(exact, "MOMENT_SHININESS", 0)
    slow, _, _ = exact.exact_render(*args, block=4, group=2)
    assert mask.any()
    assert torch.allclose(fast, slow, rtol=1e-6, atol=0)
