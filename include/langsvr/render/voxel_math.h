// SPDX-License-Identifier: Apache-2.0
/// @file voxel_math.h
/// @brief Per-element math of the rasterizer, written once for host and device code: density
/// activation, trilinear sampling, spherical harmonics, ray-box segments, per-voxel optical depth,
/// and their derivatives. Both backends call these; nothing here allocates or loops over voxels.
#pragma once

#include <cmath>

#include "langsvr/common.h"
#include "langsvr/math.h"

namespace langsvr::raster {

/// exp-linear activation: sigma = d above 1.1, exp(d/1.1 - (1 - ln 1.1)) below; value and slope
/// meet at 1.1, so sigma is C1 and positive everywhere.
template <class T>
LANGSVR_HOST_DEVICE inline T exp_linear(T d) {
    return d > T(1.1) ? d : std::exp(d / T(1.1) - T(0.9046898201960321));
}
/// d sigma / d d.
template <class T>
LANGSVR_HOST_DEVICE inline T exp_linear_grad(T d) {
    return d > T(1.1) ? T(1) : std::exp(d / T(1.1) - T(0.9046898201960321)) / T(1.1);
}

/// Trilinear weights of the 8 corners (slot c = dx<<2 | dy<<1 | dz) at local coordinate u in [0,1]^3.
template <class T>
LANGSVR_HOST_DEVICE inline void trilinear_weights(Vec3<T> u, T w[8]) {
    const T ux[2] = {T(1) - u.x, u.x}, uy[2] = {T(1) - u.y, u.y}, uz[2] = {T(1) - u.z, u.z};
    for (int c = 0; c < 8; ++c) w[c] = ux[(c >> 2) & 1] * uy[(c >> 1) & 1] * uz[c & 1];
}

/// Real spherical-harmonic basis up to `degree` (0..3) at unit direction d; writes (degree+1)^2
/// values. Standard orthonormal real SH with the usual sign convention of radiance-field work.
template <class T>
LANGSVR_HOST_DEVICE inline void sh_basis(int degree, Vec3<T> d, T out[16]) {
    const T x = d.x, y = d.y, z = d.z;
    out[0] = T(0.28209479177387814);
    if (degree < 1) return;
    const T c1 = T(0.4886025119029199);
    out[1] = -c1 * y;
    out[2] = c1 * z;
    out[3] = -c1 * x;
    if (degree < 2) return;
    const T xx = x * x, yy = y * y, zz = z * z;
    out[4] = T(1.0925484305920792) * x * y;
    out[5] = T(-1.0925484305920792) * y * z;
    out[6] = T(0.31539156525252005) * (T(2) * zz - xx - yy);
    out[7] = T(-1.0925484305920792) * x * z;
    out[8] = T(0.5462742152960396) * (xx - yy);
    if (degree < 3) return;
    out[9] = T(-0.5900435899266435) * y * (T(3) * xx - yy);
    out[10] = T(2.890611442640554) * x * y * z;
    out[11] = T(-0.4570457994644658) * y * (T(4) * zz - xx - yy);
    out[12] = T(0.3731763325901154) * z * (T(2) * zz - T(3) * xx - T(3) * yy);
    out[13] = T(-0.4570457994644658) * x * (T(4) * zz - xx - yy);
    out[14] = T(1.445305721320277) * z * (xx - yy);
    out[15] = T(-0.5900435899266435) * x * (xx - T(3) * yy);
}

inline constexpr double kShC0 = 0.28209479177387814;
/// SH DC coefficient that yields colour `rgb` (colour = SH + 0.5).
template <class T>
LANGSVR_HOST_DEVICE inline T rgb_to_sh_dc(T rgb) { return (rgb - T(0.5)) / T(kShC0); }

/// Colour of one voxel seen along `dir`: max(0, sum_l sh[l] Y_l(dir) + 0.5) per channel.
/// `sh` is [16][3]. `active[ch]` reports whether the clamp let the value through (gradient mask).
template <class T>
LANGSVR_HOST_DEVICE inline void sh_to_rgb(int degree, Vec3<T> dir, const T* sh, T rgb[3], bool active[3]) {
    T basis[16];
    sh_basis(degree, dir, basis);
    const int n = (degree + 1) * (degree + 1);
    for (int ch = 0; ch < 3; ++ch) {
        T v = T(0.5);
        for (int l = 0; l < n; ++l) v += sh[l * 3 + ch] * basis[l];
        active[ch] = v > T(0);
        rgb[ch] = active[ch] ? v : T(0);
    }
}

/// Adds dL/dsh for one voxel given dL/drgb (exact: zero where the clamp was active).
template <class T>
LANGSVR_HOST_DEVICE inline void sh_to_rgb_backward(int degree, Vec3<T> dir, const T dL_drgb[3], const bool active[3], T* dL_dsh) {
    T basis[16];
    sh_basis(degree, dir, basis);
    const int n = (degree + 1) * (degree + 1);
    for (int ch = 0; ch < 3; ++ch) {
        if (!active[ch]) continue;
        for (int l = 0; l < n; ++l) dL_dsh[l * 3 + ch] += dL_drgb[ch] * basis[l];
    }
}

/// Slab test: the ray o + t d (inv_d = 1/d componentwise) meets the box [lo, hi] for t in [a, b].
/// Returns false when it misses (a > b).
template <class T>
LANGSVR_HOST_DEVICE inline bool ray_box(Vec3<T> o, Vec3<T> inv_d, Vec3<T> lo, Vec3<T> hi, T& a, T& b) {
    T t0 = (lo.x - o.x) * inv_d.x, t1 = (hi.x - o.x) * inv_d.x;
    a = t0 < t1 ? t0 : t1;
    b = t0 < t1 ? t1 : t0;
    t0 = (lo.y - o.y) * inv_d.y;
    t1 = (hi.y - o.y) * inv_d.y;
    a = a > (t0 < t1 ? t0 : t1) ? a : (t0 < t1 ? t0 : t1);
    b = b < (t0 < t1 ? t1 : t0) ? b : (t0 < t1 ? t1 : t0);
    t0 = (lo.z - o.z) * inv_d.z;
    t1 = (hi.z - o.z) * inv_d.z;
    a = a > (t0 < t1 ? t0 : t1) ? a : (t0 < t1 ? t0 : t1);
    b = b < (t0 < t1 ? t1 : t0) ? b : (t0 < t1 ? t1 : t0);
    return a <= b;
}

inline constexpr int kMaxSamplesPerVoxel = 3;

/// Optical depth of the segment [a, b] of ray o + t d (unit d) through the voxel with minimum
/// corner `lo`, side `size` and raw corner densities g[8]: K midpoint samples of exp_linear of
/// the trilinear field, each weighted by density_scale * (b - a) / K. Optionally returns
/// dI/dg[8].
template <class T>
LANGSVR_HOST_DEVICE inline T voxel_optical_depth(Vec3<T> o, Vec3<T> d, T a, T b, Vec3<T> lo, T size, const T g[8],
                                                 int samples, T density_scale, T* dI_dg) {
    const T step = (b - a) / T(samples);
    const T inv_size = T(1) / size;
    T optical = T(0);
    if (dI_dg)
        for (int c = 0; c < 8; ++c) dI_dg[c] = T(0);
    for (int k = 0; k < samples; ++k) {
        const T t = a + (T(k) + T(0.5)) * step;
        Vec3<T> u = (o + d * t - lo) * inv_size;
        u.x = u.x < T(0) ? T(0) : (u.x > T(1) ? T(1) : u.x);
        u.y = u.y < T(0) ? T(0) : (u.y > T(1) ? T(1) : u.y);
        u.z = u.z < T(0) ? T(0) : (u.z > T(1) ? T(1) : u.z);
        T w[8];
        trilinear_weights(u, w);
        T raw = T(0);
        for (int c = 0; c < 8; ++c) raw += w[c] * g[c];
        optical += density_scale * step * exp_linear(raw);
        if (dI_dg) {
            const T s = density_scale * step * exp_linear_grad(raw);
            for (int c = 0; c < 8; ++c) dI_dg[c] += s * w[c];
        }
    }
    return optical;
}

/// Unnormalized density gradient of a voxel from its corner values (constant over the voxel):
/// component x is sum over x=1 corners minus sum over x=0 corners, and so on.
template <class T>
LANGSVR_HOST_DEVICE inline Vec3<T> corner_gradient(const T g[8]) {
    Vec3<T> n{};
    for (int c = 0; c < 8; ++c) {
        n.x += ((c >> 2) & 1) ? g[c] : -g[c];
        n.y += ((c >> 1) & 1) ? g[c] : -g[c];
        n.z += (c & 1) ? g[c] : -g[c];
    }
    return n;
}

/// Outward surface normal of a voxel: -grad/|grad| (density grows into the surface, so the
/// normal points back out, towards where the camera sees it from). Zero if the field is flat.
template <class T>
LANGSVR_HOST_DEVICE inline Vec3<T> voxel_normal(const T g[8]) {
    const Vec3<T> grad = corner_gradient(g);
    const T len = norm(grad);
    return len > T(1e-12) ? grad * (T(-1) / len) : Vec3<T>{};
}

/// Adds dL/dg[8] given dL/dn for n = voxel_normal(g).
template <class T>
LANGSVR_HOST_DEVICE inline void voxel_normal_backward(const T g[8], Vec3<T> dL_dn, T dL_dg[8]) {
    const Vec3<T> grad = corner_gradient(g);
    const T len = norm(grad);
    if (!(len > T(1e-12))) return;
    // n = -h/|h|: dn/dh = -(I - h h^T/|h|^2)/|h|
    const Vec3<T> h = grad / len;
    const Vec3<T> dL_dgrad = (dL_dn - h * dot(dL_dn, h)) * (T(-1) / len);
    for (int c = 0; c < 8; ++c) {
        dL_dg[c] += (((c >> 2) & 1) ? dL_dgrad.x : -dL_dgrad.x) + (((c >> 1) & 1) ? dL_dgrad.y : -dL_dgrad.y) +
                    ((c & 1) ? dL_dgrad.z : -dL_dgrad.z);
    }
}

/// Octant of a direction: bit 2 set if x < 0, bit 1 if y < 0, bit 0 if z < 0.
template <class T>
LANGSVR_HOST_DEVICE inline unsigned direction_octant(Vec3<T> d) {
    return (unsigned(d.x < T(0)) << 2) | (unsigned(d.y < T(0)) << 1) | unsigned(d.z < T(0));
}

/// Pixel-space bounds of a voxel box on screen, from its 8 corners in camera space (z forward)
/// and the pinhole intrinsics. The part in front of the near plane is the box clipped by it: its
/// vertices are the corners in front plus the points where the box's 12 edges cross the plane
/// (corners c and c | (4 >> axis) share an edge). Shared by the CPU and CUDA binning so both
/// cull and bin identically; callers skip boxes with no corner in front.
struct ScreenBounds {
    double umin = 1e300, umax = -1e300, vmin = 1e300, vmax = -1e300;
};

LANGSVR_HOST_DEVICE inline ScreenBounds clipped_screen_bounds(const Vec3d q[8], double near_plane, double fx, double fy,
                                                              double cx, double cy) {
    ScreenBounds b;
    auto extend = [&](const Vec3d& p) {
        const double u = fx * p.x / p.z + cx, w = fy * p.y / p.z + cy;
        // std::min / std::max semantics, spelled out so device code computes the same.
        b.umin = u < b.umin ? u : b.umin;
        b.umax = b.umax < u ? u : b.umax;
        b.vmin = w < b.vmin ? w : b.vmin;
        b.vmax = b.vmax < w ? w : b.vmax;
    };
    for (unsigned c = 0; c < 8; ++c) {
        if (q[c].z > near_plane) extend(q[c]);
        for (unsigned axis = 0; axis < 3; ++axis) {
            const unsigned d = c | (4u >> axis);
            if (d == c) continue;
            const bool fc = q[c].z > near_plane, fd = q[d].z > near_plane;
            if (fc == fd) continue;
            const double t = (near_plane - q[c].z) / (q[d].z - q[c].z);
            Vec3d p = q[c] + (q[d] - q[c]) * t;
            p.z = near_plane;
            extend(p);
        }
    }
    return b;
}

}  // namespace langsvr::raster
