// SPDX-License-Identifier: Apache-2.0
#include <cmath>
#include <random>
#include <vector>

#include "langsvr/loss/depth_losses.h"
#include "test_support.h"

using namespace langsvr::loss;

namespace {
/// 1 - Pearson correlation written directly from the definition with explicit z-scores.
double reference(const std::vector<double>& r, const std::vector<double>& d, const std::vector<unsigned char>& valid) {
    std::vector<double> a, b;
    for (size_t i = 0; i < r.size(); ++i)
        if (valid[i]) {
            a.push_back(r[i]);
            b.push_back(d[i]);
        }
    auto zscore = [](std::vector<double>& v) {
        double m = 0, s = 0;
        for (double x : v) m += x;
        m /= double(v.size());
        for (double x : v) s += (x - m) * (x - m);
        s = std::sqrt(s / double(v.size()));
        for (double& x : v) x = (x - m) / s;
    };
    zscore(a);
    zscore(b);
    double total = 0;
    for (size_t i = 0; i < a.size(); ++i) total += 1 - a[i] * b[i];
    return total / double(a.size());
}
}  // namespace

TEST_CASE("depth correlation loss: value equals mean(1 - z(Dr) z(Dd)) and gradient matches finite differences") {
    std::mt19937_64 rng(3);
    std::uniform_real_distribution<double> u(0.5, 4.0);
    std::bernoulli_distribution keep(0.8);
    for (int trial = 0; trial < 5; ++trial) {
        const size_t n = 50 + size_t(trial) * 37;
        std::vector<double> r(n), d(n);
        std::vector<unsigned char> valid(n);
        for (size_t i = 0; i < n; ++i) {
            r[i] = u(rng);
            d[i] = 0.7 * r[i] + 0.3 * u(rng);
            valid[i] = keep(rng);
        }
        std::vector<double> grad(n, 0.0);
        const double value = depth_correlation_loss(r.data(), d.data(), valid.data(), n, grad.data(), 1.0);
        CHECK(value == doctest::Approx(reference(r, d, valid)).epsilon(1e-12));
        for (size_t i = 0; i < n; i += 7) {
            const double h = 1e-6, saved = r[i];
            r[i] = saved + h;
            const double lp = depth_correlation_loss(r.data(), d.data(), valid.data(), n, (double*)nullptr, 1.0);
            r[i] = saved - h;
            const double lm = depth_correlation_loss(r.data(), d.data(), valid.data(), n, (double*)nullptr, 1.0);
            r[i] = saved;
            const double fd = (lp - lm) / (2 * h);
            CHECK(std::abs(fd - grad[i]) <= 1e-3 * std::max(std::abs(fd), 1e-6) + 1e-9);
            if (!valid[i]) CHECK(grad[i] == 0.0);
        }
    }
}

TEST_CASE("depth correlation loss is invariant to scale and shift of either map, and 0 for a perfect affine match") {
    std::vector<double> r{1, 2, 3, 4, 5.5}, d(5);
    for (size_t i = 0; i < 5; ++i) d[i] = 3.0 * r[i] - 2.0;
    CHECK(depth_correlation_loss(r.data(), d.data(), nullptr, 5, (double*)nullptr) == doctest::Approx(0.0).epsilon(1e-12));
    std::vector<double> flipped(5);
    for (size_t i = 0; i < 5; ++i) flipped[i] = -d[i];
    CHECK(depth_correlation_loss(r.data(), flipped.data(), nullptr, 5, (double*)nullptr) == doctest::Approx(2.0));
    std::vector<double> constant(5, 1.0), grad(5, 0.0);
    CHECK(depth_correlation_loss(r.data(), constant.data(), nullptr, 5, grad.data()) == 0.0);
    CHECK(grad == std::vector<double>(5, 0.0));
}

TEST_CASE("patch depth correlation: the mean of the per-tile losses, tiles without a defined correlation skipped") {
    std::mt19937_64 rng(5);
    std::uniform_real_distribution<double> u(0.5, 4.0);
    const int w = 13, h = 9, patch = 4;  // 4 x 3 tiles, the last column and row of tiles smaller
    std::vector<double> r(size_t(w) * h), d(r.size());
    std::vector<unsigned char> valid(r.size(), 1);
    for (size_t i = 0; i < r.size(); ++i) r[i] = u(rng), d[i] = 0.5 * r[i] + 0.5 * u(rng);
    // Tile (0, 0) keeps a single valid pixel: no correlation there.
    for (int y = 0; y < 4; ++y)
        for (int x = 0; x < 4; ++x) valid[size_t(y) * w + x] = (x == 1 && y == 2);
    double expected = 0;
    int tiles = 0;
    for (int y0 = 0; y0 < h; y0 += patch)
        for (int x0 = 0; x0 < w; x0 += patch) {
            std::vector<double> tr, td;
            std::vector<unsigned char> tv;
            for (int y = y0; y < std::min(h, y0 + patch); ++y)
                for (int x = x0; x < std::min(w, x0 + patch); ++x) {
                    const size_t i = size_t(y) * w + x;
                    tr.push_back(r[i]), td.push_back(d[i]), tv.push_back(valid[i]);
                }
            int n = 0;
            for (unsigned char v : tv) n += v;
            if (n < 2) continue;
            expected += reference(tr, td, tv);
            ++tiles;
        }
    CHECK(tiles == 10);  // 12 tiles less tile (0, 0) and the 1x1 corner tile
    std::vector<double> grad(r.size(), 0.0);
    const double value = patch_depth_correlation_loss(r.data(), d.data(), valid.data(), w, h, patch, grad.data(), 2.0);
    CHECK(value == doctest::Approx(expected / tiles).epsilon(1e-12));
    for (size_t i = 0; i < r.size(); i += 5) {
        const double step = 1e-6, saved = r[i];
        r[i] = saved + step;
        const double lp = patch_depth_correlation_loss(r.data(), d.data(), valid.data(), w, h, patch, (double*)nullptr, 1.0);
        r[i] = saved - step;
        const double lm = patch_depth_correlation_loss(r.data(), d.data(), valid.data(), w, h, patch, (double*)nullptr, 1.0);
        r[i] = saved;
        const double fd = 2.0 * (lp - lm) / (2 * step);
        CHECK(std::abs(fd - grad[i]) <= 1e-3 * std::max(std::abs(fd), 1e-6) + 1e-9);
        if (!valid[i]) CHECK(grad[i] == 0.0);
    }
    // One tile covering the image is the global loss; a perfectly correlated tile scores 0 and counts.
    CHECK(patch_depth_correlation_loss(r.data(), d.data(), valid.data(), w, h, 64, (double*)nullptr) ==
          doctest::Approx(depth_correlation_loss(r.data(), d.data(), valid.data(), r.size(), (double*)nullptr)).epsilon(1e-12));
    std::vector<double> affine(r.size());
    for (size_t i = 0; i < r.size(); ++i) affine[i] = 3 * r[i] + 1;
    CHECK(patch_depth_correlation_loss(r.data(), affine.data(), nullptr, w, h, patch, (double*)nullptr) == doctest::Approx(0.0).scale(1));
    CHECK_THROWS_AS(patch_depth_correlation_loss(r.data(), d.data(), nullptr, w, h, 1, (double*)nullptr), langsvr::Error);
}

namespace {
/// L_p written from its definition: every pixel against each of its 8 neighbours (so every
/// pair twice), halved; cosine with n(a) = sqrt(a.a + 1e-12).
double pattern_reference(const std::vector<double>& f, int cf, const std::vector<double>& g, int cg,
                         const std::vector<unsigned char>& valid, int w, int h) {
    auto cosine = [](const double* a, const double* b, int n) {
        double ab = 0, aa = 0, bb = 0;
        for (int c = 0; c < n; ++c) ab += a[c] * b[c], aa += a[c] * a[c], bb += b[c] * b[c];
        return ab / (std::sqrt(aa + 1e-12) * std::sqrt(bb + 1e-12));
    };
    double total = 0, pairs = 0;
    for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x)
            for (int dy = -1; dy <= 1; ++dy)
                for (int dx = -1; dx <= 1; ++dx) {
                    const int qx = x + dx, qy = y + dy;
                    if ((!dx && !dy) || qx < 0 || qy < 0 || qx >= w || qy >= h) continue;
                    const size_t p = size_t(y) * w + x, q = size_t(qy) * w + qx;
                    if (!valid[p] || !valid[q]) continue;
                    total += std::abs(cosine(&f[p * cf], &f[q * cf], cf) - cosine(&g[p * cg], &g[q * cg], cg));
                    pairs += 1;
                }
    return pairs ? total / pairs : 0.0;
}
}  // namespace

TEST_CASE("pattern consistency loss: value equals the definition, gradient matches finite differences") {
    std::mt19937_64 rng(17);
    std::normal_distribution<double> g01(0, 1);
    std::bernoulli_distribution keep(0.85);
    for (int trial = 0; trial < 3; ++trial) {
        const int w = 6 + trial, h = 5, cf = 4 + trial, cg = 3;  // different widths on purpose
        std::vector<double> f(size_t(w) * h * cf), g(size_t(w) * h * cg);
        std::vector<unsigned char> valid(size_t(w) * h);
        for (double& v : f) v = g01(rng);
        for (double& v : g) v = g01(rng);
        for (auto& v : valid) v = keep(rng);
        std::vector<double> grad(f.size(), 0.0);
        const double value = pattern_consistency_loss(f.data(), cf, g.data(), cg, valid.data(), w, h, grad.data(), 0.5);
        CHECK(value == doctest::Approx(pattern_reference(f, cf, g, cg, valid, w, h)).epsilon(1e-12));
        CHECK(value > 0.1);
        for (size_t i = 0; i < f.size(); i += 3) {
            const double step = 1e-6, saved = f[i];
            f[i] = saved + step;
            const double lp = pattern_consistency_loss(f.data(), cf, g.data(), cg, valid.data(), w, h, (double*)nullptr);
            f[i] = saved - step;
            const double lm = pattern_consistency_loss(f.data(), cf, g.data(), cg, valid.data(), w, h, (double*)nullptr);
            f[i] = saved;
            const double fd = 0.5 * (lp - lm) / (2 * step);
            CHECK(std::abs(fd - grad[i]) <= 1e-3 * std::max(std::abs(fd), 1e-6) + 1e-9);
            if (!valid[i / size_t(cf)]) CHECK(grad[i] == 0.0);
        }
    }
}

TEST_CASE("pattern consistency loss: hand cases, equal patterns, zero vectors and errors") {
    // 2x1 image: f orthogonal (cos 0), g parallel (cos 1): one pair, |0 - 1| = 1.
    const std::vector<double> f = {1, 0, 0, 1}, g = {2, 5};
    CHECK(pattern_consistency_loss(f.data(), 2, g.data(), 1, nullptr, 2, 1, (double*)nullptr) == doctest::Approx(1.0));
    // Scaled copies have the same similarity pattern whatever the channel count.
    std::mt19937_64 rng(2);
    std::normal_distribution<double> g01(0, 1);
    std::vector<double> a(4 * 3 * 3), b(4 * 3 * 6);
    for (size_t p = 0; p < 12; ++p)
        for (int c = 0; c < 3; ++c) {
            a[p * 3 + size_t(c)] = g01(rng);
            b[p * 6 + size_t(c)] = 2.5 * a[p * 3 + size_t(c)];
            b[p * 6 + 3 + size_t(c)] = 0.0;
        }
    CHECK(pattern_consistency_loss(a.data(), 3, b.data(), 6, nullptr, 4, 3, (double*)nullptr) == doctest::Approx(0.0).scale(1));
    // Zero vectors are finite (cos 0), and no valid pair gives 0.
    const std::vector<double> zeros(8, 0.0);
    std::vector<double> grad(8, 0.0);
    const double z = pattern_consistency_loss(zeros.data(), 2, g.data(), 1, nullptr, 2, 1, grad.data());
    CHECK(std::isfinite(z));
    for (double v : grad) CHECK(std::isfinite(v));
    const std::vector<unsigned char> none(2, 0);
    CHECK(pattern_consistency_loss(f.data(), 2, g.data(), 1, none.data(), 2, 1, (double*)nullptr) == 0.0);
    CHECK_THROWS_AS(pattern_consistency_loss(f.data(), 0, g.data(), 1, nullptr, 2, 1, (double*)nullptr), langsvr::Error);
}

TEST_CASE("normals from depth: a plane's analytic depth map gives the plane normal, facing the camera") {
    using namespace langsvr;
    std::mt19937_64 rng(17);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    for (int trial = 0; trial < 6; ++trial) {
        CAPTURE(trial);
        // A camera looking at the origin from a random direction, and a random plane through a
        // point in front of it, tilted at most ~60 degrees from facing the camera.
        const Vec3d eye = normalized(Vec3d{u(rng), u(rng), u(rng)}) * 3.0;
        const Camera cam = Camera::look_at(eye, {0, 0, 0}, {0, 0, 1}, 40 + trial * 3, 30 + trial, 1.0);
        Vec3d n = normalized(normalized(eye) + Vec3d{u(rng), u(rng), u(rng)} * 0.5);
        if (trial % 2) n = -n;  // either orientation in, the camera-facing one out
        const Vec3d on_plane = Vec3d{u(rng), u(rng), u(rng)} * 0.2;
        std::vector<float> depth(size_t(cam.width) * cam.height);
        for (int y = 0; y < cam.height; ++y)
            for (int x = 0; x < cam.width; ++x) {
                // z-depth where the pixel's ray meets the plane: dot(n, o + R d z - p0) = 0.
                const Vec3d d = cam.to_world_direction(cam.camera_direction(x + 0.5, y + 0.5));
                depth[size_t(y) * cam.width + x] = float(dot(n, on_plane - cam.position) / dot(n, d));
            }
        depth[size_t(5) * cam.width + 7] = 0;  // a hole: it and its 4 neighbours get no normal
        const std::vector<float> normals = normals_from_depth(depth.data(), cam);
        const Vec3d facing = dot(n, cam.position - on_plane) > 0 ? n : -n;
        int checked = 0;
        for (int y = 0; y < cam.height; ++y)
            for (int x = 0; x < cam.width; ++x) {
                const float* m = &normals[(size_t(y) * cam.width + x) * 3];
                const bool border = x == 0 || y == 0 || x == cam.width - 1 || y == cam.height - 1;
                const bool near_hole = std::abs(x - 7) + std::abs(y - 5) <= 1;
                if (border || near_hole) {
                    CHECK((m[0] == 0 && m[1] == 0 && m[2] == 0));
                    continue;
                }
                const double c = m[0] * facing.x + m[1] * facing.y + m[2] * facing.z;
                CHECK(c > 1 - 1e-5);
                ++checked;
            }
        CHECK(checked == (cam.width - 2) * (cam.height - 2) - 5);
    }
}

TEST_CASE("depth-normal loss: value equals mean(1 - <N_r, N_d>) over targeted pixels, gradient matches finite differences") {
    std::mt19937_64 rng(23);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    for (int trial = 0; trial < 4; ++trial) {
        const size_t pixels = 40 + size_t(trial) * 13;
        std::vector<double> rendered(pixels * 3);
        std::vector<float> target(pixels * 3, 0.0f);
        double expected = 0;
        int count = 0;
        for (size_t p = 0; p < pixels; ++p) {
            for (int c = 0; c < 3; ++c) rendered[p * 3 + c] = 0.6 * u(rng);
            if (rng() % 4 == 0) continue;  // no target here
            double t[3] = {u(rng), u(rng), u(rng)};
            const double len = std::sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2]);
            for (int c = 0; c < 3; ++c) target[p * 3 + c] = float(t[c] / len);
            expected += 1 - (rendered[p * 3] * double(target[p * 3]) + rendered[p * 3 + 1] * double(target[p * 3 + 1]) +
                             rendered[p * 3 + 2] * double(target[p * 3 + 2]));
            ++count;
        }
        expected /= count;
        const double weight = 0.25 + trial;
        std::vector<double> grad(pixels * 3, 0.0);
        CHECK(depth_normal_loss(rendered.data(), target.data(), pixels, grad.data(), weight) ==
              doctest::Approx(expected).epsilon(1e-12));
        for (size_t i = 0; i < pixels * 3; i += 5) {
            const double h = 1e-6, saved = rendered[i];
            rendered[i] = saved + h;
            const double lp = depth_normal_loss(rendered.data(), target.data(), pixels, (double*)nullptr);
            rendered[i] = saved - h;
            const double lm = depth_normal_loss(rendered.data(), target.data(), pixels, (double*)nullptr);
            rendered[i] = saved;
            CHECK(std::abs(weight * (lp - lm) / (2 * h) - grad[i]) <= 1e-6);
        }
    }
    std::vector<double> n(6, 0.5), g(6, 0.0);
    const std::vector<float> none(6, 0.0f);
    CHECK(depth_normal_loss(n.data(), none.data(), 2, g.data()) == 0.0);  // no target: no loss, no gradient
    CHECK(g == std::vector<double>(6, 0.0));
}

TEST_CASE("expected-depth correlation: L_d of D / (1 - T) over opaque pixels, gradients to D and T match finite differences") {
    std::mt19937_64 rng(31);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    for (int patch : {0, 4}) {
        CAPTURE(patch);
        const int W = 9, H = 7;
        const size_t n = size_t(W) * H;
        std::vector<double> depth(n), trans(n), prior(n);
        for (size_t i = 0; i < n; ++i) {
            trans[i] = 0.8 * u(rng);                           // opacity 0.2 .. 1
            if (i % 11 == 0) trans[i] = 0.95;                  // too transparent: left out
            depth[i] = (1 - trans[i]) * (1 + 3 * u(rng));      // expected depth 1 .. 4
            prior[i] = i % 13 == 0 ? 0.0 : 0.5 + 2 * u(rng);   // some pixels without a prior
        }
        // Reference: the plain L_d of the expected-depth map with the documented validity.
        std::vector<double> expected(n);
        std::vector<unsigned char> valid(n);
        for (size_t i = 0; i < n; ++i) {
            valid[i] = prior[i] > 0 && 1 - trans[i] >= 0.1;
            expected[i] = valid[i] ? depth[i] / (1 - trans[i]) : 0;
        }
        const double reference = patch ? patch_depth_correlation_loss(expected.data(), prior.data(), valid.data(), W, H, patch,
                                                                      (double*)nullptr)
                                       : depth_correlation_loss(expected.data(), prior.data(), valid.data(), n, (double*)nullptr);
        std::vector<double> gd(n, 0.0), gt(n, 0.0);
        const double weight = 0.7;
        const double value =
            expected_depth_correlation_loss(depth.data(), trans.data(), prior.data(), W, H, patch, 0.1, gd.data(), gt.data(), weight);
        CHECK(value == doctest::Approx(reference).epsilon(1e-12));
        CHECK(value > 0);
        auto loss = [&] {
            return expected_depth_correlation_loss(depth.data(), trans.data(), prior.data(), W, H, patch, 0.1, (double*)nullptr,
                                                   (double*)nullptr, weight);
        };
        for (size_t i = 0; i < n; i += 3) {
            CAPTURE(i);
            for (auto* field : {&depth, &trans}) {
                const double h = 1e-6, saved = (*field)[i];
                (*field)[i] = saved + h;
                const double lp = loss();
                (*field)[i] = saved - h;
                const double lm = loss();
                (*field)[i] = saved;
                const double fd = weight * (lp - lm) / (2 * h);
                const double analytic = field == &depth ? gd[i] : gt[i];
                CHECK(std::abs(fd - analytic) <= 1e-5 * std::max(1.0, std::abs(fd)));
            }
            if (!valid[i]) CHECK((gd[i] == 0 && gt[i] == 0));
        }
    }
}
