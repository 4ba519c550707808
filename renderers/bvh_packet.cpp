// The packet traversal of renderers/bvh.py: the body of its wp.func_native occlusion_bits
// (arguments and the contract in that function's docstring). bvh.py drops these leading
// comment lines and fills in @PACKET_CPU@, @PACKET_GPU@ and @STACK@ before warp compiles it.

    using namespace wp;
#if defined(__CUDA_ARCH__)
    #define ES_PACKET @PACKET_GPU@
    #define ES_LOWEST(x) (__ffs(x) - 1)
    typedef unsigned int lanes_t;
#else
    #define ES_PACKET @PACKET_CPU@
    #define ES_LOWEST(x) __builtin_ctzll(x)
    typedef unsigned long long lanes_t;
#endif
    // Plain min/max: every operand is finite here, so no NaN handling is needed.
    #define ES_MIN(a, b) ((a) < (b) ? (a) : (b))
    #define ES_MAX(a, b) ((a) > (b) ? (a) : (b))
    const float* node_data = nodes.data;
    const float* tri_data = triangles.data;
    const vec3* dirs = light_dir.data;
    const vec3* pows = light_pow.data;
    const int* ord = order.data;
    uint32* row = bits.data + (long long)row_index * words;
    for (int w = 0; w < words; ++w)
        row[w] = 0u;
    const int skip = own < 0 ? -2 : own;  // child groups are >= -1 (-1: mixed)
    const float ox = start[0], oy = start[1], oz = start[2];
    // The packet, one entry per lane: inverse direction, Woop set-up, and the light's bit.
#if defined(__clang__) && !defined(__CUDA_ARCH__)
    // On a CPU the slab test runs on 8 lanes at once (clang's vector extension: the same float
    // operations, lane by lane, as the scalar test).
    #define ES_VECTOR 1
    typedef float es_f8 __attribute__((ext_vector_type(8)));
    typedef float es_f8u __attribute__((ext_vector_type(8), aligned(4)));  // an unaligned load
    typedef int es_i8 __attribute__((ext_vector_type(8)));
    float inv_x[ES_PACKET], inv_y[ES_PACKET], inv_z[ES_PACKET];
#else
    #define ES_VECTOR 0
    float inv_x[ES_PACKET], inv_y[ES_PACKET], inv_z[ES_PACKET];
#endif
    float shear_x[ES_PACKET], shear_y[ES_PACKET], scale_z[ES_PACKET];
    int axis_x[ES_PACKET], axis_y[ES_PACKET], axis_z[ES_PACKET], lane_bit[ES_PACKET];
    int stack_node[@STACK@];
    lanes_t stack_mask[@STACK@];
    // Warp's Woop ray-triangle test (native/intersect.h, as in mesh_query_ray_anyhit), operation
    // for operation, for lane l and the triangle's vertices relative to the origin.
    auto blocks = [&](const vec3& A, const vec3& B, const vec3& C, int l) -> bool {
        const int kx = axis_x[l], ky = axis_y[l], kz = axis_z[l];
        const float Sx = shear_x[l], Sy = shear_y[l], Sz = scale_z[l];
        const float Ax = A[kx] - Sx * A[kz];
        const float Ay = A[ky] - Sy * A[kz];
        const float Bx = B[kx] - Sx * B[kz];
        const float By = B[ky] - Sy * B[kz];
        const float Cx = C[kx] - Sx * C[kz];
        const float Cy = C[ky] - Sy * C[kz];
        float U = diff_product(Cx, By, Cy, Bx);
        float V = diff_product(Ax, Cy, Ay, Cx);
        float W = diff_product(Bx, Ay, By, Ax);
        if (U == 0.0f || V == 0.0f || W == 0.0f) {
            double CxBy = (double)Cx * (double)By;
            double CyBx = (double)Cy * (double)Bx;
            U = (float)(CxBy - CyBx);
            double AxCy = (double)Ax * (double)Cy;
            double AyCx = (double)Ay * (double)Cx;
            V = (float)(AxCy - AyCx);
            double BxAy = (double)Bx * (double)Ay;
            double ByAx = (double)By * (double)Ax;
            W = (float)(BxAy - ByAx);
        }
        if ((U < 0.0f || V < 0.0f || W < 0.0f) && (U > 0.0f || V > 0.0f || W > 0.0f))
            return false;
        const float det = U + V + W;
        if (det == 0.0f)
            return false;
        const float T = U * (Sz * A[kz]) + V * (Sz * B[kz]) + W * (Sz * C[kz]);
        if (xorf(T, sign_mask(det)) < 0.0f)
            return false;
        const float tri_t = T * (1.0f / det);
        return tri_t < 1.0e30f && tri_t >= 0.0f;
    };
    // Whether a box (corners relative to the origin) lies outside the rays' cone: its bounding
    // sphere does (the cone is padded far beyond float rounding).
    auto outside_cone = [&](float lx, float ly, float lz, float hx, float hy, float hz) -> bool {
        const float cx = 0.5f * (lx + hx), cy = 0.5f * (ly + hy), cz = 0.5f * (lz + hz);
        const float ex = hx - lx, ey = hy - ly, ez = hz - lz;
        const float r2 = 0.25f * (ex * ex + ey * ey + ez * ez);
        const float d2 = cx * cx + cy * cy + cz * cz;
        if (d2 <= 1.001f * r2)
            return false;  // the origin is (nearly) inside the sphere
        // cos(axis, centre) < cos(α + β), times the distance d: sin β = r / d, cos β = √(d² − r²) / d.
        const float along = cone[0] * cx + cone[1] * cy + cone[2] * cz;
        return along < cone_cos * sqrtf(d2 - r2) - cone[3] * sqrtf(r2);
    };
    // Whether some ray of the cone might hit a triangle (vertices absolute): not when the origin
    // lies clearly on one side of its plane and every ray of the cone moves away from it, nor
    // when the triangle's box is outside the cone.
    auto reachable = [&](const float* t) -> bool {
        const vec3 a = vec3(t[0], t[1], t[2]) - start;
        const vec3 b = vec3(t[3], t[4], t[5]) - start;
        const vec3 c = vec3(t[6], t[7], t[8]) - start;
        const vec3 n = wp::cross(b - a, c - a);
        const float nn = wp::length(n);
        if (nn > 0.0f) {
            const float h = -wp::dot(n, a);  // |n| x the origin's height above the plane
            const float guard = 1.0e-5f * nn * (wp::length(a) + wp::length(b - a) + wp::length(c - a));
            const float along = (cone[0] * n[0] + cone[1] * n[1] + cone[2] * n[2]) / nn;
            if (h > guard && along >= cone[3] + 1.0e-6f)
                return false;
            if (h < -guard && along <= -cone[3] - 1.0e-6f)
                return false;
        }
        return !outside_cone(ES_MIN(ES_MIN(a[0], b[0]), c[0]), ES_MIN(ES_MIN(a[1], b[1]), c[1]),
                             ES_MIN(ES_MIN(a[2], b[2]), c[2]), ES_MAX(ES_MAX(a[0], b[0]), c[0]),
                             ES_MAX(ES_MAX(a[1], b[1]), c[1]), ES_MAX(ES_MAX(a[2], b[2]), c[2]));
    };
    if (cone_cos >= -1.0f) {
        // No ray at all when the cone reaches no triangle (see reachable) in the BVH.
        bool reach = false;
        int sp = 0;
        int node = 0;
        while (true) {
            const float* nd = node_data + node * 16;
            int next[2];
            int count = 0;
            for (int c = 0; c < 2 && !reach; ++c) {
                if (__float_as_int(nd[14 + c]) == skip)
                    continue;
                const float* b = nd + 6 * c;
                if (outside_cone(b[0] - ox, b[1] - oy, b[2] - oz, b[3] - ox, b[4] - oy, b[5] - oz))
                    continue;
                const int ref = __float_as_int(nd[12 + c]);
                if (ref < 0) {
                    const int code = -1 - ref;
                    const float* tri = tri_data + (code >> 4) * 9;
                    const float* tri_end = tri + (code & 15) * 9;
                    for (; tri < tri_end && !reach; tri += 9)
                        reach = reachable(tri);
                } else {
                    next[count++] = ref;
                }
            }
            if (reach)
                break;
            if (count == 2) {
                stack_node[sp++] = next[1];
                node = next[0];
            } else if (count == 1) {
                node = next[0];
            } else if (sp > 0) {
                node = stack_node[--sp];
            } else {
                break;
            }
        }
        if (!reach)
            return;
    }
    // A block's rays (in a cone) fill the widest packet; rays spread over the sphere (no cone: the
    // ray caster's lights) keep 32 lanes, and no interval test (it would seldom decide for them).
    // On a GPU the lanes stay 8 and the test is not used: it was only measured on a CPU.
#if defined(__CUDA_ARCH__)
    const bool coherent = false;
#else
    const bool coherent = cone_cos >= -1.0f;
#endif
    const int packet_size = (coherent || ES_PACKET < 32) ? ES_PACKET : 32;
    int j = j0;
    while (true) {
        // The packet's smallest and largest inverse direction per axis (see the interval test below).
        float lo_x = 3.0e38f, lo_y = 3.0e38f, lo_z = 3.0e38f;
        float hi_x = -3.0e38f, hi_y = -3.0e38f, hi_z = -3.0e38f;
        // Gather the next rays that need the BVH, under the shade kernel's own conditions.
        int m = 0;
        for (; j < j1 && m < packet_size; ++j) {
            const int k = ord[j];
            const vec3 w = dirs[k];
            if (wp::dot(ng, w) <= 0.0f)
                continue;
            if ((cull & 1) && wp::dot(ns, w) <= 0.0f)
                continue;
            if (cull & 2) {
                const vec3 e = pows[k];
                if (e[0] + e[1] + e[2] <= 0.0f)
                    continue;
            }
            float inv[3];
            for (int a = 0; a < 3; ++a) {  // |w| clamped away from 0: no 0 * inf (boxes are padded)
                float c = w[a];
                if (wp::abs(c) < 1.0e-12f)
                    c = (c < 0.0f) ? -1.0e-12f : 1.0e-12f;
                inv[a] = 1.0f / c;
            }
            // The padded box of the whole mesh first: most rays from the ground miss it.
            const float ax = (box_lo[0] - ox) * inv[0], bx = (box_hi[0] - ox) * inv[0];
            const float ay = (box_lo[1] - oy) * inv[1], by = (box_hi[1] - oy) * inv[1];
            const float az = (box_lo[2] - oz) * inv[2], bz = (box_hi[2] - oz) * inv[2];
            const float t0 = ES_MAX(ES_MAX(ES_MIN(ax, bx), ES_MIN(ay, by)), ES_MAX(ES_MIN(az, bz), 0.0f));
            const float t1 = ES_MIN(ES_MIN(ES_MAX(ax, bx), ES_MAX(ay, by)), ES_MAX(az, bz));
            if (!(t0 <= t1))
                continue;
            inv_x[m] = inv[0];
            inv_y[m] = inv[1];
            inv_z[m] = inv[2];
            lo_x = ES_MIN(lo_x, inv[0]), hi_x = ES_MAX(hi_x, inv[0]);
            lo_y = ES_MIN(lo_y, inv[1]), hi_y = ES_MAX(hi_y, inv[1]);
            lo_z = ES_MIN(lo_z, inv[2]), hi_z = ES_MAX(hi_z, inv[2]);
            // Ray-constant part of warp's Woop triangle test (native/intersect.h).
            int kz = max_dim(w);
            int kx = kz + 1;
            if (kx == 3) kx = 0;
            int ky = kx + 1;
            if (ky == 3) ky = 0;
            if (w[kz] < 0.0f) { int tmp = kx; kx = ky; ky = tmp; }
            axis_x[m] = kx;
            axis_y[m] = ky;
            axis_z[m] = kz;
            shear_x[m] = w[kx] / w[kz];
            shear_y[m] = w[ky] / w[kz];
            scale_z[m] = 1.0f / w[kz];
            lane_bit[m] = k - k0;
            ++m;
        }
        if (m == 0)
            break;
        for (int l = m; l < ((m + 7) & ~7) && l < ES_PACKET; ++l)  // defined values in a last partial group of 8
            inv_x[l] = inv_y[l] = inv_z[l] = 1.0f;
        if (count_index >= 0)
            ray_count.data[count_index] += m;
        // The packet's direction for the traversal order: the cone's axis, or its first ray's.
        float dir_x = cone[0], dir_y = cone[1], dir_z = cone[2];
        if (!(cone_cos >= -1.0f)) {
            dir_x = 1.0f / inv_x[0], dir_y = 1.0f / inv_y[0], dir_z = 1.0f / inv_z[0];
        }
        lanes_t alive = (m == 8 * (int)sizeof(lanes_t)) ? ~(lanes_t)0 : (((lanes_t)1 << m) - 1u);
        int sp = 0;
        int node = 0;
        lanes_t mask = alive;
        while (true) {
            const float* nd = node_data + node * 16;
            lanes_t hit[2];
            int ref[2];
            float ahead[2] = {0.0f, 0.0f};  // how far along the packet's direction each child's centre is
            for (int c = 0; c < 2; ++c) {
                ref[c] = __float_as_int(nd[12 + c]);
                hit[c] = 0u;
                if (__float_as_int(nd[14 + c]) == skip)
                    continue;  // the convex group the rays leave from
                // Slab test of the child's box for every lane still in the mask.
                const float* b = nd + 6 * c;
                const float lx = b[0] - ox, ly = b[1] - oy, lz = b[2] - oz;
                const float hx = b[3] - ox, hy = b[4] - oy, hz = b[5] - oz;
                ahead[c] = dir_x * (lx + hx) + dir_y * (ly + hy) + dir_z * (lz + hz);
                lanes_t todo = mask, h = 0u;
                if (lx <= 0.0f && ly <= 0.0f && lz <= 0.0f && hx >= 0.0f && hy >= 0.0f && hz >= 0.0f) {
                    h = mask;  // the origin is in the box: each lane's test would pass (t0 = 0 <= t1)
                    todo = 0u;
                } else if (coherent) {
                    // Interval test: a lane's products l·inv lie between those of the packet's
                    // smallest and largest inverse (rounding is monotonic), so its t0 and t1 lie
                    // between the bounds below; when they decide, every lane's test would agree.
                    float near_lo[3], near_hi[3], far_lo[3], far_hi[3];
                    const float lows[3] = {lx, ly, lz}, highs[3] = {hx, hy, hz};
                    const float inv_lo[3] = {lo_x, lo_y, lo_z}, inv_hi[3] = {hi_x, hi_y, hi_z};
                    for (int a = 0; a < 3; ++a) {
                        const float p0 = lows[a] * inv_lo[a], p1 = lows[a] * inv_hi[a];
                        const float q0 = highs[a] * inv_lo[a], q1 = highs[a] * inv_hi[a];
                        const float a_lo = ES_MIN(p0, p1), a_hi = ES_MAX(p0, p1);
                        const float b_lo = ES_MIN(q0, q1), b_hi = ES_MAX(q0, q1);
                        near_lo[a] = ES_MIN(a_lo, b_lo);
                        near_hi[a] = ES_MIN(a_hi, b_hi);
                        far_lo[a] = ES_MAX(a_lo, b_lo);
                        far_hi[a] = ES_MAX(a_hi, b_hi);
                    }
                    const float t0_hi = ES_MAX(ES_MAX(near_hi[0], near_hi[1]), ES_MAX(near_hi[2], 0.0f));
                    const float t1_lo = ES_MIN(ES_MIN(far_lo[0], far_lo[1]), far_lo[2]);
                    const float t0_lo = ES_MAX(ES_MAX(near_lo[0], near_lo[1]), ES_MAX(near_lo[2], 0.0f));
                    const float t1_hi = ES_MIN(ES_MIN(far_hi[0], far_hi[1]), far_hi[2]);
                    if (!(t0_lo <= t1_hi))
                        continue;  // every lane misses the box
                    if (t0_hi <= t1_lo) {
                        h = mask;  // every lane hits it
                        todo = 0u;
                    } else if (cone_cos >= -1.0f && outside_cone(lx, ly, lz, hx, hy, hz)) {
                        continue;  // every ray lies in the cone: all of them miss this box
                    }
                }
#if ES_VECTOR
                for (int base = 0; base < m; base += 8) {
                    const unsigned group = (unsigned)(todo >> base) & 0xffu;
                    if (!group)
                        continue;
                    const es_f8 ix = *(const es_f8u*)(inv_x + base);
                    const es_f8 iy = *(const es_f8u*)(inv_y + base);
                    const es_f8 iz = *(const es_f8u*)(inv_z + base);
                    const es_f8 ax = lx * ix, bx = hx * ix;
                    const es_f8 ay = ly * iy, by = hy * iy;
                    const es_f8 az = lz * iz, bz = hz * iz;
                    const es_f8 zero = 0.0f;
                    const es_f8 t0 = ES_MAX(ES_MAX(ES_MIN(ax, bx), ES_MIN(ay, by)), ES_MAX(ES_MIN(az, bz), zero));
                    const es_f8 t1 = ES_MIN(ES_MIN(ES_MAX(ax, bx), ES_MAX(ay, by)), ES_MAX(az, bz));
                    const es_i8 pass = t0 <= t1;
                    unsigned bits8 = 0u;
                    for (int e = 0; e < 8; ++e)
                        bits8 |= (unsigned)(pass[e] & 1) << e;
                    h |= (lanes_t)(bits8 & group) << base;
                }
                todo = 0u;
#endif
                while (todo) {
                    const int l = ES_LOWEST(todo);
                    todo &= todo - 1u;
                    const float ax = lx * inv_x[l], bx = hx * inv_x[l];
                    const float ay = ly * inv_y[l], by = hy * inv_y[l];
                    const float az = lz * inv_z[l], bz = hz * inv_z[l];
                    const float t0 = ES_MAX(ES_MAX(ES_MIN(ax, bx), ES_MIN(ay, by)), ES_MAX(ES_MIN(az, bz), 0.0f));
                    const float t1 = ES_MIN(ES_MIN(ES_MAX(ax, bx), ES_MAX(ay, by)), ES_MAX(az, bz));
                    h |= ((lanes_t)(t0 <= t1)) << l;
                }
                if (h && ref[c] < 0) {
                    // A leaf: its triangles against each ray that reaches it, with exactly the
                    // operations of warp's any-hit query (mesh_query_ray_anyhit).
                    const int code = -1 - ref[c];
                    const float* tri = tri_data + (code >> 4) * 9;
                    const float* tri_end = tri + (code & 15) * 9;
                    for (; tri < tri_end && h; tri += 9) {
                        const vec3 A = vec3(tri[0], tri[1], tri[2]) - start;
                        const vec3 B = vec3(tri[3], tri[4], tri[5]) - start;
                        const vec3 C = vec3(tri[6], tri[7], tri[8]) - start;
                        lanes_t rays = h;
                        while (rays) {
                            const int l = ES_LOWEST(rays);
                            rays &= rays - 1u;
                            if (blocks(A, B, C, l)) {  // record it and retire the ray from the packet
                                row[lane_bit[l] >> 5] |= 1u << (lane_bit[l] & 31);
                                alive &= ~((lanes_t)1 << l);
                                h &= ~((lanes_t)1 << l);
                            }
                        }
                    }
                    h = 0u;  // nothing below a leaf
                }
                hit[c] = h;
            }
            if (!alive)
                break;
            hit[0] &= alive;
            hit[1] &= alive;
            if (hit[0] && hit[1]) {  // the nearer child first (any-hit: a blocked ray leaves sooner)
                const int first = ahead[1] < ahead[0] ? 1 : 0;
                stack_node[sp] = ref[1 - first];
                stack_mask[sp++] = hit[1 - first];
                node = ref[first];
                mask = hit[first];
            } else if (hit[0] || hit[1]) {
                const int c = hit[0] ? 0 : 1;
                node = ref[c];
                mask = hit[c];
            } else {
                mask = 0u;
                while (sp > 0 && !mask) {  // the next deferred child some live ray still reaches
                    --sp;
                    node = stack_node[sp];
                    mask = stack_mask[sp] & alive;
                }
                if (!mask)
                    break;
            }
        }
    }
    #undef ES_PACKET
    #undef ES_VECTOR
    #undef ES_LOWEST
    #undef ES_MIN
    #undef ES_MAX
