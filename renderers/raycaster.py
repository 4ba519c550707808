"""Ray casting a scene under one or several light sets: primary rays, shading, background.

One call renders one camera view of one scene under S light sets (e.g. every method,
or every frame of a sequence) and returns S linear images plus the object mask. The
scene's warp BVH (primary rays) and its shadow-ray BVH (:mod:`renderers.bvh`) are built
once per device, and a light set (or list of them) used by several renders is uploaded
once (see :func:`upload_lights`), with its lights sorted by direction for the shadow
rays' packets. Shadow rays are answered first, one bit per (pixel, light), then shaded
in the lights' own order, so the pixels do not depend on that sorting.
"""

from __future__ import annotations

import hashlib
import threading
import weakref
from collections import OrderedDict
from dataclasses import astuple, dataclass

import numpy as np
import torch
import warp as wp

from pipeline.core import warp_runtime
from pipeline.core.envmap import directions_to_pixels

from . import kernels
from .bvh import build_bvh
from .camera import Camera
from .light_upload import LightUpload, cosine_table, direction_order, upload_lights  # noqa: F401 (re-exported)
from .materials import Material
from .occluders import occluder_groups
from .scenes import Scene

#: Shadow-ray origin offset along the geometric normal, as a fraction of the scene's size.
OFFSET_FRACTION = 1e-4
#: Most bytes of shadow-ray visibility bits held at once (more lights go in chunks).
VISIBILITY_BYTES = 32 << 20


@dataclass(frozen=True)
class Skips:
    """Work the ray caster leaves out because it cannot change a pixel (all on by default).

    Attributes:
        occluder_free: cast no shadow rays in a scene without possible occluders (``ball``).
        horizon: no shadow ray for a light below the shading or geometric horizon, or of zero power.
        specular: no Phong evaluation when ks = 0.
        background: shade only pixels whose primary ray hit geometry.
        own_convex_group: no BVH query of the convex occluder group a shadow ray leaves
            from (see :mod:`renderers.occluders`).
    """

    occluder_free: bool = True
    horizon: bool = True
    specular: bool = True
    background: bool = True
    own_convex_group: bool = True


NO_SKIPS = Skips(False, False, False, False, False)


def warp_device(device: torch.device) -> str:
    device = torch.device(device)
    if device.type == "cuda":
        return f"cuda:{device.index if device.index is not None else torch.cuda.current_device()}"
    return "cpu"


# --------------------------------------------------------------------------- uploads

_MESHES: "weakref.WeakKeyDictionary[Scene, dict]" = weakref.WeakKeyDictionary()
_LOCK = threading.Lock()


@dataclass
class DeviceScene:
    """A scene's geometry on one device, built once (see :func:`scene_mesh`).

    Attributes:
        mesh: warp BVH of the triangles (primary rays), grouped by occluder group when the
            scene casts shadows.
        corner_normals: (3F,) vec3 shading normal of each face corner.
        offset: shadow-ray origin offset along the geometric normal, metres.
        box_lo, box_hi: (3,) float64 bounds of the mesh padded by 2·offset.
        face_group: (F,) int32 occluder group of each face.
        group_convex: (G,) int32, 1 for a convex group; all zeros = never skip the own group.
        no_convex: (G,) int32 zeros (the own-group skip switched off).
        groups: (F,) int32 numpy copy of ``face_group``, for building the shadow rays' BVH.
        bvh_nodes, bvh_triangles: the shadow rays' BVH (:mod:`renderers.bvh`), flat float32;
            built on first use (:func:`shadow_bvh`), None until then.
    """

    mesh: wp.Mesh
    corner_normals: wp.array
    offset: float
    box_lo: np.ndarray
    box_hi: np.ndarray
    face_group: wp.array
    group_convex: wp.array
    no_convex: wp.array
    groups: np.ndarray
    bvh_nodes: wp.array | None = None
    bvh_triangles: wp.array | None = None


def scene_mesh(scene: Scene, device: str) -> DeviceScene:
    """The scene's warp BVH, normals, shadow offset and occluder groups on ``device`` (built once)."""
    with _LOCK:
        per_device = _MESHES.setdefault(scene, {})
        if device not in per_device:
            lo, hi = scene.bounds()
            size = float(np.linalg.norm(hi - lo))
            offset = OFFSET_FRACTION * size
            pad = 2 * offset  # boxes padded so their test never rejects a true hit
            points = wp.array(scene.vertices, dtype=wp.vec3, device=device)
            indices = wp.array(scene.faces.reshape(-1), dtype=wp.int32, device=device)
            n_faces = scene.triangle_count
            if scene.occluders:
                groups = occluder_groups(scene.vertices, scene.faces, offset)
                face_group = groups.face_group
                mesh = wp.Mesh(
                    points=points, indices=indices, groups=wp.array(face_group, dtype=wp.int32, device=device)
                )
                convex = groups.convex.astype(np.int32)
            else:  # no shadow rays unless asked for (Skips.occluder_free off): one group, never convex
                face_group = np.zeros(n_faces, dtype=np.int32)
                mesh = wp.Mesh(points=points, indices=indices)
                convex = np.zeros(1, dtype=np.int32)
            per_device[device] = DeviceScene(
                mesh=mesh,
                corner_normals=wp.array(
                    np.asarray(scene.corner_normals, np.float32).reshape(-1, 3), dtype=wp.vec3, device=device
                ),
                offset=offset,
                box_lo=lo - pad,
                box_hi=hi + pad,
                face_group=wp.array(face_group, dtype=wp.int32, device=device),
                group_convex=wp.array(convex, dtype=wp.int32, device=device),
                no_convex=wp.zeros(len(convex), dtype=wp.int32, device=device),
                groups=face_group,
            )
        return per_device[device]


def shadow_bvh(scene: Scene, device: str) -> DeviceScene:
    """:func:`scene_mesh` with the shadow rays' BVH built (once per scene and device)."""
    geo = scene_mesh(scene, device)
    with _LOCK:
        if geo.bvh_nodes is None:
            flat = build_bvh(scene.vertices, scene.faces, geo.groups)
            geo.bvh_triangles = wp.array(flat.triangles.reshape(-1), dtype=float, device=device)
            geo.bvh_nodes = wp.array(flat.nodes.reshape(-1), dtype=float, device=device)
    return geo


# --------------------------------------------------------------------------- rendering


def _vec3(t: torch.Tensor) -> wp.array:
    return wp.from_torch(t, dtype=wp.vec3)


def background(envmap: torch.Tensor | None, dirs: torch.Tensor) -> torch.Tensor:
    """Environment radiance (P, 3) seen along unit directions (P, 3): the containing pixel's value."""
    if envmap is None:
        return torch.zeros_like(dirs)
    row, col = directions_to_pixels(dirs.double(), envmap.shape[-2], envmap.shape[-1])
    return envmap.to(dirs.device)[:, row, col].T.float()


def trace_primary(scene: Scene, camera: Camera, width: int, height: int, device: torch.device):
    """Primary rays of every pixel (row-major) and what they hit.

    Returns:
        dirs (P, 3) unit ray directions, hit (P,) int32 (1 on scene pixels), and for hit
        pixels the point pos (P, 3), shading normal ns and geometric normal ng (P, 3),
        both turned towards the camera; P = width·height, float32, on ``device``.
    """
    return trace_primary_groups(scene, camera, width, height, device, convex_groups=False)[:5]


def trace_primary_groups(
    scene: Scene, camera: Camera, width: int, height: int, device: torch.device, convex_groups: bool = True
):
    """:func:`trace_primary` plus own (P,) int32: the convex occluder group the pixel's point
    lies on, seen from outside, or −1 (always −1 without ``convex_groups``); see
    :func:`renderers.kernels.intersect`."""
    wdev = warp_device(device)
    geo = scene_mesh(scene, wdev)
    origin, dirs = camera.rays(width, height, device=device)
    n = dirs.shape[0]
    hit, own = (torch.empty(n, dtype=torch.int32, device=device) for _ in range(2))
    pos, ns, ng = (torch.empty(n, 3, dtype=torch.float32, device=device) for _ in range(3))
    warp_runtime.launch_tiled(
        kernels.intersect,
        n,
        [
            geo.mesh.id,
            geo.corner_normals,
            wp.vec3(*origin.tolist()),
            _vec3(dirs),
            1 if scene.ground else 0,
            float(scene.ground_extent),
            geo.face_group,
            geo.group_convex if convex_groups else geo.no_convex,
        ],
        [wp.from_torch(hit), _vec3(pos), _vec3(ns), _vec3(ng), wp.from_torch(own)],
        wdev,
    )
    return dirs, hit, pos, ns, ng, own


def chunk_length(rows: int, max_set: int) -> int:
    """Lights per chunk: all of the largest set when the visibility bits of ``rows``
    (set, pixel) rows fit in :data:`VISIBILITY_BYTES`, else fewer; a multiple of 32."""
    fit = max(1, VISIBILITY_BYTES // (4 * max(rows, 1))) * 32
    return max(32, min(-(-max_set // 32) * 32, fit))


def render_view(
    scene: Scene,
    lights: LightUpload,
    camera: Camera,
    width: int,
    height: int,
    material: Material,
    ambient: torch.Tensor,
    envmap: torch.Tensor | None,
    device: torch.device,
    skips: Skips = Skips(),
    reuse_visibility: bool = False,
    light_model: str = "delta",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Render one view under every uploaded light set.

    Args:
        ambient: (S, 3) ambient radiance A per light set (multiplied by ka here).
        envmap: (3, H, W) map shown by background pixels, or None for black.
        reuse_visibility: keep the shadow rays' answers in memory and reuse them for a
            later render of the same view and light directions, whatever the light power
            or material (ground truth: its directions do not depend on the map).
        light_model: "delta" (every light a direction) or "lobe" (each light the vMF lobe of
            its sharpness, a set without lobes as deltas; see :mod:`renderers.materials`).

    Returns:
        images (S, height, width, 3) float32 linear radiance, mask (height, width) bool
        (True where the pixel sees the scene, False for background).
    """
    dirs, hit, pos, ns, ng, own = trace_primary_groups(
        scene, camera, width, height, device, convex_groups=skips.own_convex_group
    )
    n = dirs.shape[0]
    mask = hit.bool()
    shade_idx = mask.nonzero().squeeze(1) if skips.background else torch.arange(n, device=device)
    s_count = lights.count
    images = background(envmap, dirs).unsqueeze(0).repeat(s_count, 1, 1)  # (S, P, 3)
    if shade_idx.numel():
        key = None
        if reuse_visibility:
            digest = hashlib.sha1(lights.directions.cpu().numpy().tobytes()).hexdigest()
            key = (
                scene.key,
                astuple(camera),
                width,
                height,
                str(device),
                skips.background,
                skips.horizon,
                lights.sizes,
                digest,
                light_model,  # lobes trace the rays below the shading horizon too
            )
        gather = lambda t: t[shade_idx].contiguous()  # noqa: E731
        out = _shade_pixels(
            scene,
            lights,
            material,
            ambient,
            device,
            skips,
            gather(pos),
            gather(ns),
            gather(ng),
            gather(own),
            (-dirs[shade_idx]).contiguous(),
            key,
            light_model == "lobe",
        )
        hit_rows = mask[shade_idx]
        images[:, shade_idx[hit_rows]] = out[:, hit_rows]
    return images.reshape(s_count, height, width, 3), mask.reshape(height, width)


def _shade_pixels(
    scene: Scene,
    lights: LightUpload,
    material: Material,
    ambient: torch.Tensor,
    device: torch.device,
    skips: Skips,
    pos,
    ns,
    ng,
    own,
    view,
    key,
    lobes: bool = False,
) -> torch.Tensor:
    """(S, P, 3) radiance of P shaded points under every light set.

    Lights go in chunks (usually one): per chunk, :func:`kernels.visibility` casts the
    shadow rays into bits — or the bits kept under ``key`` are reused — then
    :func:`kernels.shade` sums the lights in their order.
    """
    global VISIBILITY_LAUNCHES
    wdev = warp_device(device)
    n_pix, s_count = pos.shape[0], lights.count
    rows = s_count * n_pix
    shadows = scene.occluders or not skips.occluder_free
    geo = shadow_bvh(scene, wdev) if shadows else scene_mesh(scene, wdev)
    max_set = max(lights.sizes, default=0)
    chunk = chunk_length(rows, max_set)
    words = chunk // 32 if shadows else 0
    starts = range(0, max(max_set, 1), chunk)
    if not shadows or 4 * rows * words * len(starts) > VISIBILITY_CACHE_BYTES:
        key = None  # nothing to keep, or too much
    kept = _kept_visibility(key)
    if kept is not None:
        bits = kept
    elif key is not None:  # one buffer per chunk, to keep
        bits = [wp.zeros(rows * words, dtype=wp.uint32, device=wdev) for _ in starts]
    else:  # one buffer for every chunk
        bits = [wp.zeros(max(1, rows * words), dtype=wp.uint32, device=wdev)]
    out = torch.empty(rows, 3, dtype=torch.float32, device=device)
    ka_ambient = (material.ka * ambient.to(device=device, dtype=torch.float64)).float().contiguous()
    cull = 1 if skips.horizon else 0
    # Kept visibility must hold for any light power, so only then are zero-power lights traced.
    # A lobe centred below the shading horizon still lights the point: its ray is traced
    # (rays below the geometric horizon never are).
    ray_cull = (1 if skips.horizon and not lobes else 0) | (2 if skips.horizon and key is None else 0)
    point_args = [_vec3(pos), _vec3(ns), _vec3(ng)]
    light_args = [_vec3(lights.directions), _vec3(lights.power)]
    table = cosine_table(device) if lobes else [wp.zeros(1, dtype=float, device=wdev)] * 3
    for c, first in enumerate(starts):
        chunk_bits = bits[min(c, len(bits) - 1)]
        if shadows and kept is None:
            VISIBILITY_LAUNCHES += 1
            warp_runtime.launch_tiled(
                kernels.visibility,
                rows,
                [geo.bvh_nodes, geo.bvh_triangles, wp.vec3(*geo.box_lo.tolist()), wp.vec3(*geo.box_hi.tolist())]
                + point_args
                + [wp.from_torch(own)]
                + light_args
                + [
                    wp.from_torch(lights.order(chunk)),
                    wp.from_torch(lights.set_start),
                    first,
                    chunk,
                    words,
                    float(geo.offset),
                    ray_cull,
                ],
                [n_pix, chunk_bits],
                wdev,
            )
        warp_runtime.launch_tiled(
            kernels.shade,
            rows,
            [1 if scene.ground else 0, float(scene.ground_extent)]
            + point_args
            + [_vec3(view)]
            + light_args
            + [
                wp.from_torch(lights.lobes, dtype=wp.vec4),
                wp.from_torch(lights.set_start),
                _vec3(ka_ambient),
                float(material.kd),
                float(material.ks),
                float(material.ns),
                float(geo.offset),
                1 if shadows else 0,
                cull,
                1 if (material.ks > 0 or not skips.specular) else 0,
                1 if lobes else 0,
                *table,
                first,
                chunk,
                words,
                chunk_bits,
                1 if first + chunk >= max_set else 0,
            ],
            [n_pix, _vec3(out)],
            wdev,
        )
    if kept is None and key is not None:
        _keep_visibility(key, bits)
    return out.reshape(s_count, n_pix, 3)


#: Most bytes of shadow-ray visibility kept for reuse (``render_view(reuse_visibility=True)``).
VISIBILITY_CACHE_BYTES = 256 << 20
#: How many times shadow rays were cast (tests check that kept visibility casts none).
VISIBILITY_LAUNCHES = 0
_KEPT: "OrderedDict[tuple, list]" = OrderedDict()


def forget_visibility() -> None:
    """Drop every kept shadow-ray visibility (benchmarks start cold with it)."""
    with _LOCK:
        _KEPT.clear()


def _kept_visibility(key) -> list | None:
    with _LOCK:
        if key is None or key not in _KEPT:
            return None
        _KEPT.move_to_end(key)
        return _KEPT[key]


def _keep_visibility(key, bits: list) -> None:
    """Keep ``bits`` under ``key``, dropping the least recently used entries beyond the budget."""
    with _LOCK:
        _KEPT[key] = bits
        while sum(b.capacity for v in _KEPT.values() for b in v) > VISIBILITY_CACHE_BYTES:
            _KEPT.popitem(last=False)
