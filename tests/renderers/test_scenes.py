"""The procedural scenes, user meshes and orbit viewpoints."""

from __future__ import annotations

import time

import numpy as np
import pytest
import trimesh

from pipeline.core.errors import EnvstrataError
from renderers import orbit_views
from renderers.camera import view_camera
from renderers.scenes import get_scene, load_mesh, scene_names
from renderers.scenes.girl import build_girl
from renderers.scenes.tree import build_tree


@pytest.mark.parametrize("name", scene_names())
def test_scene_is_a_clean_mesh_with_unit_outward_normals(name):
    scene = get_scene(name)
    v, f, n = scene.vertices, scene.faces, scene.corner_normals
    assert v.dtype == np.float32 and f.dtype == np.int32 and n.shape == (len(f), 3, 3)
    assert f.min() >= 0 and f.max() < len(v)
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-5)
    tri = v[f].astype(np.float64)
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    # Shading normals agree with their face's orientation (consistent winding).
    assert (np.einsum("fcx,fx->fc", n, face_n) > 0).mean() > 0.99
    if scene.ground:
        assert abs(v[:, 1].min()) < 0.05, "objects stand on the ground"


def test_ball_is_a_convex_unit_sphere_without_occluders():
    ball = get_scene("ball")
    assert not ball.occluders and not ball.ground
    np.testing.assert_allclose(np.linalg.norm(ball.vertices, axis=1), 1.0, atol=1e-6)
    centroid = ball.vertices[ball.faces].mean(axis=1)
    assert (np.einsum("fcx,fx->f", ball.corner_normals, centroid) > 0).all()


def test_girl_is_tens_of_thousands_of_triangles_built_fast():
    # CPU seconds, not wall time: a loaded machine stretches the wall clock, not the work (0.13 s here).
    t0 = time.process_time()
    girl = build_girl()
    assert time.process_time() - t0 < 2.0
    assert 20_000 <= girl.triangle_count <= 100_000
    lo, hi = girl.bounds()
    assert 1.3 < hi[1] < 1.6 and lo[1] >= 0.0  # a child's height, standing on y = 0
    # The head is the widest thing near the top; the skirt is the widest thing at knee height.
    v = girl.vertices
    head = v[v[:, 1] > 1.36]  # above the pigtail ties
    skirt = v[(v[:, 1] > 0.45) & (v[:, 1] < 0.55)]
    assert np.abs(head[:, 0]).max() < 0.2 < np.abs(skirt[:, 0]).max()


def test_scenes_are_seeded_and_reproducible():
    a, b, c = build_tree(0), build_tree(0), build_tree(1)
    assert a.key == b.key and a.key != c.key
    assert get_scene("girl") is get_scene("girl")


def test_user_mesh_is_scaled_onto_the_ground(tmp_path):
    path = tmp_path / "box.obj"
    trimesh.creation.box(extents=(2.0, 4.0, 1.0)).apply_translation((5.0, 7.0, -3.0)).export(path)
    scene = get_scene(str(path))
    lo, hi = scene.bounds()
    np.testing.assert_allclose(lo, [-0.25, 0.0, -0.125], atol=1e-6)
    np.testing.assert_allclose(hi, [0.25, 1.0, 0.125], atol=1e-6)
    assert scene.ground and scene.triangle_count == 12


def test_bad_mesh_files_raise(tmp_path):
    with pytest.raises(EnvstrataError, match="no such mesh"):
        load_mesh(tmp_path / "missing.ply")
    bad = tmp_path / "bad.ply"
    bad.write_text("not a ply file")
    with pytest.raises(EnvstrataError, match="bad.ply"):
        load_mesh(bad)


def test_orbit_views_are_reproducible_prefixes_at_the_default_distance():
    scene = get_scene("girl")
    twenty = orbit_views(scene, 20, seed=0)
    assert orbit_views(scene, 5, seed=0) == twenty[:5]
    assert orbit_views(scene, 5, seed=1) != twenty[:5]
    base = np.linalg.norm(np.subtract(scene.camera.eye, scene.camera.target))
    lo, hi = scene.orbit_elevation
    for cam in twenty:
        offset = np.subtract(cam.eye, cam.target)
        assert np.isclose(np.linalg.norm(offset), base)
        elevation = np.degrees(np.arcsin(offset[1] / np.linalg.norm(offset)))
        assert lo - 1e-9 <= elevation <= hi + 1e-9
    assert len({round(c.eye[0], 6) for c in twenty}) == 20
    assert view_camera(scene, 0) == scene.camera and view_camera(scene, 3) == twenty[2]
