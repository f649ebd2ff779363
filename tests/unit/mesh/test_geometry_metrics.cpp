// SPDX-License-Identifier: Apache-2.0
// Depth and normal map errors, surface sampling, exact nearest distances and F-score, and the
// analytic scene's visible-surface samples.
#include <doctest/doctest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <set>
#include <vector>

#include "langsvr/mesh/geometry_metrics.h"
#include "langsvr/synth/procedural_scene.h"
#include "langsvr/synth/random.h"
#include "test_support.h"

using namespace langsvr;

namespace {

constexpr double kPi = 3.141592653589793;

ImageF random_map(synth::Rng& rng, int w, int h, int c, double lo, double hi) {
    ImageF image(w, h, c);
    for (auto& v : image.data) v = float(rng.uniform(lo, hi));
    return image;
}

Vec3f random_point(synth::Rng& rng, double lo, double hi) {
    return {float(rng.uniform(lo, hi)), float(rng.uniform(lo, hi)), float(rng.uniform(lo, hi))};
}

// Unit vector uniform on the sphere.
Vec3d random_direction(synth::Rng& rng) {
    for (;;) {
        const Vec3d d{rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)};
        const double n = norm(d);
        if (n > 0.1 && n <= 1.0) return d / n;
    }
}

// The same formula as the library: squared distance in double from float coordinates.
double brute_nearest(const Vec3f& q, const std::vector<Vec3f>& set) {
    double best = INFINITY;
    for (const Vec3f& p : set) {
        const double dx = double(p.x) - q.x, dy = double(p.y) - q.y, dz = double(p.z) - q.z;
        best = std::min(best, dx * dx + dy * dy + dz * dz);
    }
    return std::sqrt(best);
}

bool same_points(const std::vector<Vec3f>& a, const std::vector<Vec3f>& b) {
    if (a.size() != b.size()) return false;
    for (size_t i = 0; i < a.size(); ++i)
        if (a[i].x != b[i].x || a[i].y != b[i].y || a[i].z != b[i].z) return false;
    return true;
}

}  // namespace

// ---- depth -------------------------------------------------------------------------------------

TEST_CASE("depth_abs_rel hand-computed values") {
    ImageF truth(3, 2, 1), pred(3, 2, 1);
    truth.data = {1.f, 2.f, 0.f, 4.f, NAN, 5.f};
    pred.data = {1.5f, 1.f, 7.f, 4.f, 3.f, INFINITY};
    // Pixels 0 (0.5), 1 (0.5), 3 (0); 2 has t = 0, 4 a NaN truth, 5 an infinite prediction.
    CHECK(depth_abs_rel(pred, truth) == doctest::Approx(1.0 / 3.0).epsilon(1e-12));
    ImageT<uint8_t> mask(3, 2, 1, 1);
    mask.data[0] = 0;
    CHECK(depth_abs_rel(pred, truth, &mask) == doctest::Approx(0.25).epsilon(1e-12));
    // A hole in the prediction (0) counts with error 1.
    pred.data[3] = 0.f;
    CHECK(depth_abs_rel(pred, truth, &mask) == doctest::Approx(0.75).epsilon(1e-12));
    CHECK(depth_abs_rel(truth, truth, &mask) == 0.0);
}

TEST_CASE("depth_abs_rel equals a direct double computation on random maps") {
    for (uint64_t seed : {1u, 2u, 3u, 4u}) {
        synth::Rng rng(seed);
        const int w = 17 + rng.index(20), h = 9 + rng.index(20);
        ImageF truth = random_map(rng, w, h, 1, 0.2, 8.0), pred = random_map(rng, w, h, 1, 0.0, 9.0);
        ImageT<uint8_t> mask(w, h, 1);
        for (auto& m : mask.data) m = uint8_t(rng.uniform() < 0.7 ? 1 + rng.index(255) : 0);
        for (size_t i = 0; i < truth.data.size(); i += 7) truth.data[i] = 0.f;  // no truth there
        double sum = 0, sum_masked = 0;
        size_t n = 0, n_masked = 0;
        for (size_t i = 0; i < truth.data.size(); ++i) {
            if (truth.data[i] <= 0) continue;
            const double e = std::abs(double(pred.data[i]) - double(truth.data[i])) / double(truth.data[i]);
            sum += e;
            ++n;
            if (mask.data[i]) sum_masked += e, ++n_masked;
        }
        CHECK(depth_abs_rel(pred, truth) == doctest::Approx(sum / double(n)).epsilon(1e-12));
        CHECK(depth_abs_rel(pred, truth, &mask) == doctest::Approx(sum_masked / double(n_masked)).epsilon(1e-12));
    }
}

TEST_CASE("per-pixel metrics reject mismatched shapes and empty selections") {
    const ImageF a(4, 3, 1, 1.f), b(5, 3, 1, 1.f), n3(4, 3, 3, 1.f), n3b(4, 2, 3, 1.f);
    LANGSVR_CHECK_ERROR_CONTAINS(depth_abs_rel(a, b), "4x3x1");
    LANGSVR_CHECK_ERROR_CONTAINS(depth_abs_rel(a, b), "5x3x1");
    LANGSVR_CHECK_ERROR_CONTAINS(depth_abs_rel(n3, n3), "1 channel");
    LANGSVR_CHECK_ERROR_CONTAINS(normal_angle_error_degrees(n3, n3b), "4x2x3");
    LANGSVR_CHECK_ERROR_CONTAINS(normal_angle_error_degrees(a, a), "3 channel");
    const ImageT<uint8_t> wrong_mask(4, 4, 1, 1), zero_mask(4, 3, 1, 0);
    LANGSVR_CHECK_ERROR_CONTAINS(depth_abs_rel(a, a, &wrong_mask), "4x4x1");
    LANGSVR_CHECK_ERROR_CONTAINS(depth_abs_rel(a, a, &zero_mask), "no valid pixel");
    LANGSVR_CHECK_ERROR_CONTAINS(normal_angle_error_degrees(n3, n3, &zero_mask), "no valid pixel");
    LANGSVR_CHECK_ERROR_CONTAINS(depth_abs_rel(a, ImageF(4, 3, 1, 0.f)), "no valid pixel");
    ImageF broken = a;
    broken.data.pop_back();
    LANGSVR_CHECK_ERROR_CONTAINS(depth_abs_rel(broken, a), "data sizes");
}

// ---- normals -----------------------------------------------------------------------------------

TEST_CASE("normal_angle_error_degrees hand-computed values") {
    ImageF truth(6, 1, 3), pred(6, 1, 3);
    const float t[6][3] = {{0, 0, 1}, {0, 0, 1}, {0, 0, 3}, {0, 0, 1}, {0, 0, 1}, {0, 0, 0}};
    const float p[6][3] = {{0, 0, 2}, {1, 0, 0}, {1, 0, 1}, {0, 0, -1}, {0, 0, 0}, {1, 0, 0}};
    for (int i = 0; i < 6; ++i)
        for (int c = 0; c < 3; ++c) truth.at(i, 0, c) = t[i][c], pred.at(i, 0, c) = p[i][c];
    // 0, 90, 45, 180, and 90 for the empty prediction; the zero truth is skipped.
    CHECK(normal_angle_error_degrees(pred, truth) == doctest::Approx((0 + 90 + 45 + 180 + 90) / 5.0).epsilon(1e-12));
    ImageT<uint8_t> mask(6, 1, 1, 1);
    mask.data[3] = 0;
    CHECK(normal_angle_error_degrees(pred, truth, &mask) == doctest::Approx((0 + 90 + 45 + 90) / 4.0).epsilon(1e-12));
    pred.at(1, 0, 0) = NAN;  // a non-finite prediction is skipped
    CHECK(normal_angle_error_degrees(pred, truth, &mask) == doctest::Approx((0 + 45 + 90) / 3.0).epsilon(1e-12));
}

TEST_CASE("normal_angle_error_degrees equals acos of normalized dots on random maps") {
    for (uint64_t seed : {5u, 6u, 7u}) {
        synth::Rng rng(seed);
        const int w = 11 + rng.index(30), h = 7 + rng.index(30);
        const ImageF truth = random_map(rng, w, h, 3, -1, 1), pred = random_map(rng, w, h, 3, -2, 2);
        double sum = 0;
        for (size_t i = 0; i < truth.num_pixels(); ++i) {
            const Vec3d a{truth.data[3 * i], truth.data[3 * i + 1], truth.data[3 * i + 2]};
            const Vec3d b{pred.data[3 * i], pred.data[3 * i + 1], pred.data[3 * i + 2]};
            sum += std::acos(std::clamp(dot(normalized(a), normalized(b)), -1.0, 1.0)) * 180.0 / kPi;
        }
        const double expected = sum / double(truth.num_pixels());
        CHECK(expected > 60.0);  // random directions: ~90 degrees
        CHECK(normal_angle_error_degrees(pred, truth) == doctest::Approx(expected).epsilon(1e-9));
        // Small rotations: the error is the rotation angle.
        ImageF rotated = truth;
        const double angle = rng.uniform(0.001, 0.01);
        for (size_t i = 0; i < truth.num_pixels(); ++i) {
            const Vec3d a = normalized(Vec3d{truth.data[3 * i], truth.data[3 * i + 1], truth.data[3 * i + 2]});
            const Vec3d axis = normalized(cross(a, random_direction(rng)));
            const Vec3d r = std::cos(angle) * a + std::sin(angle) * cross(axis, a);
            for (int c = 0; c < 3; ++c) rotated.data[3 * i + size_t(c)] = float(r[c] * 2.5);
        }
        CHECK(normal_angle_error_degrees(rotated, truth) == doctest::Approx(angle * 180.0 / kPi).epsilon(1e-3));
    }
}

// ---- nearest distances and F-score -------------------------------------------------------------

TEST_CASE("nearest_distances equals brute force, outliers and empty regions included") {
    for (uint64_t seed : {11u, 12u, 13u, 14u, 15u}) {
        synth::Rng rng(seed);
        std::vector<Vec3f> reference, queries;
        // Two tight clusters far apart (most of the bounding box is empty), a line of points,
        // exact duplicates, and a few far outliers.
        for (int i = 0; i < 700; ++i) reference.push_back(random_point(rng, -0.1, 0.1));
        for (int i = 0; i < 500; ++i) {
            Vec3f p = random_point(rng, -0.05, 0.05);
            reference.push_back({p.x + 30.f, p.y - 20.f, p.z + 5.f});
        }
        for (int i = 0; i < 100; ++i) reference.push_back({float(i) * 0.1f, 3.f, -2.f});
        // A flat patch with queries hovering over it (every split of it is along the patch).
        for (int i = 0; i < 400; ++i) reference.push_back({float(rng.uniform(5, 7)), float(rng.uniform(5, 7)), 0.5f});
        for (int i = 0; i < 100; ++i)
            queries.push_back({float(rng.uniform(4, 8)), float(rng.uniform(4, 8)), float(rng.uniform(0.5, 3))});
        for (int i = 0; i < 50; ++i) reference.push_back(reference[size_t(rng.index(1300))]);
        reference.push_back({1e4f, -3e3f, 2e3f});
        for (int i = 0; i < 400; ++i) queries.push_back(random_point(rng, -1, 1));
        for (int i = 0; i < 300; ++i) queries.push_back(random_point(rng, -50, 50));
        for (int i = 0; i < 50; ++i) queries.push_back(reference[size_t(rng.index(int(reference.size())))]);
        for (int i = 0; i < 20; ++i) queries.push_back(random_point(rng, -1e5, 1e5));
        queries.push_back({-1e6f, 1e6f, 0.f});

        const std::vector<double> d = nearest_distances(queries, reference);
        REQUIRE(d.size() == queries.size());
        int mismatches = 0, exact_hits = 0;
        for (size_t i = 0; i < queries.size(); ++i) {
            mismatches += d[i] != brute_nearest(queries[i], reference);
            exact_hits += d[i] == 0.0;
        }
        CHECK(mismatches == 0);
        CHECK(exact_hits >= 50);

        // A single reference point, and the reverse direction.
        const std::vector<Vec3f> one{random_point(rng, -5, 5)};
        const std::vector<double> d1 = nearest_distances(queries, one);
        for (size_t i = 0; i < queries.size(); i += 37) CHECK(d1[i] == brute_nearest(queries[i], one));
        const std::vector<double> back = nearest_distances(reference, queries);
        mismatches = 0;
        for (size_t i = 0; i < reference.size(); ++i) mismatches += back[i] != brute_nearest(reference[i], queries);
        CHECK(mismatches == 0);
    }
    CHECK(nearest_distances({}, {Vec3f{0, 0, 0}}).empty());
}

TEST_CASE("surface_distance of identical sets and of shifted sets with known distances") {
    synth::Rng rng(21);
    std::vector<Vec3f> lattice;
    for (int x = 0; x < 10; ++x)
        for (int y = 0; y < 10; ++y)
            for (int z = 0; z < 10; ++z) lattice.push_back({float(x), float(y), float(z)});
    const SurfaceDistance same = surface_distance(lattice, lattice, 0.01);
    CHECK(same.chamfer == 0.0);
    CHECK(same.precision == 1.0);
    CHECK(same.recall == 1.0);
    CHECK(same.fscore == 1.0);
    CHECK(same.threshold == 0.01);

    // Even points move by 0.05, odd ones by 0.3, in random directions: on a unit lattice every
    // moved point stays nearest to its origin (other lattice points are >= 0.7 away), so the
    // distances are known exactly. Plus K outliers at distance exactly 100 from the corner.
    std::vector<Vec3f> moved;
    for (size_t i = 0; i < lattice.size(); ++i) {
        const Vec3d d = random_direction(rng) * (i % 2 == 0 ? 0.05 : 0.3);
        moved.push_back(Vec3f(Vec3d(lattice[i]) + d));
    }
    const int K = 25;
    for (int k = 0; k < K; ++k) moved.push_back({109.f, 0.f, 0.f});
    const SurfaceDistance s = surface_distance(moved, lattice, 0.1);
    const double n = double(lattice.size());
    const double accuracy = (500 * 0.05 + 500 * 0.3 + K * 100.0) / (n + K);
    const double completeness = (0.05 + 0.3) / 2;
    // Float coordinates put each distance within ~1e-6 of its exact value.
    CHECK(s.accuracy == doctest::Approx(accuracy).epsilon(1e-5));
    CHECK(s.completeness == doctest::Approx(completeness).epsilon(1e-5));
    CHECK(s.chamfer == doctest::Approx(0.5 * (accuracy + completeness)).epsilon(1e-5));
    const double precision = 500 / (n + K), recall = 0.5;
    CHECK(s.precision == doctest::Approx(precision).epsilon(1e-12));
    CHECK(s.recall == doctest::Approx(recall).epsilon(1e-12));
    CHECK(s.fscore == doctest::Approx(2 * precision * recall / (precision + recall)).epsilon(1e-12));
    // A threshold below every distance: nothing is close.
    const SurfaceDistance none = surface_distance(moved, lattice, 0.04);
    CHECK(none.precision == 0.0);
    CHECK(none.recall == 0.0);
    CHECK(none.fscore == 0.0);
}

TEST_CASE("surface_distance matches brute force on random sets") {
    for (uint64_t seed : {31u, 32u, 33u}) {
        synth::Rng rng(seed);
        std::vector<Vec3f> a, b;
        for (int i = 0; i < 600; ++i) a.push_back(random_point(rng, 0, 1));
        for (int i = 0; i < 450; ++i) b.push_back(random_point(rng, 0.2, 1.3));
        b.push_back({8.f, 8.f, 8.f});
        const double threshold = 0.08 + 0.04 * rng.uniform();
        double acc = 0, comp = 0;
        int prec = 0, rec = 0;
        for (const Vec3f& p : a) {
            const double d = brute_nearest(p, b);
            acc += d;
            prec += d < threshold;
        }
        for (const Vec3f& p : b) {
            const double d = brute_nearest(p, a);
            comp += d;
            rec += d < threshold;
        }
        const SurfaceDistance s = surface_distance(a, b, threshold);
        CHECK(s.accuracy == doctest::Approx(acc / double(a.size())).epsilon(1e-12));
        CHECK(s.completeness == doctest::Approx(comp / double(b.size())).epsilon(1e-12));
        CHECK(s.precision == double(prec) / double(a.size()));
        CHECK(s.recall == double(rec) / double(b.size()));
        CHECK(s.precision > 0.05);
        CHECK(s.recall > 0.05);
    }
}

TEST_CASE("surface_distance argument errors") {
    const std::vector<Vec3f> a{{0, 0, 0}}, empty;
    LANGSVR_CHECK_ERROR_CONTAINS(surface_distance(a, empty, 0.1), "empty");
    LANGSVR_CHECK_ERROR_CONTAINS(surface_distance(empty, a, 0.1), "empty");
    LANGSVR_CHECK_ERROR_CONTAINS(surface_distance(a, a, 0.0), "threshold");
    LANGSVR_CHECK_ERROR_CONTAINS(surface_distance(a, a, NAN), "threshold");
    const std::vector<Vec3f> bad{{0, 0, 0}, {0, NAN, 0}};
    LANGSVR_CHECK_ERROR_CONTAINS(surface_distance(a, bad, 0.1), "point 1 is not finite");
    LANGSVR_CHECK_ERROR_CONTAINS(nearest_distances(bad, a), "query point 1");
}

// ---- mesh sampling -----------------------------------------------------------------------------

TEST_CASE("sample_mesh_surface puts samples on the triangles, deterministically") {
    for (uint64_t seed : {41u, 42u, 43u}) {
        synth::Rng rng(seed);
        TriangleMesh mesh;
        for (int i = 0; i < 30; ++i) mesh.positions.push_back(random_point(rng, -2, 2));
        for (int t = 0; t < 20; ++t)
            for (int k = 0; k < 3; ++k) mesh.indices.push_back(uint32_t(rng.index(30)));
        const std::vector<Vec3f> samples = sample_mesh_surface(mesh, 2000, seed);
        REQUIRE(samples.size() == 2000);
        int off = 0;
        for (const Vec3f& s : samples) {
            // On some triangle: within 1e-5 of its plane and not more than 1e-5 outside any edge.
            bool on = false;
            for (size_t t = 0; t < mesh.num_triangles() && !on; ++t) {
                const std::array<Vec3d, 3> v{Vec3d(mesh.positions[mesh.indices[3 * t]]),
                                             Vec3d(mesh.positions[mesh.indices[3 * t + 1]]),
                                             Vec3d(mesh.positions[mesh.indices[3 * t + 2]])};
                const Vec3d n = cross(v[1] - v[0], v[2] - v[0]);
                if (norm(n) < 1e-9) continue;
                const Vec3d unit = normalized(n);
                if (std::abs(dot(Vec3d(s) - v[0], unit)) > 1e-5) continue;
                on = true;
                for (int k = 0; k < 3; ++k) {
                    const Vec3d e = v[size_t((k + 1) % 3)] - v[size_t(k)];
                    on = on && dot(cross(e, Vec3d(s) - v[size_t(k)]), unit) / norm(e) >= -1e-5;
                }
            }
            off += !on;
        }
        CHECK(off == 0);
        CHECK(same_points(sample_mesh_surface(mesh, 2000, seed), samples));
        CHECK(!same_points(sample_mesh_surface(mesh, 2000, seed + 100), samples));
        CHECK(sample_mesh_surface(mesh, 0, seed).empty());
    }
}

TEST_CASE("sample_mesh_surface weights triangles by area and is uniform inside them") {
    // Areas 1 and 99 (far apart), plus a degenerate triangle that must never be chosen.
    TriangleMesh mesh;
    const double small = std::sqrt(2.0), big = std::sqrt(2.0 * 99.0);
    mesh.positions = {{0, 0, 0}, {float(small), 0, 0}, {0, float(small), 0},
                      {10, 0, 0}, {10, float(big), 0}, {10, 0, float(big)},
                      {-5, 0, 0}, {-4, 1, 1}, {-3, 2, 2}};
    mesh.indices = {0, 1, 2, 6, 7, 8, 3, 4, 5};
    for (uint64_t seed : {51u, 52u, 53u}) {
        const size_t n = 200000;
        const std::vector<Vec3f> samples = sample_mesh_surface(mesh, n, seed);
        size_t on_small = 0, on_degenerate = 0, central = 0;
        double mean_y = 0, mean_z = 0;
        for (const Vec3f& s : samples) {
            if (s.x < -2) ++on_degenerate;
            if (s.x < 5) {
                ++on_small;
                continue;
            }
            mean_y += s.y;
            mean_z += s.z;
            // The middle triangle of the big one (corners at the edge midpoints) has 1/4 of its area.
            const double y = s.y / big, z = s.z / big;
            if (y <= 0.5 && z <= 0.5 && y + z >= 0.5) ++central;
        }
        const double p = 0.01, sigma = std::sqrt(p * (1 - p) / double(n));
        CHECK(on_degenerate == 0);
        CHECK(std::abs(double(on_small) / double(n) - p) < 5 * sigma);
        const double n_big = double(n - on_small);
        CHECK(std::abs(central / n_big - 0.25) < 5 * std::sqrt(0.25 * 0.75 / n_big));
        // The centroid of the big triangle is at (big / 3, big / 3); the std of y is big / sqrt(18).
        CHECK(std::abs(mean_y / n_big - big / 3) < 5 * big / std::sqrt(18.0 * n_big));
        CHECK(std::abs(mean_z / n_big - big / 3) < 5 * big / std::sqrt(18.0 * n_big));
    }
}

TEST_CASE("sample_mesh_surface argument errors") {
    TriangleMesh mesh;
    mesh.positions = {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}};
    mesh.indices = {0, 1, 2};
    LANGSVR_CHECK_ERROR_CONTAINS(sample_mesh_surface(mesh, 10, 1), "no triangle of positive area");
    CHECK(sample_mesh_surface(mesh, 0, 1).empty());
    mesh.indices = {0, 1, 3};
    LANGSVR_CHECK_ERROR_CONTAINS(sample_mesh_surface(mesh, 10, 1), "uses vertex 3 of 3");
    mesh.indices = {0, 1};
    LANGSVR_CHECK_ERROR_CONTAINS(sample_mesh_surface(mesh, 10, 1), "multiple of 3");
}

// ---- analytic reference surface ----------------------------------------------------------------

TEST_CASE("sample_visible_surface points lie on the surfaces the cameras see") {
    for (uint64_t seed : {61u, 62u}) {
        const synth::ProceduralScene scene(seed);
        synth::SynthOptions options;
        options.seed = seed;
        options.num_views = 4;
        options.num_eval_views = 0;
        options.width = 40;
        options.height = 30;
        const std::vector<Camera> cameras = synth::make_synth_cameras(options, scene);
        REQUIRE(cameras.size() == 4);
        const int stride = 3;
        const std::vector<Vec3f> samples = sample_visible_surface(scene, cameras, stride);
        // The room is closed: every ray hits, so every stride-th pixel gives a sample.
        CHECK(samples.size() == cameras.size() * 14 * 10);
        // Tracing from some camera towards each sample hits that very point.
        int missed = 0;
        for (const Vec3f& s : samples) {
            bool seen = false;
            for (const Camera& c : cameras) {
                const auto hit = scene.trace(c.position, Vec3d(s) - c.position);
                if (hit && norm(hit->position - Vec3d(s)) < 1e-5) seen = true;
            }
            missed += !seen;
        }
        CHECK(missed == 0);
        // The first camera's first row, pixel by pixel.
        const Camera& c0 = cameras[0];
        for (int i = 0; i < 14; ++i) {
            const Vec3d dir = c0.to_world_direction(c0.camera_direction(i * stride + 0.5, 0.5));
            const auto hit = scene.trace(c0.position, dir);
            REQUIRE(hit);
            CHECK(norm(Vec3d(samples[size_t(i)]) - hit->position) < 1e-5);
        }

        // Thinning: one sample per cell, and every dropped sample has a kept one in its cell.
        const double spacing = 0.2;
        const std::vector<Vec3f> thin = sample_visible_surface(scene, cameras, stride, spacing);
        CHECK(thin.size() < samples.size());
        CHECK(thin.size() > 20);
        auto cell = [&](const Vec3f& p) {
            return std::array<int64_t, 3>{int64_t(std::floor(p.x / spacing)), int64_t(std::floor(p.y / spacing)),
                                          int64_t(std::floor(p.z / spacing))};
        };
        std::set<std::array<int64_t, 3>> kept;
        for (const Vec3f& p : thin) kept.insert(cell(p));
        CHECK(kept.size() == thin.size());
        int uncovered = 0;
        for (const Vec3f& p : samples) uncovered += kept.count(cell(p)) == 0;
        CHECK(uncovered == 0);
        CHECK(same_points({thin[0]}, {samples[0]}));
    }
    const synth::ProceduralScene scene(1);
    LANGSVR_CHECK_ERROR_CONTAINS(sample_visible_surface(scene, {}, 0), "stride");
    LANGSVR_CHECK_ERROR_CONTAINS(sample_visible_surface(scene, {}, 1, -1.0), "min_spacing");
    CHECK(sample_visible_surface(scene, {}, 1).empty());
    Camera bad;
    LANGSVR_CHECK_ERROR_CONTAINS(sample_visible_surface(scene, {bad}, 1), "camera 0");
}
