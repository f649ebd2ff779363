// SPDX-License-Identifier: Apache-2.0
// The training kernels on the GPU (train/training_kernels_cuda.h) against their CPU references
// on fresh random images and parameters: MSE and L1 (with and without a mask) and the Adam step
// give bit-equal per-value results and losses within 1e-12 relative (sums in another order);
// SSIM's loss agrees within 1e-12 relative and its gradient within 1e-9 of the largest value
// (double sums in another order). Without a GPU each case logs "SKIPPED" with the reason.
#include <doctest/doctest.h>

#include <random>

#include "cuda_test_util.h"
#include "langsvr/loss/image_losses.h"
#include "langsvr/optim/adam.h"
#include "langsvr/render/supersample.h"
#include "langsvr/train/training_kernels_cuda.h"

#if defined(LANGSVR_HAS_CUDA)
#include <cuda_runtime_api.h>
#endif

using namespace langsvr;
using namespace langsvr::test::cuda;

namespace {

#if defined(LANGSVR_HAS_CUDA)
/// A device copy of a host vector, freed at scope exit.
struct DeviceCopy {
    float* ptr = nullptr;
    size_t n = 0;
    explicit DeviceCopy(const std::vector<float>& host) : n(host.size()) {
        REQUIRE(cudaMalloc(reinterpret_cast<void**>(&ptr), std::max<size_t>(n, 1) * sizeof(float)) == cudaSuccess);
        REQUIRE(cudaMemcpy(ptr, host.data(), n * sizeof(float), cudaMemcpyHostToDevice) == cudaSuccess);
    }
    ~DeviceCopy() { cudaFree(ptr); }
    std::vector<float> host() const {
        std::vector<float> out(n);
        REQUIRE(cudaMemcpy(out.data(), ptr, n * sizeof(float), cudaMemcpyDeviceToHost) == cudaSuccess);
        return out;
    }
};

std::vector<float> uniform(std::mt19937_64& rng, size_t n, float lo, float hi) {
    std::uniform_real_distribution<float> u(lo, hi);
    std::vector<float> v(n);
    for (float& x : v) x = u(rng);
    return v;
}
#endif


}  // namespace

TEST_CASE("CUDA training kernels: MSE and L1 equal the CPU's, with and without a mask") {
    if (!gpu_or_skip()) return;
#if defined(LANGSVR_HAS_CUDA)
    std::mt19937_64 rng(501);
    for (const std::array<int, 3> shape : {std::array<int, 3>{37, 23, 3}, std::array<int, 3>{64, 64, 1}, std::array<int, 3>{5, 300, 4}}) {
        const int w = shape[0], h = shape[1], c = shape[2];  // not bindings: clang 14 cannot capture them in INFO
        for (bool masked : {false, true}) {
            const size_t n = size_t(w) * h * c;
            const std::vector<float> pred = uniform(rng, n, 0, 1), target = uniform(rng, n, 0, 1), seed_grad = uniform(rng, n, -1, 1);
            std::vector<float> mask = uniform(rng, size_t(w) * h, 0, 2);
            for (size_t i = 0; i < mask.size(); i += 7) mask[i] = 0;
            for (int kind = 0; kind < 2; ++kind) {
                INFO((kind ? "l1" : "mse") << " " << w << "x" << h << "x" << c << (masked ? " masked" : ""));
                std::vector<float> cpu_grad = seed_grad;
                const float* m = masked ? mask.data() : nullptr;
                const double cpu = kind ? loss::l1(pred.data(), target.data(), w, h, c, cpu_grad.data(), 0.7, m)
                                        : loss::mse(pred.data(), target.data(), w, h, c, cpu_grad.data(), 0.7, m);
                const DeviceCopy dp(pred), dt(target), dg(seed_grad), dm(mask);
                const double gpu = kind ? cuda::l1(dp.ptr, dt.ptr, w, h, c, dg.ptr, 0.7, masked ? dm.ptr : nullptr, nullptr)
                                        : cuda::mse(dp.ptr, dt.ptr, w, h, c, dg.ptr, 0.7, masked ? dm.ptr : nullptr, nullptr);
                CHECK(gpu == doctest::Approx(cpu).epsilon(1e-12));
                const std::vector<float> gpu_grad = dg.host();
                size_t differ = 0;
                for (size_t i = 0; i < n; ++i) differ += gpu_grad[i] != cpu_grad[i];
                CHECK(differ == 0);
            }
        }
    }
#endif
}

TEST_CASE("CUDA training kernels: SSIM loss and gradient equal the CPU's") {
    if (!gpu_or_skip()) return;
#if defined(LANGSVR_HAS_CUDA)
    std::mt19937_64 rng(502);
    for (const std::array<int, 3> shape : {std::array<int, 3>{11, 11, 1}, std::array<int, 3>{40, 27, 3}, std::array<int, 3>{128, 96, 3}}) {
        const int w = shape[0], h = shape[1], c = shape[2];
        INFO(w << "x" << h << "x" << c);
        const size_t n = size_t(w) * h * c;
        std::vector<float> target = uniform(rng, n, 0, 1), pred = target;
        std::normal_distribution<float> noise(0, 0.1f);
        for (float& p : pred) p += noise(rng);
        const std::vector<float> seed_grad = uniform(rng, n, -0.01f, 0.01f);
        std::vector<float> cpu_grad = seed_grad;
        const double cpu = loss::ssim_loss(pred.data(), target.data(), w, h, c, cpu_grad.data(), 0.3);
        const DeviceCopy dp(pred), dt(target), dg(seed_grad);
        const double gpu = cuda::ssim_loss(dp.ptr, dt.ptr, w, h, c, dg.ptr, 0.3, nullptr);
        CHECK(gpu == doctest::Approx(cpu).epsilon(1e-12));
        CHECK(cuda::ssim_loss(dp.ptr, dt.ptr, w, h, c, nullptr, 1.0, nullptr) == doctest::Approx(cpu).epsilon(1e-12));
        const std::vector<float> gpu_grad = dg.host();
        // The gradient is added to float seeds: allow the double sums' order plus a float
        // rounding step of the result.
        double worst = 0, largest = 0, excess = 0;
        for (size_t i = 0; i < n; ++i) largest = std::max(largest, double(std::abs(cpu_grad[i] - seed_grad[i])));
        for (size_t i = 0; i < n; ++i) {
            const double d = std::abs(double(gpu_grad[i]) - double(cpu_grad[i]));
            worst = std::max(worst, d);
            excess = std::max(excess, d - (1e-9 * largest + 2.4e-7 * std::abs(double(cpu_grad[i]))));
        }
        MESSAGE("SSIM " << w << "x" << h << "x" << c << ": loss " << gpu << ", gradient max |GPU - CPU| " << worst << " of " << largest);
        CHECK(largest > 0);
        CHECK(excess <= 0);
    }
    const DeviceCopy small(std::vector<float>(10 * 10, 0.5f));
    LANGSVR_CHECK_ERROR_CONTAINS(cuda::ssim_loss(small.ptr, small.ptr, 10, 10, 1, nullptr, 1.0, nullptr), "smaller than the 11x11");
#endif
}

TEST_CASE("CUDA training kernels: the Adam step is bit-equal to the CPU's over several steps, flat and on column blocks") {
    if (!gpu_or_skip()) return;
#if defined(LANGSVR_HAS_CUDA)
    std::mt19937_64 rng(503);
    const size_t rows = 20011, stride = 48;
    std::vector<float> params = uniform(rng, rows * stride, -2, 2);
    // A flat group (all values) and the SH layout's two column blocks, [0, 3) and [3, 48).
    struct Group {
        size_t stride, begin, end;
    };
    for (const Group g : {Group{1, 0, 1}, Group{stride, 0, 3}, Group{stride, 3, stride}}) {
        INFO("stride " << g.stride << " columns [" << g.begin << ", " << g.end << ")");
        const size_t r = g.stride == 1 ? rows * stride : rows, cols = g.end - g.begin;
        optim::AdamState state;
        optim::AdamSettings settings;
        settings.lr = 0.02;
        const DeviceCopy dp(params), dm(std::vector<float>(r * cols, 0.0f)), dv(std::vector<float>(r * cols, 0.0f));
        std::vector<float> host = params;
        for (int step = 1; step <= 4; ++step) {
            const std::vector<float> grads = uniform(rng, rows * stride, -1, 1);
            optim::adam_step(host.data(), grads.data(), r, g.stride, g.begin, g.end, state, settings);
            const DeviceCopy dg(grads);
            cuda::adam_step(dp.ptr, dg.ptr, r, g.stride, g.begin, g.end, dm.ptr, dv.ptr, step, settings, nullptr);
        }
        CHECK(cudaDeviceSynchronize() == cudaSuccess);
        CHECK(dp.host() == host);
        CHECK(dm.host() == state.m);
        CHECK(dv.host() == state.v);
        LANGSVR_CHECK_ERROR_CONTAINS(cuda::adam_step(dp.ptr, dp.ptr, r, g.stride, g.begin, g.end, dm.ptr, dv.ptr, 0, settings, nullptr),
                                     "step must be >= 1");
    }
#endif
}

TEST_CASE("CUDA training kernels: the supersampling box average, its adjoint and the target upsample equal the CPU's") {
    if (!gpu_or_skip()) return;
#if defined(LANGSVR_HAS_CUDA)
    std::mt19937_64 rng(std::random_device{}());
    for (const std::array<int, 5> s : {std::array<int, 5>{600, 450, 400, 300, 3}, std::array<int, 5>{37, 29, 25, 20, 1},
                                       std::array<int, 5>{18, 14, 18, 14, 3}, std::array<int, 5>{101, 7, 80, 5, 4}}) {
        const int W = s[0], H = s[1], w = s[2], h = s[3], C = s[4];
        INFO(W << "x" << H << " -> " << w << "x" << h << " x" << C);
        const std::vector<float> hi = uniform(rng, size_t(W) * H * C, -1, 2), g_lo = uniform(rng, size_t(w) * h * C, -1, 1);
        // The CPU reference: render/supersample.cpp's per-pixel functions.
        raster::RenderResult<float> r;
        r.width = W;
        r.height = H;
        r.feature_dim = C;
        r.feature = hi;
        const raster::RenderResult<float> lo = raster::downsample_channels(r, w, h);
        raster::OutputGradients<float> g;
        g.feature = g_lo.data();
        g.target_rgb = C == 3 ? g_lo.data() : nullptr;
        const raster::SupersampledGradients up = raster::upsample_gradients(g, w, h, C, W, H);

        const DeviceCopy d_hi(hi), d_glo(g_lo), d_lo(std::vector<float>(g_lo.size())), d_ghi(std::vector<float>(hi.size()));
        cuda::area_downsample(d_hi.ptr, W, H, C, d_lo.ptr, w, h, nullptr);
        CHECK(d_lo.host() == lo.feature);
        cuda::area_downsample_adjoint(d_glo.ptr, w, h, C, d_ghi.ptr, W, H, nullptr);
        CHECK(d_ghi.host() == up.feature);
        if (C == 3) {
            cuda::nearest_upsample(d_glo.ptr, w, h, C, d_ghi.ptr, W, H, nullptr);
            CHECK(d_ghi.host() == up.target_rgb);
        }
    }
    const DeviceCopy one(std::vector<float>(12));
    CHECK_THROWS_AS(cuda::area_downsample(one.ptr, 2, 2, 3, one.ptr, 3, 2, nullptr), Error);
#endif
}
