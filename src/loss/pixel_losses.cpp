// SPDX-License-Identifier: Apache-2.0
// Per-value losses (MSE, L1) with optional per-pixel mask.
#include <cmath>
#include <vector>

#include <fmt/format.h>

#include "langsvr/loss/image_losses.h"
#include "langsvr/util/parallel.h"

namespace langsvr::loss {
namespace detail {

// Shared with ssim.cpp (declared there): argument validation and the threading grain.
void check_image_args(const char* fn, const void* pred, const void* target, int width, int height,
                      int channels) {
    if (!pred || !target)
        throw Error(Status::invalid_argument, fmt::format("{}: pred and target must be non-null", fn));
    if (width <= 0 || height <= 0 || channels <= 0)
        throw Error(Status::invalid_argument,
                    fmt::format("{}: image shape {}x{}x{} must be positive", fn, width, height, channels));
}

// Rows per parallel_for chunk: big enough (~16K values) that small images stay on one thread,
// where spawning threads would cost more than the work.
size_t rows_per_chunk(size_t values_per_row) {
    const size_t target = 16384;
    return values_per_row >= target ? 1 : target / values_per_row;
}

}  // namespace detail

namespace {

enum class Kind { squared, absolute };

template <Kind kind, class T>
double pixel_loss(const char* fn, const T* pred, const T* target, int width, int height, int channels,
                  T* dL_dpred, double weight, const T* mask) {
    detail::check_image_args(fn, pred, target, width, height, channels);
    const size_t C = size_t(channels);
    const size_t row_len = size_t(width) * C;
    const size_t chunk = detail::rows_per_chunk(row_len);

    // Normaliser: number of values, or C * sum(mask). Per-row partials summed in row order keep the
    // result independent of the thread count.
    std::vector<double> row_sum(size_t(height), 0.0);
    double denom = double(width) * double(height) * double(channels);
    if (mask) {
        parallel_for(size_t(height), [&](size_t y, int) {
            double s = 0.0;
            const T* m = mask + y * size_t(width);
            for (int x = 0; x < width; ++x) s += double(m[x]);
            row_sum[y] = s;
        }, chunk);
        double total = 0.0;
        for (double s : row_sum) total += s;
        if (!(total > 0.0)) return 0.0;  // nothing selected: zero loss, no gradient
        denom = total * double(channels);
    }
    const double inv_denom = 1.0 / denom;
    const double grad_scale = weight * inv_denom * (kind == Kind::squared ? 2.0 : 1.0);

    parallel_for(size_t(height), [&](size_t y, int) {
        const size_t base = y * row_len;
        double s = 0.0;
        for (size_t x = 0; x < size_t(width); ++x) {
            const double m = mask ? double(mask[y * size_t(width) + x]) : 1.0;
            for (size_t c = 0; c < C; ++c) {
                const size_t i = base + x * C + c;
                const double d = double(pred[i]) - double(target[i]);
                if constexpr (kind == Kind::squared) {
                    s += m * d * d;
                    if (dL_dpred) dL_dpred[i] += T(grad_scale * m * d);
                } else {
                    s += m * std::abs(d);
                    // sign(d), with 0 at equality (a valid subgradient).
                    const double sgn = d > 0.0 ? 1.0 : (d < 0.0 ? -1.0 : 0.0);
                    if (dL_dpred) dL_dpred[i] += T(grad_scale * m * sgn);
                }
            }
        }
        row_sum[y] = s;
    }, chunk);
    double total = 0.0;
    for (double s : row_sum) total += s;
    return total * inv_denom;
}

}  // namespace

template <class T>
double mse(const T* pred, const T* target, int width, int height, int channels, T* dL_dpred, double weight,
           const T* mask) {
    return pixel_loss<Kind::squared>("mse", pred, target, width, height, channels, dL_dpred, weight, mask);
}

template <class T>
double l1(const T* pred, const T* target, int width, int height, int channels, T* dL_dpred, double weight,
          const T* mask) {
    return pixel_loss<Kind::absolute>("l1", pred, target, width, height, channels, dL_dpred, weight, mask);
}

template double mse<float>(const float*, const float*, int, int, int, float*, double, const float*);
template double mse<double>(const double*, const double*, int, int, int, double*, double, const double*);
template double l1<float>(const float*, const float*, int, int, int, float*, double, const float*);
template double l1<double>(const double*, const double*, int, int, int, double*, double, const double*);

}  // namespace langsvr::loss
