"""Scene receptance: how much light from each map pixel's direction the visible scene can receive.

For a scene, a view (camera and image size) and a map grid (H, W), the receptance of map
pixel (i, j), whose centre direction is ω, is

    V(ω) = Σ_p w_p · max(0, n_s(p) · ω) · [n_g(p) · ω > 0] · [the ray p → ω misses the ground square]

over the scene pixels p whose primary ray hits the scene (w_p = 1 image pixel each: the
errors the project measures weigh image pixels alike). Those are the terms of the ray
caster's shading (:mod:`renderers.kernels`) for a light at ω — both horizons and the
ground square — without the triangles' shadows: V is a conservative probe. Where V = 0,
no visible point receives ω, so a light there changes no pixel of any render of the view
(nor of the exact ground truth, which treats each map pixel as a light at its centre);
where a triangle blocks ω for every point V may still be > 0.

The sum is exact at every pixel centre without visiting every (point, pixel) pair: for a
point and a map row (θ fixed) each term is a condition on the azimuth φ whose breakpoints
are closed-form (a horizon ``a sin φ + b cos φ + c = 0``, a side of the ground square
``sin φ`` or ``cos φ`` = const), so the row splits into at most 13 arcs on which the
condition is constant, and n_s · ω = a sin φ + b cos φ + c is linear in (sin φ, cos φ).
Each arc adds its point's (1, a, b, c) to a running difference array of the row; prefix
sums then give V at every pixel in O(P · H + H · W) instead of O(P · H · W). The
conditions are relaxed by :data:`MARGIN` (a horizon counts from −MARGIN, the ground square
is shrunk by MARGIN) so float32 rounding in the renderer cannot make a received direction
look unreceived: the zeros stay conservative.

Results are kept per view in memory (:func:`receptance` caches them like the visibility).
"""

from __future__ import annotations

import math
from dataclasses import asdict

import torch
import warp as wp

from pipeline.core.kept import Kept
from pipeline.core.warp_runtime import launch_tiled

from . import receptance_kernels as rk
from .camera import Camera, view_camera
from .raycaster import scene_mesh, trace_primary, warp_device
from .scenes import Scene, get_scene

#: Relaxation of every condition (cosines and metres): a direction within MARGIN of
#: receiving counts as received, so V's zeros survive the renderer's float32 rounding.
MARGIN = 1e-5

#: Point chunks on a GPU (each adds a (H, W + 1) float64 difference array per sum): threads enough to fill it.
_GPU_CHUNKS = 16

#: The receptances of the last views and map sizes asked for.
_KEPT: "Kept[torch.Tensor]" = Kept(16)


def receptance(
    scene: "str | Scene",
    view: "int | Camera",
    width: int,
    height: int,
    map_height: int,
    map_width: int,
    device="cpu",
) -> torch.Tensor:
    """V(ω) of every pixel of a ``map_height`` × ``map_width`` map for a scene and view.

    Args:
        scene: a scene name, mesh path or :class:`Scene`.
        view: 0 (default camera), an orbit index or a :class:`Camera` (as :func:`view_camera`).
        width, height: the render's image size, pixels.
        map_height, map_width: the map grid (the map sampled; V depends only on its size).
        device: where to trace and compute.

    Returns:
        (map_height, map_width) float64 tensor on ``device``: Σ over visible scene pixels of
        max(0, n_s·ω), in image pixels (0 exactly where no visible point receives ω).
    """
    scene = get_scene(scene)
    camera = view_camera(scene, view)
    device = torch.device(device)
    key = view_key(scene, camera, width, height, device) + (int(map_height), int(map_width))

    def compute() -> torch.Tensor:
        extent = float(scene.ground_extent) if scene.ground else None
        return receptance_of_points(
            *visible_points(scene, camera, width, height, device), map_height, map_width, extent
        )

    return _KEPT.get(key, compute).to(device)


def view_key(scene: Scene, camera: Camera, width: int, height: int, device: torch.device) -> tuple:
    """What a view's visible points depend on: the scene, the camera, the image size, the device type."""
    cam = tuple((k, tuple(v) if isinstance(v, (tuple, list)) else v) for k, v in asdict(camera).items())
    return (scene.key, cam, int(width), int(height), torch.device(device).type)


def forget() -> None:
    """Drop every cached receptance (tests)."""
    _KEPT.clear()


def visible_points(scene: Scene, camera: Camera, width: int, height: int, device: torch.device):
    """The visible shading points as the shadow rays see them: (origin, n_s, n_g, weight).

    origin (P, 3) is the hit point moved along n_g by the shadow offset, as the ray caster
    starts its shadow rays; normals (P, 3) face the camera; weight (P,) counts image pixels.
    Points that face straight up (the ground: n_s = n_g = +Y) receive the same directions
    wherever they are, so they are merged into one point of their count's weight.
    """
    _, hit, pos, ns, ng = trace_primary(scene, camera, width, height, device)
    m = hit.bool()
    offset = float(scene_mesh(scene, warp_device(device)).offset)
    origin = (pos[m].double() + offset * ng[m].double()).contiguous()
    ns, ng = ns[m].double(), ng[m].double()
    up = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64, device=device)
    flat = (ns == up).all(1) & (ng == up).all(1)
    weight = torch.ones(origin.shape[0], dtype=torch.float64, device=device)
    if int(flat.sum()) > 1:
        keep = ~flat
        first = flat.nonzero()[0]
        weight = torch.cat([weight[keep], flat.sum().double().reshape(1)])
        origin, ns, ng = (torch.cat([t[keep], t[first]]) for t in (origin, ns, ng))
    return origin, ns, ng, weight


def receptance_of_points(
    origin: torch.Tensor,
    ns: torch.Tensor,
    ng: torch.Tensor,
    weight: torch.Tensor,
    map_height: int,
    map_width: int,
    ground_extent: float | None,
) -> torch.Tensor:
    """V (map_height, map_width) float64 of points (P, 3) float64 of the given weights (P,).

    ``ground_extent``: half-size of the ground square y = 0, or None without a ground.
    """
    device = origin.device
    h, w, n = int(map_height), int(map_width), int(origin.shape[0])
    # One thread per (chunk of points, row); each chunk has its own rows, summed below in a fixed order.
    chunks = 1 if device.type == "cpu" else max(1, min(_GPU_CHUNKS, n // 1024))
    chunk_len = max(1, -(-n // chunks))
    diff = torch.zeros(4, chunks * h * (w + 1), dtype=torch.float64, device=device)
    wdev = warp_device(device)
    launch_tiled(
        rk.receptance_rows,
        chunks * h,
        [
            wp.from_torch(origin.contiguous(), dtype=wp.vec3d),
            wp.from_torch(ns.contiguous(), dtype=wp.vec3d),
            wp.from_torch(ng.contiguous(), dtype=wp.vec3d),
            wp.from_torch(weight.contiguous()),
            n,
            chunk_len,
            h,
            w,
            0 if ground_extent is None else 1,
            float(ground_extent or 0.0) - MARGIN,
            MARGIN,
        ],
        [wp.from_torch(diff[k]) for k in range(4)],
        wdev,
    )
    sums = diff.view(4, chunks, h, w + 1).sum(1).cumsum(2)[:, :, :w]
    phi = (torch.arange(w, dtype=torch.float64, device=device) + 0.5) * (2.0 * math.pi / w)
    value = sums[1] * torch.sin(phi) + sums[2] * torch.cos(phi) + sums[3]
    received = sums[0] > 0.5
    # Received within the margin but with n_s·ω ≈ 0: keep it received (a zero must be exact).
    tiny = torch.finfo(torch.float64).tiny
    return torch.where(received, value.clamp_min(tiny), torch.zeros_like(value))
