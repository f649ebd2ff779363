// SPDX-License-Identifier: Apache-2.0
/// @file voxel_scene.h
/// @brief The trainable scene: the grid plus its four fields in structure-of-arrays storage.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "langsvr/dataset.h"
#include "langsvr/grid/octree_grid.h"

namespace langsvr {

inline constexpr int kMaxShDegree = 3;
inline constexpr int kShCoefficients = (kMaxShDegree + 1) * (kMaxShDegree + 1);  ///< 16 per colour channel
inline constexpr int kDefaultFeatureDim = 32;
inline constexpr float kEmptyDensity = -10.0f;  ///< raw density of empty space: sigma ~ 4.5e-5

/// Per-voxel and per-corner parameters, one flat float array each.
struct Fields {
    int feature_dim = kDefaultFeatureDim;
    std::vector<float> density;     ///< [M] raw (pre-activation) density on grid points
    std::vector<float> sh;          ///< [N, 16, 3] SH coefficients, coefficient-major per voxel
    std::vector<float> feature;     ///< [N, feature_dim] language latent
    std::vector<float> confidence;  ///< [N] raw confidence (sigmoid applied after rendering)
};

struct VoxelScene {
    Grid grid;
    Fields fields;
    int active_sh_degree = kMaxShDegree;  ///< degrees above this are ignored when rendering
    bool unbounded = false;               ///< has background shells outside the main cube
    Vec3d inside_center{};                ///< the main (foreground) cube
    double inside_extent = 1.0;
    float background = -1.0f;             ///< constant background value, < 0 for none

    size_t num_voxels() const { return grid.num_voxels(); }
    /// Throws Error(internal) if field sizes disagree with the grid.
    void check_invariants() const;
};

/// Sizes all fields for the grid: density kEmptyDensity, SH for grey 0.5, features 0, confidence 0.
void reset_fields(VoxelScene& scene, int feature_dim);

/// Splits every voxel with mask[v] != 0 into its 8 children (up to level 16). Children copy the
/// parent's SH, feature and confidence; their corner densities are the parent's trilinear field
/// sampled at the child corners, so the field is unchanged where the grid stays conforming. Corner
/// values are then averaged into the rebuilt shared points, which changes the field only where a
/// new corner coincides with a finer neighbour's hanging corner.
void subdivide_voxels(VoxelScene& scene, const std::vector<uint8_t>& mask);

/// Keeps the voxels with keep[v] != 0 and drops the rest (with their corner points if unused).
void prune_voxels(VoxelScene& scene, const std::vector<uint8_t>& keep);

/// Both at once, with one grid rebuild: drops the voxels with (*keep)[v] == 0, then splits the
/// kept ones with (*split)[v] != 0 as subdivide_voxels does; a null mask keeps, or splits, none.
/// The result equals prune_voxels then subdivide_voxels (pruning leaves every kept point's
/// density unchanged), bit for bit.
void restructure_voxels(VoxelScene& scene, const std::vector<uint8_t>* keep, const std::vector<uint8_t>* split);

/// Per-voxel corner densities [N*8] gathered from the shared points.
std::vector<float> gather_corner_density(const Grid& grid, const std::vector<float>& point_density);
/// Averages per-voxel corner values [N*8] into the grid's shared points [M].
std::vector<float> average_into_points(const Grid& grid, const std::vector<float>& corner_values);

/// Main-region initialization: a dense block of (2^init_level)^3 voxels filling the inside cube
/// given by `bounds` (side 2 * radius). With `background_levels` > 0 the scene cube is
/// 2^background_levels times larger and filled with shells of background voxels whose size grows
/// with distance; those are then refined where cameras see them at high resolution, to about
/// `background_ratio` times the inside voxel count. Voxels no camera sees are dropped.
struct GridInitOptions {
    int init_level = 6;           ///< inside block is (2^init_level)^3 voxels
    int background_levels = 0;    ///< 0: bounded scene
    double background_ratio = 2.0;
    int feature_dim = kDefaultFeatureDim;
};
VoxelScene initialize_scene(const SceneBounds& bounds, const std::vector<Camera>& cameras, const GridInitOptions& options);

/// Largest screen footprint in pixels of each voxel over the cameras (0: seen by none), the
/// quantity that drives visibility filtering, background refinement and subdivision limits.
/// With `only`, voxels with (*only)[v] == 0 are skipped (0).
std::vector<float> max_screen_footprint(const Grid& grid, const std::vector<Camera>& cameras, double near_plane = 0.02,
                                        const std::vector<uint8_t>* only = nullptr);

/// The 8-bit view-independent colour of voxel v, from its SH DC term:
/// round(255 * clamp(0.5 + C0 * sh_dc, 0, 1)) per channel (NaN gives 0). Exports use it.
std::array<uint8_t, 3> voxel_base_color8(const VoxelScene& scene, size_t v);

}  // namespace langsvr
