"""Warp kernels of the exact ground truth: one thread per shaded pixel walks the map's blocks.

For a pixel with shadow-ray origin o, shading normal n and geometric normal g, the walk
over superblocks, then their blocks (:mod:`renderers.map_blocks`) decides per block:

* **dark** — every light is below the horizon of n or of g, or (with a ground) every ray
  from o meets the ground square: the block adds nothing, no light is visited;
* **occluded** — its cone meets the cone of an occluder sphere seen from o
  (:mod:`renderers.occluder_spheres`): its shadow rays are cast, in one packet walk of
  the BVH (:func:`renderers.bvh.occlusion_bits`), into one row of 64 bits;
* **open** — otherwise no triangle can block any of its lights.

:func:`walk` does one of three jobs over the same decisions, so that the rows of bits
line up: count the occluded blocks (and the rays they need), cast their rays, or shade.
Shading adds each block's lights in float64: an open block wholly above both horizons of
a diffuse point (no Phong lobe inside it) adds its precomputed Σ E_k ω_kᵀ · n at once;
any other block adds its lights one by one with the terms of :func:`renderers.kernels.shade`
(same visibility: bit, geometric horizon, ground square).
"""

from __future__ import annotations

import warp as wp

from . import bvh
from .kernels import blocked, ground_hit

COUNT = 0
TRACE = 1
SHADE = 2
#: SHADE, but light by light everywhere, marking each light that adds to the pixel (tests).
EXPAND = 3


@wp.kernel
def sphere_cones(pos: wp.array(dtype=wp.vec3), ng: wp.array(dtype=wp.vec3), own_group: wp.array(dtype=wp.int32),
                 spheres: wp.array(dtype=wp.vec4), sphere_group: wp.array(dtype=wp.int32), n_spheres: int,
                 offset: float, start: int, count: int, cones: wp.array(dtype=wp.vec4)):
    """Cone of every occluder sphere seen from pixel p's shadow-ray origin: axis xyz and sin β,
    with sin β = −1 for a sphere of the pixel's own convex group (never met) and 2 when
    the origin is inside the sphere (always met)."""
    i = wp.tid() + start
    if i >= count:
        return
    o = pos[i] + offset * ng[i]
    own = own_group[i]
    for s in range(n_spheres):
        sp = spheres[s]
        u = wp.vec3(sp[0], sp[1], sp[2]) - o
        d = wp.length(u)
        out = wp.vec4(0.0, 0.0, 0.0, 2.0)
        if own >= 0 and sphere_group[s] == own:
            out = wp.vec4(0.0, 0.0, 0.0, -1.0)
        elif d > sp[3] * 1.001:
            u = u / d
            out = wp.vec4(u[0], u[1], u[2], sp[3] / d)
        cones[i * n_spheres + s] = out


@wp.func
def cones_meet(cone: wp.vec4, cos_a: float, sphere: wp.vec4):
    """Whether a block's cone (axis, sin α; cos α) meets a sphere's cone (axis, sin β)."""
    sin_b = sphere[3]
    result = bool(False)
    if sin_b > 1.0 or cos_a < -1.0:
        result = True
    elif sin_b >= 0.0:
        cos_b = wp.sqrt(1.0 - sin_b * sin_b)
        along = cone[0] * sphere[0] + cone[1] * sphere[1] + cone[2] * sphere[2]
        result = along >= cos_a * cos_b - cone[3] * sin_b  # angle between axes <= α + β
    return result


@wp.func
def all_below(cone: wp.vec4, n: wp.vec3):
    """Every direction of the cone has n·ω <= 0 (False for an undecided cone)."""
    return cone[0] * n[0] + cone[1] * n[1] + cone[2] * n[2] <= -cone[3]


@wp.func
def all_above(cone: wp.vec4, n: wp.vec3):
    """Every direction of the cone has n·ω > 0."""
    return cone[0] * n[0] + cone[1] * n[1] + cone[2] * n[2] >= cone[3]


@wp.func
def all_meet_ground(cone: wp.vec4, cos_a: float, o: wp.vec3, extent: float):
    """Every ray from o (above the ground) along the cone meets the ground square y = 0."""
    result = bool(False)
    if o[1] > 0.0 and cos_a >= -1.0:
        c1 = -cone[1]  # cosine of the axis' angle from straight down
        s1 = wp.sqrt(wp.max(1.0 - c1 * c1, 0.0))
        cos_g = c1 * cos_a - s1 * cone[3]  # widest angle from straight down: axis angle + α
        sin_g = s1 * cos_a + c1 * cone[3]
        if cos_g > 1.0e-3 and sin_g >= 0.0:
            reach = o[1] * sin_g / cos_g  # horizontal distance to the farthest ground hit
            limit = extent * 0.999
            result = wp.abs(o[0]) + reach < limit and wp.abs(o[2]) + reach < limit
    return result


@wp.kernel
def walk(job: int, nodes: wp.array(dtype=float), triangles: wp.array(dtype=float), box_lo: wp.vec3,
         box_hi: wp.vec3, pos: wp.array(dtype=wp.vec3), ns: wp.array(dtype=wp.vec3), ng: wp.array(dtype=wp.vec3),
         view: wp.array(dtype=wp.vec3), own_group: wp.array(dtype=wp.int32), cones: wp.array(dtype=wp.vec4),
         n_spheres: int, light_dir: wp.array(dtype=wp.vec3), light_pow: wp.array(dtype=wp.vec3),
         order: wp.array(dtype=wp.int32), block_first: wp.array(dtype=wp.int32),
         super_first: wp.array(dtype=wp.int32), block_cone: wp.array(dtype=wp.vec4),
         block_cos: wp.array(dtype=float), super_cone: wp.array(dtype=wp.vec4), super_cos: wp.array(dtype=float),
         block_sums: wp.array(dtype=wp.mat33d), has_ground: int, ground_extent: float, shadows: int,
         kd: float, ks: float, shininess: float, offset: float, row_first: wp.array(dtype=wp.int64),
         start: int, count: int, bits: wp.array(dtype=wp.uint32), rows: wp.array(dtype=wp.int32),
         rays: wp.array(dtype=wp.int32), brute: wp.array(dtype=wp.int32), out: wp.array(dtype=wp.vec3d),
         lit: wp.array(dtype=wp.uint8)):
    """One job (COUNT, TRACE, SHADE or EXPAND) for pixel i; see the module docstring.

    COUNT writes rows[i] (occluded blocks), rays[i] (shadow rays they need: lights above
    both horizons) and brute[i] (the rays a ray per light above both horizons would
    cast). TRACE writes those blocks' bits from row row_first[i] on; SHADE reads them and
    writes out[i], the pixel's radiance without the ambient term. EXPAND also sets
    lit[i·L + k] = 1 for every stored light k that is visible and above both horizons.
    """
    i = wp.tid() + start
    if i >= count:
        return
    x = pos[i]
    n = ns[i]
    g = ng[i]
    o = x + offset * g
    v = view[i]
    own = own_group[i]
    mirror = 2.0 * wp.dot(n, v) * n - v  # r·v = ω·mirror: the Phong lobe's axis
    specular = ks > 0.0
    diffuse = kd / wp.pi
    spec_norm = ks * (shininess + 2.0) / (2.0 * wp.pi)
    nd = wp.vec3d(wp.float64(n[0]), wp.float64(n[1]), wp.float64(n[2]))
    row = int(0)
    if job != COUNT:
        row = int(row_first[i])
    n_rows = int(0)
    n_rays = int(0)
    n_brute = int(0)
    acc = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
    ground = has_ground != 0 and shadows != 0
    for sb in range(super_first.shape[0] - 1):
        sc = super_cone[sb]
        if all_below(sc, g) or all_below(sc, n):
            continue
        s_dark = bool(False)
        if ground:
            s_dark = all_meet_ground(sc, super_cos[sb], o, ground_extent)
        if s_dark and job != COUNT:
            continue
        mask = wp.uint64(0)
        if shadows != 0 and not s_dark:
            for s in range(n_spheres):
                if cones_meet(sc, super_cos[sb], cones[i * n_spheres + s]):
                    mask = mask | (wp.uint64(1) << wp.uint64(s))
        for b in range(super_first[sb], super_first[sb + 1]):
            bc = block_cone[b]
            if all_below(bc, g) or all_below(bc, n):
                continue
            above = all_above(bc, g) and all_above(bc, n)
            k0 = block_first[b]
            k1 = block_first[b + 1]
            if job == COUNT:
                if above:
                    n_brute += k1 - k0
                else:
                    for k in range(k0, k1):
                        w = light_dir[k]
                        if wp.dot(n, w) > 0.0 and wp.dot(g, w) > 0.0:
                            n_brute += 1
            dark = bool(s_dark)
            if ground and not dark:
                dark = all_meet_ground(bc, block_cos[b], o, ground_extent)
            if dark:
                continue
            occluded = bool(False)
            if mask != wp.uint64(0):
                for s in range(n_spheres):
                    if (mask >> wp.uint64(s)) & wp.uint64(1) != wp.uint64(0):
                        if cones_meet(bc, block_cos[b], cones[i * n_spheres + s]):
                            occluded = True
                            break
            if job == COUNT:
                if occluded:
                    n_rows += 1
                    for k in range(k0, k1):
                        w = light_dir[k]
                        if wp.dot(n, w) > 0.0 and wp.dot(g, w) > 0.0:
                            n_rays += 1
                continue
            if job == TRACE:
                if occluded:
                    bvh.occlusion_bits(nodes, triangles, light_dir, light_pow, order, k0, k1, k0, o, n, g, own, 1,
                                       box_lo, box_hi, bc, block_cos[b], bits, row, 2)
                    row += 1
                continue
            # SHADE
            lobe = specular and not all_below(bc, mirror)
            may_hit_ground = ground and o[1] > 0.0 and not all_above(bc, wp.vec3(0.0, 1.0, 0.0))
            if above and not occluded and not lobe and not may_hit_ground and job == SHADE:
                acc = acc + wp.float64(diffuse) * (block_sums[b] * nd)
                continue
            for k in range(k0, k1):
                w = light_dir[k]
                cos_n = wp.dot(n, w)
                if cos_n <= 0.0 or wp.dot(g, w) <= 0.0:
                    continue
                if occluded:
                    if blocked(bits, row, 2, k - k0):
                        continue
                if may_hit_ground:
                    if ground_hit(o, w, ground_extent, 1.0e30) < 1.0e30:
                        continue
                if job == EXPAND:
                    lit[i * light_dir.shape[0] + k] = wp.uint8(1)
                f = float(diffuse)
                if lobe:
                    r = 2.0 * cos_n * n - w
                    rv = wp.dot(r, v)
                    if rv > 0.0:
                        f = f + spec_norm * wp.pow(rv, shininess)
                e = light_pow[k] * (f * cos_n)
                acc = acc + wp.vec3d(wp.float64(e[0]), wp.float64(e[1]), wp.float64(e[2]))
            if occluded:
                row += 1
    if job == COUNT:
        rows[i] = n_rows
        rays[i] = n_rays
        brute[i] = n_brute
    if job == SHADE or job == EXPAND:
        out[i] = acc
