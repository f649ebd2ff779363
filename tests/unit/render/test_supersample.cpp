// SPDX-License-Identifier: Apache-2.0
// Supersampled training renders (render/supersample.h, render/area_resample.h): the box average
// of every channel, its adjoint (the gradient path), the colour-concentration target and the
// supersampled camera, on fresh random images.
#include <doctest/doctest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <random>
#include <vector>

#include "langsvr/render/area_resample.h"
#include "langsvr/render/supersample.h"
#include "test_support.h"

using namespace langsvr;
using namespace langsvr::raster;

namespace {

std::vector<float> random_values(std::mt19937& rng, size_t n) {
    std::uniform_real_distribution<float> u(-1.f, 1.f);
    std::vector<float> v(n);
    for (float& x : v) x = u(rng);
    return v;
}

/// Output (x, y, c) of the w x h box average of src (W x H x C), from the pixels' overlaps in
/// real coordinates: an independent reference for area_resample.h's integer arithmetic.
double box_reference(const std::vector<float>& src, int W, int H, int C, int w, int h, int x, int y, int c) {
    const double sx = double(W) / w, sy = double(H) / h;
    double sum = 0, area = 0;
    for (int j = 0; j < H; ++j)
        for (int i = 0; i < W; ++i) {
            const double ox = std::max(0.0, std::min((x + 1) * sx, i + 1.0) - std::max(x * sx, double(i)));
            const double oy = std::max(0.0, std::min((y + 1) * sy, j + 1.0) - std::max(y * sy, double(j)));
            sum += ox * oy * src[(size_t(j) * W + i) * C + c];
            area += ox * oy;
        }
    return sum / area;
}

}  // namespace

TEST_CASE("downsample_channels: every channel is the box average of the render") {
    const unsigned seed = std::random_device{}();
    INFO("seed " << seed);
    std::mt19937 rng(seed);
    for (const std::array<int, 4> size : {std::array{15, 12, 10, 8}, std::array{7, 5, 7, 5}, std::array{23, 17, 16, 11}, std::array{9, 9, 1, 1}}) {
        const int W = size[0], H = size[1], w = size[2], h = size[3];  // not bindings: clang 14 cannot capture them
        CAPTURE(W);
        CAPTURE(w);
        RenderResult<float> hi;
        hi.width = W;
        hi.height = H;
        hi.feature_dim = 5;
        const size_t n = size_t(W) * H;
        hi.rgb = random_values(rng, n * 3);
        hi.depth = random_values(rng, n);
        hi.normal = random_values(rng, n * 3);
        hi.feature = random_values(rng, n * 5);
        hi.transmittance = random_values(rng, n);
        const RenderResult<float> lo = downsample_channels(hi, w, h);
        CHECK(lo.width == w);
        CHECK(lo.height == h);
        CHECK(lo.median_depth.empty());  // not rendered, not averaged
        CHECK(lo.confidence.empty());
        const auto check = [&](const std::vector<float>& src, const std::vector<float>& got, int C) {
            REQUIRE(got.size() == size_t(w) * h * C);
            double worst = 0;
            for (int y = 0; y < h; ++y)
                for (int x = 0; x < w; ++x)
                    for (int c = 0; c < C; ++c)
                        worst = std::max(worst, std::abs(double(got[(size_t(y) * w + x) * C + c]) - box_reference(src, W, H, C, w, h, x, y, c)));
            CHECK(worst <= 2e-6);
        };
        check(hi.rgb, lo.rgb, 3);
        check(hi.depth, lo.depth, 1);
        check(hi.normal, lo.normal, 3);
        check(hi.feature, lo.feature, 5);
        check(hi.transmittance, lo.transmittance, 1);
    }
}

TEST_CASE("upsample_gradients is the adjoint of downsample_channels: <A x, y> = <x, A^T y>") {
    const unsigned seed = std::random_device{}();
    INFO("seed " << seed);
    std::mt19937 rng(seed);
    for (const std::array<int, 4> size : {std::array{15, 12, 10, 8}, std::array{600, 9, 400, 6}, std::array{13, 13, 12, 12}}) {
        const int W = size[0], H = size[1], w = size[2], h = size[3];
        CAPTURE(W);
        CAPTURE(w);
        const int C = 3;
        RenderResult<float> hi;
        hi.width = W;
        hi.height = H;
        hi.rgb = random_values(rng, size_t(W) * H * C);
        const std::vector<float> y = random_values(rng, size_t(w) * h * C);
        const RenderResult<float> lo = downsample_channels(hi, w, h);
        OutputGradients<float> g;
        g.rgb = y.data();
        const SupersampledGradients up = upsample_gradients(g, w, h, 0, W, H);
        REQUIRE(up.rgb.size() == hi.rgb.size());
        CHECK(up.depth.empty());
        CHECK(up.view().depth == nullptr);
        double ax_y = 0, x_aty = 0, scale = 0;
        for (size_t i = 0; i < y.size(); ++i) ax_y += double(lo.rgb[i]) * y[i];
        for (size_t i = 0; i < hi.rgb.size(); ++i) {
            x_aty += double(hi.rgb[i]) * up.rgb[i];
            scale += std::abs(double(hi.rgb[i]) * up.rgb[i]);
        }
        CHECK(std::abs(ax_y - x_aty) <= 1e-5 * scale);
        // Each output's weights sum to 1, so the adjoint spreads every gradient over the render's
        // pixels without losing or adding any of it.
        double sum_up = 0, sum_y = 0;
        for (float v : up.rgb) sum_up += v;
        for (float v : y) sum_y += v;
        CHECK(sum_up == doctest::Approx(sum_y).epsilon(1e-4));
    }
}

TEST_CASE("upsample_gradients: the colour-concentration target takes the photo pixel under each render pixel's centre") {
    const int w = 4, h = 3, W = 6, H = 5;
    std::vector<float> target(size_t(w) * h * 3);
    for (size_t i = 0; i < target.size(); ++i) target[i] = float(i);
    OutputGradients<float> g;
    g.target_rgb = target.data();
    const SupersampledGradients up = upsample_gradients(g, w, h, 0, W, H);
    REQUIRE(up.target_rgb.size() == size_t(W) * H * 3);
    for (int Y = 0; Y < H; ++Y)
        for (int X = 0; X < W; ++X) {
            // The centre (X + 0.5) * w / W in photo pixels.
            const int x = int(std::floor((X + 0.5) * w / W)), y = int(std::floor((Y + 0.5) * h / H));
            for (int c = 0; c < 3; ++c) CHECK(up.target_rgb[(size_t(Y) * W + X) * 3 + c] == target[(size_t(y) * w + x) * 3 + c]);
        }
    CHECK(up.rgb.empty());
}

TEST_CASE("supersampled_camera: the view at a multiple of its size, 1 leaves it as it is") {
    Camera c;
    c.width = 400;
    c.height = 300;
    c.fx = c.fy = 500;
    c.cx = 200;
    c.cy = 150;
    const Camera s = supersampled_camera(c, 1.5);
    CHECK(s.width == 600);
    CHECK(s.height == 450);
    CHECK(s.fx == doctest::Approx(750));
    CHECK(s.cx == doctest::Approx(300));
    const Camera same = supersampled_camera(c, 1.0);
    CHECK(same.width == 400);
    CHECK(same.fx == 500);
    CHECK_THROWS_AS(supersampled_camera(c, 0.5), Error);
}
