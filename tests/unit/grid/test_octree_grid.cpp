// SPDX-License-Identifier: Apache-2.0
#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>

#include "langsvr/grid/voxel_scene.h"
#include "langsvr/render/rasterizer.h"
#include "test_support.h"

using namespace langsvr;

TEST_CASE("morton paths round-trip and order children x, y, z") {
    std::mt19937_64 rng(3);
    for (int n = 0; n < 1000; ++n) {
        const int level = 1 + int(rng() % 16);
        const uint32_t mask = (1u << level) - 1;
        const uint32_t i = uint32_t(rng()) & mask, j = uint32_t(rng()) & mask, k = uint32_t(rng()) & mask;
        uint32_t a, b, c;
        ijk_from_path(path_from_ijk(i, j, k, level), level, a, b, c);
        CHECK(a == i);
        CHECK(b == j);
        CHECK(c == k);
    }
    // Level 1: child index bits are x (bit 2), y (bit 1), z (bit 0), in bits 45..47.
    CHECK(path_from_ijk(1, 0, 0, 1) == (uint64_t(4) << 45));
    CHECK(path_from_ijk(0, 1, 0, 1) == (uint64_t(2) << 45));
    CHECK(path_from_ijk(0, 0, 1, 1) == (uint64_t(1) << 45));
    CHECK(repeat_octant(5) == 0xb6db6db6db6dull);  // 101 repeated in all 16 slots
}

TEST_CASE("dense grid shares corners and locates points") {
    const Grid g = Grid::dense({1, 2, 3}, 2.0, 3);
    g.check_invariants();
    CHECK(g.num_voxels() == 512);
    CHECK(g.num_points() == 9 * 9 * 9);
    std::mt19937_64 rng(1);
    std::uniform_real_distribution<double> u(-0.999, 0.999);
    for (int n = 0; n < 2000; ++n) {
        const Vec3d p{1 + u(rng), 2 + u(rng), 3 + u(rng)};
        const int64_t v = g.locate(p);
        REQUIRE(v >= 0);
        const Vec3d lo = g.voxel_min(size_t(v));
        const double s = g.voxel_size(size_t(v));
        CHECK(p.x >= lo.x);
        CHECK(p.x <= lo.x + s);
        CHECK(p.y >= lo.y);
        CHECK(p.z <= lo.z + s);
    }
    CHECK(g.locate({5, 5, 5}) == -1);
    // Each corner index points to the point at the voxel's corner position.
    for (size_t v = 0; v < g.num_voxels(); v += 37)
        for (int c = 0; c < 8; ++c) {
            const Vec3d expect = g.voxel_min(v) + Vec3d{double((c >> 2) & 1), double((c >> 1) & 1), double(c & 1)} * g.voxel_size(v);
            const Vec3d got = g.point_position(g.corners[v * 8 + c]);
            CHECK(norm(expect - got) < 1e-12);
        }
}

TEST_CASE("subdivision keeps leaves disjoint and the density field unchanged") {
    std::mt19937_64 rng(7);
    VoxelScene scene;
    scene.grid = Grid::dense({0, 0, 0}, 1.0, 2);
    reset_fields(scene, 4);
    std::uniform_real_distribution<float> u(-3, 3);
    for (auto& d : scene.fields.density) d = u(rng);
    for (size_t v = 0; v < scene.num_voxels(); ++v) scene.fields.sh[v * 48] = float(v);
    // Record the trilinear field at random points before subdividing.
    auto field_at = [&](const VoxelScene& s, Vec3d p) {
        const int64_t v = s.grid.locate(p);
        REQUIRE(v >= 0);
        const Vec3d lo = s.grid.voxel_min(size_t(v));
        const double sz = s.grid.voxel_size(size_t(v));
        const Vec3d t = (p - lo) / sz;
        double val = 0;
        for (int c = 0; c < 8; ++c) {
            const double w = (((c >> 2) & 1) ? t.x : 1 - t.x) * (((c >> 1) & 1) ? t.y : 1 - t.y) * ((c & 1) ? t.z : 1 - t.z);
            val += w * s.fields.density[s.grid.corners[size_t(v) * 8 + c]];
        }
        return val;
    };
    std::vector<Vec3d> probes;
    std::vector<double> before;
    std::vector<float> owner_sh;
    std::uniform_real_distribution<double> up(-0.49, 0.49);
    for (int n = 0; n < 500; ++n) {
        probes.push_back({up(rng), up(rng), up(rng)});
        before.push_back(field_at(scene, probes.back()));
        owner_sh.push_back(scene.fields.sh[size_t(scene.grid.locate(probes.back())) * 48]);
    }
    // Subdividing every voxel keeps a conforming grid: the field must be exactly preserved.
    subdivide_voxels(scene, std::vector<uint8_t>(scene.num_voxels(), 1));
    scene.check_invariants();
    CHECK(scene.num_voxels() == 512);
    for (size_t n = 0; n < probes.size(); ++n) {
        CHECK(field_at(scene, probes[n]) == doctest::Approx(before[n]).epsilon(1e-5));
        CHECK(scene.fields.sh[size_t(scene.grid.locate(probes[n])) * 48] == owner_sh[n]);  // children inherit SH
    }
    // Partial subdivision: leaves stay disjoint and levels mix.
    std::vector<uint8_t> mask(scene.num_voxels(), 0);
    for (size_t v = 0; v < mask.size(); v += 5) mask[v] = 1;
    subdivide_voxels(scene, mask);
    scene.check_invariants();
    CHECK(scene.num_voxels() == 512 + 7 * ((512 + 4) / 5));
}

TEST_CASE("pruning removes voxels and their unused points") {
    VoxelScene scene;
    scene.grid = Grid::dense({0, 0, 0}, 1.0, 2);
    reset_fields(scene, 2);
    for (size_t p = 0; p < scene.fields.density.size(); ++p) scene.fields.density[p] = float(p % 13);
    std::vector<uint8_t> keep(scene.num_voxels(), 0);
    keep[0] = 1;
    keep[63] = 1;
    const Vec3d p0 = scene.grid.voxel_center(0), p63 = scene.grid.voxel_center(63);
    const float d0 = scene.fields.density[scene.grid.corners[3]];
    const Vec3d corner3 = scene.grid.point_position(scene.grid.corners[3]);
    prune_voxels(scene, keep);
    scene.check_invariants();
    CHECK(scene.num_voxels() == 2);
    CHECK(scene.grid.num_points() == 16);
    CHECK(scene.grid.locate(p0) >= 0);
    CHECK(scene.grid.locate(p63) >= 0);
    CHECK(scene.grid.locate({0.1, -0.3, 0.2}) == -1);
    const int64_t v = scene.grid.locate(p0);
    CHECK(norm(scene.grid.point_position(scene.grid.corners[size_t(v) * 8 + 3]) - corner3) < 1e-12);
    CHECK(scene.fields.density[scene.grid.corners[size_t(v) * 8 + 3]] == d0);
}

TEST_CASE("initialization: bounded block and unbounded background shells") {
    std::vector<Camera> cams;
    for (int i = 0; i < 8; ++i) {
        const double a = i * 0.785;
        cams.push_back(Camera::look_at({3 * std::cos(a), 3 * std::sin(a), 1}, {0, 0, 0}, {0, 0, 1}, 64, 48, 1.0));
    }
    SceneBounds b;
    b.radius = 1.0;
    GridInitOptions bounded;
    bounded.init_level = 4;
    const VoxelScene s1 = initialize_scene(b, cams, bounded);
    s1.check_invariants();
    CHECK(s1.grid.extent == doctest::Approx(2.0));
    CHECK(s1.num_voxels() <= 4096);
    CHECK(s1.num_voxels() > 3000);  // almost all of the block is seen
    CHECK_FALSE(s1.unbounded);

    GridInitOptions unbounded = bounded;
    unbounded.background_levels = 3;
    const VoxelScene s2 = initialize_scene(b, cams, unbounded);
    s2.check_invariants();
    CHECK(s2.unbounded);
    CHECK(s2.grid.extent == doctest::Approx(16.0));
    size_t inside = 0, outside = 0;
    for (size_t v = 0; v < s2.num_voxels(); ++v) {
        const Vec3d c = s2.grid.voxel_center(v);
        (std::max({std::abs(c.x), std::abs(c.y), std::abs(c.z)}) < 1.0 ? inside : outside) += 1;
    }
    CHECK(inside == s1.num_voxels());
    CHECK(outside > inside);  // background refined towards ~2x the inside count
    CHECK(outside < 3 * inside);
    // Every camera centre lies inside some leaf of the unbounded grid (cameras sit in the shells).
    for (const Camera& c : cams) CHECK(s2.grid.locate(c.position) >= 0);
}

TEST_CASE("Grid::assign of shuffled mixed-level leaves: sorted paths and the reference corner numbering") {
    std::random_device rd;
    const uint32_t seed = rd();
    INFO("seed " << seed);
    std::mt19937_64 rng(seed);
    // Random disjoint leaves: a dense level-3 block with random cells split once or twice.
    Grid g = Grid::dense({0, 0, 0}, 2.0, 3);
    std::vector<uint64_t> paths;
    std::vector<uint8_t> levels;
    for (size_t v = 0; v < g.num_voxels(); ++v) {
        const int splits = int(rng() % 3);
        if (splits == 0) {
            paths.push_back(g.paths[v]);
            levels.push_back(g.levels[v]);
            continue;
        }
        const int level = g.levels[v] + splits;
        const uint64_t children = uint64_t(1) << (3 * splits);
        for (uint64_t c = 0; c < children; ++c) {
            paths.push_back(g.paths[v] | (c << (3 * (kMaxLevel - level))));
            levels.push_back(uint8_t(level));
        }
    }
    std::vector<size_t> perm(paths.size());
    std::iota(perm.begin(), perm.end(), size_t(0));
    std::shuffle(perm.begin(), perm.end(), rng);
    std::vector<uint64_t> shuffled_paths;
    std::vector<uint8_t> shuffled_levels;
    for (size_t i : perm) {
        shuffled_paths.push_back(paths[i]);
        shuffled_levels.push_back(levels[i]);
    }
    Grid h;
    h.center = g.center;
    h.extent = g.extent;
    std::vector<uint32_t> order;
    h.assign(shuffled_paths, shuffled_levels, &order);
    h.check_invariants();
    REQUIRE(h.num_voxels() == paths.size());
    for (size_t n = 0; n < order.size(); ++n) CHECK(h.paths[n] == shuffled_paths[order[n]]);
    CHECK(std::is_sorted(h.paths.begin(), h.paths.end()));
    // The reference numbering: the sorted unique corner keys, each slot the index of its key.
    std::vector<uint64_t> keys;
    for (size_t v = 0; v < h.num_voxels(); ++v) {
        uint32_t i, j, k;
        ijk_from_path(h.paths[v], h.levels[v], i, j, k);
        const int shift = kMaxLevel - h.levels[v];
        for (uint32_t c = 0; c < 8; ++c)
            keys.push_back(pack_corner_key((i + ((c >> 2) & 1)) << shift, (j + ((c >> 1) & 1)) << shift, (k + (c & 1)) << shift));
    }
    std::vector<uint64_t> unique_keys = keys;
    std::sort(unique_keys.begin(), unique_keys.end());
    unique_keys.erase(std::unique(unique_keys.begin(), unique_keys.end()), unique_keys.end());
    CHECK(h.point_keys == unique_keys);
    REQUIRE(h.corners.size() == keys.size());
    size_t wrong = 0;
    for (size_t e = 0; e < keys.size(); ++e)
        wrong += h.corners[e] != uint32_t(std::lower_bound(unique_keys.begin(), unique_keys.end(), keys[e]) - unique_keys.begin());
    CHECK(wrong == 0);
}

TEST_CASE("Grid::locate_in finds what locate finds, among a subset of the leaves") {
    const uint32_t seed = std::random_device{}();
    INFO("seed " << seed);
    std::mt19937_64 rng(seed);
    VoxelScene scene;
    scene.grid = Grid::dense({0.2, -0.1, 0.3}, 2.0, 3);
    reset_fields(scene, 0);
    // Mixed levels with gaps: subdivide some voxels twice over, then prune some.
    for (int round = 0; round < 2; ++round) {
        std::vector<uint8_t> mask(scene.num_voxels());
        for (auto& m : mask) m = rng() % 4 == 0;
        subdivide_voxels(scene, mask);
    }
    std::vector<uint8_t> keep(scene.num_voxels());
    for (auto& k : keep) k = rng() % 6 != 0;
    prune_voxels(scene, keep);
    const Grid& g = scene.grid;
    for (int trial = 0; trial < 4; ++trial) {
        std::vector<uint32_t> subset;  // ascending, as locate_in requires
        const unsigned every = 1 + unsigned(rng() % 7);
        for (uint32_t v = 0; v < g.num_voxels(); ++v)
            if (rng() % every == 0) subset.push_back(v);
        std::uniform_real_distribution<double> u(-1.2, 1.2);  // partly outside the scene cube
        size_t found = 0;
        for (int n = 0; n < 3000; ++n) {
            // Random points, and points just outside random voxels (as the instance probes use).
            Vec3d p{g.center.x + u(rng), g.center.y + u(rng), g.center.z + u(rng)};
            if (n % 2) {
                const size_t v = size_t(rng() % g.num_voxels());
                p = g.voxel_center(v) + Vec3d{double(int(rng() % 3) - 1), double(int(rng() % 3) - 1), double(int(rng() % 3) - 1)} *
                                            (0.5 * g.voxel_size(v) + 1e-6 * g.extent);
            }
            const int64_t leaf = g.locate(p);
            int64_t expected = -1;
            if (leaf >= 0) {
                const auto it = std::lower_bound(subset.begin(), subset.end(), uint32_t(leaf));
                if (it != subset.end() && int64_t(*it) == leaf) expected = int64_t(it - subset.begin());
            }
            const int64_t got = g.locate_in(subset, p);
            INFO("trial ", trial, " point ", n);
            REQUIRE(got == expected);
            found += got >= 0;
        }
        CHECK(found > 0);
    }
    CHECK(g.locate_in({}, g.center) == -1);
}

TEST_CASE("restructure_voxels equals prune_voxels then subdivide_voxels, bit for bit") {
    const uint32_t seed = std::random_device{}();
    INFO("seed " << seed);
    std::mt19937_64 rng(seed);
    VoxelScene scene;
    scene.grid = Grid::dense({0, 0, 0}, 1.0, 3);
    reset_fields(scene, 3);
    std::uniform_real_distribution<float> u(-3, 3);
    // Mixed levels first, so that hanging corners are averaged too.
    std::vector<uint8_t> first(scene.num_voxels());
    for (auto& m : first) m = rng() % 3 == 0;
    subdivide_voxels(scene, first);
    for (auto& d : scene.fields.density) d = u(rng);
    for (auto& x : scene.fields.sh) x = u(rng);
    for (auto& x : scene.fields.feature) x = u(rng);
    for (auto& x : scene.fields.confidence) x = u(rng);
    const size_t n = scene.num_voxels();
    std::vector<uint8_t> keep(n), split(n);
    for (size_t v = 0; v < n; ++v) {
        keep[v] = rng() % 5 != 0;
        split[v] = rng() % 4 == 0;
    }
    // Sequential reference: prune, then split the kept voxels that were chosen.
    VoxelScene reference = scene;
    prune_voxels(reference, keep);
    std::vector<uint8_t> split_kept;
    for (size_t v = 0; v < n; ++v)
        if (keep[v]) split_kept.push_back(split[v]);
    subdivide_voxels(reference, split_kept);

    VoxelScene once = scene;
    restructure_voxels(once, &keep, &split);
    once.check_invariants();
    CHECK(once.grid.paths == reference.grid.paths);
    CHECK(once.grid.levels == reference.grid.levels);
    CHECK(once.grid.corners == reference.grid.corners);
    CHECK(once.grid.point_keys == reference.grid.point_keys);
    CHECK(once.fields.density == reference.fields.density);
    CHECK(once.fields.sh == reference.fields.sh);
    CHECK(once.fields.feature == reference.fields.feature);
    CHECK(once.fields.confidence == reference.fields.confidence);

    // Null masks: keep all / split none.
    VoxelScene same = scene;
    restructure_voxels(same, nullptr, nullptr);
    CHECK(same.grid.paths == scene.grid.paths);
    CHECK(same.fields.density == scene.fields.density);
    std::vector<uint8_t> wrong(n + 1, 1);
    CHECK_THROWS_AS(restructure_voxels(same, &wrong, nullptr), Error);
}
