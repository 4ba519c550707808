"""The ray caster's warp kernels and the per-device bookkeeping around them.

Three kernels do the work (warp compiles each on first use and caches it in
``~/.cache/warp``): :func:`intersect` for primary rays, :func:`visibility` for the
shadow rays of every (pixel, light) — traced in packets through the BVH of
:mod:`renderers.bvh`, answers kept as one bit each — and :func:`shade` for the shading
formula of :mod:`renderers.materials`, which reads those bits. The ground plane y = 0
(a square of half-size ``ground_extent``) is intersected analytically, so shadow rays
that miss the object's bounding box cost almost nothing. A shadow ray never queries the
convex occluder group it leaves from (see :mod:`renderers.occluders`). Optional work is
switched by runtime flags, not separate kernels.

Each kernel takes a ``start`` and a ``count`` and thread i does the work of index
``start + i`` alone, so :func:`pipeline.core.warp_runtime.launch_tiled` may cut a launch
into tiles run in parallel on the CPU without changing a pixel.
"""

from __future__ import annotations

import warp as wp

from pipeline.core import lobes as lobe_math

from . import bvh

wp.set_module_options({"enable_backward": False})  # never differentiated: compile the forward code only


@wp.func
def ground_hit(o: wp.vec3, d: wp.vec3, extent: float, max_t: float):
    """Distance along the ray to the ground square y = 0, or max_t when it misses."""
    t = max_t
    if d[1] < 0.0 and o[1] > 0.0:
        tg = -o[1] / d[1]
        p = o + tg * d
        if tg < max_t and wp.abs(p[0]) <= extent and wp.abs(p[2]) <= extent:
            t = tg
    return t


@wp.kernel
def intersect(
    mesh: wp.uint64,
    corner_normals: wp.array(dtype=wp.vec3),
    origin: wp.vec3,
    dirs: wp.array(dtype=wp.vec3),
    has_ground: int,
    ground_extent: float,
    face_group: wp.array(dtype=wp.int32),
    group_convex: wp.array(dtype=wp.int32),
    start: int,
    count: int,
    out_hit: wp.array(dtype=wp.int32),
    out_pos: wp.array(dtype=wp.vec3),
    out_ns: wp.array(dtype=wp.vec3),
    out_ng: wp.array(dtype=wp.vec3),
    out_group: wp.array(dtype=wp.int32),
):
    """Closest hit of each primary ray; normals are turned to face the camera.

    ``out_group`` is the hit face's occluder group when that group is convex and the
    face is seen from its outward side (its normal was not flipped), else −1: shadow
    rays from such a point cannot hit their own group (see renderers.occluders).
    """
    i = wp.tid() + start
    if i >= count:
        return
    d = dirs[i]
    max_t = 1.0e30
    q = wp.mesh_query_ray(mesh, origin, d, max_t)
    t_mesh = max_t
    if q.result:
        t_mesh = q.t
    t_ground = max_t
    if has_ground != 0:
        t_ground = ground_hit(origin, d, ground_extent, t_mesh)
    hit = 0
    ng = wp.vec3(0.0, 1.0, 0.0)
    ns = ng
    t = max_t
    group = int(-1)
    if t_ground < t_mesh:
        hit = 1
        t = t_ground
    elif q.result:
        hit = 1
        t = t_mesh
        ng = wp.normalize(q.normal)
        f = q.face * 3
        # Barycentrics as warp defines them: p = u·p0 + v·p1 + (1 − u − v)·p2.
        ns = wp.normalize(
            q.u * corner_normals[f] + q.v * corner_normals[f + 1] + (1.0 - q.u - q.v) * corner_normals[f + 2]
        )
        g = face_group[q.face]
        if group_convex[g] != 0 and wp.dot(ng, d) <= 0.0:
            group = g
    if wp.dot(ng, d) > 0.0:
        ng = -ng
    if wp.dot(ns, ng) < 0.0:
        ns = -ns
    out_hit[i] = hit
    out_pos[i] = origin + t * d
    out_ns[i] = ns
    out_ng[i] = ng
    out_group[i] = group


@wp.kernel
def visibility(
    nodes: wp.array(dtype=float),
    triangles: wp.array(dtype=float),
    box_lo: wp.vec3,
    box_hi: wp.vec3,
    pos: wp.array(dtype=wp.vec3),
    ns: wp.array(dtype=wp.vec3),
    ng: wp.array(dtype=wp.vec3),
    own_group: wp.array(dtype=wp.int32),
    light_dir: wp.array(dtype=wp.vec3),
    light_pow: wp.array(dtype=wp.vec3),
    order: wp.array(dtype=wp.int32),
    set_start: wp.array(dtype=wp.int32),
    chunk_first: int,
    chunk_len: int,
    words: int,
    offset: float,
    cull: int,
    start: int,
    count: int,
    n_pix: int,
    bits: wp.array(dtype=wp.uint32),
):
    """Shadow rays of pixel p under the lights of set s in one chunk: thread (s·n_pix + p).

    The chunk is the set's lights chunk_first .. chunk_first + chunk_len − 1, traced in
    ``order`` (sorted by direction, so a packet of rays stays together down the BVH); the
    thread writes one bit per light to its row of ``bits``: 1 when a triangle blocks it.
    """
    i = wp.tid() + start
    if i >= count:
        return
    s = i // n_pix
    p = i - s * n_pix
    k0 = set_start[s] + chunk_first
    k1 = wp.min(set_start[s + 1], k0 + chunk_len)
    g = ng[p]
    bvh.occlusion_bits(
        nodes,
        triangles,
        light_dir,
        light_pow,
        order,
        k0,
        k1,
        k0,
        pos[p] + offset * g,
        ns[p],
        g,
        own_group[p],
        cull,
        box_lo,
        box_hi,
        wp.vec4(0.0, 0.0, 0.0, 0.0),
        -2.0,
        bits,
        i,
        words,
        set_start,
        -1,
    )


@wp.func
def blocked(bits: wp.array(dtype=wp.uint32), row: int, words: int, b: int):
    """Bit b of row ``row`` of the visibility bits (see :func:`visibility`)."""
    word = bits[row * words + (b >> 5)]
    return (word >> wp.uint32(b & 31)) & wp.uint32(1) != wp.uint32(0)


# The cosine table of pipeline.core.lobes, as the kernels index it.
_ROWS = wp.constant(lobe_math.TABLE_ROWS)
_COLUMNS = wp.constant(lobe_math.TABLE_COLUMNS)
_KAPPA_MIN = wp.constant(lobe_math.KAPPA_MIN)
_KAPPA_MAX = wp.constant(lobe_math.KAPPA_MAX)


@wp.func
def _cosine_row(
    table: wp.array(dtype=float), reach: wp.array(dtype=float), slope: wp.array(dtype=float), j: int, c: float
):
    r = reach[j]
    if c > r:
        return slope[j] * c
    if c < -r:
        return 0.0
    col = (c / r + 1.0) * 0.5 * float(_COLUMNS - 1)
    i0 = wp.clamp(int(wp.floor(col)), 0, _COLUMNS - 2)
    g = wp.clamp(col - float(i0), 0.0, 1.0)
    return table[j * _COLUMNS + i0] * (1.0 - g) + table[j * _COLUMNS + i0 + 1] * g


@wp.func
def lobe_cosine(
    table: wp.array(dtype=float), reach: wp.array(dtype=float), slope: wp.array(dtype=float), pos: float, c: float
):
    """∫ vMF_κ(ω) max(0, n·ω) dω for n·μ = c, read from pipeline.core.lobes.cosine_table
    as :func:`pipeline.core.lobes.lookup_cosine` reads it; ``pos`` is κ's fractional row
    (:func:`renderers.light_upload.lobe_terms`)."""
    j0 = wp.clamp(int(wp.floor(pos)), 0, _ROWS - 2)
    f = wp.clamp(pos - float(j0), 0.0, 1.0)
    return _cosine_row(table, reach, slope, j0, c) * (1.0 - f) + _cosine_row(table, reach, slope, j0 + 1, c) * f


@wp.func
def _shade_lobes(
    acc: wp.vec3,
    k0: int,
    k1: int,
    x: wp.vec3,
    n: wp.vec3,
    g: wp.vec3,
    v: wp.vec3,
    origin: wp.vec3,
    light_dir: wp.array(dtype=wp.vec3),
    light_pow: wp.array(dtype=wp.vec3),
    light_lobe: wp.array(dtype=wp.vec4),
    has_ground: int,
    ground_extent: float,
    diffuse: float,
    ks: float,
    shininess: float,
    shadows: int,
    cull: int,
    specular: int,
    cos_table: wp.array(dtype=float),
    table_reach: wp.array(dtype=float),
    table_slope: wp.array(dtype=float),
    bits: wp.array(dtype=wp.uint32),
    row: int,
    words: int,
):
    """:func:`shade`'s sum over lights k0 .. k1 − 1 as vMF lobes (see renderers.materials)."""
    mirror = 2.0 * wp.dot(n, v) * n - v  # the view mirrored about n: r_k·v = ω·mirror
    for k in range(k0, k1):
        w = light_dir[k]
        e = light_pow[k]
        cos_g = wp.dot(g, w)
        cos_n = wp.dot(n, w)
        lobe = light_lobe[k]  # κ, its table row, A₃(κ), its reach (light_upload.lobe_terms)
        kappa = lobe[0]
        if cull != 0:
            if e[0] + e[1] + e[2] <= 0.0:
                continue
            if kappa >= _KAPPA_MAX:
                if cos_n <= 0.0 or cos_g <= 0.0:  # a delta below a horizon adds exactly 0
                    continue
            elif cos_n < -lobe[3]:  # the lobe wholly below the shading horizon
                continue
        if shadows != 0:
            # no ray is cast below the geometric horizon: the lobe's part above it is unshadowed
            if blocked(bits, row, words, k - k0):
                continue
            if has_ground != 0:
                if ground_hit(origin, w, ground_extent, 1.0e30) < 1.0e30:
                    continue
        if kappa >= _KAPPA_MAX:  # a delta: the delta loop's formula, operation for operation (same bits)
            if cos_g <= 0.0:
                continue
            f = diffuse
            if specular != 0:
                r = 2.0 * cos_n * n - w
                rv = wp.dot(r, v)
                if rv > 0.0:
                    f = f + ks * (shininess + 2.0) / (2.0 * wp.pi) * wp.pow(rv, shininess)
            acc = acc + e * (1.0 * f * wp.max(cos_n, 0.0))
            continue
        d = lobe_cosine(cos_table, table_reach, table_slope, lobe[1], cos_n)
        if cos_g <= 0.0:  # centred behind the facet: only what the lobe puts in front of it
            d = wp.min(d, lobe_cosine(cos_table, table_reach, table_slope, lobe[1], cos_g))
        f = diffuse * d
        if specular != 0 and cos_g > 0.0:
            rv = wp.dot(w, mirror)
            if rv > 0.0:
                # first-moment match (renderers.materials): the Phong lobe as a density,
                # (e + 1)/(2π)·x^e with mean x (e + 1)/(e + 2), convolved with the vMF
                r_phong = (shininess + 1.0) / (shininess + 2.0)
                r_both = r_phong * lobe[2]
                e_lobe = wp.max((2.0 * r_both - 1.0) / (1.0 - r_both), 0.0)
                k_phong = r_phong * (3.0 - r_phong * r_phong) / (1.0 - r_phong * r_phong)
                axis = wp.normalize(w + (k_phong / wp.max(kappa, _KAPPA_MIN)) * mirror)  # their product's axis
                density = (e_lobe + 1.0) / (2.0 * wp.pi) * wp.pow(rv, e_lobe)
                f = f + ks * (shininess + 2.0) / (shininess + 1.0) * density * wp.max(wp.dot(n, axis), 0.0)
        acc = acc + e * f
    return acc


@wp.kernel
def shade(
    has_ground: int,
    ground_extent: float,
    pos: wp.array(dtype=wp.vec3),
    ns: wp.array(dtype=wp.vec3),
    ng: wp.array(dtype=wp.vec3),
    view: wp.array(dtype=wp.vec3),
    light_dir: wp.array(dtype=wp.vec3),
    light_pow: wp.array(dtype=wp.vec3),
    light_lobe: wp.array(dtype=wp.vec4),
    set_start: wp.array(dtype=wp.int32),
    ambient: wp.array(dtype=wp.vec3),
    kd: float,
    ks: float,
    shininess: float,
    offset: float,
    shadows: int,
    cull: int,
    specular: int,
    lobes: int,
    cos_table: wp.array(dtype=float),
    table_reach: wp.array(dtype=float),
    table_slope: wp.array(dtype=float),
    chunk_first: int,
    chunk_len: int,
    words: int,
    bits: wp.array(dtype=wp.uint32),
    last: int,
    start: int,
    count: int,
    n_pix: int,
    out: wp.array(dtype=wp.vec3),
):
    """Radiance of pixel p under light set s: thread (s·n_pix + p) writes out[s·n_pix + p].

    One call covers one chunk of each set's lights (see :func:`visibility`, whose bits
    say which shadow rays a triangle blocks); ``out`` carries the running sum from chunk
    to chunk, and the ``last`` chunk adds the ambient term. ``cull`` skips lights below
    the shading or geometric horizon or with zero power; ``specular`` evaluates the Phong
    lobe; ``shadows`` applies shadows at all. Each skip only avoids work whose result is
    multiplied by zero. With ``lobes`` each light is a vMF lobe (``light_lobe``: its sharpness first)
    (∞: a delta) shaded as :mod:`renderers.materials` states, its shadow that of its centre
    direction; ``cull`` then skips only lights of zero power, since a lobe centred below a
    horizon may still light the point.
    """
    i = wp.tid() + start
    if i >= count:
        return
    s = i // n_pix
    p = i - s * n_pix
    x = pos[p]
    n = ns[p]
    g = ng[p]
    v = view[p]
    origin = x + offset * g
    diffuse = kd / wp.pi
    spec_norm = ks * (shininess + 2.0) / (2.0 * wp.pi)
    acc = wp.vec3(0.0, 0.0, 0.0)
    if chunk_first > 0:
        acc = out[i]
    k0 = set_start[s] + chunk_first
    if lobes != 0:
        acc = _shade_lobes(
            acc,
            k0,
            wp.min(set_start[s + 1], k0 + chunk_len),
            x,
            n,
            g,
            v,
            origin,
            light_dir,
            light_pow,
            light_lobe,
            has_ground,
            ground_extent,
            diffuse,
            ks,
            shininess,
            shadows,
            cull,
            specular,
            cos_table,
            table_reach,
            table_slope,
            bits,
            i,
            words,
        )
        k0 = set_start[s + 1]  # the delta loop below has nothing left to do
    for k in range(k0, wp.min(set_start[s + 1], k0 + chunk_len)):
        w = light_dir[k]
        e = light_pow[k]
        cos_n = wp.dot(n, w)
        cos_g = wp.dot(g, w)
        if cull != 0:
            if cos_n <= 0.0 or cos_g <= 0.0 or e[0] + e[1] + e[2] <= 0.0:
                continue
        visible = float(1.0)
        if cos_g <= 0.0:
            visible = 0.0
        elif shadows != 0:
            if blocked(bits, i, words, k - k0):
                visible = 0.0
            elif has_ground != 0:
                if ground_hit(origin, w, ground_extent, 1.0e30) < 1.0e30:
                    visible = 0.0
        f = diffuse
        if specular != 0:
            r = 2.0 * cos_n * n - w
            rv = wp.dot(r, v)
            if rv > 0.0:  # max(0, r·v)^ns without a pow call for the zero half
                f = f + spec_norm * wp.pow(rv, shininess)
        acc = acc + e * (visible * f * wp.max(cos_n, 0.0))
    if last != 0:
        out[i] = ambient[s] + acc
    else:
        out[i] = acc
