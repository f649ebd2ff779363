// SPDX-License-Identifier: Apache-2.0
// The CUDA rasterizer against the CPU reference in float, on fresh random mixed-level scenes:
// binning (pixel rectangles, sorted per-tile lists, voxel colours), every output channel, and
// every gradient group. Every case prints its largest errors (MESSAGE), so a GPU run's log shows
// them. Without CUDA, or without a usable GPU, each case logs "SKIPPED" with the reason.
//
// Tolerances (docs/cuda.md):
//   images, smooth settings (min_alpha = early stop = 0): |gpu - cpu| <= 1e-5 + 1e-5 |cpu| everywhere;
//   images, default thresholds: the same, except at most 0.5% of values (a pixel whose T or alpha lies
//     within float rounding of early_stop / min_alpha), each within 2e-4 (1 + max |value|);
//   binning: identical (rectangles, tile ranges, per-tile per-octant order); voxel colours within 1e-6;
//   gradients: max |g_gpu - g_cpu| <= 1e-4 max |g_cpu| + 1e-7 per group (smooth), 1e-3 with default thresholds;
//   max_weight: as the images.
#include <cmath>
#include <random>
#include <string>

#include "cuda_test_util.h"

using namespace langsvr;
using namespace langsvr::raster;
using namespace langsvr::test::cuda;

namespace {

struct SceneCase {
    uint64_t seed;
    int level;   ///< base level of random_grid (2..4: 64 .. ~10k voxels)
    int k;       ///< feature channels
    int width, height;
    int samples;  ///< K
    bool background;
    bool inside;  ///< camera inside the grid (near-plane clipping)
};

std::string describe(const SceneCase& c, size_t voxels) {
    return "seed " + std::to_string(c.seed) + " level " + std::to_string(c.level) + " (" + std::to_string(voxels) +
           " voxels) k=" + std::to_string(c.k) + " " + std::to_string(c.width) + "x" + std::to_string(c.height) +
           " K=" + std::to_string(c.samples) + (c.background ? " bg" : "") + (c.inside ? " inside" : " outside");
}

struct Scene {
    Grid grid;
    test::RandomParams params;
    FloatParams fparams;
    Camera camera;
};

Scene make_scene(const SceneCase& c) {
    std::mt19937_64 rng(c.seed * 7919 + 17);
    Scene s;
    s.grid = test::random_grid(rng, c.level);
    s.params = test::random_params(rng, s.grid, c.k);
    s.fparams = to_float(s.params);
    s.camera = test::random_camera(rng, c.width, c.height, c.inside ? 0.25 : 2.2);
    return s;
}

RenderSettings smooth_settings(const SceneCase& c) {
    RenderSettings s;
    s.density_scale = 2.0;  // moderate opacity over the unit cube
    s.min_alpha = 0;
    s.early_stop_transmittance = 0;
    s.samples_per_voxel = c.samples;
    s.use_background = c.background;
    s.background = {0.25f, 0.5f, 0.75f};
    s.track_max_weight = true;
    return s;
}

uint32_t channels_of(const SceneCase& c) { return c.k > 0 ? kAllChannels : (kAllChannels & ~uint32_t(channel_feature)); }

/// GPU forward vs CPU float forward; returns a one-line summary of the largest errors.
std::string check_forward(CudaRasterizer& gpu, const Scene& sc, const RenderSettings& s, uint32_t channels,
                          const std::string& label, const ImageTolerance& tol, bool check_binning = true) {
    RenderResult<float> cpu, dev;
    render_forward(sc.grid, sc.fparams.view(), sc.camera, s, channels, cpu);
    gpu.upload(sc.grid, sc.fparams.view());
    gpu.render_forward(sc.camera, s, channels);
    gpu.download(dev, /*with_binning=*/true);
    CHECK(dev.width == cpu.width);
    CHECK(dev.height == cpu.height);
    CHECK(dev.channels == cpu.channels);
    CHECK(dev.feature_dim == cpu.feature_dim);
    if (check_binning) compare_binning(label, cpu, dev, sc.grid.num_voxels());
    const int W = sc.camera.width;
    std::string line = label + ": max |gpu-cpu|";
    auto add = [&](const char* name, double e) { line += std::string(" ") + name + " " + fmt_err(e); };
    add("T", compare_channel(label, "transmittance", cpu.transmittance, dev.transmittance, 1, W, tol));
    if (channels & channel_rgb) add("rgb", compare_channel(label, "rgb", cpu.rgb, dev.rgb, 3, W, tol));
    if (channels & channel_depth) add("depth", compare_channel(label, "depth", cpu.depth, dev.depth, 1, W, tol));
    if (channels & channel_median_depth) {
        // The median voxel is the one where T crosses 0.5; where T lands within rounding of 0.5
        // the two backends may pick neighbouring voxels, so a few pixels may differ by a voxel.
        ImageTolerance mt = tol;
        mt.max_outliers = std::max<size_t>(2, cpu.median_depth.size() / 200);
        mt.outlier_abs = 1e30;
        add("median", compare_channel(label, "median_depth", cpu.median_depth, dev.median_depth, 1, W, mt));
    }
    if (channels & channel_normal) add("normal", compare_channel(label, "normal", cpu.normal, dev.normal, 3, W, tol));
    if (channels & channel_feature)
        add("feature", compare_channel(label, "feature", cpu.feature, dev.feature, cpu.feature_dim, W, tol));
    if (channels & channel_confidence)
        add("conf", compare_channel(label, "confidence", cpu.confidence, dev.confidence, 1, W, tol));
    if (s.track_max_weight) {
        ImageTolerance wt = tol;
        wt.rtol = 0;
        add("max_w", compare_channel(label, "max_weight", cpu.max_weight, dev.max_weight, 0, 0, wt));
    }
    size_t covered = 0;
    for (float t : cpu.transmittance) covered += t < 0.999f;
    line += "; entries " + std::to_string(gpu.stats().entries) + ", covered pixels " + std::to_string(covered) + "/" +
            std::to_string(cpu.transmittance.size());
    return line;
}

const SceneCase kForwardCases[] = {
    {1, 2, 0, 16, 16, 1, false, false},   {2, 2, 16, 37, 29, 2, true, false},  {3, 3, 32, 64, 48, 3, false, false},
    {4, 3, 16, 101, 77, 1, true, true},   {5, 2, 32, 33, 17, 2, true, true},   {6, 4, 0, 96, 80, 1, false, false},
    {7, 4, 32, 75, 61, 1, true, true},    {8, 3, 0, 1, 1, 1, true, false},     {9, 2, 16, 160, 120, 3, false, false},
    {10, 3, 0, 17, 250, 2, true, false},
};

}  // namespace

TEST_CASE("cuda: cuda_device_available answers without aborting, with a reason") {
    std::string reason;
    const bool ok = cuda_device_available(&reason);
    CHECK(!reason.empty());
    MESSAGE("cuda_device_available: " << std::string(ok ? "yes" : "no") << ": " << reason);
    MESSAGE("cuda_device_description: " << cuda_device_description(0));
    if (!ok) {
        // Without a device the context refuses to start with Error(unsupported), never aborts.
        bool threw = false;
        try {
            CudaRasterizer gpu;
        } catch (const Error& e) {
            threw = true;
            CHECK(e.status() == Status::unsupported);
            MESSAGE("CudaRasterizer(): " << std::string(e.what()));
        }
        CHECK(threw);
        return;
    }
    std::string other;
    CHECK_FALSE(cuda_device_available(&other, 1 << 20));  // a device that does not exist
    CHECK(!other.empty());
    CudaRasterizer gpu;
    CHECK(gpu.device() == 0);
    CHECK(gpu.stream() != nullptr);
}

TEST_CASE("cuda: forward equals the CPU float forward, smooth settings (every channel, sizes, k, K, inside/outside)") {
    if (!gpu_or_skip()) return;
    CudaRasterizer gpu;
    for (const SceneCase& c : kForwardCases) {
        const Scene sc = make_scene(c);
        const std::string label = describe(c, sc.grid.num_voxels());
        CAPTURE(label);
        MESSAGE(check_forward(gpu, sc, smooth_settings(c), channels_of(c), label, ImageTolerance{}));
    }
}

TEST_CASE("cuda: forward with the default thresholds (min_alpha, early stop, max_alpha clamp)") {
    if (!gpu_or_skip()) return;
    CudaRasterizer gpu;
    const SceneCase cases[] = {{21, 3, 16, 64, 64, 1, true, false},
                               {22, 4, 0, 90, 70, 2, false, false},
                               {23, 3, 32, 48, 40, 3, true, true}};
    for (const SceneCase& c : cases)
        for (double scale : {10.0, 100.0}) {
            const Scene sc = make_scene(c);
            RenderSettings s;  // defaults: min_alpha 1e-5, early stop 1e-4, max_alpha 0.99999
            s.density_scale = scale;
            s.samples_per_voxel = c.samples;
            s.use_background = c.background;
            s.background = {1.f, 0.5f, 0.f};
            s.track_max_weight = true;
            s.sh_degree = int(c.seed % 4);
            const std::string label = describe(c, sc.grid.num_voxels()) + " density_scale " + std::to_string(int(scale)) +
                                      " sh_degree " + std::to_string(s.sh_degree);
            CAPTURE(label);
            ImageTolerance tol;
            tol.max_outliers = std::max<size_t>(3, size_t(c.width) * c.height / 200);
            tol.outlier_abs = 2e-4 * (1.0 + 3.0);  // |values| <= ~3 (depth), features and confidence in [-1, 1]
            MESSAGE(check_forward(gpu, sc, s, channels_of(c), label, tol));
        }
}

TEST_CASE("cuda: channel subsets, transmittance only, and parameters updated in place") {
    if (!gpu_or_skip()) return;
    CudaRasterizer gpu;
    const SceneCase c{31, 3, 16, 45, 38, 2, true, false};
    Scene sc = make_scene(c);
    const RenderSettings s = smooth_settings(c);
    for (uint32_t ch : {0u, uint32_t(channel_rgb), uint32_t(channel_depth), uint32_t(channel_normal),
                        uint32_t(channel_feature), uint32_t(channel_confidence | channel_rgb)}) {
        const std::string label = describe(c, sc.grid.num_voxels()) + " channels " + std::to_string(ch);
        CAPTURE(label);
        MESSAGE(check_forward(gpu, sc, s, ch, label, ImageTolerance{}));
    }
    // New parameters through update_params (no re-upload of the grid): equals the CPU with them.
    std::mt19937_64 rng(99);
    test::RandomParams p2 = test::random_params(rng, sc.grid, c.k, -2.0, 3.0);
    const FloatParams f2 = to_float(p2);
    gpu.upload(sc.grid, sc.fparams.view());
    gpu.update_params(f2.view());
    gpu.render_forward(sc.camera, s, kAllChannels);
    RenderResult<float> cpu, dev;
    render_forward(sc.grid, f2.view(), sc.camera, s, kAllChannels, cpu);
    gpu.download(dev);
    compare_channel("update_params", "rgb", cpu.rgb, dev.rgb, 3, c.width, ImageTolerance{});
    compare_channel("update_params", "feature", cpu.feature, dev.feature, c.k, c.width, ImageTolerance{});
    compare_channel("update_params", "transmittance", cpu.transmittance, dev.transmittance, 1, c.width, ImageTolerance{});
}

namespace {

/// GPU backward vs CPU float backward for every gradient group.
std::string check_backward(CudaRasterizer& gpu, const Scene& sc, const RenderSettings& s, uint32_t channels,
                           const OutputGradients<float>& dl, const std::string& label, double rel) {
    const int k = sc.fparams.feature_dim;
    RenderResult<float> fwd;
    render_forward(sc.grid, sc.fparams.view(), sc.camera, s, channels, fwd);
    HostGradients cpu(sc.grid, k), dev(sc.grid, k);
    ParamGradients<float> cg = cpu.view();
    render_backward(sc.grid, sc.fparams.view(), sc.camera, s, fwd, dl, cg);

    gpu.upload(sc.grid, sc.fparams.view());
    gpu.render_forward(sc.camera, s, channels);
    gpu.zero_gradients();
    gpu.render_backward(s, dl);
    gpu.download_gradients(dev.view());

    std::string line = label + ": max |gpu-cpu| / max|cpu|";
    auto add = [&](const char* name, double e) { line += std::string(" ") + name + " " + fmt_err(e); };
    const double abs_floor = 1e-7;
    add("density", compare_gradient(label, "density", cpu.density, dev.density, rel, abs_floor));
    add("sh", compare_gradient(label, "sh", cpu.sh, dev.sh, rel, abs_floor));
    if (k > 0) add("feature", compare_gradient(label, "feature", cpu.feature, dev.feature, rel, abs_floor));
    add("conf", compare_gradient(label, "confidence", cpu.confidence, dev.confidence, rel, abs_floor));
    add("priority", compare_gradient(label, "priority", cpu.priority, dev.priority, rel, 1e-12));
    double dmax = 0;
    for (float g : cpu.density) dmax = std::max(dmax, double(std::abs(g)));
    line += "; max|d density| " + fmt_err(dmax) + ", hits " + std::to_string(gpu.stats().hits);
    return line;
}

}  // namespace

TEST_CASE("cuda: backward equals the CPU float backward for every gradient group (smooth settings)") {
    if (!gpu_or_skip()) return;
    CudaRasterizer gpu;
    for (const SceneCase& c : kForwardCases) {
        const Scene sc = make_scene(c);
        std::mt19937_64 rng(c.seed + 1000);
        const RandomOutputGradients dl(rng, size_t(c.width) * c.height, c.k);
        for (bool language_geometry : {true, false}) {
            if (!language_geometry && c.k == 0) continue;
            RenderSettings s = smooth_settings(c);
            s.language_moves_geometry = language_geometry;
            const std::string label = describe(c, sc.grid.num_voxels()) + (language_geometry ? "" : " language_moves_geometry=0");
            CAPTURE(label);
            MESSAGE(check_backward(gpu, sc, s, channels_of(c), dl.view(), label, 1e-4));
        }
    }
}

TEST_CASE("cuda: the colour clamp's gradient, straight through and exact, equals the CPU's") {
    if (!gpu_or_skip()) return;
    CudaRasterizer gpu;
    const SceneCase c{11, 3, 0, 64, 48, 1, true, false};
    Scene sc = make_scene(c);
    // DC terms giving colours of -0.5..1.5 (plus the small higher-degree terms of the random SH):
    // the clamp at 0 is active for about a quarter of the channels.
    std::mt19937_64 rng(c.seed + 2000);
    std::uniform_real_distribution<double> dc(-1.0, 1.0);
    for (size_t v = 0; v < sc.grid.num_voxels(); ++v)
        for (int ch = 0; ch < 3; ++ch) sc.params.sh[v * 48 + size_t(ch)] = dc(rng) / 0.28209479177387814;
    sc.fparams = to_float(sc.params);
    const RandomOutputGradients dl(rng, size_t(c.width) * c.height, c.k);
    RenderResult<float> fwd;
    render_forward(sc.grid, sc.fparams.view(), sc.camera, smooth_settings(c), channel_rgb, fwd);
    size_t clamped = 0;
    for (size_t v = 0; v < sc.grid.num_voxels(); ++v)
        for (int ch = 0; ch < 3; ++ch) clamped += fwd.binned.pixel_rect[v * 4] >= 0 && fwd.voxel_rgb_active[v * 3 + size_t(ch)] == 0;
    REQUIRE(clamped > 0);
    for (bool straight : {true, false}) {
        RenderSettings s = smooth_settings(c);
        s.color_clamp_straight_through = straight;
        const std::string label = describe(c, sc.grid.num_voxels()) + (straight ? " clamp straight through" : " clamp exact") +
                                  ", " + std::to_string(clamped) + " clamped visible channels";
        CAPTURE(label);
        MESSAGE(check_backward(gpu, sc, s, channels_of(c), dl.view(), label, 1e-4));
    }
}

TEST_CASE("cuda: backward of single outputs (rgb, depth, normal, feature, confidence, transmittance alone)") {
    if (!gpu_or_skip()) return;
    CudaRasterizer gpu;
    const SceneCase c{41, 3, 16, 53, 41, 2, true, false};
    const Scene sc = make_scene(c);
    std::mt19937_64 rng(41);
    const RandomOutputGradients all(rng, size_t(c.width) * c.height, c.k);
    const OutputGradients<float> full = all.view();
    struct Single {
        const char* name;
        uint32_t channels;
        OutputGradients<float> dl;
    };
    OutputGradients<float> only_rgb, only_depth, only_normal, only_feature, only_conf, only_trans;
    only_rgb.rgb = full.rgb;
    only_depth.depth = full.depth;
    only_normal.normal = full.normal;
    only_feature.feature = full.feature;
    only_conf.confidence = full.confidence;
    only_trans.transmittance = full.transmittance;
    const Single singles[] = {{"rgb", channel_rgb, only_rgb},
                              {"depth", channel_depth, only_depth},
                              {"normal", channel_normal, only_normal},
                              {"feature", channel_feature, only_feature},
                              {"confidence", channel_confidence, only_conf},
                              {"transmittance", 0u, only_trans},
                              {"all channels, rgb gradient only", kAllChannels, only_rgb}};
    for (const Single& one : singles) {
        const std::string label = describe(c, sc.grid.num_voxels()) + " dL/d" + one.name;
        CAPTURE(label);
        MESSAGE(check_backward(gpu, sc, smooth_settings(c), one.channels, one.dl, label, 1e-4));
    }
}

TEST_CASE("cuda: backward with the distortion and colour-concentration regularizers") {
    if (!gpu_or_skip()) return;
    CudaRasterizer gpu;
    const SceneCase c{51, 3, 16, 48, 36, 1, true, false};
    const Scene sc = make_scene(c);
    std::mt19937_64 rng(51);
    const RandomOutputGradients all(rng, size_t(c.width) * c.height, c.k);
    RenderSettings s = smooth_settings(c);
    const double pixels = double(c.width) * c.height;
    {  // distortion alone: no output gradient at all
        RenderSettings d = s;
        d.lambda_distortion = 0.5 * pixels;
        d.distortion_unit = 0.7;
        const std::string label = describe(c, sc.grid.num_voxels()) + " distortion only";
        CAPTURE(label);
        MESSAGE(check_backward(gpu, sc, d, kAllChannels, OutputGradients<float>{}, label, 1e-4));
    }
    {  // colour concentration alone: dL/drgb = 0 with a target
        std::vector<float> zero(all.rgb.size(), 0.f);
        OutputGradients<float> g;
        g.rgb = zero.data();
        g.target_rgb = all.target.data();
        RenderSettings cc = s;
        cc.lambda_color_concentration = 0.3 * pixels;
        const std::string label = describe(c, sc.grid.num_voxels()) + " colour concentration only";
        CAPTURE(label);
        MESSAGE(check_backward(gpu, sc, cc, kAllChannels, g, label, 1e-4));
    }
    {  // both with every output gradient (the trainer's combination)
        RenderSettings both = s;
        both.lambda_distortion = 0.1 * pixels;
        both.distortion_unit = 1.3;
        both.lambda_color_concentration = 0.01 * pixels;
        for (int samples : {1, 3}) {
            both.samples_per_voxel = samples;
            const std::string label = describe(c, sc.grid.num_voxels()) + " all outputs + distortion + concentration K=" +
                                      std::to_string(samples);
            CAPTURE(label);
            MESSAGE(check_backward(gpu, sc, both, kAllChannels, all.view(), label, 1e-4));
        }
    }
}

/// The default thresholds (min_alpha, early stop, max_alpha clamp) at `density_scale`, with the
/// case's sample count and background.
RenderSettings threshold_settings(const SceneCase& c, double density_scale) {
    RenderSettings s;
    s.density_scale = density_scale;
    s.samples_per_voxel = c.samples;
    s.use_background = c.background;
    s.background = {0.2f, 0.9f, 0.4f};
    return s;
}

TEST_CASE("cuda: backward with the default thresholds") {
    if (!gpu_or_skip()) return;
    CudaRasterizer gpu;
    const SceneCase cases[] = {{61, 3, 16, 64, 48, 1, true, false}, {62, 4, 32, 70, 50, 2, false, true}};
    for (const SceneCase& c : cases)
        for (double scale : {10.0, 100.0}) {
            const Scene sc = make_scene(c);
            std::mt19937_64 rng(c.seed);
            const RandomOutputGradients dl(rng, size_t(c.width) * c.height, c.k);
            const RenderSettings s = threshold_settings(c, scale);
            const std::string label = describe(c, sc.grid.num_voxels()) + " default thresholds, density_scale " +
                                      std::to_string(int(scale));
            CAPTURE(label);
            // A pixel ending one voxel earlier (T within rounding of 1e-4) moves gradients by ~1e-4 relative.
            MESSAGE(check_backward(gpu, sc, s, channels_of(c), dl.view(), label, 1e-3));
        }
}

TEST_CASE("cuda: backward through deep transmittance (early stop off, pixels stop at kMinTransmittance)") {
    // The backward pass divides T_{i+1} by (1 - alpha_i) to recover each hit's T; here pixels
    // fall through 1e-20 (checked) and stop at kMinTransmittance, the rule that keeps those
    // divisions normal. The CPU stops there too. The second case adds distortion, whose sums in
    // front of a hit the backward pass also derives (by subtraction).
    if (!gpu_or_skip()) return;
    CudaRasterizer gpu;
    // Small: with early stop off every pixel walks its whole list (slow in the CPU emulation).
    const SceneCase cases[] = {{81, 3, 8, 40, 32, 1, true, false}, {82, 3, 0, 33, 17, 2, false, true}};
    for (const SceneCase& c : cases)
        for (double scale : {300.0, 3000.0}) {
            const Scene sc = make_scene(c);
            std::mt19937_64 rng(c.seed);
            const RandomOutputGradients dl(rng, size_t(c.width) * c.height, c.k);
            RenderSettings s = threshold_settings(c, scale);
            s.early_stop_transmittance = 0;
            if (&c == &cases[1]) s.lambda_distortion = 0.2 * c.width * c.height;
            const std::string label = describe(c, sc.grid.num_voxels()) + " early stop off, density_scale " +
                                      std::to_string(int(scale));
            CAPTURE(label);
            if (scale > 1000) {  // the case this test is for must occur
                RenderResult<float> cpu;
                render_forward(sc.grid, sc.fparams.view(), sc.camera, s, channel_rgb, cpu);
                size_t deep = 0;
                for (float t : cpu.transmittance) deep += t < 1e-20f;
                CHECK(deep > 0);
            }
            MESSAGE(check_backward(gpu, sc, s, channels_of(c), dl.view(), label, 1e-3));
        }
}

TEST_CASE("cuda: gradients accumulate across backward calls until zero_gradients; groups can be left out") {
    if (!gpu_or_skip()) return;
    CudaRasterizer gpu;
    const SceneCase c{71, 3, 16, 40, 30, 1, true, false};
    const Scene sc = make_scene(c);
    std::mt19937_64 rng(71);
    const RandomOutputGradients dl(rng, size_t(c.width) * c.height, c.k);
    const RenderSettings s = smooth_settings(c);
    gpu.upload(sc.grid, sc.fparams.view());
    gpu.render_forward(sc.camera, s, kAllChannels);
    HostGradients once(sc.grid, c.k), twice(sc.grid, c.k), none(sc.grid, c.k), partial(sc.grid, c.k);
    gpu.render_backward(s, dl.view());
    gpu.download_gradients(once.view());
    gpu.render_backward(s, dl.view());
    gpu.download_gradients(twice.view());
    for (size_t i = 0; i < once.density.size(); ++i) once.density[i] *= 2.f;
    for (size_t i = 0; i < once.sh.size(); ++i) once.sh[i] *= 2.f;
    compare_gradient("accumulate", "density", once.density, twice.density, 1e-5, 1e-9);
    compare_gradient("accumulate", "sh", once.sh, twice.sh, 1e-5, 1e-9);
    gpu.zero_gradients();
    gpu.download_gradients(none.view());
    for (float g : none.density) REQUIRE(g == 0.f);
    // Only density and priority: the others stay zero, density is unchanged.
    gpu.render_backward(s, dl.view(), grad_density | grad_priority);
    gpu.download_gradients(partial.view());
    for (size_t i = 0; i < once.density.size(); ++i) once.density[i] *= 0.5f;
    compare_gradient("groups", "density", once.density, partial.density, 1e-5, 1e-9);
    for (float g : partial.sh) REQUIRE(g == 0.f);
    for (float g : partial.feature) REQUIRE(g == 0.f);
    for (float g : partial.confidence) REQUIRE(g == 0.f);
    double prio = 0;
    for (double p : partial.priority) prio += p;
    CHECK(prio > 0);
}

TEST_CASE("cuda: empty scene and a camera looking away render the background, with zero gradients") {
    if (!gpu_or_skip()) return;
    CudaRasterizer gpu;
    RenderSettings s;
    s.use_background = true;
    s.background = {0.1f, 0.2f, 0.3f};
    s.track_max_weight = true;
    const int W = 35, H = 21;
    std::mt19937_64 rng(81);
    const RandomOutputGradients dl(rng, size_t(W) * H, 8);
    {  // no voxels at all
        Grid empty;
        std::vector<float> nothing;
        SceneParams<float> p{nothing.data(), nothing.data(), nullptr, 0, nothing.data()};
        gpu.upload(empty, p);
        const Camera cam = Camera::look_at({2, 0, 0}, {0, 0, 0}, {0, 0, 1}, W, H, 0.9);
        const uint32_t ch = kAllChannels & ~uint32_t(channel_feature);
        gpu.render_forward(cam, s, ch);
        RenderResult<float> dev, cpu;
        gpu.download(dev, true);
        render_forward(empty, p, cam, s, ch, cpu);
        CHECK(gpu.stats().entries == 0);
        CHECK(dev.rgb == cpu.rgb);
        CHECK(dev.transmittance == cpu.transmittance);
        CHECK(dev.depth == cpu.depth);
        CHECK(dev.normal == cpu.normal);
        CHECK(dev.confidence == cpu.confidence);
        CHECK(dev.max_weight.empty());
        for (float t : dev.transmittance) REQUIRE(t == 1.f);
        gpu.render_backward(s, dl.view());
        CHECK(gpu.stats().hits == 0);
        ParamGradients<float> none{};
        gpu.download_gradients(none);
    }
    {  // a real scene behind the camera
        const SceneCase c{82, 3, 8, W, H, 1, true, false};
        const Scene sc = make_scene(c);
        const Camera away = Camera::look_at({0, 0, 1.5}, {0, 0, 5}, {0, 1, 0}, W, H, 0.9);
        gpu.upload(sc.grid, sc.fparams.view());
        gpu.render_forward(away, s, kAllChannels);
        RenderResult<float> dev, cpu;
        gpu.download(dev, true);
        render_forward(sc.grid, sc.fparams.view(), away, s, kAllChannels, cpu);
        CHECK(gpu.stats().entries == 0);
        CHECK(cpu.binned.entries.empty());
        CHECK(dev.rgb == cpu.rgb);
        CHECK(dev.feature == cpu.feature);
        CHECK(dev.binned.pixel_rect == cpu.binned.pixel_rect);
        gpu.zero_gradients();
        gpu.render_backward(s, dl.view());
        HostGradients g(sc.grid, c.k);
        gpu.download_gradients(g.view());
        for (float v : g.density) REQUIRE(v == 0.f);
        for (float v : g.sh) REQUIRE(v == 0.f);
        for (double v : g.priority) REQUIRE(v == 0.0);
    }
}

TEST_CASE("cuda: invalid calls throw langsvr::Error") {
    if (!gpu_or_skip()) return;
    CudaRasterizer gpu;
    const SceneCase c{91, 2, 0, 20, 20, 1, false, false};
    const Scene sc = make_scene(c);
    RenderSettings s = smooth_settings(c);
    LANGSVR_CHECK_ERROR_CONTAINS(gpu.render_forward(sc.camera, s, channel_rgb), "no scene");
    gpu.upload(sc.grid, sc.fparams.view());
    LANGSVR_CHECK_ERROR_CONTAINS(gpu.render_backward(s, OutputGradients<float>{}), "no forward pass");
    RenderSettings bad = s;
    bad.sh_degree = 4;
    LANGSVR_CHECK_ERROR_CONTAINS(gpu.render_forward(sc.camera, bad, channel_rgb), "sh_degree");
    bad = s;
    bad.samples_per_voxel = 0;
    LANGSVR_CHECK_ERROR_CONTAINS(gpu.render_forward(sc.camera, bad, channel_rgb), "samples_per_voxel");
    LANGSVR_CHECK_ERROR_CONTAINS(gpu.render_forward(sc.camera, s, channel_feature), "no features");
    Camera broken = sc.camera;
    broken.fx = -1;
    LANGSVR_CHECK_ERROR_CONTAINS(gpu.render_forward(broken, s, channel_rgb), "focal length");
    gpu.render_forward(sc.camera, s, channel_rgb);
    RenderSettings other = s;
    other.density_scale = 3;
    LANGSVR_CHECK_ERROR_CONTAINS(gpu.render_backward(other, OutputGradients<float>{}), "density_scale");
    other = s;
    other.lambda_distortion = 1;  // the forward pass summed no distortion totals
    LANGSVR_CHECK_ERROR_CONTAINS(gpu.render_backward(other, OutputGradients<float>{}), "lambda_distortion");
    {
        // Densities changed between the passes: the backward pass finds other hits, or other
        // transmittances, than the forward pass did, and says so.
        FloatParams denser = sc.fparams;
        for (float& d : denser.density) d = d * 3.f + 1.f;
        gpu.update_params(denser.view());
        std::vector<float> ones(size_t(sc.camera.width) * sc.camera.height * 3, 1.f);
        OutputGradients<float> dl;
        dl.rgb = ones.data();
        LANGSVR_CHECK_ERROR_CONTAINS(gpu.render_backward(s, dl), "other hits");
        gpu.update_params(sc.fparams.view());
        gpu.render_forward(sc.camera, s, channel_rgb);
        gpu.render_backward(s, dl);  // the same parameters again: no error
    }
    FloatParams wrong = sc.fparams;
    wrong.feature.assign(sc.grid.num_voxels() * 4, 0.f);
    wrong.feature_dim = 4;
    LANGSVR_CHECK_ERROR_CONTAINS(gpu.update_params(wrong.view()), "feature_dim");
    Camera huge = sc.camera.resized(5000, 5000);
    LANGSVR_CHECK_ERROR_CONTAINS(gpu.render_forward(huge, s, channel_rgb), "tiles");
}
