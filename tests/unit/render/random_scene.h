// SPDX-License-Identifier: Apache-2.0
// Fresh random voxel scenes for rasterizer tests: mixed levels, holes, random parameters.
#pragma once

#include <random>
#include <vector>

#include "langsvr/camera.h"
#include "langsvr/grid/voxel_scene.h"
#include "langsvr/render/rasterizer.h"

namespace langsvr::test {

/// Parameters in double precision for one grid.
struct RandomParams {
    std::vector<double> density, sh, feature, confidence;
    int feature_dim = 0;
    raster::SceneParams<double> view() const {
        return {density.data(), sh.data(), feature.data(), feature_dim, confidence.data()};
    }
};

/// A grid over the unit cube at `base_level`, with a random fifth of the voxels subdivided and
/// a random tenth removed, so levels mix and the ray meets gaps.
inline Grid random_grid(std::mt19937_64& rng, int base_level = 2) {
    VoxelScene scene;
    scene.grid = Grid::dense({0, 0, 0}, 1.0, base_level);
    reset_fields(scene, 0);
    std::bernoulli_distribution split(0.2), drop(0.1);
    std::vector<uint8_t> mask(scene.num_voxels());
    for (auto& m : mask) m = split(rng);
    subdivide_voxels(scene, mask);
    std::vector<uint8_t> keep(scene.num_voxels());
    for (auto& k : keep) k = !drop(rng);
    prune_voxels(scene, keep);
    return scene.grid;
}

inline RandomParams random_params(std::mt19937_64& rng, const Grid& grid, int feature_dim, double density_lo = -3.0,
                                  double density_hi = 2.5) {
    RandomParams p;
    p.feature_dim = feature_dim;
    std::uniform_real_distribution<double> dens(density_lo, density_hi), small(-0.12, 0.12), unit(-1, 1);
    p.density.resize(grid.num_points());
    for (auto& d : p.density) d = dens(rng);
    p.sh.resize(grid.num_voxels() * 48);
    for (auto& s : p.sh) s = small(rng);
    p.feature.resize(grid.num_voxels() * size_t(feature_dim));
    for (auto& f : p.feature) f = unit(rng);
    p.confidence.resize(grid.num_voxels());
    for (auto& c : p.confidence) c = unit(rng);
    return p;
}

/// A camera at distance `dist` from the origin in a random direction, looking at a random point
/// near the centre.
inline Camera random_camera(std::mt19937_64& rng, int width, int height, double dist = 2.2) {
    std::normal_distribution<double> g(0, 1);
    Vec3d dir{g(rng), g(rng), g(rng)};
    dir = normalized(dir);
    std::uniform_real_distribution<double> jitter(-0.1, 0.1);
    const Vec3d target{jitter(rng), jitter(rng), jitter(rng)};
    return Camera::look_at(dir * dist, target, {0, 0, 1}, width, height, 0.9);
}

}  // namespace langsvr::test
