// SPDX-License-Identifier: Apache-2.0
#include "langsvr/grid/octree_grid.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <numeric>

#include "langsvr/util/parallel.h"
#include "langsvr/util/radix_sort.h"

namespace langsvr {

Vec3d Grid::voxel_min(size_t v) const {
    uint32_t i, j, k;
    ijk_from_path(paths[v], levels[v], i, j, k);
    const double s = voxel_size(v);
    return scene_min() + Vec3d{i * s, j * s, k * s};
}

Vec3d Grid::point_position(size_t p) const {
    uint32_t x, y, z;
    unpack_corner_key(point_keys[p], x, y, z);
    const double s = extent / double(1u << kMaxLevel);
    return scene_min() + Vec3d{x * s, y * s, z * s};
}

namespace {

/// The level-16 path of the finest cell containing p (local coordinates in [0, 1]^3), or false
/// when p is outside the scene cube.
bool finest_path(Vec3d local, uint64_t& target) {
    if (!(local.x >= 0 && local.y >= 0 && local.z >= 0 && local.x <= 1 && local.y <= 1 && local.z <= 1)) return false;
    const double cells = double(1u << kMaxLevel);
    auto cell = [&](double u) { return uint32_t(std::min(cells - 1, std::floor(u * cells))); };
    target = path_from_ijk(cell(local.x), cell(local.y), cell(local.z), kMaxLevel);
    return true;
}

}  // namespace

int64_t Grid::locate(Vec3d p) const {
    uint64_t target;
    if (paths.empty() || !finest_path((p - scene_min()) / extent, target)) return -1;
    // The containing leaf, if any, is the last one whose path is <= target.
    auto it = std::upper_bound(paths.begin(), paths.end(), target);
    if (it == paths.begin()) return -1;
    const size_t v = size_t(it - paths.begin()) - 1;
    const int shift = 3 * (kMaxLevel - levels[v]);
    return (target >> shift) == (paths[v] >> shift) ? int64_t(v) : -1;
}

int64_t Grid::locate_in(const std::vector<uint32_t>& subset, Vec3d p) const {
    uint64_t target;
    if (subset.empty() || !finest_path((p - scene_min()) / extent, target)) return -1;
    // Leaves never overlap: no other leaf's path lies between the containing leaf's and target,
    // so the last subset member <= target is that leaf whenever the subset holds it.
    auto it = std::upper_bound(subset.begin(), subset.end(), target,
                               [&](uint64_t t, uint32_t v) { return t < paths[v]; });
    if (it == subset.begin()) return -1;
    const uint32_t v = *(it - 1);
    const int shift = 3 * (kMaxLevel - levels[v]);
    return (target >> shift) == (paths[v] >> shift) ? int64_t(it - 1 - subset.begin()) : -1;
}

void Grid::assign(std::vector<uint64_t> new_paths, std::vector<uint8_t> new_levels, std::vector<uint32_t>* order_out) {
    if (new_paths.size() != new_levels.size())
        throw Error(Status::internal, "Grid::assign: paths and levels differ in length");
    std::vector<uint32_t> order(new_paths.size());
    std::iota(order.begin(), order.end(), 0u);
    // Prune and subdivide hand their voxels over in path order already: no sort needed then.
    if (std::is_sorted(new_paths.begin(), new_paths.end())) {
        levels = std::move(new_levels);
    } else {
        radix_sort_pairs(new_paths, order);
        levels.resize(order.size());
        for (size_t n = 0; n < order.size(); ++n) levels[n] = new_levels[order[n]];
    }
    paths = std::move(new_paths);
    if (order_out) *order_out = std::move(order);
    rebuild_corners();
}

void Grid::rebuild_corners() {
    const size_t n = paths.size();
    if (n > size_t(UINT32_MAX) / 8)
        throw Error(Status::out_of_memory, fmt::format("grid: {} voxels; corner slots are numbered in 32 bits (at most 536870911 voxels)", n));
    std::vector<uint64_t> keys(n * 8);
    parallel_for(n, [&](size_t v, int) {
        uint32_t i, j, k;
        ijk_from_path(paths[v], levels[v], i, j, k);
        const int shift = kMaxLevel - levels[v];
        for (uint32_t c = 0; c < 8; ++c) {
            keys[v * 8 + c] = pack_corner_key((i + ((c >> 2) & 1)) << shift, (j + ((c >> 1) & 1)) << shift,
                                              (k + (c & 1)) << shift);
        }
    }, 4096);
    // Sorting the keys with their slots numbers the unique points in key order in one pass.
    std::vector<uint32_t> slot(n * 8);
    std::iota(slot.begin(), slot.end(), 0u);
    radix_sort_pairs(keys, slot);
    point_keys.clear();
    corners.resize(n * 8);
    for (size_t e = 0; e < keys.size(); ++e) {
        if (e == 0 || keys[e] != keys[e - 1]) point_keys.push_back(keys[e]);
        corners[slot[e]] = uint32_t(point_keys.size() - 1);
    }
    point_keys.shrink_to_fit();
}

void Grid::check_invariants() const {
    const size_t n = paths.size();
    if (levels.size() != n || corners.size() != n * 8)
        throw Error(Status::internal, "grid: table sizes disagree");
    for (size_t v = 0; v < n; ++v) {
        if (levels[v] < 1 || levels[v] > kMaxLevel)
            throw Error(Status::internal, fmt::format("grid: voxel {} has invalid level {}", v, int(levels[v])));
        const int shift = 3 * (kMaxLevel - levels[v]);
        if (shift < 64 && shift > 0 && (paths[v] & ((uint64_t(1) << shift) - 1)) != 0)
            throw Error(Status::internal, fmt::format("grid: voxel {} has bits below its level", v));
        if (v + 1 < n) {
            if (paths[v + 1] <= paths[v]) throw Error(Status::internal, "grid: paths not strictly sorted");
            // Leaf v covers [path, path + 8^(16-level)); the next leaf must start after it.
            const uint64_t end = paths[v] + (uint64_t(1) << shift);
            if (paths[v + 1] < end) throw Error(Status::internal, fmt::format("grid: voxels {} and {} overlap", v, v + 1));
        }
        for (int c = 0; c < 8; ++c)
            if (corners[v * 8 + c] >= point_keys.size()) throw Error(Status::internal, "grid: corner index out of range");
    }
}

Grid Grid::dense(Vec3d center, double extent, int level) {
    if (level < 1 || level > 10) throw Error(Status::invalid_argument, fmt::format("dense grid: level {} out of range 1..10", level));
    Grid g;
    g.center = center;
    g.extent = extent;
    const uint32_t res = 1u << level;
    std::vector<uint64_t> p;
    p.reserve(size_t(res) * res * res);
    for (uint32_t i = 0; i < res; ++i)
        for (uint32_t j = 0; j < res; ++j)
            for (uint32_t k = 0; k < res; ++k) p.push_back(path_from_ijk(i, j, k, level));
    g.assign(std::move(p), std::vector<uint8_t>(size_t(res) * res * res, uint8_t(level)));
    return g;
}

}  // namespace langsvr
