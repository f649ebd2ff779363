// SPDX-License-Identifier: Apache-2.0
// Helpers of the CUDA parity tests: skipping without a GPU, float copies of random scenes, and
// comparisons that report the largest errors (doctest MESSAGE) so a GPU run's log shows them.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "../render/random_scene.h"
#include "langsvr/render/rasterizer.h"
#include "langsvr/render/rasterizer_cuda.h"
#include "test_support.h"

namespace langsvr::test::cuda {

using namespace langsvr::raster;

inline constexpr uint32_t kAllChannels =
    channel_rgb | channel_depth | channel_median_depth | channel_normal | channel_feature | channel_confidence;

/// True when a CUDA device is usable. Otherwise logs "SKIPPED" with the reason (built without
/// CUDA, no driver, a driver too old for the runtime, no device, no kernel image for the device)
/// and the test case returns. With LANGSVR_TEST_REQUIRE_CUDA=1 in the environment (on a GPU
/// machine) the missing device fails the case instead, so a skip cannot pass unnoticed.
inline bool gpu_or_skip() {
    static std::string reason;
    static const bool ok = cuda_device_available(&reason);
    if (!ok) {
        const char* require = std::getenv("LANGSVR_TEST_REQUIRE_CUDA");
        if (require && *require && std::string(require) != "0")
            FAIL_CHECK("LANGSVR_TEST_REQUIRE_CUDA is set but no CUDA device is usable: " << reason);
        else
            MESSAGE("SKIPPED: no usable CUDA device: " << reason);
    }
    return ok;
}

/// A random scene's parameters in float (the GPU renders float only).
struct FloatParams {
    std::vector<float> density, sh, feature, confidence;
    int feature_dim = 0;
    SceneParams<float> view() const {
        return {density.data(), sh.data(), feature_dim > 0 ? feature.data() : nullptr, feature_dim, confidence.data()};
    }
};

inline FloatParams to_float(const RandomParams& p) {
    FloatParams f;
    f.density.assign(p.density.begin(), p.density.end());
    f.sh.assign(p.sh.begin(), p.sh.end());
    f.feature.assign(p.feature.begin(), p.feature.end());
    f.confidence.assign(p.confidence.begin(), p.confidence.end());
    f.feature_dim = p.feature_dim;
    return f;
}

/// How GPU and CPU values may differ. strict: every element within atol + rtol |cpu|. With
/// outliers allowed (default thresholds, where a transmittance or alpha within float rounding of
/// early_stop / min_alpha may end a pixel one voxel earlier on one side), up to max_outliers
/// elements may exceed that, but each must stay within outlier_abs.
struct ImageTolerance {
    double atol = 1e-5, rtol = 1e-5;
    size_t max_outliers = 0;
    double outlier_abs = 0;
};

/// Compares one output channel ([count] values, `per_pixel` per pixel, image width `width`).
/// Returns the largest error; reports the worst element with its pixel on failure.
inline double compare_channel(const std::string& label, const char* name, const std::vector<float>& cpu,
                              const std::vector<float>& gpu, int per_pixel, int width, const ImageTolerance& tol) {
    INFO(label << " channel " << std::string(name));
    REQUIRE_MESSAGE(cpu.size() == gpu.size(), label << ": " << std::string(name) << " has " << gpu.size() << " values on the GPU, "
                                                    << cpu.size() << " on the CPU");
    double max_err = 0;
    size_t worst = 0, outliers = 0, over_outlier_bound = 0;
    for (size_t i = 0; i < cpu.size(); ++i) {
        const double d = std::abs(double(gpu[i]) - double(cpu[i]));
        if (!(d <= max_err)) {  // also catches NaN
            max_err = std::isnan(d) ? INFINITY : d;
            worst = i;
        }
        if (!(d <= tol.atol + tol.rtol * std::abs(double(cpu[i])))) {
            ++outliers;
            if (!(d <= tol.outlier_abs)) ++over_outlier_bound;
        }
    }
    if (outliers > 0 || over_outlier_bound > 0) {
        const size_t pix = per_pixel > 0 ? worst / size_t(per_pixel) : worst;
        MESSAGE(label << ": " << std::string(name) << ": " << outliers << " of " << cpu.size() << " values differ by more than "
                      << tol.atol << " + " << tol.rtol << "|cpu| (allowed " << tol.max_outliers << ", each within "
                      << tol.outlier_abs << "); worst at element " << worst << " (pixel x=" << (width > 0 ? pix % size_t(width) : 0)
                      << " y=" << (width > 0 ? pix / size_t(width) : 0) << "): cpu " << cpu[worst] << " gpu " << gpu[worst]);
    }
    CHECK_MESSAGE(outliers <= tol.max_outliers, label << ": " << std::string(name) << ": too many differing values (" << outliers << ")");
    CHECK_MESSAGE(over_outlier_bound == 0, label << ": " << std::string(name) << ": " << over_outlier_bound
                                                 << " values differ by more than the outlier bound " << tol.outlier_abs);
    return max_err;
}

/// Binning: pixel rectangles, tile ranges, and per tile the sorted entries of each octant (the
/// order among entries of different octants with equal keys is free), and the voxel colours.
/// These are computed in double (rectangles) or without exp (colours), so they are expected to be
/// bit-identical; a voxel whose rectangle differs by one pixel (possible where the host compiler
/// contracts multiply-adds, e.g. on aarch64) is reported and left out of the entry comparison.
inline void compare_binning(const std::string& label, const RenderResult<float>& cpu, const RenderResult<float>& gpu,
                            size_t num_voxels) {
    INFO(label << " binning");
    REQUIRE(gpu.binned.pixel_rect.size() == num_voxels * 4);
    REQUIRE(cpu.binned.pixel_rect.size() == num_voxels * 4);
    std::vector<uint8_t> differs(num_voxels, 0);
    size_t rect_diff = 0;
    int max_delta = 0;
    for (size_t v = 0; v < num_voxels; ++v)
        for (int i = 0; i < 4; ++i) {
            const int a = cpu.binned.pixel_rect[v * 4 + i], b = gpu.binned.pixel_rect[v * 4 + i];
            if (a == b) continue;
            if (!differs[v]) {
                ++rect_diff;
                MESSAGE(label << ": voxel " << v << " pixel rect differs: cpu (" << cpu.binned.pixel_rect[v * 4] << ","
                              << cpu.binned.pixel_rect[v * 4 + 1] << ")-(" << cpu.binned.pixel_rect[v * 4 + 2] << ","
                              << cpu.binned.pixel_rect[v * 4 + 3] << ") gpu (" << gpu.binned.pixel_rect[v * 4] << ","
                              << gpu.binned.pixel_rect[v * 4 + 1] << ")-(" << gpu.binned.pixel_rect[v * 4 + 2] << ","
                              << gpu.binned.pixel_rect[v * 4 + 3] << ")");
            }
            differs[v] = 1;
            max_delta = std::max(max_delta, (a < 0 || b < 0) ? 1 << 20 : std::abs(a - b));
        }
    CHECK_MESSAGE(max_delta <= 1, label << ": a pixel rectangle differs by " << max_delta << " pixels (culling differs?)");
    CHECK_MESSAGE(rect_diff <= std::max<size_t>(2, num_voxels / 1000), label << ": " << rect_diff << " pixel rectangles differ");
    REQUIRE(cpu.binned.tile_offsets.size() == gpu.binned.tile_offsets.size());
    if (rect_diff == 0) {
        CHECK(cpu.binned.tile_offsets == gpu.binned.tile_offsets);
        CHECK(cpu.binned.entries.size() == gpu.binned.entries.size());
    }
    const size_t tiles = cpu.binned.tile_offsets.size() - 1;
    size_t tiles_differ = 0;
    for (size_t t = 0; t < tiles; ++t)
        for (uint32_t q = 0; q < 8; ++q) {
            auto seq = [&](const RenderResult<float>& r) {
                std::vector<uint32_t> s;
                for (uint32_t i = r.binned.tile_offsets[t]; i < r.binned.tile_offsets[t + 1]; ++i) {
                    const uint32_t e = r.binned.entries[i];
                    if ((e >> 29) == q && !differs[e & 0x1fffffffu]) s.push_back(e);
                }
                return s;
            };
            const std::vector<uint32_t> a = seq(cpu), b = seq(gpu);
            if (a != b) {
                if (tiles_differ++ == 0)
                    MESSAGE(label << ": tile " << t << " octant " << q << ": the sorted voxel lists differ (cpu " << a.size()
                                  << " entries, gpu " << b.size() << ")");
            }
        }
    CHECK_MESSAGE(tiles_differ == 0, label << ": " << tiles_differ << " (tile, octant) lists differ in order or content");
    if (!cpu.voxel_rgb.empty()) {
        REQUIRE(gpu.voxel_rgb.size() == cpu.voxel_rgb.size());
        double max_err = 0;
        size_t active_diff = 0;
        for (size_t i = 0; i < cpu.voxel_rgb.size(); ++i) {
            max_err = std::max(max_err, double(std::abs(cpu.voxel_rgb[i] - gpu.voxel_rgb[i])));
            if (cpu.voxel_rgb_active[i] != gpu.voxel_rgb_active[i] && std::abs(cpu.voxel_rgb[i]) > 1e-6f) ++active_diff;
        }
        CHECK_MESSAGE(max_err <= 1e-6, label << ": voxel colours differ by " << max_err);
        CHECK_MESSAGE(active_diff == 0, label << ": " << active_diff << " colour clamp flags differ");
    }
}

/// Gradient group check: max |gpu - cpu| <= rel * max |cpu| + abs_floor (atomics reorder the
/// float sums). Returns the error relative to max |cpu| for the log.
template <class T>
double compare_gradient(const std::string& label, const char* name, const std::vector<T>& cpu, const std::vector<T>& gpu,
                        double rel, double abs_floor) {
    INFO(label << " gradient " << std::string(name));
    REQUIRE(cpu.size() == gpu.size());
    double scale = 0, max_err = 0;
    size_t worst = 0;
    for (size_t i = 0; i < cpu.size(); ++i) {
        scale = std::max(scale, std::abs(double(cpu[i])));
        const double d = std::abs(double(gpu[i]) - double(cpu[i]));
        if (!(d <= max_err)) {
            max_err = std::isnan(d) ? INFINITY : d;
            worst = i;
        }
    }
    const double tol = rel * scale + abs_floor;
    CHECK_MESSAGE(max_err <= tol, label << ": d" << std::string(name) << ": max |gpu - cpu| = " << max_err << " at [" << worst
                                        << "] (cpu " << (cpu.empty() ? 0.0 : double(cpu[worst])) << ", gpu "
                                        << (gpu.empty() ? 0.0 : double(gpu[worst])) << "), allowed " << tol
                                        << " = " << rel << " * max|cpu| (" << scale << ") + " << abs_floor);
    return scale > 0 ? max_err / scale : max_err;
}

/// Random dL/d(output) in [-1, 1] for every channel and transmittance, and a target image.
struct RandomOutputGradients {
    std::vector<float> rgb, depth, normal, feature, confidence, transmittance, target;
    RandomOutputGradients(std::mt19937_64& rng, size_t npix, int k) {
        std::uniform_real_distribution<float> u(-1.f, 1.f), unit(0.f, 1.f);
        auto fill = [&](std::vector<float>& v, size_t n) {
            v.resize(n);
            for (auto& x : v) x = u(rng);
        };
        fill(rgb, npix * 3);
        fill(depth, npix);
        fill(normal, npix * 3);
        fill(feature, npix * size_t(k));
        fill(confidence, npix);
        fill(transmittance, npix);
        target.resize(npix * 3);
        for (auto& x : target) x = unit(rng);
    }
    OutputGradients<float> view() const {
        OutputGradients<float> g;
        g.rgb = rgb.data();
        g.depth = depth.data();
        g.normal = normal.data();
        g.feature = feature.empty() ? nullptr : feature.data();
        g.confidence = confidence.data();
        g.transmittance = transmittance.data();
        g.target_rgb = target.data();
        return g;
    }
};

/// Host gradient buffers of one scene, zeroed.
struct HostGradients {
    std::vector<float> density, sh, feature, confidence;
    std::vector<double> priority;
    HostGradients(const Grid& grid, int k)
        : density(grid.num_points(), 0.f), sh(grid.num_voxels() * 48, 0.f), feature(grid.num_voxels() * size_t(k), 0.f),
          confidence(grid.num_voxels(), 0.f), priority(grid.num_voxels(), 0.0) {}
    ParamGradients<float> view() {
        return {density.data(), sh.data(), feature.empty() ? nullptr : feature.data(), confidence.data(), priority.data()};
    }
};

inline std::string fmt_err(double e) {
    std::ostringstream s;
    s.precision(2);
    s << std::scientific << e;
    return s.str();
}

}  // namespace langsvr::test::cuda
