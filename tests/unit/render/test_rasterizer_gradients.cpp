// SPDX-License-Identifier: Apache-2.0
// Finite-difference checks of the CPU rasterizer's backward pass, in double precision, for every
// parameter group (corner densities, SH, feature, confidence) through every output channel.
#include <algorithm>
#include <cmath>
#include <functional>
#include <random>

#include "langsvr/render/rasterizer.h"
#include "random_scene.h"
#include "test_support.h"

using namespace langsvr;
using namespace langsvr::raster;

namespace {

constexpr uint32_t kAllChannels = channel_rgb | channel_depth | channel_normal | channel_feature | channel_confidence;

/// Random output weights: loss = sum over outputs of weight * value.
struct LinearLoss {
    std::vector<double> rgb, depth, normal, feature, confidence, transmittance;
    LinearLoss(std::mt19937_64& rng, size_t npix, int k) {
        std::uniform_real_distribution<double> u(-1, 1);
        auto fill = [&](std::vector<double>& v, size_t n) {
            v.resize(n);
            for (auto& x : v) x = u(rng);
        };
        fill(rgb, npix * 3);
        fill(depth, npix);
        fill(normal, npix * 3);
        fill(feature, npix * size_t(k));
        fill(confidence, npix);
        fill(transmittance, npix);
    }
    double value(const RenderResult<double>& r) const {
        double s = 0;
        auto acc = [&](const std::vector<double>& w, const std::vector<double>& x) {
            for (size_t i = 0; i < x.size(); ++i) s += w[i] * x[i];
        };
        acc(rgb, r.rgb);
        acc(depth, r.depth);
        acc(normal, r.normal);
        acc(feature, r.feature);
        acc(confidence, r.confidence);
        acc(transmittance, r.transmittance);
        return s;
    }
    OutputGradients<double> gradients() const {
        return {rgb.data(), depth.data(), normal.data(), feature.data(), confidence.data(), transmittance.data()};
    }
};

RenderSettings test_settings() {
    RenderSettings s;
    s.density_scale = 1.5;  // moderate opacity for a unit cube
    s.min_alpha = 0;        // no skip threshold: the loss is smooth in every parameter
    s.early_stop_transmittance = 0;
    s.use_background = true;
    s.background = {0.3f, 0.6f, 0.9f};
    s.color_clamp_straight_through = false;  // the exact gradient: what finite differences see
    return s;
}

/// Compares analytic and central-difference gradients for `count` random entries of `param`.
void check_group(const char* name, std::vector<double>& param, const std::vector<double>& analytic, std::mt19937_64& rng,
                 const std::function<double()>& loss, int count) {
    REQUIRE(param.size() == analytic.size());
    if (param.empty()) return;
    double max_abs = 0;
    for (double g : analytic) max_abs = std::max(max_abs, std::abs(g));
    REQUIRE_MESSAGE(max_abs > 0, name << ": gradient is identically zero");
    std::uniform_int_distribution<size_t> pick(0, param.size() - 1);
    int checked = 0, nonzero = 0;
    for (int n = 0; n < count * 4 && checked < count; ++n) {
        const size_t i = pick(rng);
        // Prefer entries that matter; still check some zero ones (they must stay zero).
        if (analytic[i] == 0 && n % 4 != 0) continue;
        const double h = 1e-5, saved = param[i];
        param[i] = saved + h;
        const double lp = loss();
        param[i] = saved - h;
        const double lm = loss();
        param[i] = saved;
        const double fd = (lp - lm) / (2 * h);
        const double scale = std::max({std::abs(fd), std::abs(analytic[i]), 1e-6 * max_abs});
        INFO(name << "[" << i << "] analytic " << analytic[i] << " fd " << fd);
        CHECK(std::abs(fd - analytic[i]) / scale <= 1e-3);
        ++checked;
        nonzero += analytic[i] != 0;
    }
    CHECK(checked == count);
    CHECK(nonzero > 0);
}

}  // namespace

TEST_CASE("rasterizer backward matches finite differences for every parameter group and channel") {
    for (uint64_t seed : {11ull, 12ull, 13ull}) {
        CAPTURE(seed);
        std::mt19937_64 rng(seed);
        const Grid grid = test::random_grid(rng, 2);
        const int k = 4;
        test::RandomParams p = test::random_params(rng, grid, k);
        const Camera cam = test::random_camera(rng, 22, 18);
        RenderSettings s = test_settings();
        s.samples_per_voxel = int(seed % 3) + 1;
        const LinearLoss loss(rng, size_t(cam.width) * cam.height, k);

        RenderResult<double> fwd;
        render_forward(grid, p.view(), cam, s, kAllChannels, fwd);
        std::vector<double> g_density(p.density.size(), 0), g_sh(p.sh.size(), 0), g_feat(p.feature.size(), 0),
            g_conf(p.confidence.size(), 0);
        ParamGradients<double> grads{g_density.data(), g_sh.data(), g_feat.data(), g_conf.data(), nullptr};
        render_backward(grid, p.view(), cam, s, fwd, loss.gradients(), grads);

        auto evaluate = [&] {
            RenderResult<double> r;
            render_forward(grid, p.view(), cam, s, kAllChannels, r);
            return loss.value(r);
        };
        check_group("density", p.density, g_density, rng, evaluate, 40);
        check_group("sh", p.sh, g_sh, rng, evaluate, 30);
        check_group("feature", p.feature, g_feat, rng, evaluate, 20);
        check_group("confidence", p.confidence, g_conf, rng, evaluate, 20);
    }
}

TEST_CASE("rasterizer gradients of a single channel: depth alone, normal alone, transmittance alone") {
    std::mt19937_64 rng(99);
    const Grid grid = test::random_grid(rng, 2);
    test::RandomParams p = test::random_params(rng, grid, 0);
    const Camera cam = test::random_camera(rng, 20, 20);
    const RenderSettings s = test_settings();
    for (uint32_t channel : {uint32_t(channel_depth), uint32_t(channel_normal), 0u}) {
        CAPTURE(channel);
        LinearLoss loss(rng, 400, 0);
        if (channel != 0) std::fill(loss.transmittance.begin(), loss.transmittance.end(), 0.0);
        RenderResult<double> fwd;
        render_forward(grid, p.view(), cam, s, channel, fwd);
        std::vector<double> g_density(p.density.size(), 0);
        ParamGradients<double> grads{g_density.data(), nullptr, nullptr, nullptr, nullptr};
        render_backward(grid, p.view(), cam, s, fwd, loss.gradients(), grads);
        auto evaluate = [&] {
            RenderResult<double> r;
            render_forward(grid, p.view(), cam, s, channel, r);
            return loss.value(r);
        };
        check_group("density", p.density, g_density, rng, evaluate, 30);
    }
}

TEST_CASE("float and double rasterization agree, and backward is deterministic") {
    std::mt19937_64 rng(5);
    const Grid grid = test::random_grid(rng, 3);
    test::RandomParams p = test::random_params(rng, grid, 3);
    const Camera cam = test::random_camera(rng, 40, 32);
    RenderSettings s;
    s.density_scale = 3;
    RenderResult<double> rd;
    render_forward(grid, p.view(), cam, s, kAllChannels, rd);
    std::vector<float> fd(p.density.begin(), p.density.end()), fs(p.sh.begin(), p.sh.end()),
        ff(p.feature.begin(), p.feature.end()), fc(p.confidence.begin(), p.confidence.end());
    SceneParams<float> pf{fd.data(), fs.data(), ff.data(), 3, fc.data()};
    RenderResult<float> rf;
    render_forward(grid, pf, cam, s, kAllChannels, rf);
    double max_err = 0;
    for (size_t i = 0; i < rd.rgb.size(); ++i) max_err = std::max(max_err, std::abs(rd.rgb[i] - rf.rgb[i]));
    for (size_t i = 0; i < rd.depth.size(); ++i) max_err = std::max(max_err, std::abs(rd.depth[i] - rf.depth[i]) / 3.0);
    CHECK(max_err < 1e-4);

    std::vector<float> dl(rf.rgb.size(), 1.0f);
    OutputGradients<float> og;
    og.rgb = dl.data();
    std::vector<float> g1(fd.size(), 0), g2(fd.size(), 0);
    ParamGradients<float> a{g1.data(), nullptr, nullptr, nullptr, nullptr}, b{g2.data(), nullptr, nullptr, nullptr, nullptr};
    render_backward(grid, pf, cam, s, rf, og, a);
    render_backward(grid, pf, cam, s, rf, og, b);
    CHECK(g1 == g2);
}

TEST_CASE("backward from hits kept by the forward pass equals backward that re-walks the tiles") {
    std::mt19937_64 rng(31);
    const Grid grid = test::random_grid(rng, 3);
    test::RandomParams p = test::random_params(rng, grid, 2);
    const Camera cam = test::random_camera(rng, 37, 29);
    const RenderSettings s = test_settings();
    const LinearLoss loss(rng, size_t(cam.width) * cam.height, 2);
    RenderResult<double> plain, kept;
    kept.keep_hits = true;
    render_forward(grid, p.view(), cam, s, kAllChannels, plain);
    render_forward(grid, p.view(), cam, s, kAllChannels, kept);
    CHECK(plain.rgb == kept.rgb);
    std::vector<double> a(p.density.size(), 0), b(p.density.size(), 0), sa(p.sh.size(), 0), sb(p.sh.size(), 0);
    ParamGradients<double> ga{a.data(), sa.data(), nullptr, nullptr, nullptr}, gb{b.data(), sb.data(), nullptr, nullptr, nullptr};
    render_backward(grid, p.view(), cam, s, plain, loss.gradients(), ga);
    render_backward(grid, p.view(), cam, s, kept, loss.gradients(), gb);
    CHECK(a == b);
    CHECK(sa == sb);
}

TEST_CASE("distortion regularizer gradient matches finite differences of its value") {
    std::mt19937_64 rng(41);
    const Grid grid = test::random_grid(rng, 3);
    test::RandomParams p = test::random_params(rng, grid, 0);
    const Camera cam = test::random_camera(rng, 20, 16);
    RenderSettings s = test_settings();
    s.lambda_distortion = 0.7;
    s.distortion_unit = 1.3;
    const double npix = double(cam.width) * cam.height;
    auto evaluate = [&] {
        RenderResult<double> r;
        r.keep_hits = true;
        render_forward(grid, p.view(), cam, s, 0u, r);
        double total = 0;
        for (const auto& th : r.tile_hits)
            for (size_t l = 0; l + 1 < th.offsets.size(); ++l)
                total += ray_distortion(th.hits.data() + th.offsets[l], size_t(th.offsets[l + 1] - th.offsets[l]), s.distortion_unit);
        return s.lambda_distortion * total / npix;
    };
    RenderResult<double> fwd;
    render_forward(grid, p.view(), cam, s, 0u, fwd);
    std::vector<double> g_density(p.density.size(), 0);
    ParamGradients<double> grads{g_density.data(), nullptr, nullptr, nullptr, nullptr};
    render_backward(grid, p.view(), cam, s, fwd, OutputGradients<double>{}, grads);
    CHECK(evaluate() > 0);
    check_group("density (distortion)", p.density, g_density, rng, evaluate, 40);
}

TEST_CASE("colour concentration adds exactly 2 w (c - target) / pixels to each voxel colour gradient") {
    std::mt19937_64 rng(43);
    const Grid grid = test::random_grid(rng, 2);
    test::RandomParams p = test::random_params(rng, grid, 0);
    const Camera cam = test::random_camera(rng, 16, 16);
    RenderSettings s = test_settings();
    s.sh_degree = 0;
    std::vector<double> target(16 * 16 * 3), zero(16 * 16 * 3, 0.0);
    std::uniform_real_distribution<double> u(0, 1);
    for (auto& t : target) t = u(rng);
    RenderResult<double> fwd;
    fwd.keep_hits = true;
    render_forward(grid, p.view(), cam, s, channel_rgb, fwd);
    // Reference: the regularizer's value with weights frozen is sum_i w_i |c_i - t|^2; with SH degree
    // 0, dc/dsh_dc = Y_0, so dL/dsh_dc[v] = Y_0 * sum over pixels 2 w (c - t) / pixels.
    std::vector<double> expect(p.sh.size(), 0.0);
    s.lambda_color_concentration = 0.5;
    OutputGradients<double> og;
    og.rgb = zero.data();
    og.target_rgb = target.data();
    std::vector<double> g_sh(p.sh.size(), 0.0);
    ParamGradients<double> grads{nullptr, g_sh.data(), nullptr, nullptr, nullptr};
    render_backward(grid, p.view(), cam, s, fwd, og, grads);
    for (size_t t = 0; t < fwd.tile_hits.size(); ++t) {
        const auto& th = fwd.tile_hits[t];
        for (size_t l = 0; l + 1 < th.offsets.size(); ++l) {
            const size_t pix = l;  // one 16x16 tile: local index == pixel index
            for (uint32_t h = th.offsets[l]; h < th.offsets[l + 1]; ++h) {
                const auto& hit = th.hits[h];
                const double w = hit.trans * hit.alpha;
                for (int c = 0; c < 3; ++c)
                    expect[size_t(hit.voxel) * 48 + c] += 0.28209479177387814 * 0.5 / 256.0 * 2 * w *
                                                          (fwd.voxel_rgb[size_t(hit.voxel) * 3 + c] - target[pix * 3 + c]);
            }
        }
    }
    double max_err = 0, max_val = 0;
    for (size_t i = 0; i < expect.size(); ++i) {
        max_err = std::max(max_err, std::abs(expect[i] - g_sh[i]));
        max_val = std::max(max_val, std::abs(expect[i]));
    }
    CHECK(max_val > 0);
    CHECK(max_err <= 1e-12 * std::max(1.0, max_val));
}

TEST_CASE("rasterizer: language_moves_geometry = false keeps feature and confidence gradients off the densities") {
    std::mt19937_64 rng(404);
    const Grid grid = test::random_grid(rng);
    const test::RandomParams p = test::random_params(rng, grid, 4);
    const Camera cam = test::random_camera(rng, 24, 20);
    RenderSettings s = test_settings();
    RenderResult<double> fwd;
    render_forward(grid, p.view(), cam, s, channel_feature | channel_confidence, fwd);
    std::vector<double> gf(fwd.feature.size(), 1.0), gc(fwd.confidence.size(), 1.0);
    OutputGradients<double> dL;
    dL.feature = gf.data();
    dL.confidence = gc.data();
    auto run = [&](bool moves, std::vector<double>& g_density, std::vector<double>& g_feature) {
        s.language_moves_geometry = moves;
        g_density.assign(p.density.size(), 0.0);
        g_feature.assign(p.feature.size(), 0.0);
        ParamGradients<double> grads;
        grads.density = g_density.data();
        grads.feature = g_feature.data();
        render_backward(grid, p.view(), cam, s, fwd, dL, grads);
    };
    std::vector<double> d_on, f_on, d_off, f_off;
    run(true, d_on, f_on);
    run(false, d_off, f_off);
    double on = 0;
    for (double g : d_on) on += std::abs(g);
    CHECK(on > 0);  // the features do reach the geometry by default
    for (double g : d_off) CHECK(g == 0.0);
    CHECK(f_on == f_off);  // and the feature gradients are the same either way
}

TEST_CASE("colour clamp: straight through, a clamped channel's SH gradient is the one it would have just above 0") {
    // With a loss linear in the image, a voxel's colour gradient sum_pixels w dL/dC does not depend
    // on its own colour. So the straight-through gradient at colour -delta (clamped to 0) must equal
    // the exact gradient at colour +delta, and the exact gradient at -delta must be 0.
    std::random_device rd;
    const uint64_t seed = rd();
    CAPTURE(seed);
    std::mt19937_64 rng(seed);
    const Grid grid = test::random_grid(rng, 2);
    test::RandomParams below = test::random_params(rng, grid, 0);
    const Camera cam = test::random_camera(rng, 20, 16);
    RenderSettings s = test_settings();
    s.sh_degree = 0;  // colour = 0.5 + Y_0 sh_dc
    constexpr double kY0 = 0.28209479177387814, kDelta = 1e-3;
    test::RandomParams above = below;
    std::vector<size_t> clamped;
    for (size_t v = 0; v < grid.num_voxels(); v += 2) {  // every other voxel, channel 1 (green)
        below.sh[v * 48 + 1] = (-kDelta - 0.5) / kY0;
        above.sh[v * 48 + 1] = (kDelta - 0.5) / kY0;
        clamped.push_back(v);
    }
    const LinearLoss loss(rng, size_t(cam.width) * cam.height, 0);
    auto sh_gradient = [&](const test::RandomParams& p, bool straight_through) {
        RenderSettings b = s;
        b.color_clamp_straight_through = straight_through;
        RenderResult<double> fwd;
        render_forward(grid, p.view(), cam, b, channel_rgb, fwd);
        std::vector<double> g(p.sh.size(), 0.0);
        ParamGradients<double> grads{nullptr, g.data(), nullptr, nullptr, nullptr};
        render_backward(grid, p.view(), cam, b, fwd, loss.gradients(), grads);
        return g;
    };
    const std::vector<double> through = sh_gradient(below, true), exact_below = sh_gradient(below, false),
                              exact_above = sh_gradient(above, false);
    size_t seen = 0;
    for (size_t v : clamped) {
        CAPTURE(v);
        CHECK(exact_below[v * 48 + 1] == 0.0);
        CHECK(through[v * 48 + 1] == doctest::Approx(exact_above[v * 48 + 1]).epsilon(1e-9));
        seen += exact_above[v * 48 + 1] != 0.0;
    }
    CHECK(seen > 0);  // some clamped voxels are visible
    // Channels the clamp let through get the same gradient either way.
    for (size_t v = 0; v < grid.num_voxels(); ++v)
        for (int c : {0, 2}) CHECK(through[v * 48 + size_t(c)] == exact_below[v * 48 + size_t(c)]);
}
