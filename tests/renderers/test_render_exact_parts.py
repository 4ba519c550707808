"""The exact ground truth's parts: block cones hold their lights, occluder spheres hold their triangles."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pipeline.core.envmap import directions
from renderers import exact, raycaster
from renderers.bvh import build_bvh
from renderers.map_blocks import CONE_MARGIN, map_blocks
from renderers.occluder_spheres import MAX_SPHERES, occluder_spheres
from renderers.scenes import get_scene


@pytest.mark.parametrize("h,block,group", [(16, 8, 8), (18, 4, 2), (64, 8, 8), (9, 2, 3)])
def test_every_light_lies_in_its_block_and_superblock_cone(h, block, group):
    b = map_blocks(h, 2 * h, "cpu", block, group)
    assert sorted(b.pixel.tolist()) == list(range(2 * h * h))  # every pixel once
    expected = directions(h, 2 * h, dtype=torch.float64).reshape(-1, 3).float()[b.pixel]
    assert torch.equal(b.directions, expected)
    super_of_block = torch.repeat_interleave(torch.arange(len(b.super_first) - 1), torch.diff(b.super_first.long()))
    for cone, cos, owner in ((b.block_cone, b.block_cos, b.block_of), (b.super_cone, b.super_cos,
                                                                       super_of_block[b.block_of])):
        ok = cos[owner] >= -1.0  # undecided cones (sentinels) claim nothing
        axis = cone[owner, :3].double()
        along = (axis * b.directions.double()).sum(1)
        angle = torch.acos(along.clamp(-1, 1))
        half = torch.acos(cos[owner].double().clamp(-1, 1))
        assert (angle[ok] <= half[ok] - 0.5 * CONE_MARGIN).all()
        assert torch.allclose(cone[owner, 3][ok].double() ** 2 + cos[owner][ok].double() ** 2,
                              torch.ones(int(ok.sum()), dtype=torch.float64), atol=1e-6)
    # Block sums: the 3x3 product equals the sum of the block's lights' cosine-weighted power.
    power = torch.rand(len(b.pixel), 3, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    n = torch.tensor([0.3, 0.8, -0.52], dtype=torch.float64)
    sums = b.block_sums(power)
    k = int(torch.argmax(torch.bincount(b.block_of)))
    members = b.block_of == k
    direct = (power[members] * (b.directions[members].double() @ n)[:, None]).sum(0)
    torch.testing.assert_close(sums[k] @ n, direct, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(b.super_sums(sums).sum(0), sums.sum(0), rtol=1e-12, atol=1e-12)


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
