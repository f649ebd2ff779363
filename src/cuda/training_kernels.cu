// SPDX-License-Identifier: Apache-2.0
// The training arithmetic on the GPU (train/training_kernels_cuda.h): MSE and L1 with masks,
// SSIM with its exact gradient, and the Adam step. Each follows its CPU reference operation by
// operation (src/loss/pixel_losses.cpp, src/loss/ssim.cpp, src/optim/adam.cpp): per-value
// gradients are bit-equal, sums differ only by their order.
#include <cuda_runtime_api.h>

#include <cmath>
#include <string>

#include "cuda_check.h"
#include "block_reduce.cuh"
#include "device_buffer.h"
#include "langsvr/loss/ssim_math.h"
#include "langsvr/render/area_resample.h"
#include "langsvr/train/training_kernels_cuda.h"

namespace langsvr::cuda {

using raster::gpu_detail::DeviceBuffer;

namespace {

constexpr int kThreads = 256;
constexpr int K = loss::ssim_window;

cudaStream_t as_stream(void* s) { return static_cast<cudaStream_t>(s); }

/// Grow-only scratch of the calling thread, so that a training loop allocates nothing per
/// iteration (cudaFree would also synchronize the device). Every function here synchronizes its
/// stream before returning, so the scratch is free again when the next call starts. It lives on
/// the device that was current at its first use: one thread works with one device (the Trainer
/// uses device 0).
struct Scratch {
    DeviceBuffer<double> sums, moments, coef;
};
Scratch& scratch() {
    thread_local Scratch s;
    return s;
}
unsigned blocks_for(size_t n) { return unsigned((n + kThreads - 1) / kThreads); }

__device__ void block_sum_into(double v, double* total) { gpu_reduce::block_sum_into<kThreads>(v, total); }

__global__ void mask_sum_kernel(const float* __restrict__ mask, size_t pixels, double* total) {
    const size_t i = size_t(blockIdx.x) * blockDim.x + threadIdx.x;
    block_sum_into(i < pixels ? double(mask[i]) : 0.0, total);
}

template <bool squared>
__global__ void pixel_loss_kernel(const float* __restrict__ pred, const float* __restrict__ target, size_t count, int channels,
                                  const float* __restrict__ mask, double grad_scale, float* __restrict__ grad, double* total) {
    const size_t i = size_t(blockIdx.x) * blockDim.x + threadIdx.x;
    double s = 0;
    if (i < count) {
        const double m = mask ? double(mask[i / size_t(channels)]) : 1.0;
        const double d = double(pred[i]) - double(target[i]);
        if (squared) {
            s = m * d * d;
            if (grad) grad[i] += float(grad_scale * m * d);
        } else {
            s = m * fabs(d);
            const double sgn = d > 0.0 ? 1.0 : (d < 0.0 ? -1.0 : 0.0);
            if (grad) grad[i] += float(grad_scale * m * sgn);
        }
    }
    block_sum_into(s, total);
}

template <bool squared>
double pixel_loss(const char* fn, const float* pred, const float* target, int width, int height, int channels, float* grad,
                  double weight, const float* mask, void* stream) {
    if (!pred || !target) throw Error(Status::invalid_argument, std::string(fn) + ": pred and target must be non-null");
    if (width <= 0 || height <= 0 || channels <= 0)
        throw Error(Status::invalid_argument, std::string(fn) + ": image shape must be positive");
    const cudaStream_t s = as_stream(stream);
    const size_t pixels = size_t(width) * size_t(height), count = pixels * size_t(channels);
    DeviceBuffer<double>& sums = scratch().sums;
    sums.resize(2);
    sums.zero(s);
    double denom = double(count);
    if (mask) {
        mask_sum_kernel<<<blocks_for(pixels), kThreads, 0, s>>>(mask, pixels, sums.data() + 1);
        LANGSVR_CUDA_CHECK_LAUNCH("mask_sum_kernel", s);
        double mask_total = 0;
        LANGSVR_CUDA_CHECK(cudaMemcpyAsync(&mask_total, sums.data() + 1, sizeof(double), cudaMemcpyDeviceToHost, s));
        LANGSVR_CUDA_CHECK(cudaStreamSynchronize(s));
        if (!(mask_total > 0.0)) return 0.0;  // nothing selected: zero loss, no gradient
        denom = mask_total * double(channels);
    }
    const double inv_denom = 1.0 / denom;
    const double grad_scale = weight * inv_denom * (squared ? 2.0 : 1.0);
    pixel_loss_kernel<squared><<<blocks_for(count), kThreads, 0, s>>>(pred, target, count, channels, mask, grad_scale, grad, sums.data());
    LANGSVR_CUDA_CHECK_LAUNCH("pixel_loss_kernel", s);
    double total = 0;
    sums.download(&total, 1, s);
    LANGSVR_CUDA_CHECK(cudaStreamSynchronize(s));
    return total * inv_denom;
}

// --- SSIM: four separable passes in double (forward moments, terms, adjoint) ---------------

struct Taps {
    double w[K];
};

Taps gaussian_taps() {
    Taps t{};
    double sum = 0.0;
    for (int k = 0; k < K; ++k) {
        const double u = double(k - loss::ssim_radius);
        t.w[k] = std::exp(-(u * u) / (2.0 * loss::ssim_sigma * loss::ssim_sigma));
        sum += t.w[k];
    }
    for (double& v : t.w) v /= sum;
    return t;
}

/// Horizontal pass: for image row y, valid column j, channel c, the windowed sums of x, y, x^2,
/// y^2, xy into h[5][H][Wv][C].
__global__ void ssim_horizontal_kernel(const float* __restrict__ x, const float* __restrict__ y, int W, int H, int C, Taps taps,
                                       double* __restrict__ h) {
    const int Wv = W - K + 1;
    const size_t n = size_t(H) * Wv * C;
    const size_t i = size_t(blockIdx.x) * blockDim.x + threadIdx.x;
    if (i >= n) return;
    const int c = int(i % C);
    const int j = int(i / C % Wv);
    const int row = int(i / (size_t(C) * Wv));
    double ax = 0, ay = 0, axx = 0, ayy = 0, axy = 0;
    for (int k = 0; k < K; ++k) {
        const size_t p = (size_t(row) * W + j + k) * C + c;
        const double xv = x[p], yv = y[p];
        const double wx = taps.w[k] * xv, wy = taps.w[k] * yv;
        ax += wx;
        ay += wy;
        axx += wx * xv;
        ayy += wy * yv;
        axy += wx * yv;
    }
    h[i] = ax, h[n + i] = ay, h[2 * n + i] = axx, h[3 * n + i] = ayy, h[4 * n + i] = axy;
}

/// Vertical pass and the per-position SSIM: value summed into *total, and the coefficients
/// dS/dE[x], dS/dE[x^2], dS/dE[xy] into coef[3][Hv][Wv][C] (when coef is non-null).
__global__ void ssim_terms_kernel(const double* __restrict__ h, int W, int H, int C, Taps taps, double* __restrict__ coef,
                                  double* total) {
    const int Wv = W - K + 1, Hv = H - K + 1;
    const size_t nh = size_t(H) * Wv * C, nv = size_t(Hv) * Wv * C;
    const size_t i = size_t(blockIdx.x) * blockDim.x + threadIdx.x;
    double value = 0;
    if (i < nv) {
        const size_t col = i % (size_t(Wv) * C);  // (j, c) within a valid row
        const int row = int(i / (size_t(Wv) * C));
        double m[5] = {};
        for (int k = 0; k < K; ++k) {
            const size_t p = size_t(row + k) * Wv * C + col;
            for (int q = 0; q < 5; ++q) m[q] += taps.w[k] * h[q * nh + p];
        }
        const loss::SsimTerm<double> t = loss::ssim_term<double>(m[0], m[1], m[2], m[3], m[4], loss::ssim_c1, loss::ssim_c2);
        value = t.value;
        if (coef) coef[i] = t.d_mu_x, coef[nv + i] = t.d_exx, coef[2 * nv + i] = t.d_exy;
    }
    block_sum_into(value, total);
}

/// Vertical adjoint: image row r gets tap k from valid row r - k; into g[3][H][Wv][C].
__global__ void ssim_vertical_adjoint_kernel(const double* __restrict__ coef, int W, int H, int C, Taps taps, double* __restrict__ g) {
    const int Wv = W - K + 1, Hv = H - K + 1;
    const size_t nv = size_t(Hv) * Wv * C, nh = size_t(H) * Wv * C;
    const size_t i = size_t(blockIdx.x) * blockDim.x + threadIdx.x;
    if (i >= nh) return;
    const size_t col = i % (size_t(Wv) * C);
    const int r = int(i / (size_t(Wv) * C));
    double a[3] = {};
    for (int k = 0; k < K; ++k) {
        const int v = r - k;
        if (v < 0 || v >= Hv) continue;
        const size_t p = size_t(v) * Wv * C + col;
        for (int q = 0; q < 3; ++q) a[q] += taps.w[k] * coef[q * nv + p];
    }
    g[i] = a[0], g[nh + i] = a[1], g[2 * nh + i] = a[2];
}

/// Horizontal adjoint and the chain rule through the moments: pixel (r, x, c) adds
/// scale * (gm + 2 x gxx + y gxy) into the gradient.
__global__ void ssim_horizontal_adjoint_kernel(const double* __restrict__ g, const float* __restrict__ x, const float* __restrict__ y,
                                               int W, int H, int C, Taps taps, double scale, float* __restrict__ grad) {
    const int Wv = W - K + 1;
    const size_t nh = size_t(H) * Wv * C, n = size_t(H) * W * C;
    const size_t i = size_t(blockIdx.x) * blockDim.x + threadIdx.x;
    if (i >= n) return;
    const int c = int(i % C);
    const int col = int(i / C % W);
    const int r = int(i / (size_t(C) * W));
    double am = 0, axx = 0, axy = 0;
    for (int k = 0; k < K; ++k) {
        const int j = col - k;
        if (j < 0 || j >= Wv) continue;
        const size_t p = (size_t(r) * Wv + j) * C + c;
        am += taps.w[k] * g[p];
        axx += taps.w[k] * g[nh + p];
        axy += taps.w[k] * g[2 * nh + p];
    }
    grad[i] += float(scale * (am + 2.0 * double(x[i]) * axx + double(y[i]) * axy));
}

__global__ void adam_kernel(float* __restrict__ params, const float* __restrict__ grads, float* __restrict__ m, float* __restrict__ v,
                            size_t rows, size_t stride, size_t col_begin, size_t cols, float b1, float b2, float step_size,
                            float inv_sqrt_bc2, float eps) {
    const size_t i = size_t(blockIdx.x) * blockDim.x + threadIdx.x;  // moment index r * cols + c
    if (i >= rows * cols) return;
    const size_t p = (i / cols) * stride + col_begin + i % cols;
    const float g = grads[p];
    const float mi = b1 * m[i] + (1.0f - b1) * g;
    const float vi = b2 * v[i] + (1.0f - b2) * g * g;
    m[i] = mi;
    v[i] = vi;
    params[p] -= step_size * mi / (sqrtf(vi) * inv_sqrt_bc2 + eps);
}

}  // namespace

double mse(const float* pred, const float* target, int width, int height, int channels, float* dL_dpred, double weight,
           const float* mask, void* stream) {
    return pixel_loss<true>("cuda::mse", pred, target, width, height, channels, dL_dpred, weight, mask, stream);
}

double l1(const float* pred, const float* target, int width, int height, int channels, float* dL_dpred, double weight,
          const float* mask, void* stream) {
    return pixel_loss<false>("cuda::l1", pred, target, width, height, channels, dL_dpred, weight, mask, stream);
}

double ssim_loss(const float* pred, const float* target, int width, int height, int channels, float* dL_dpred, double weight,
                 void* stream) {
    if (!pred || !target) throw Error(Status::invalid_argument, "cuda::ssim_loss: pred and target must be non-null");
    if (width < K || height < K || channels <= 0)
        throw Error(Status::invalid_argument, "cuda::ssim_loss: the image is smaller than the 11x11 SSIM window");
    const cudaStream_t s = as_stream(stream);
    const Taps taps = gaussian_taps();
    const int W = width, H = height, C = channels, Wv = W - K + 1, Hv = H - K + 1;
    const size_t nh = size_t(H) * Wv * C, nv = size_t(Hv) * Wv * C, n = size_t(H) * W * C;
    DeviceBuffer<double>& h = scratch().moments;
    DeviceBuffer<double>& coef = scratch().coef;
    DeviceBuffer<double>& total = scratch().sums;
    h.resize(5 * nh);
    total.resize(1);
    total.zero(s);
    if (dL_dpred) coef.resize(3 * nv);
    ssim_horizontal_kernel<<<blocks_for(nh), kThreads, 0, s>>>(pred, target, W, H, C, taps, h.data());
    LANGSVR_CUDA_CHECK_LAUNCH("ssim_horizontal_kernel", s);
    ssim_terms_kernel<<<blocks_for(nv), kThreads, 0, s>>>(h.data(), W, H, C, taps, dL_dpred ? coef.data() : nullptr, total.data());
    LANGSVR_CUDA_CHECK_LAUNCH("ssim_terms_kernel", s);
    if (dL_dpred) {
        // The moment buffer h is no longer needed: reuse its first three planes for the adjoint.
        ssim_vertical_adjoint_kernel<<<blocks_for(nh), kThreads, 0, s>>>(coef.data(), W, H, C, taps, h.data());
        LANGSVR_CUDA_CHECK_LAUNCH("ssim_vertical_adjoint_kernel", s);
        const double scale = -weight / double(nv);  // dL/dS at every position
        ssim_horizontal_adjoint_kernel<<<blocks_for(n), kThreads, 0, s>>>(h.data(), pred, target, W, H, C, taps, scale, dL_dpred);
        LANGSVR_CUDA_CHECK_LAUNCH("ssim_horizontal_adjoint_kernel", s);
    }
    double sum = 0;
    total.download(&sum, 1, s);
    LANGSVR_CUDA_CHECK(cudaStreamSynchronize(s));
    return 1.0 - sum / double(nv);
}

void adam_step(float* params, const float* grads, size_t rows, size_t stride, size_t col_begin, size_t col_end, float* m, float* v,
               int64_t step, const optim::AdamSettings& st, void* stream) {
    if (step < 1) throw Error(Status::invalid_argument, "cuda::adam_step: step must be >= 1");
    if (col_end > stride || col_begin >= col_end) throw Error(Status::invalid_argument, "cuda::adam_step: bad column range");
    const size_t cols = col_end - col_begin;
    if (rows == 0) return;
    // The same float constants as optim::adam_step.
    const double bc1 = 1.0 - std::pow(st.beta1, double(step));
    const double bc2 = 1.0 - std::pow(st.beta2, double(step));
    const cudaStream_t s = as_stream(stream);
    adam_kernel<<<blocks_for(rows * cols), kThreads, 0, s>>>(params, grads, m, v, rows, stride, col_begin, cols, float(st.beta1),
                                                             float(st.beta2), float(st.lr / bc1), float(1.0 / std::sqrt(bc2)), float(st.eps));
    LANGSVR_CUDA_CHECK_LAUNCH("adam_kernel", s);
}

namespace {

__global__ void area_downsample_kernel(const float* __restrict__ src, int W, int H, int C, float* __restrict__ dst, int w, int h) {
    const size_t i = size_t(blockIdx.x) * blockDim.x + threadIdx.x;
    if (i >= size_t(w) * size_t(h)) return;
    raster::area_average_pixel(src, W, H, C, w, h, int(i % size_t(w)), int(i / size_t(w)), dst + i * size_t(C));
}

__global__ void area_adjoint_kernel(const float* __restrict__ g_dst, int w, int h, int C, float* __restrict__ g_src, int W, int H) {
    const size_t i = size_t(blockIdx.x) * blockDim.x + threadIdx.x;
    if (i >= size_t(W) * size_t(H)) return;
    raster::area_adjoint_pixel(g_dst, w, h, C, W, H, int(i % size_t(W)), int(i / size_t(W)), g_src + i * size_t(C));
}

__global__ void nearest_upsample_kernel(const float* __restrict__ src, int w, int h, int C, float* __restrict__ dst, int W, int H) {
    const size_t i = size_t(blockIdx.x) * blockDim.x + threadIdx.x;
    if (i >= size_t(W) * size_t(H)) return;
    const int x = int(i % size_t(W)), y = int(i / size_t(W));
    const float* p = src + (size_t(raster::area_parent(y, H, h)) * size_t(w) + size_t(raster::area_parent(x, W, w))) * size_t(C);
    for (int c = 0; c < C; ++c) dst[i * size_t(C) + c] = p[c];
}

void check_sizes(const char* what, int W, int H, int w, int h, int C) {
    if (W <= 0 || H <= 0 || w <= 0 || h <= 0 || C <= 0 || w > W || h > H || W > 65535 || H > 65535)
        throw Error(Status::invalid_argument, std::string("cuda::") + what + ": bad sizes (the small image must fit in the large one)");
}

}  // namespace

void area_downsample(const float* src, int W, int H, int C, float* dst, int w, int h, void* stream) {
    check_sizes("area_downsample", W, H, w, h, C);
    const cudaStream_t s = as_stream(stream);
    area_downsample_kernel<<<blocks_for(size_t(w) * size_t(h)), kThreads, 0, s>>>(src, W, H, C, dst, w, h);
    LANGSVR_CUDA_CHECK_LAUNCH("area_downsample_kernel", s);
}

void area_downsample_adjoint(const float* g_dst, int w, int h, int C, float* g_src, int W, int H, void* stream) {
    check_sizes("area_downsample_adjoint", W, H, w, h, C);
    const cudaStream_t s = as_stream(stream);
    area_adjoint_kernel<<<blocks_for(size_t(W) * size_t(H)), kThreads, 0, s>>>(g_dst, w, h, C, g_src, W, H);
    LANGSVR_CUDA_CHECK_LAUNCH("area_adjoint_kernel", s);
}

void nearest_upsample(const float* src, int w, int h, int C, float* dst, int W, int H, void* stream) {
    check_sizes("nearest_upsample", W, H, w, h, C);
    const cudaStream_t s = as_stream(stream);
    nearest_upsample_kernel<<<blocks_for(size_t(W) * size_t(H)), kThreads, 0, s>>>(src, w, h, C, dst, W, H);
    LANGSVR_CUDA_CHECK_LAUNCH("nearest_upsample_kernel", s);
}

}  // namespace langsvr::cuda
