// SPDX-License-Identifier: Apache-2.0
/// @file octree_grid.h
/// @brief The sparse-voxel grid: leaves of an implicit octree and their shared corner points.
#pragma once

#include <cstdint>
#include <vector>

#include "langsvr/grid/morton.h"
#include "langsvr/math.h"

namespace langsvr {

/// Leaves of an implicit octree inside the scene cube (centre, side `extent`). Leaves never
/// overlap and are kept sorted by path, so a point is located by binary search. Each voxel holds
/// the indices of its 8 corner points (corner slot c = dx<<2 | dy<<1 | dz); corner points are
/// deduplicated at the finest level, so neighbouring voxels of one level share them exactly.
/// Where a coarse voxel meets finer ones, the finer voxels' extra corners are free ("hanging").
class Grid {
public:
    Vec3d center{};         ///< centre of the scene cube (world units)
    double extent = 1.0;    ///< side of the scene cube
    std::vector<uint64_t> paths;    ///< [N] sorted ascending
    std::vector<uint8_t> levels;    ///< [N] 1..16
    std::vector<uint32_t> corners;  ///< [N*8] indices into point_keys
    std::vector<uint64_t> point_keys;  ///< [M] packed level-16 corner coordinates, sorted

    size_t num_voxels() const { return paths.size(); }
    size_t num_points() const { return point_keys.size(); }

    Vec3d scene_min() const { return center - Vec3d{extent, extent, extent} * 0.5; }
    double voxel_size(size_t v) const { return level_size(levels[v]); }
    double level_size(int level) const { return extent / double(uint64_t(1) << level); }
    /// Minimum corner of voxel v.
    Vec3d voxel_min(size_t v) const;
    Vec3d voxel_center(size_t v) const { return voxel_min(v) + Vec3d{1, 1, 1} * (0.5 * voxel_size(v)); }
    Vec3d point_position(size_t p) const;

    /// Index of the leaf containing world point p, or -1 if p is outside every leaf.
    int64_t locate(Vec3d p) const;
    /// locate() among a subset of the leaves, given as ascending voxel indices: the position in
    /// `subset` of the leaf containing p if that leaf is in the subset, else -1. The leaf
    /// containing p is the last one whose path is <= p's, so the search needs only the subset's
    /// paths (a small subset stays in cache).
    int64_t locate_in(const std::vector<uint32_t>& subset, Vec3d p) const;

    /// Replaces the leaves with (paths, levels) given in any order, then sorts them and rebuilds
    /// the corner tables. `order_out`, if given, receives for each new index its input index.
    void assign(std::vector<uint64_t> new_paths, std::vector<uint8_t> new_levels,
                std::vector<uint32_t>* order_out = nullptr);

    /// Throws Error(internal) if leaves overlap, are unsorted, or corner tables are inconsistent.
    void check_invariants() const;

    /// A dense block of (2^level)^3 voxels filling the whole scene cube.
    static Grid dense(Vec3d center, double extent, int level);

private:
    void rebuild_corners();
};

}  // namespace langsvr
