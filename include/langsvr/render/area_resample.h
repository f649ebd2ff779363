// SPDX-License-Identifier: Apache-2.0
/// @file area_resample.h
/// @brief The exact box filter between a W x H image and a w x h one (any ratio), per pixel, for
/// the CPU and the GPU alike: supersampled training renders at a multiple of the photo's size,
/// averages the render down to it, and sends the loss gradients back through the adjoint.
///
/// Along one axis of src pixels resized to dst pixels, output pixel o covers [o*src, (o+1)*src)
/// and source pixel s covers [s*dst, (s+1)*dst), so every overlap is an integer and the overlaps
/// of one output sum to src (as resize_area of image.h).
#pragma once

#include <cstdint>

#include "langsvr/math.h"

namespace langsvr::raster {

/// First and last source pixel under output pixel o.
LANGSVR_HOST_DEVICE inline int area_first(int o, int src, int dst) { return int(int64_t(o) * src / dst); }
LANGSVR_HOST_DEVICE inline int area_last(int o, int src, int dst) {
    const int64_t s = (int64_t(o + 1) * src - 1) / dst;
    return int(s < src - 1 ? s : src - 1);
}
/// Length of the overlap of output o and source s (0 if they do not overlap).
LANGSVR_HOST_DEVICE inline int64_t area_overlap(int o, int s, int src, int dst) {
    const int64_t lo_o = int64_t(o) * src, hi_o = int64_t(o + 1) * src;
    const int64_t lo_s = int64_t(s) * dst, hi_s = int64_t(s + 1) * dst;
    const int64_t lo = lo_o > lo_s ? lo_o : lo_s, hi = hi_o < hi_s ? hi_o : hi_s;
    return hi > lo ? hi - lo : 0;
}
/// The output pixel that holds the centre of source pixel s.
LANGSVR_HOST_DEVICE inline int area_parent(int s, int src, int dst) { return int((int64_t(2 * s + 1) * dst) / (int64_t(2) * src)); }

/// Output pixel (x, y) of the w x h box average of `src` (W x H, C interleaved channels) into out[C].
template <class T>
LANGSVR_HOST_DEVICE inline void area_average_pixel(const T* src, int W, int H, int C, int w, int h, int x, int y, T* out) {
    for (int c = 0; c < C; ++c) out[c] = T(0);
    const T norm = T(1) / (T(W) * T(H));
    for (int sy = area_first(y, H, h); sy <= area_last(y, H, h); ++sy) {
        const int64_t oy = area_overlap(y, sy, H, h);
        for (int sx = area_first(x, W, w); sx <= area_last(x, W, w); ++sx) {
            const T weight = T(oy * area_overlap(x, sx, W, w)) * norm;
            const T* p = src + (size_t(sy) * size_t(W) + size_t(sx)) * size_t(C);
            for (int c = 0; c < C; ++c) out[c] += weight * p[c];
        }
    }
}

/// Source pixel (X, Y) of the adjoint: the sum, over the outputs of the w x h average that
/// overlap it, of g_out (w x h, C channels) times their weight, into g_src[C].
template <class T>
LANGSVR_HOST_DEVICE inline void area_adjoint_pixel(const T* g_out, int w, int h, int C, int W, int H, int X, int Y, T* g_src) {
    for (int c = 0; c < C; ++c) g_src[c] = T(0);
    const T norm = T(1) / (T(W) * T(H));
    // The outputs over source pixel X are those over which X is the first to last source.
    for (int y = area_first(Y, h, H); y <= area_last(Y, h, H); ++y) {
        const int64_t oy = area_overlap(y, Y, H, h);
        for (int x = area_first(X, w, W); x <= area_last(X, w, W); ++x) {
            const T weight = T(oy * area_overlap(x, X, W, w)) * norm;
            const T* g = g_out + (size_t(y) * size_t(w) + size_t(x)) * size_t(C);
            for (int c = 0; c < C; ++c) g_src[c] += weight * g[c];
        }
    }
}

}  // namespace langsvr::raster
