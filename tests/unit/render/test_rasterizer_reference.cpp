// SPDX-License-Identifier: Apache-2.0
// The tile/octant/Morton rasterizer against an independent brute-force ray marcher over the same
// voxels: the marcher finds voxels by point location along each ray, so it needs no projection,
// binning or sorting, and checks that the rasterizer's order and culling are exact.
#include <algorithm>
#include <cmath>
#include <random>

#include "langsvr/render/rasterizer.h"
#include "langsvr/render/voxel_math.h"
#include "random_scene.h"
#include "test_support.h"

using namespace langsvr;
using namespace langsvr::raster;

namespace {

struct MarchedPixel {
    double rgb[3] = {0, 0, 0}, depth = 0, median_depth = 0, normal[3] = {0, 0, 0}, conf = 0, trans = 1;
    std::vector<double> feature;
};

/// Steps along the ray in tiny increments, locating the voxel at each point; each newly entered
/// voxel is integrated over its exact segment.
MarchedPixel march(const Grid& grid, const test::RandomParams& p, const Camera& cam, const RenderSettings& s, int px, int py) {
    MarchedPixel out;
    out.feature.assign(size_t(p.feature_dim), 0.0);
    const Vec3d dc = cam.camera_direction(px + 0.5, py + 0.5);
    const double len = norm(dc);
    const Vec3d d = cam.to_world_direction(dc) / len, o = cam.position;
    const Vec3d inv{1 / d.x, 1 / d.y, 1 / d.z};
    const Vec3d lo_cube = grid.scene_min(), hi_cube = lo_cube + Vec3d{1, 1, 1} * grid.extent;
    double t0 = 0, t1 = -1;
    if (!ray_box(o, inv, lo_cube, hi_cube, t0, t1)) t1 = -1;  // misses the grid: background only
    double t = std::max(t0, s.near_plane * len);
    const double step = 1e-4;
    int64_t last = -1;
    while (t < t1) {
        const int64_t v = grid.locate(o + d * (t + 1e-9));
        if (v < 0 || v == last) {
            t += step;
            continue;
        }
        last = v;
        const Vec3d lo = grid.voxel_min(size_t(v));
        const double size = grid.voxel_size(size_t(v));
        double a, b;
        ray_box(o, inv, lo, lo + Vec3d{size, size, size}, a, b);
        a = std::max(a, s.near_plane * len);
        double g[8];
        for (int c = 0; c < 8; ++c) g[c] = p.density[grid.corners[size_t(v) * 8 + c]];
        if (b > a) {
            const double I = voxel_optical_depth(o, d, a, b, lo, size, g, s.samples_per_voxel, s.density_scale, (double*)nullptr);
            const double alpha = std::min(s.max_alpha, 1 - std::exp(-I));
            const double w = out.trans * alpha;
            double rgb[3];
            bool active[3];
            sh_to_rgb(s.sh_degree, normalized(grid.voxel_center(size_t(v)) - cam.position), &p.sh[size_t(v) * 48], rgb, active);
            const Vec3d n = voxel_normal(g);
            for (int c = 0; c < 3; ++c) {
                out.rgb[c] += w * rgb[c];
                out.normal[c] += w * n[c];
            }
            out.depth += w * 0.5 * (a + b) / len;
            if (out.trans > 0.5 && out.trans * (1 - alpha) <= 0.5) out.median_depth = 0.5 * (a + b) / len;
            out.conf += w * p.confidence[size_t(v)];
            for (int c = 0; c < p.feature_dim; ++c) out.feature[c] += w * p.feature[size_t(v) * p.feature_dim + c];
            out.trans *= 1 - alpha;
        }
        t = std::max(t + step * 0.01, b);
    }
    if (s.use_background)
        for (int c = 0; c < 3; ++c) out.rgb[c] += out.trans * s.background[c];
    return out;
}

/// Returns how many pixels have a median depth (their T falls to 0.5).
int compare_with_marcher(const Grid& grid, const test::RandomParams& p, const Camera& cam, const RenderSettings& s) {
    RenderResult<double> r;
    const uint32_t all = channel_rgb | channel_depth | channel_median_depth | channel_normal | channel_feature | channel_confidence;
    render_forward(grid, p.view(), cam, s, all, r);
    double max_err = 0;
    int covered = 0, with_median = 0;
    for (int py = 0; py < cam.height; ++py)
        for (int px = 0; px < cam.width; ++px) {
            const size_t pix = size_t(py) * cam.width + px;
            const MarchedPixel m = march(grid, p, cam, s, px, py);
            covered += m.trans < 0.999;
            auto err = [&](double a, double b) { max_err = std::max(max_err, std::abs(a - b)); };
            for (int c = 0; c < 3; ++c) {
                err(m.rgb[c], r.rgb[pix * 3 + c]);
                err(m.normal[c], r.normal[pix * 3 + c]);
            }
            err(m.depth, r.depth[pix]);
            err(m.median_depth, r.median_depth[pix]);
            with_median += m.median_depth > 0;
            err(m.conf, r.confidence[pix]);
            err(m.trans, r.transmittance[pix]);
            for (int c = 0; c < p.feature_dim; ++c) err(m.feature[c], r.feature[pix * p.feature_dim + c]);
        }
    CHECK(covered > cam.width * cam.height / 4);  // the view really sees the scene
    CHECK(max_err < 1e-9);
    return with_median;
}

}  // namespace

TEST_CASE("rasterizer equals a brute-force ray marcher on random mixed-level scenes") {
    int with_median = 0;
    for (uint64_t seed : {1ull, 2ull, 3ull, 4ull}) {
        CAPTURE(seed);
        std::mt19937_64 rng(seed);
        const Grid grid = test::random_grid(rng, 2 + int(seed % 2));
        const test::RandomParams p = test::random_params(rng, grid, 3);
        RenderSettings s;
        s.density_scale = 2.0;
        s.min_alpha = 0;
        s.early_stop_transmittance = 0;
        s.samples_per_voxel = int(seed % 3) + 1;
        s.use_background = seed % 2 == 0;
        s.background = {1, 1, 1};
        with_median += compare_with_marcher(grid, p, test::random_camera(rng, 40, 30), s);
    }
    CHECK(with_median > 100);  // the median depth was compared where it exists
}

TEST_CASE("rasterizer equals the marcher with the camera inside the grid (near-plane clipping)") {
    std::mt19937_64 rng(21);
    const Grid grid = test::random_grid(rng, 3);
    const test::RandomParams p = test::random_params(rng, grid, 2, -4.0, 0.5);
    RenderSettings s;
    s.density_scale = 1.0;
    s.min_alpha = 0;
    s.early_stop_transmittance = 0;
    const Camera cam = Camera::look_at({0.05, -0.1, 0.02}, {0.3, 0.4, 0.1}, {0, 0, 1}, 36, 28, 1.4);
    compare_with_marcher(grid, p, cam, s);
}

TEST_CASE("early termination changes the image by at most the remaining transmittance") {
    std::mt19937_64 rng(8);
    const Grid grid = test::random_grid(rng, 3);
    const test::RandomParams p = test::random_params(rng, grid, 0, 0.0, 4.0);
    const Camera cam = test::random_camera(rng, 32, 32);
    RenderSettings exact;
    exact.early_stop_transmittance = 0;
    RenderSettings fast = exact;
    fast.early_stop_transmittance = 1e-4;
    RenderResult<double> a, b;
    render_forward(grid, p.view(), cam, exact, channel_rgb, a);
    render_forward(grid, p.view(), cam, fast, channel_rgb, b);
    for (size_t i = 0; i < a.rgb.size(); ++i) CHECK(std::abs(a.rgb[i] - b.rgb[i]) <= 1e-4 * 2);
}
