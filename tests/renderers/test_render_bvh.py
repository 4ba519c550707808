"""The shadow rays' BVH and packet query (renderers.bvh) against warp's own mesh queries."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import warp as wp

import renderers
from renderers import bvh, raycaster
from renderers.primitives import box, merge
from renderers.scenes import get_scene
from tests.conftest import random_lights


def _leaves(flat: bvh.FlatBVH):
    """(first, count) of every leaf the inner nodes point to, and (node, child) of each."""
    refs = flat.nodes.view(np.int32)[:, 12:14]
    node, child = np.nonzero(refs < 0)
    code = -1 - refs[node, child]
    return code >> 4, code & 15, node, child


def _check_tree(flat: bvh.FlatBVH, vertices, faces, groups):
    first, count, node, child = _leaves(flat)
    cover = np.zeros(len(faces), int)
    for f, c in zip(first, count):
        cover[f : f + c] += 1
    assert (cover == 1).all()  # every triangle in exactly one leaf
    np.testing.assert_array_equal(flat.triangles.reshape(-1, 3, 3), vertices[faces[flat.face]])
    boxes = flat.nodes[:, :12].reshape(-1, 2, 2, 3)  # node, child, lo/hi, xyz
    ints = flat.nodes.view(np.int32)
    for f, c, n, k in zip(first, count, node, child):  # a leaf box holds its triangles; groups are right
        if c:
            pts = flat.triangles[f : f + c].reshape(-1, 3)
            assert (boxes[n, k, 0] < pts.min(0)).all() and (boxes[n, k, 1] > pts.max(0)).all()
            assert set(groups[flat.face[f : f + c]]) == {ints[n, 14 + k]}
    parent, side = np.nonzero(ints[:, 12:14] >= 0)  # an inner child's box holds its own children's
    inner = ints[parent, 12 + side]
    assert (boxes[parent, side, 0][:, None] <= boxes[inner, :, 0]).all()
    assert (boxes[parent, side, 1][:, None] >= boxes[inner, :, 1]).all()


def test_bvh_of_a_scene_holds_every_triangle_once_in_padded_boxes():
    scene = get_scene("tableset")
    geo = raycaster.scene_mesh(scene, "cpu")
    flat = bvh.build_bvh(scene.vertices, scene.faces, geo.groups)
    _check_tree(flat, scene.vertices, scene.faces, geo.groups)
    assert len(np.unique(geo.groups)) > 1


def test_degenerate_and_tiny_meshes():
    v, f, _ = merge([box((0, 0, 0), (1, 1, 1))])
    one = f[:1]
    flat = bvh.build_bvh(v, one)  # a single leaf: a root holding it and an empty leaf
    assert flat.nodes.shape == (1, bvh.NODE_WORDS)
    _check_tree(flat, v, one, np.zeros(1, int))
    same = np.repeat(f[:1], 300, axis=0)  # 300 copies of one triangle: the SAH cannot split them
    flat = bvh.build_bvh(v, same)
    _check_tree(flat, v, same, np.zeros(300, int))
    with pytest.raises(ValueError):
        bvh.build_bvh(v, f[:0])


@wp.kernel
def _bits_of_rays(
    nodes: wp.array(dtype=float),
    triangles: wp.array(dtype=float),
    dirs: wp.array(dtype=wp.vec3),
    power: wp.array(dtype=wp.vec3),
    order: wp.array(dtype=wp.int32),
    per_origin: int,
    origins: wp.array(dtype=wp.vec3),
    normals: wp.array(dtype=wp.vec3),
    own: wp.array(dtype=wp.int32),
    box_lo: wp.vec3,
    box_hi: wp.vec3,
    words: int,
    bits: wp.array(dtype=wp.uint32),
):
    i = wp.tid()
    k0 = i * per_origin
    bvh.occlusion_bits(
        nodes,
        triangles,
        dirs,
        power,
        order,
        k0,
        k0 + per_origin,
        k0,
        origins[i],
        normals[i],
        normals[i],
        own[i],
        0,
        box_lo,
        box_hi,
        wp.vec4(0.0, 0.0, 0.0, 0.0),
        -2.0,
        bits,
        i,
        words,
        own,
        -1,
    )


@wp.kernel
def _warp_anyhit(
    mesh: wp.uint64,
    roots: wp.array(dtype=wp.int32),
    origins: wp.array(dtype=wp.vec3),
    dirs: wp.array(dtype=wp.vec3),
    per_origin: int,
    out: wp.array2d(dtype=wp.int32),
):
    r, g = wp.tid()
    out[r, g] = wp.where(wp.mesh_query_ray_anyhit(mesh, origins[r // per_origin], dirs[r], 1.0e30, roots[g]), 1, 0)


@wp.kernel
def _group_roots(mesh: wp.uint64, out: wp.array(dtype=wp.int32)):
    g = wp.tid()
    out[g + 1] = wp.mesh_get_group_root(mesh, g)


def test_packet_query_agrees_with_warps_anyhit_also_skipping_the_own_group():
    """Per ray, the packet traversal blocks exactly the rays wp.mesh_query_ray_anyhit blocks;
    with an own convex group, exactly those some other group's subtree blocks."""
    scene = get_scene("girl")
    geo = raycaster.shadow_bvh(scene, "cpu")
    rng = np.random.default_rng(0)
    n_org, per = 240, 70  # 70 rays per origin: packets of 32, 32 and 6
    # Origins just off the surface (like shadow rays) and at random points in the box.
    face = rng.integers(0, scene.triangle_count, n_org // 2)
    bary = rng.dirichlet(np.ones(3), n_org // 2)
    tri = scene.vertices[scene.faces[face]].astype(np.float64)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    on_surface = np.einsum("nc,ncx->nx", bary, tri) + geo.offset * normal
    lo, hi = scene.bounds()
    origins = np.concatenate([on_surface, lo + rng.random((n_org // 2, 3)) * (hi - lo)]).astype(np.float32)
    normals = np.concatenate([normal, rng.normal(size=(n_org // 2, 3))]).astype(np.float32)
    d = rng.normal(size=(n_org, per, 3))
    d *= np.where(np.einsum("nkx,nx->nk", d, normals) < 0, -1.0, 1.0)[..., None]  # all above the origin's plane
    dirs = (d / np.linalg.norm(d, axis=2, keepdims=True)).reshape(-1, 3).astype(np.float32)
    groups = geo.groups[face]
    own = np.concatenate([np.where(geo.group_convex.numpy()[groups] != 0, groups, -1), np.full(n_org // 2, -1)])
    assert (own >= 0).sum() > 50
    n_groups = int(geo.groups.max()) + 1
    roots = wp.full(n_groups + 1, -1, dtype=wp.int32)
    wp.launch(_group_roots, dim=n_groups, inputs=[geo.mesh.id, roots])
    warp_hits = wp.zeros((n_org * per, n_groups + 1), dtype=wp.int32)
    wp_origins, wp_dirs = wp.array(origins, dtype=wp.vec3), wp.array(dirs, dtype=wp.vec3)
    wp.launch(
        _warp_anyhit, dim=(n_org * per, n_groups + 1), inputs=[geo.mesh.id, roots, wp_origins, wp_dirs, per, warp_hits]
    )
    hits = warp_hits.numpy()
    words = -(-per // 32)
    for use_own in (False, True):
        own_arg = own if use_own else np.full(n_org, -1)
        bits = wp.zeros(n_org * words, dtype=wp.uint32)
        order = np.arange(n_org * per, dtype=np.int32)
        wp.launch(
            _bits_of_rays,
            dim=n_org,
            inputs=[
                geo.bvh_nodes,
                geo.bvh_triangles,
                wp_dirs,
                wp.array(np.ones((n_org * per, 3), np.float32), dtype=wp.vec3),
                wp.array(order, dtype=wp.int32),
                per,
                wp_origins,
                wp.array(normals, dtype=wp.vec3),
                wp.array(own_arg.astype(np.int32), dtype=wp.int32),
                wp.vec3(*geo.box_lo),
                wp.vec3(*geo.box_hi),
                words,
                bits,
            ],
        )
        b = bits.numpy().reshape(n_org, words)
        k = np.arange(per)
        ours = ((b[:, k >> 5] >> (k & 31).astype(np.uint32)) & 1).reshape(-1)
        ray_own = np.repeat(own_arg, per)
        others = hits[:, 1:].copy()
        others[ray_own >= 0, ray_own[ray_own >= 0]] = 0  # the own group's subtree is skipped
        expected = np.where(ray_own >= 0, others.max(axis=1), hits[:, 0])
        assert 0.1 < ours.mean() < 0.9  # both blocked and free rays are exercised
        np.testing.assert_array_equal(ours, expected)
    np.testing.assert_array_equal(hits[:, 0], hits[:, 1:].max(axis=1))  # groups partition the mesh


def test_lights_in_many_chunks_give_the_same_pixels(monkeypatch):
    sets = [random_lights(300, 1, 6), random_lights(45, 2, 6), random_lights(1, 3, 6)]
    one, mask = renderers.render("girl", sets, 24, 24, material="phong")
    monkeypatch.setattr(raycaster, "VISIBILITY_BYTES", 24 * 24 * 3 * 4)  # 32 lights per chunk
    assert raycaster.chunk_length(int(mask.sum()) * 3, 300) == 32
    many, mask2 = renderers.render("girl", sets, 24, 24, material="phong")
    assert torch.equal(mask, mask2) and torch.equal(one, many)


def test_direction_order_sorts_within_segments_and_brings_neighbours_together():
    lights = random_lights(2000, 4, 6)
    segment = torch.arange(2000) // 700
    order = raycaster.direction_order(lights.directions.float(), segment).long()
    assert torch.equal(order.sort().values, torch.arange(2000))
    assert torch.equal(segment[order], segment)  # each segment stays in place
    d = lights.directions[order]
    sorted_gap = (d[1:] * d[:-1]).sum(1).clamp(-1, 1).acos().median()
    random_gap = (lights.directions[1:] * lights.directions[:-1]).sum(1).clamp(-1, 1).acos().median()
    assert sorted_gap < 0.25 * random_gap
