// SPDX-License-Identifier: Apache-2.0
// SSIM loss with separable Gaussian filtering and its exact adjoint.
//
// Forward: the five raw moments E[x], E[y], E[x^2], E[y^2], E[xy] at every valid window position
// are 2D Gaussian correlations; the Gaussian is separable, so each is a vertical 11-tap pass
// followed by a horizontal one. Backward: L = 1 - mean S, and S depends on x only through
// E[x], E[x^2], E[xy]; so dL/dx_p = sum_q w(p - q) [g_mu(q) + 2 x_p g_xx(q) + y_p g_xy(q)],
// i.e. the transposed filter (again separable) applied to the three coefficient maps g.
#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

#include <fmt/format.h>

#include "langsvr/loss/image_losses.h"
#include "langsvr/loss/ssim_math.h"
#include "langsvr/util/parallel.h"

namespace langsvr::loss {
namespace detail {
void check_image_args(const char* fn, const void* pred, const void* target, int width, int height,
                      int channels);
size_t rows_per_chunk(size_t values_per_row);
}  // namespace detail

namespace {

constexpr int K = ssim_window;

const std::array<double, K>& gaussian_taps() {
    static const std::array<double, K> taps = [] {
        std::array<double, K> t{};
        double sum = 0.0;
        for (int k = 0; k < K; ++k) {
            const double u = double(k - ssim_radius);
            t[size_t(k)] = std::exp(-u * u / (2.0 * ssim_sigma * ssim_sigma));
            sum += t[size_t(k)];
        }
        for (double& v : t) v /= sum;
        return t;
    }();
    return taps;
}

// The row kernels below take __restrict pointers: their many streams would otherwise need more
// runtime alias checks than the compiler allows, and they would not vectorise. Taps are
// innermost with register accumulators, so vectorisation runs across the row.

// Vertical 11-tap pass of x, y, x^2, y^2, xy for one valid row; x, y point at its first image row.
template <class T>
void vertical_moments(const T* __restrict x, const T* __restrict y, size_t stride, size_t n,
                      const double* __restrict w, double* __restrict mx, double* __restrict my,
                      double* __restrict mxx, double* __restrict myy, double* __restrict mxy) {
    for (size_t j = 0; j < n; ++j) {
        double ax = 0, ay = 0, axx = 0, ayy = 0, axy = 0;
        for (int k = 0; k < K; ++k) {
            const double xv = double(x[size_t(k) * stride + j]), yv = double(y[size_t(k) * stride + j]);
            const double wx = w[k] * xv, wy = w[k] * yv;
            ax += wx, ay += wy, axx += wx * xv, ayy += wy * yv, axy += wx * yv;
        }
        mx[j] = ax, my[j] = ay, mxx[j] = axx, myy[j] = ayy, mxy[j] = axy;
    }
}

// Horizontal 11-tap pass in place: taps step over whole pixels (C values) since channels are
// interleaved; output o reads o + k*C >= o, so writing v[o] never clobbers a pending input.
void horizontal_inplace(double* v, size_t n_out, size_t C, const double* __restrict w) {
    for (size_t o = 0; o < n_out; ++o) {
        double acc = 0;
        for (int k = 0; k < K; ++k) acc += w[k] * v[o + size_t(k) * C];
        v[o] = acc;
    }
}

void ssim_terms(const double* __restrict mx, const double* __restrict my, const double* __restrict mxx,
                const double* __restrict myy, const double* __restrict mxy, size_t n, double* __restrict s,
                double* __restrict c_mu, double* __restrict c_xx, double* __restrict c_xy) {
    for (size_t o = 0; o < n; ++o) {
        const SsimTerm<double> st = ssim_term<double>(mx[o], my[o], mxx[o], myy[o], mxy[o], ssim_c1, ssim_c2);
        s[o] = st.value;
        c_mu[o] = st.d_mu_x;
        c_xx[o] = st.d_exx;
        c_xy[o] = st.d_exy;
    }
}

// Forward for one valid row i. Returns the row's SSIM sum (added in position order) and writes
// dS/dE[x], dS/dE[x^2], dS/dE[xy] to coef[0..n), [n..2n), [2n..3n) with n = vrow_len.
// scratch must hold 5 * row_len + vrow_len doubles.
template <class T>
double forward_row(const T* pred, const T* target, size_t i, size_t row_len, size_t vrow_len, size_t C,
                   const double* w, double* scratch, double* coef) {
    double* v[5];
    for (size_t q = 0; q < 5; ++q) v[q] = scratch + q * row_len;
    double* sv = scratch + 5 * row_len;
    vertical_moments(pred + i * row_len, target + i * row_len, row_len, row_len, w, v[0], v[1], v[2], v[3], v[4]);
    for (double* m : v) horizontal_inplace(m, vrow_len, C, w);
    ssim_terms(v[0], v[1], v[2], v[3], v[4], vrow_len, sv, coef, coef + vrow_len, coef + 2 * vrow_len);
    double sum = 0.0;
    for (size_t o = 0; o < vrow_len; ++o) sum += sv[o];
    return sum;
}

// Vertical adjoint for one image row: rows[k] is the coefficient row (3 planes of n) of valid
// row r - k, or zeros.
void vertical_adjoint(const double* const* rows, size_t n, const double* __restrict w,
                      double* __restrict gm, double* __restrict gxx, double* __restrict gxy) {
    for (size_t o = 0; o < n; ++o) {
        double am = 0, axx = 0, axy = 0;
        for (int k = 0; k < K; ++k) {
            const double* c = rows[k];
            am += w[k] * c[o], axx += w[k] * c[n + o], axy += w[k] * c[2 * n + o];
        }
        gm[o] = am, gxx[o] = axx, gxy[o] = axy;
    }
}

// Horizontal adjoint plus the chain rule through x, x^2, xy for one image row. h* are the
// vertical adjoints with (K-1)*C zeros in front, so value j gathers tap k from h[j + (K-1-k) C].
template <class T>
void horizontal_adjoint(const double* __restrict hm, const double* __restrict hxx,
                        const double* __restrict hxy, const T* __restrict x, const T* __restrict y,
                        size_t n, size_t C, const double* __restrict w, double scale, T* __restrict out) {
    for (size_t j = 0; j < n; ++j) {
        double am = 0, axx = 0, axy = 0;
        for (int k = 0; k < K; ++k) {
            const size_t src = j + size_t(K - 1 - k) * C;
            am += w[k] * hm[src], axx += w[k] * hxx[src], axy += w[k] * hxy[src];
        }
        out[j] += T(scale * (am + 2.0 * double(x[j]) * axx + double(y[j]) * axy));
    }
}

}  // namespace

template <class T>
double ssim_loss(const T* pred, const T* target, int width, int height, int channels, T* dL_dpred,
                 double weight) {
    detail::check_image_args("ssim_loss", pred, target, width, height, channels);
    if (width < K || height < K)
        throw Error(Status::invalid_argument,
                    fmt::format("ssim_loss: image {}x{}x{} is smaller than the {}x{} SSIM window", width,
                                height, channels, K, K));
    double w[K];  // local taps: cannot alias any output
    for (int k = 0; k < K; ++k) w[k] = gaussian_taps()[size_t(k)];
    const size_t C = size_t(channels);
    const size_t H = size_t(height);
    const size_t row_len = size_t(width) * C;          // values in an image row
    const size_t hv = H - size_t(K - 1);               // valid rows
    const size_t vrow_len = size_t(width - K + 1) * C; // values in a valid row
    const size_t fwd_scratch = 5 * row_len + 4 * vrow_len;  // moments, SSIM row, coefficients
    std::vector<double> row_sum(hv, 0.0);  // per valid row, summed in order: thread-count independent

    if (!dL_dpred) {
        std::vector<std::vector<double>> scratch{size_t(num_threads())};  // worker t owns scratch[t]
        parallel_for(hv, [&](size_t i, int t) {
            auto& buf = scratch[size_t(t)];
            buf.resize(fwd_scratch);
            row_sum[i] = forward_row(pred, target, i, row_len, vrow_len, C, w, buf.data(),
                                     buf.data() + 5 * row_len + vrow_len);
        }, detail::rows_per_chunk(row_len));
        double total = 0.0;
        for (double s : row_sum) total += s;
        return 1.0 - total / double(hv * vrow_len);
    }

    // With a gradient, image row r needs the coefficients of valid rows r-K+1 .. r. Rather than
    // storing all of them (a large, page-faulting buffer), each band of image rows recomputes its
    // K-1 halo rows and keeps the last K coefficient rows in a ring. Each row's arithmetic is the
    // same whatever the banding, so results do not depend on the thread count.
    const double n = double(hv * vrow_len);
    const double scale = -weight / n;  // dL/dS at every position
    const size_t pad = size_t(K - 1);
    const size_t gpad_len = vrow_len + 2 * pad * C;  // vertical adjoint row with zero margins
    const size_t threads = size_t(num_threads());
    const size_t band = std::max<size_t>(32, (H + threads - 1) / threads);
    const size_t bands = (H + band - 1) / band;
    parallel_for(bands, [&](size_t b, int) {
        const size_t r0 = b * band, r1 = std::min(H, r0 + band);
        std::vector<double> fwd(fwd_scratch);
        std::vector<double> ring(size_t(K) * 3 * vrow_len);
        const std::vector<double> zero(3 * vrow_len, 0.0);
        std::vector<double> g(3 * gpad_len, 0.0);
        size_t next = r0 > pad ? r0 - pad : 0;  // next valid row to compute
        const double* rows[K];
        for (size_t r = r0; r < r1; ++r) {
            for (; next <= r && next < hv; ++next) {
                const double s = forward_row(pred, target, next, row_len, vrow_len, C, w,
                                             fwd.data(), ring.data() + (next % K) * 3 * vrow_len);
                if (next >= r0) row_sum[next] = s;  // halo rows belong to the band above
            }
            // Vertical adjoint: image row r gets tap k from valid row r - k (zero outside [0, hv)).
            for (size_t k = 0; k < size_t(K); ++k) {
                rows[k] = (r >= k && r - k < hv) ? ring.data() + ((r - k) % K) * 3 * vrow_len : zero.data();
            }
            double* gm = g.data() + pad * C;  // pad*C zeros on each side for the horizontal gather
            vertical_adjoint(rows, vrow_len, w, gm, gm + gpad_len, gm + 2 * gpad_len);
            horizontal_adjoint(g.data(), g.data() + gpad_len, g.data() + 2 * gpad_len, pred + r * row_len,
                               target + r * row_len, row_len, C, w, scale, dL_dpred + r * row_len);
        }
    });
    double total = 0.0;
    for (double s : row_sum) total += s;
    return 1.0 - total / n;
}

template double ssim_loss<float>(const float*, const float*, int, int, int, float*, double);
template double ssim_loss<double>(const double*, const double*, int, int, int, double*, double);

}  // namespace langsvr::loss
