"""The exact ground truth: every pixel of the map a light, with shadows, without a ray it can skip.

``exact_render`` gives what the ray caster (:mod:`renderers.raycaster`) gives with every
pixel of ``light_map`` as a light — the same shadow rays, bit for bit, the same terms,
summed in float64 — while casting only the rays a triangle could block: per pixel, the
lights of the map's blocks (:mod:`renderers.map_blocks`) whose cone meets an occluder
sphere's (:mod:`renderers.occluder_spheres`), above both horizons and not on their way
to the ground square. Blocks wholly below a horizon are skipped, open blocks of a
diffuse point are one 3×3 product each (see :mod:`renderers.exact_kernels`). The rays'
answers are kept per view (:mod:`renderers.visibility_store`): a later ground truth of
the view — another map, a rotation, another material — casts none.
"""

from __future__ import annotations

import threading
import weakref
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import warp as wp

from pipeline.core.warp_runtime import launch_tiled

from . import exact_kernels as ek
from . import visibility_store
from .bvh import build_bvh
from .camera import Camera
from .map_blocks import BLOCK, GROUP, lobe_coefficients, map_blocks
from .materials import Material
from .occluder_spheres import MAX_SPHERES, occluder_spheres
from .raycaster import background, scene_mesh, shadow_bvh, trace_primary_groups, warp_device
from .scenes import Scene


@dataclass
class ExactStats:
    """What one exact ground truth did: shadow rays cast (0 when the view's visibility was
    kept), the rays a ray per (pixel, light above both horizons) would cast, and where
    the visibility came from: ``"traced"``, ``"memory"`` or ``"disk"``."""

    rays: int
    brute_rays: int
    visibility: str


_SPHERES: "weakref.WeakKeyDictionary[Scene, dict]" = weakref.WeakKeyDictionary()
_LOCK = threading.Lock()


def _vec3(t: torch.Tensor) -> wp.array:
    return wp.from_torch(t.contiguous(), dtype=wp.vec3)


def scene_spheres(scene: Scene, device: str) -> tuple[wp.array, wp.array, int]:
    """The scene's occluder spheres and their groups on a warp device (built once), and their count."""
    with _LOCK:
        per_device = _SPHERES.setdefault(scene, {})
        if device not in per_device:
            if scene.occluders:
                flat = build_bvh(scene.vertices, scene.faces, scene_mesh(scene, device).groups)
                spheres, groups = occluder_spheres(flat)
            else:
                spheres, groups = np.zeros((0, 4), np.float32), np.zeros(0, np.int32)
            count = len(groups)
            # One more sphere, of no group, enclosing all the others.
            lo = (spheres[:, :3] - spheres[:, 3:]).min(0) if count else np.zeros(3)
            hi = (spheres[:, :3] + spheres[:, 3:]).max(0) if count else np.zeros(3)
            centre = 0.5 * (lo + hi)
            radius = float((np.linalg.norm(spheres[:, :3] - centre, axis=1) + spheres[:, 3]).max()) if count else 0.0
            enclosing = np.array([[*centre, radius * (1 + 1e-5)]], np.float32)
            per_device[device] = (
                wp.array(np.concatenate([spheres, enclosing]), dtype=wp.vec4, device=device),
                wp.array(np.append(groups, -1).astype(np.int32), dtype=wp.int32, device=device),
                count,
            )
        return per_device[device]


def visibility_key(
    scene: Scene,
    camera: Camera,
    width: int,
    height: int,
    grid: tuple[int, int],
    device: torch.device,
    block: int,
    group: int,
) -> dict:
    """What a view's visibility depends on (see :mod:`renderers.visibility_store`)."""
    cam = {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(camera).items()}
    return {
        "scene": scene.key,
        "camera": cam,
        "image": [int(width), int(height)],
        "grid": list(grid),
        "block": block,
        "group": group,
        "spheres": MAX_SPHERES,
        "device": torch.device(device).type,
    }


#: Launches the first exact GT of a view casts its shadow rays in when it reports progress.
PROGRESS_STEPS = 50

#: Largest whole Phong shininess whose lobe open blocks sum as a polynomial (moments of
#: degree ns + 1: (ns + 2)(ns + 3)/2 of them per block, and as many coefficients per point).
MOMENT_SHININESS = 20


def exact_render(
    scene: Scene,
    light_map: torch.Tensor,
    camera: Camera,
    width: int,
    height: int,
    material: Material,
    ambient: torch.Tensor,
    background_map: torch.Tensor | None,
    device,
    cache_dir: str | Path | None = None,
    block: int = BLOCK,
    group: int = GROUP,
    lit: torch.Tensor | None = None,
    progress=None,
) -> tuple[torch.Tensor, torch.Tensor, ExactStats]:
    """``scene`` lit by every pixel of ``light_map`` (3, H, W) as a directional light.

    Args:
        ambient: (3,) ambient radiance A (multiplied by ka).
        background_map: the map background pixels show (usually the full-resolution one).
        cache_dir: folder of the on-disk visibility (``cache_dir/visibility``); None: memory only.
        block, group: block and superblock sizes (tests use small ones on small maps).
        lit: for tests, a (P·H·W,) uint8 zero tensor on ``device`` (P: scene pixels, row-major):
            set to 1 for each (scene pixel, map pixel i·W + j) whose light is visible and
            above both horizons (slow: every light is visited).
        progress: None, or ``progress(done, total, rays)`` called while the view's shadow rays are
            cast (only then: not when its visibility is kept): scene pixels done of ``total``, rays
            cast so far. The pixels are the same either way.

    Returns:
        image (height, width, 3) float32, mask (height, width) bool, and :class:`ExactStats`.
    """
    device = torch.device(device)
    wdev = warp_device(device)
    dirs, hit, pos, ns, ng, own = trace_primary_groups(scene, camera, width, height, device, convex_groups=True)
    mask = hit.bool()
    image = background(background_map, dirs)
    idx = mask.nonzero().squeeze(1)
    _, map_h, map_w = light_map.shape
    key = visibility_key(scene, camera, width, height, (map_w, map_h), device, block, group)
    folder = Path(cache_dir) / "visibility" if cache_dir is not None else None
    stats = ExactStats(0, 0, "traced")
    if idx.numel():
        pix = [t[idx].contiguous() for t in (pos, ns, ng, own)] + [(-dirs[idx]).contiguous()]
        radiance, stats = _shade(
            scene, light_map.to(device), material, device, wdev, key, folder, block, group, lit, progress, *pix
        )
        ka_ambient = material.ka * ambient.to(device=device, dtype=torch.float64)
        image[idx] = (radiance + ka_ambient).float()
    return image.reshape(height, width, 3), mask.reshape(height, width), stats


def _shade(scene, light_map, material, device, wdev, key, folder, block, group, lit, progress, pos, ns, ng, own, view):
    """(P, 3) float64 radiance of the shaded points without the ambient term, and the stats."""
    n_pix = pos.shape[0]
    _, map_h, map_w = light_map.shape
    blocks = map_blocks(map_h, map_w, device, block, group)
    shadows = bool(scene.occluders)
    geo = shadow_bvh(scene, wdev) if shadows else scene_mesh(scene, wdev)
    spheres, sphere_group, n_spheres = scene_spheres(scene, wdev)
    cones = wp.empty(n_pix * (n_spheres + 1), dtype=wp.vec4, device=wdev)
    cones_cos = wp.empty(n_pix * (n_spheres + 1), dtype=float, device=wdev)
    point_args = [_vec3(pos), _vec3(ng), wp.from_torch(own)]
    launch_tiled(
        ek.sphere_cones,
        n_pix,
        point_args + [spheres, sphere_group, n_spheres, float(geo.offset)],
        [cones, cones_cos],
        wdev,
    )
    power = blocks.power(light_map)
    sums = blocks.block_sums(power)
    super_sums = blocks.super_sums(sums)
    dummy = wp.zeros(16, dtype=float, device=wdev)
    order = torch.arange(blocks.directions.shape[0], dtype=torch.int32, device=device)
    nodes, triangles = (geo.bvh_nodes, geo.bvh_triangles) if shadows else (dummy, dummy)
    # The walk's arguments before [start, count]: everything but the job, the rows' first row and the outputs.
    shared = [
        nodes,
        triangles,
        wp.vec3(*geo.box_lo.tolist()),
        wp.vec3(*geo.box_hi.tolist()),
        _vec3(pos),
        _vec3(ns),
        _vec3(ng),
        _vec3(view),
        wp.from_torch(own),
        cones,
        cones_cos,
        n_spheres,
        _vec3(blocks.directions),
        _vec3(power.float()),
        wp.from_torch(order),
        wp.from_torch(blocks.block_first),
        wp.from_torch(blocks.super_first),
        wp.from_torch(blocks.block_cone, dtype=wp.vec4),
        wp.from_torch(blocks.block_cos),
        wp.from_torch(blocks.super_cone, dtype=wp.vec4),
        wp.from_torch(blocks.super_cos),
        wp.from_torch(sums, dtype=wp.mat33d),
        wp.from_torch(super_sums, dtype=wp.mat33d),
        1 if scene.ground else 0,
        float(scene.ground_extent),
        1 if shadows else 0,
        float(material.kd),
        float(material.ks),
        float(material.ns),
        _whole(material.ns),
        float(geo.offset),
    ] + _lobe_moments(material, blocks, power, ns, view)
    counts = [torch.zeros(n_pix, dtype=torch.int32, device=device) for _ in range(3)]
    out = torch.zeros(n_pix, 3, dtype=torch.float64, device=device)
    stored_lit = torch.zeros(max(1, lit.numel() if lit is not None else 1), dtype=torch.uint8, device=device)

    def outputs(bits):
        return (
            [bits]
            + [wp.from_torch(c) for c in counts]
            + [wp.from_torch(out, dtype=wp.vec3d), wp.from_torch(stored_lit)]
        )

    def launch(job, row_first, bits, start=0, end=n_pix):
        before = [job] + shared + [wp.from_torch(row_first, dtype=wp.int64)]
        launch_tiled(ek.walk, end, before, outputs(bits), wdev, start=start)

    vis, source = visibility_store.recall(key, folder, device, wdev)
    stats = ExactStats(0, 0, source)
    if vis is None:
        no_rows = torch.zeros(n_pix, dtype=torch.int64, device=device)
        launch(ek.COUNT, no_rows, wp.zeros(2, dtype=wp.uint32, device=wdev))
        rows = counts[0].clone()
        total = int(rows.long().sum())
        bits = wp.zeros(max(2, 2 * total), dtype=wp.uint32, device=wdev)
        if progress is None:
            launch(ek.TRACE, _row_first(rows), bits)
        else:  # in PROGRESS_STEPS launches over the points, each point's rays as in one launch
            first = _row_first(rows)
            for step in range(PROGRESS_STEPS):
                start, end = n_pix * step // PROGRESS_STEPS, n_pix * (step + 1) // PROGRESS_STEPS
                launch(ek.TRACE, first, bits, start, end)
                progress(end, n_pix, int(counts[1][:end].long().sum()))
        stats = ExactStats(int(counts[1].long().sum()), int(counts[2].long().sum()), "traced")
        vis = visibility_store.Visibility(rows, bits)
        visibility_store.keep(key, vis, folder)
    launch(ek.SHADE if lit is None else ek.EXPAND, _row_first(vis.rows), vis.bits)
    if lit is not None:  # stored light order -> map pixel order
        n_lights = blocks.pixel.shape[0]
        lit.view(n_pix, n_lights)[:, blocks.pixel] = stored_lit.view(n_pix, n_lights)
    return out, stats


def _lobe_moments(material: Material, blocks, power: torch.Tensor, normal: torch.Tensor, view: torch.Tensor) -> list:
    """The walk's [n_mono, coeffs, block_moments, super_moments]: the Phong lobe of open blocks as
    a polynomial (see :mod:`renderers.exact_kernels`), or n_mono = 0 (light by light) when its
    shininess is not a whole number up to :data:`MOMENT_SHININESS`."""
    device = power.device
    shininess = _whole(material.ns)
    if material.ks <= 0.0 or not 1 <= shininess <= MOMENT_SHININESS:
        empty = wp.from_torch(torch.zeros(1, 3, dtype=torch.float64, device=device), dtype=wp.vec3d)
        return [0, wp.from_torch(torch.zeros(1, dtype=torch.float64, device=device)), empty, empty]
    n, v = normal.double(), view.double()
    mirror = 2.0 * (n * v).sum(1, keepdim=True) * n - v
    coeffs = lobe_coefficients(mirror, n, shininess)
    moments = blocks.lobe_moments(power, shininess + 1)
    as_vec = lambda m: wp.from_torch(m.reshape(-1, 3).contiguous(), dtype=wp.vec3d)  # noqa: E731
    return [
        coeffs.shape[1],
        wp.from_torch(coeffs.reshape(-1).contiguous()),
        as_vec(moments),
        as_vec(blocks.super_sums(moments)),
    ]


def _whole(shininess: float) -> int:
    """The Phong shininess as a whole number for exponentiation by squaring, or 0 (use pow)."""
    return int(shininess) if shininess == int(shininess) and 1 <= shininess <= 1 << 20 else 0


def _row_first(rows: torch.Tensor) -> torch.Tensor:
    """(P,) int64 first row of each pixel's occluded blocks."""
    first = torch.cumsum(rows.long(), 0) - rows.long()
    return first.contiguous()
