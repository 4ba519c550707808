"""Occluder groups, against independent expectations (the shadow query itself: test_render_bvh.py)."""

from __future__ import annotations

import numpy as np
import torch

import renderers
from renderers import raycaster
from renderers.occluders import face_components, is_convex, occluder_groups
from renderers.primitives import box, ellipsoid, lathe, merge
from renderers.scenes import get_scene
from tests.conftest import random_lights


def _mesh(parts):
    v, f, _ = merge(parts)
    return v, f


def test_components_and_convexity_of_known_shapes():
    # Two disjoint boxes, a sphere, and a non-convex "vase" (waist narrower than its ends).
    vase = lathe([(0.0, 0.0), (0.3, 0.0), (0.1, 0.5), (0.3, 1.0), (0.0, 1.0)], 32).transformed(translation=(5, 0, 0))
    parts = [box((0, 0, 0), (1, 1, 1)), box((3, 0, 0), (1, 2, 1)), ellipsoid((0, 3, 0), (1, 0.5, 0.7), 12, 24), vase]
    v, f = _mesh(parts)
    label = face_components(f, len(v))
    assert label.max() + 1 == 4
    groups = occluder_groups(v, f, offset=1e-3)
    assert groups.count == 4
    centre_x = np.array([v[f[groups.face_group == g]].reshape(-1, 3)[:, 0].mean() for g in range(4)])
    by_x = {round(float(x)): bool(c) for x, c in zip(centre_x, groups.convex)}
    assert by_x[0] and by_x[3] and by_x[5] is False
    # Group boxes are the bounds of their faces' vertices.
    for g in range(4):
        pts = v[f[groups.face_group == g]].reshape(-1, 3)
        np.testing.assert_array_equal(groups.lower[g], pts.min(axis=0))
        np.testing.assert_array_equal(groups.upper[g], pts.max(axis=0))
    # Turning one face of a box inside out makes it non-convex.
    bv, bf = _mesh([box((0, 0, 0), (1, 1, 1))])
    assert is_convex(bv, bf, 1e-6)
    dented = bv.copy()
    dented[0] *= 0.2  # pull a corner in towards the centre
    assert not is_convex(dented, bf, 1e-6)


def test_many_components_are_pooled_and_pools_are_not_convex():
    parts = [box((2.0 * k, 0, 0), (1, 1, 1)) for k in range(30)]
    v, f = _mesh(parts)
    groups = occluder_groups(v, f, offset=1e-3, max_groups=10)
    assert groups.count == 10
    sizes = np.bincount(groups.face_group, minlength=10)
    assert (sizes == 12).sum() == groups.convex.sum() == 5  # the kept single boxes
    assert not groups.convex[sizes > 12].any()


def test_convex_group_skip_is_used_and_changes_no_pixel(device):
    scene = get_scene("girl")
    lights = random_lights(40, 2)
    _, hit, _, _, _, own = raycaster.trace_primary_groups(scene, scene.camera, 48, 48, device)
    assert (own[hit.bool()] >= 0).float().mean() > 0.02  # pixels on convex pieces exist
    fast, _ = renderers.render(scene, lights, 48, 48, device=device)
    slow, _ = renderers.render(scene, lights, 48, 48, skips=renderers.Skips(own_convex_group=False), device=device)
    assert torch.equal(fast, slow)
