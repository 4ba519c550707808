"""The exact ("full") ground truth against a brute force: a ray per (pixel, light), summed in float64.

The brute force casts warp's own any-hit query (``wp.mesh_query_ray_anyhit``, through a
plain mesh without the renderer's BVH, groups or culling) for every (scene pixel, map
pixel) above both horizons, tests the ground square, and sums the shading formula of
:mod:`renderers.materials` in float64 with torch. The exact ground truth must agree on
every visibility bit and on every pixel to 1e-6 relative.
"""

from __future__ import annotations

import math

import pytest
import torch
import warp as wp

import renderers
from pipeline.core.envmap import rotate
from pipeline.core.synthetic import sky_with_sun, studio
from renderers import exact, raycaster, visibility_store
from renderers.camera import view_camera
from renderers.ground_truth import ground_truth_entry
from renderers.kernels import ground_hit
from renderers.materials import Material, ambient_of_map, material
from renderers.scenes import get_scene


@wp.kernel
def _brute_visibility(
    mesh: wp.uint64,
    pos: wp.array(dtype=wp.vec3),
    ns: wp.array(dtype=wp.vec3),
    ng: wp.array(dtype=wp.vec3),
    dirs: wp.array(dtype=wp.vec3),
    n_lights: int,
    offset: float,
    has_ground: int,
    extent: float,
    out: wp.array(dtype=wp.uint8),
):
    t = wp.tid()
    p = t // n_lights
    w = dirs[t - p * n_lights]
    g = ng[p]
    if wp.dot(ns[p], w) <= 0.0 or wp.dot(g, w) <= 0.0:
        return
    o = pos[p] + offset * g
    if wp.mesh_query_ray_anyhit(mesh, o, w, 1.0e30):
        return
    if has_ground != 0 and ground_hit(o, w, extent, 1.0e30) < 1.0e30:
        return
    out[t] = wp.uint8(1)


def brute_force(scene, env: torch.Tensor, camera, width: int, height: int, mat: Material):
    """(image (H, W, 3) float64, mask, visibility (P, L) bool) the slow, obvious way."""
    dirs, hit, pos, ns, ng, _ = raycaster.trace_primary_groups(scene, camera, width, height, torch.device("cpu"))
    m = hit.bool()
    pos, ns, ng, view = pos[m], ns[m], ng[m], -dirs[m]
    lights = renderers.ground_truth_lights(env, (env.shape[-1], env.shape[-2]))
    w = lights.directions.float()
    geo = raycaster.scene_mesh(scene, "cpu")
    mesh = wp.Mesh(
        points=wp.array(scene.vertices, dtype=wp.vec3), indices=wp.array(scene.faces.reshape(-1), dtype=wp.int32)
    )
    vis = torch.zeros(len(pos) * len(w), dtype=torch.uint8)
    shadows = scene.occluders
    if shadows:
        wp.launch(
            _brute_visibility,
            dim=vis.numel(),
            inputs=[
                mesh.id,
                wp.from_torch(pos, dtype=wp.vec3),
                wp.from_torch(ns, dtype=wp.vec3),
                wp.from_torch(ng, dtype=wp.vec3),
                wp.from_torch(w, dtype=wp.vec3),
                len(w),
                float(geo.offset),
                int(scene.ground),
                float(scene.ground_extent),
                wp.from_torch(vis),
            ],
        )
        vis = vis.view(len(pos), len(w)).bool()
    else:
        vis = ((ns @ w.T) > 0) & ((ng @ w.T) > 0)
    cos_n = ns.double() @ w.double().T
    f = torch.full_like(cos_n, mat.kd / math.pi)
    if mat.ks > 0:
        mirror = 2.0 * (ns.double() * view.double()).sum(1, keepdim=True) * ns.double() - view.double()
        rv = (mirror @ w.double().T).clamp_min(0)
        f = f + mat.ks * (mat.ns + 2) / (2 * math.pi) * rv**mat.ns
    weight = torch.where(vis, f * cos_n, 0.0)
    radiance = weight @ lights.power.double() + mat.ka * ambient_of_map(env)
    image = raycaster.background(env, dirs).double()
    image[m] = radiance
    return image.reshape(height, width, 3), m.reshape(height, width), vis


CASES = [  # scene, view, material, map, image size, block, group
    ("girl", 0, "diffuse", "sky", 20, 4, 2),
    ("girl", 1, "phong", "sky", 20, 8, 8),
    ("tableset", 0, "phong", "studio", 18, 4, 2),
    ("tree", 0, "diffuse", "studio", 18, 2, 4),
    ("ball", 0, "phong", "sky", 16, 4, 2),
    ("girl", 0, Material(ks=0.3, ns=100.0), "sky", 20, 8, 8),  # Table 1: negligible lobes are skipped
    ("tableset", 1, Material(ks=0.9, ns=7.5), "studio", 18, 4, 2),  # not a whole shininess: pow
    ("girl", 0, "phong", "odd", 16, 8, 8),  # a 36x18 map: blocks cut short at the map's edges
]


@pytest.mark.parametrize("name,view,mat_name,map_name,size,block,group", CASES)
def test_exact_ground_truth_matches_brute_force(name, view, mat_name, map_name, size, block, group):
    scene = get_scene(name)
    env = {
        "sky": lambda: sky_with_sun(32, sun_elevation=35.0),
        "studio": lambda: studio(32),
        "odd": lambda: torch.nn.functional.interpolate(sky_with_sun(32)[None], size=(18, 36))[0],
    }[map_name]()
    mat = material(mat_name) if isinstance(mat_name, str) else mat_name
    camera = view_camera(scene, view)
    visibility_store.forget()
    hit = raycaster.trace_primary(scene, camera, size, size, torch.device("cpu"))[1]
    lit = torch.zeros(int(hit.sum()) * env.shape[-1] * env.shape[-2], dtype=torch.uint8)
    image, mask, stats = exact.exact_render(
        scene, env, camera, size, size, mat, ambient_of_map(env), env, "cpu", block=block, group=group, lit=lit
    )
    ref, ref_mask, vis = brute_force(scene, env, camera, size, size, mat)
    assert torch.equal(mask, ref_mask) and mask.sum() > 50
    assert torch.equal(lit.view(vis.shape).bool(), vis)  # every visibility bit
    if scene.occluders:
        assert (~vis).any() and 0 < stats.rays < stats.brute_rays  # shadows exist, and rays were culled
    err = (image.double() - ref).abs()
    assert (err <= 1e-6 * ref.abs() + 1e-12).all(), float((err / ref.abs().clamp_min(1e-30)).max())
    # The fast path (no light-by-light expansion) gives the same pixels.
    fast, _, again = exact.exact_render(
        scene, env, camera, size, size, mat, ambient_of_map(env), env, "cpu", block=block, group=group
    )
    assert again.visibility == "memory"
    assert ((fast.double() - ref).abs() <= 1e-6 * ref.abs() + 1e-12).all()


def test_full_ground_truth_rotation_and_disk_visibility(tmp_path):
    """A later GT of the view — a whole-pixel rotation, another material, a fresh process
    reading the visibility from disk — casts no ray and equals one computed from scratch."""
    env = sky_with_sun(32, sun_elevation=40.0)
    kw = dict(resolution="full", width=20, height=20, cache_dir=tmp_path)
    visibility_store.forget()
    first, mask, made = ground_truth_entry("girl", env, **kw)
    assert not made.cached and made.exact.visibility == "traced" and made.exact.rays > 0
    assert len(list((tmp_path / "visibility").glob("*.npz"))) == 1
    visibility_store.forget()  # as a new process would start
    turned, _, made = ground_truth_entry("girl", env, rotation=90.0, material="phong", **kw)
    assert not made.cached and made.exact.visibility == "disk" and made.exact.rays == 0
    scratch, _, made = ground_truth_entry(
        "girl",
        env,
        rotation=90.0,
        material="phong",
        resolution="full",
        width=20,
        height=20,
        cache=False,
        cache_dir=tmp_path / "other",
    )
    assert made.exact.visibility == "memory"
    visibility_store.forget()
    scratch2, _, made = ground_truth_entry(
        "girl", env, rotation=90.0, material="phong", resolution="full", width=20, height=20, cache=False
    )
    assert made.exact.visibility == "traced"
    assert torch.equal(turned, scratch) and torch.equal(turned, scratch2)
    ref, _, _ = brute_force(get_scene("girl"), rotate(env, 90.0), get_scene("girl").camera, 20, 20, material("phong"))
    assert ((turned.double() - ref).abs() <= 1e-6 * ref.abs() + 1e-12).all()
    # A damaged visibility entry is recomputed, not trusted.
    entry = next((tmp_path / "visibility").glob("*.npz"))
    entry.write_bytes(b"garbage")
    visibility_store.forget()
    again, _, made = ground_truth_entry("girl", env * 2.0, **kw)
    assert made.exact.visibility == "traced"
    assert torch.equal(mask, ground_truth_entry("girl", env, **kw)[1]) and not torch.equal(again, first)
