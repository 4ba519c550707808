// The packet traversal of renderers/bvh.py: the body of its wp.func_native occlusion_bits
// (arguments and the contract in that function's docstring). bvh.py drops these leading
// comment lines and fills in @PACKET_CPU@, @PACKET_GPU@ and @STACK@ before warp compiles it.

    using namespace wp;
#if defined(__CUDA_ARCH__)
    #define ES_PACKET @PACKET_GPU@
    #define ES_LOWEST(x) (__ffs(x) - 1)
#else
    #define ES_PACKET @PACKET_CPU@
    #define ES_LOWEST(x) __builtin_ctz(x)
#endif
    // Plain min/max: every operand is finite here, so no NaN handling is needed.
    #define ES_MIN(a, b) ((a) < (b) ? (a) : (b))
    #define ES_MAX(a, b) ((a) > (b) ? (a) : (b))
    typedef unsigned int lanes_t;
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
    float inv_x[ES_PACKET], inv_y[ES_PACKET], inv_z[ES_PACKET];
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
        const float d = sqrtf(d2);
        const float sin_b = sqrtf(r2) / d;
        const float cos_b = sqrtf(ES_MAX(1.0f - sin_b * sin_b, 0.0f));
        const float along = (cone[0] * cx + cone[1] * cy + cone[2] * cz) / d;
        return along < cone_cos * cos_b - cone[3] * sin_b;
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
    int j = j0;
    while (true) {
        // Gather the next rays that need the BVH, under the shade kernel's own conditions.
        int m = 0;
        for (; j < j1 && m < ES_PACKET; ++j) {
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
        if (count_index >= 0)
            ray_count.data[count_index] += m;
        lanes_t alive = (m == 32) ? ~0u : ((1u << m) - 1u);
        int sp = 0;
        int node = 0;
        lanes_t mask = alive;
        while (true) {
            const float* nd = node_data + node * 16;
            lanes_t hit[2];
            int ref[2];
            for (int c = 0; c < 2; ++c) {
                ref[c] = __float_as_int(nd[12 + c]);
                hit[c] = 0u;
                if (__float_as_int(nd[14 + c]) == skip)
                    continue;  // the convex group the rays leave from
                // Slab test of the child's box for every lane still in the mask.
                const float* b = nd + 6 * c;
                const float lx = b[0] - ox, ly = b[1] - oy, lz = b[2] - oz;
                const float hx = b[3] - ox, hy = b[4] - oy, hz = b[5] - oz;
                if (cone_cos >= -1.0f && outside_cone(lx, ly, lz, hx, hy, hz))
                    continue;  // every ray lies in the cone: all of them miss this box
                lanes_t todo = mask, h = 0u;
                if (lx <= 0.0f && ly <= 0.0f && lz <= 0.0f && hx >= 0.0f && hy >= 0.0f && hz >= 0.0f) {
                    h = mask;  // the origin is in the box: each lane's test would pass (t0 = 0 <= t1)
                    todo = 0u;
                }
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
                                alive &= ~(1u << l);
                                h &= ~(1u << l);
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
            if (hit[0] && hit[1]) {  // child 0 first, child 1 later
                stack_node[sp] = ref[1];
                stack_mask[sp++] = hit[1];
                node = ref[0];
                mask = hit[0];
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
    #undef ES_LOWEST
    #undef ES_MIN
    #undef ES_MAX
