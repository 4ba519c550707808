"""Warp kernels of the exact ground truth: one thread per shaded pixel walks the map's blocks.

For a pixel with shadow-ray origin o, shading normal n and geometric normal g, the walk
over superblocks, then their blocks (:mod:`renderers.map_blocks`) decides per block:

* **dark** — every light is below the horizon of n or of g, or (with a ground) every ray
  from o meets the ground square: the block adds nothing, no light is visited;
* **occluded** — its cone meets the cone of an occluder sphere seen from o
  (:mod:`renderers.occluder_spheres`): it gets one row of 64 bits, and its shadow rays
  are cast in one packet walk of the BVH (:func:`renderers.bvh.occlusion_bits`) — none
  when the cone reaches no leaf of the BVH;
* **open** — otherwise no triangle can block any of its lights.

:func:`walk` does one of three jobs over the same decisions, so that the rows of bits
line up: count the occluded blocks (and the rays they need), cast their rays, or shade.
Shading adds each block's lights in float64: an open block (or superblock) wholly above
both horizons adds its precomputed diffuse sum Σ E_k ω_kᵀ · n at once, and its Phong term
either not at all (the lobe is negligible there), or at once as well when the lobe is a
polynomial (a whole shininess ns, up to :data:`renderers.exact.MOMENT_SHININESS`) and the
block lies wholly on the lobe's side: Σ_k E_k (ω_k·r)^ns (n·ω_k) = Σ_α c_α M_α, the point's
coefficients of the degree-(ns + 1) polynomial times the block's moments Σ_k E_k ω_k^α.
Any other block adds its lights one by one with the terms of :func:`renderers.kernels.shade`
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
def sphere_cones(
    pos: wp.array(dtype=wp.vec3),
    ng: wp.array(dtype=wp.vec3),
    own_group: wp.array(dtype=wp.int32),
    spheres: wp.array(dtype=wp.vec4),
    sphere_group: wp.array(dtype=wp.int32),
    n_spheres: int,
    offset: float,
    start: int,
    count: int,
    cones: wp.array(dtype=wp.vec4),
    cones_cos: wp.array(dtype=float),
):
    """Cone of every occluder sphere seen from pixel p's shadow-ray origin — axis xyz and sin β
    in ``cones``, cos β in ``cones_cos`` — with sin β = −1 for a sphere of the pixel's own
    convex group (never met) and 2 when the origin is inside the sphere (always met).

    ``spheres`` holds n_spheres + 1 entries: the last one encloses all the others, so a
    direction outside its cone is outside every sphere's (one test instead of n_spheres).
    """
    i = wp.tid() + start
    if i >= count:
        return
    o = pos[i] + offset * ng[i]
    own = own_group[i]
    for s in range(n_spheres + 1):
        sp = spheres[s]
        u = wp.vec3(sp[0], sp[1], sp[2]) - o
        d = wp.length(u)
        out = wp.vec4(0.0, 0.0, 0.0, 2.0)
        if own >= 0 and sphere_group[s] == own:
            out = wp.vec4(0.0, 0.0, 0.0, -1.0)
        elif d > sp[3] * 1.001:
            u = u / d
            out = wp.vec4(u[0], u[1], u[2], sp[3] / d)
        cones[i * (n_spheres + 1) + s] = out
        cones_cos[i * (n_spheres + 1) + s] = wp.sqrt(wp.max(1.0 - out[3] * out[3], 0.0))


@wp.func
def cones_meet(cone: wp.vec4, cos_a: float, sphere: wp.vec4, cos_b: float):
    """Whether a block's cone (axis, sin α; cos α) meets a sphere's cone (axis, sin β; cos β)."""
    sin_b = sphere[3]
    result = bool(False)
    if sin_b > 1.0 or cos_a < -1.0:
        result = True
    elif sin_b >= 0.0:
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


@wp.func
def power(x: wp.float64, shininess: float, whole: int):
    """x^shininess in float64: by squaring for a whole shininess (``whole`` > 0), else ``pow``."""
    result = wp.float64(0.0)
    if whole <= 0:
        result = wp.pow(x, wp.float64(shininess))
    else:
        base = x
        result = wp.float64(1.0)
        e = int(whole)
        while e > 0:
            if (e & 1) != 0:
                result = result * base
            base = base * base
            e = e >> 1
    return result


@wp.func
def lobe_negligible(cone: wp.vec4, cos_a: float, mirror: wp.vec3, diffuse: float, spec_norm: float, shininess: float):
    """Whether the Phong term of every light in the cone is below 2e-8 of the diffuse term
    (under half a float32 ulp: the ray caster's float32 sum diffuse + Phong would drop it)."""
    result = bool(False)
    if cos_a >= -1.0 and diffuse > 0.0:
        along = wp.clamp(cone[0] * mirror[0] + cone[1] * mirror[1] + cone[2] * mirror[2], -1.0, 1.0)
        across = wp.sqrt(wp.max(1.0 - along * along, 0.0))
        # Largest r·v over the cone: cos(angle to the lobe axis − α), padded for rounding.
        top = 1.0
        if along < cos_a:
            top = wp.min(along * cos_a + across * cone[3] + 1.0e-5, 1.0)
        if top <= 0.0:
            result = True
        else:
            result = spec_norm * wp.pow(top, shininess) < diffuse * 2.0e-8
    return result


@wp.func
def lobe_sum(coeffs: wp.array(dtype=wp.float64), i: int, moments: wp.array(dtype=wp.vec3d), m: int, n_mono: int):
    """Σ_k E_k (r·v)^ns (n·ω_k) over the lights of block (or superblock) m, all with r·v > 0:
    point i's lobe coefficients contracted with the block's moments (:mod:`renderers.map_blocks`)."""
    acc = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
    for a in range(n_mono):
        acc = acc + coeffs[i * n_mono + a] * moments[m * n_mono + a]
    return acc


@wp.kernel
def walk(
    job: int,
    nodes: wp.array(dtype=float),
    triangles: wp.array(dtype=float),
    box_lo: wp.vec3,
    box_hi: wp.vec3,
    pos: wp.array(dtype=wp.vec3),
    ns: wp.array(dtype=wp.vec3),
    ng: wp.array(dtype=wp.vec3),
    view: wp.array(dtype=wp.vec3),
    own_group: wp.array(dtype=wp.int32),
    cones: wp.array(dtype=wp.vec4),
    cones_cos: wp.array(dtype=float),
    n_spheres: int,
    light_dir: wp.array(dtype=wp.vec3),
    light_pow: wp.array(dtype=wp.vec3),
    order: wp.array(dtype=wp.int32),
    block_first: wp.array(dtype=wp.int32),
    super_first: wp.array(dtype=wp.int32),
    block_cone: wp.array(dtype=wp.vec4),
    block_cos: wp.array(dtype=float),
    super_cone: wp.array(dtype=wp.vec4),
    super_cos: wp.array(dtype=float),
    block_sums: wp.array(dtype=wp.mat33d),
    super_sums: wp.array(dtype=wp.mat33d),
    has_ground: int,
    ground_extent: float,
    shadows: int,
    kd: float,
    ks: float,
    shininess: float,
    whole_shininess: int,
    offset: float,
    n_mono: int,
    coeffs: wp.array(dtype=wp.float64),
    block_moments: wp.array(dtype=wp.vec3d),
    super_moments: wp.array(dtype=wp.vec3d),
    row_first: wp.array(dtype=wp.int64),
    start: int,
    count: int,
    bits: wp.array(dtype=wp.uint32),
    rows: wp.array(dtype=wp.int32),
    rays: wp.array(dtype=wp.int32),
    brute: wp.array(dtype=wp.int32),
    out: wp.array(dtype=wp.vec3d),
    lit: wp.array(dtype=wp.uint8),
):
    """One job (COUNT, TRACE, SHADE or EXPAND) for pixel i; see the module docstring.

    COUNT writes rows[i] (occluded blocks) and brute[i] (the rays a ray per light above
    both horizons would cast). TRACE writes those blocks' bits from row row_first[i] on
    and adds the shadow rays it casts to rays[i]; SHADE reads the bits and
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
    vd = wp.vec3d(wp.float64(v[0]), wp.float64(v[1]), wp.float64(v[2]))
    md = wp.float64(2.0) * wp.dot(nd, vd) * nd - vd  # the mirror direction, in float64
    row = int(0)
    if job != COUNT:
        row = int(row_first[i])
    n_rows = int(0)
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
        first_cone = i * (n_spheres + 1)
        if shadows != 0 and not s_dark:
            if cones_meet(sc, super_cos[sb], cones[first_cone + n_spheres], cones_cos[first_cone + n_spheres]):
                for s in range(n_spheres):
                    if cones_meet(sc, super_cos[sb], cones[first_cone + s], cones_cos[first_cone + s]):
                        mask = mask | (wp.uint64(1) << wp.uint64(s))
        if mask == wp.uint64(0) and not s_dark and job != EXPAND and all_above(sc, g) and all_above(sc, n):
            # No occluder, both horizons below: the superblock is one open block.
            if job == COUNT:
                n_brute += block_first[super_first[sb + 1]] - block_first[super_first[sb]]
                continue
            if job == TRACE:
                continue
            s_lobe = specular and not all_below(sc, mirror)
            if s_lobe:
                s_lobe = not lobe_negligible(sc, super_cos[sb], mirror, diffuse, spec_norm, shininess)
            s_ground = ground and o[1] > 0.0 and not all_above(sc, wp.vec3(0.0, 1.0, 0.0))
            if not s_ground and (not s_lobe or (n_mono > 0 and all_above(sc, mirror))):
                acc = acc + wp.float64(diffuse) * (super_sums[sb] * nd)
                if s_lobe:
                    acc = acc + wp.float64(spec_norm) * lobe_sum(coeffs, i, super_moments, sb, n_mono)
                continue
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
                        if cones_meet(bc, block_cos[b], cones[first_cone + s], cones_cos[first_cone + s]):
                            occluded = True
                            break
            if job == COUNT:
                if occluded:
                    n_rows += 1
                continue
            if job == TRACE:
                if occluded:
                    bvh.occlusion_bits(
                        nodes,
                        triangles,
                        light_dir,
                        light_pow,
                        order,
                        k0,
                        k1,
                        k0,
                        o,
                        n,
                        g,
                        own,
                        1,
                        box_lo,
                        box_hi,
                        bc,
                        block_cos[b],
                        bits,
                        row,
                        2,
                        rays,
                        i,
                    )
                    row += 1
                continue
            # SHADE
            lobe = specular and not all_below(bc, mirror)
            if lobe:
                lobe = not lobe_negligible(bc, block_cos[b], mirror, diffuse, spec_norm, shininess)
            may_hit_ground = ground and o[1] > 0.0 and not all_above(bc, wp.vec3(0.0, 1.0, 0.0))
            none_blocked = not occluded
            if occluded:  # rays were cast; none blocked: the block is open after all
                none_blocked = bits[2 * row] == wp.uint32(0) and bits[2 * row + 1] == wp.uint32(0)
            if above and none_blocked and not may_hit_ground and job == SHADE:
                if not lobe or (n_mono > 0 and all_above(bc, mirror)):
                    acc = acc + wp.float64(diffuse) * (block_sums[b] * nd)
                    if lobe:
                        acc = acc + wp.float64(spec_norm) * lobe_sum(coeffs, i, block_moments, b, n_mono)
                    if occluded:
                        row += 1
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
                e = light_pow[k]
                ed = wp.vec3d(wp.float64(e[0]), wp.float64(e[1]), wp.float64(e[2]))
                if lobe:  # r·v = ω·mirror in float64: r·v^ns magnifies its rounding ns times
                    rv = wp.float64(w[0]) * md[0] + wp.float64(w[1]) * md[1] + wp.float64(w[2]) * md[2]
                    fd = wp.float64(diffuse)
                    if rv > wp.float64(0.0):
                        fd = fd + wp.float64(spec_norm) * power(rv, shininess, whole_shininess)
                    acc = acc + ed * (fd * wp.float64(cos_n))
                else:
                    acc = acc + ed * wp.float64(diffuse * cos_n)
            if occluded:
                row += 1
    if job == COUNT:
        rows[i] = n_rows
        brute[i] = n_brute
    if job == SHADE or job == EXPAND:
        out[i] = acc
