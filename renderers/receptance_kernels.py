"""Warp kernel of the scene receptance (:mod:`renderers.receptance`): one map row per thread.

A thread owns one map row (polar angle θ) and one chunk of the visible points. For each
point it finds the azimuths φ where one of the ray caster's conditions for a light at
(θ, φ) changes — the shading and geometric horizons (``a sin φ + b cos φ + c = 0``), the
four sides of the ground square (``sin φ`` or ``cos φ`` = const) — sorts them, tests the
conditions at the middle of each arc, and adds the point's (weight, a, b, c) to the row's
difference arrays over the columns whose centres lie on a receiving arc. The thread writes
only its own row, so no atomics are needed and the sums are deterministic.
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})

#: Breakpoints per (point, row): 2 per horizon, 2 per side of the ground square.
MAX_BREAKS = wp.constant(12)
_breaks = wp.types.vector(length=12, dtype=wp.float64)

TWO_PI = wp.constant(wp.float64(6.283185307179586))


@wp.func
def _wrap(x: wp.float64):
    return x - TWO_PI * wp.floor(x / TWO_PI)


@wp.func
def _cos_roots(a: wp.float64, b: wp.float64, c: wp.float64):
    """The two φ where a sin φ + b cos φ + c = 0, or (0, 0) when there are none."""
    r = wp.sqrt(a * a + b * b)
    out = wp.vec2d(wp.float64(0.0), wp.float64(0.0))
    if r > wp.float64(0.0) and wp.abs(c) <= r:
        psi = wp.atan2(a, b)
        half = wp.acos(wp.clamp(-c / r, wp.float64(-1.0), wp.float64(1.0)))
        out = wp.vec2d(_wrap(psi - half), _wrap(psi + half))
    return out


@wp.func
def _side_roots(s: wp.float64, cosine: int):
    """The two φ where sin φ = s (``cosine`` = 0) or cos φ = s (1), or (0, 0) when |s| > 1."""
    out = wp.vec2d(wp.float64(0.0), wp.float64(0.0))
    if wp.abs(s) <= wp.float64(1.0):
        if cosine != 0:
            x = wp.acos(s)
            out = wp.vec2d(_wrap(x), _wrap(-x))
        else:
            x = wp.asin(s)
            out = wp.vec2d(_wrap(x), _wrap(wp.float64(3.141592653589793) - x))
    return out


@wp.func
def _flush(
    d_weight: wp.array(dtype=wp.float64),
    d_a: wp.array(dtype=wp.float64),
    d_b: wp.array(dtype=wp.float64),
    d_c: wp.array(dtype=wp.float64),
    base: int,
    j0: int,
    j1: int,
    wt: wp.float64,
    a: wp.float64,
    b: wp.float64,
    c: wp.float64,
):
    """Add (wt, wt·a, wt·b, wt·c) to the row's columns j0 .. j1 − 1 (as differences)."""
    if j1 > j0:
        d_weight[base + j0] = d_weight[base + j0] + wt
        d_weight[base + j1] = d_weight[base + j1] - wt
        d_a[base + j0] = d_a[base + j0] + wt * a
        d_a[base + j1] = d_a[base + j1] - wt * a
        d_b[base + j0] = d_b[base + j0] + wt * b
        d_b[base + j1] = d_b[base + j1] - wt * b
        d_c[base + j0] = d_c[base + j0] + wt * c
        d_c[base + j1] = d_c[base + j1] - wt * c


@wp.func
def _column(phi: wp.float64, scale: wp.float64, w: int):
    """The first column whose centre is at or after φ (0 .. w)."""
    j = int(wp.ceil(phi * scale - wp.float64(0.5)))
    return wp.clamp(j, 0, w)


@wp.kernel
def receptance_rows(
    origin: wp.array(dtype=wp.vec3d),
    ns: wp.array(dtype=wp.vec3d),
    ng: wp.array(dtype=wp.vec3d),
    weight: wp.array(dtype=wp.float64),
    n_points: int,
    chunk_len: int,
    map_h: int,
    map_w: int,
    has_ground: int,
    extent: wp.float64,
    margin: wp.float64,
    start: int,
    count: int,
    d_weight: wp.array(dtype=wp.float64),
    d_a: wp.array(dtype=wp.float64),
    d_b: wp.array(dtype=wp.float64),
    d_c: wp.array(dtype=wp.float64),
):
    """Thread (chunk · map_h + row): the chunk's points on the row, into its difference arrays.

    ``extent`` is the ground square's half-size already shrunk by ``margin``; a horizon
    counts from −``margin``. The arrays are (chunks, map_h, map_w + 1) flattened.
    """
    i = wp.tid() + start
    if i >= count:
        return
    chunk = i // map_h
    row = i - chunk * map_h
    theta = (wp.float64(row) + wp.float64(0.5)) * wp.float64(3.141592653589793) / wp.float64(map_h)
    st = wp.sin(theta)
    ct = wp.cos(theta)
    scale = wp.float64(map_w) / TWO_PI
    base = i * (map_w + 1)
    zero = wp.float64(0.0)
    p1 = wp.min(n_points, (chunk + 1) * chunk_len)
    for p in range(chunk * chunk_len, p1):
        n = ns[p]
        g = ng[p]
        o = origin[p]
        a = n[0] * st
        b = -n[2] * st
        c = n[1] * ct
        ga = g[0] * st
        gb = -g[2] * st
        gc = g[1] * ct
        if wp.sqrt(a * a + b * b) + c <= -margin or wp.sqrt(ga * ga + gb * gb) + gc <= -margin:
            continue  # below a horizon on the whole row
        ground = has_ground != 0 and ct < zero and o[1] > zero
        d = zero
        if ground:
            d = o[1] * st / (-ct)  # horizontal distance to where the ray meets y = 0
            if d <= extent - wp.max(wp.abs(o[0]), wp.abs(o[2])):
                continue  # every ray of the row meets the ground square
        # Every candidate breakpoint; a missing one is 0, which only adds an empty arc.
        h1 = _cos_roots(a, b, c + margin)
        h2 = _cos_roots(ga, gb, gc + margin)
        x1 = wp.vec2d(zero, zero)
        x2 = wp.vec2d(zero, zero)
        z1 = wp.vec2d(zero, zero)
        z2 = wp.vec2d(zero, zero)
        if ground:
            x1 = _side_roots((extent - o[0]) / d, 0)
            x2 = _side_roots((-extent - o[0]) / d, 0)
            z1 = _side_roots((o[2] - extent) / d, 1)
            z2 = _side_roots((o[2] + extent) / d, 1)
        v = _breaks(h1[0], h1[1], h2[0], h2[1], x1[0], x1[1], x2[0], x2[1], z1[0], z1[1], z2[0], z2[1])
        k = 4  # the horizons' breakpoints come first; the ground's only when the ray can meet it
        if ground:
            k = MAX_BREAKS
        for s in range(k - 1):  # bubble sort of v[:k]
            for t in range(k - 1 - s):
                if v[t] > v[t + 1]:
                    x = v[t]
                    v[t] = v[t + 1]
                    v[t + 1] = x
        wt = weight[p]
        lo = zero
        run = wp.float64(-1.0)  # start of the current receiving run, or −1
        for s in range(k + 1):
            hi = TWO_PI
            if s < k:
                hi = v[s]
            if hi > lo:
                mid = wp.float64(0.5) * (lo + hi)
                sm = wp.sin(mid)
                cm = wp.cos(mid)
                ok = a * sm + b * cm + c > -margin and ga * sm + gb * cm + gc > -margin
                if ok and ground:
                    ok = not (wp.abs(o[0] + d * sm) <= extent and wp.abs(o[2] - d * cm) <= extent)
                if ok and run < zero:
                    run = lo
                if not ok and run >= zero:
                    j0 = _column(run, scale, map_w)
                    _flush(d_weight, d_a, d_b, d_c, base, j0, _column(lo, scale, map_w), wt, a, b, c)
                    run = wp.float64(-1.0)
            lo = hi
        if run >= zero:
            _flush(d_weight, d_a, d_b, d_c, base, _column(run, scale, map_w), map_w, wt, a, b, c)
