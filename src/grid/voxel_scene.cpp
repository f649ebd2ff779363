// SPDX-License-Identifier: Apache-2.0
#include "langsvr/grid/voxel_scene.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "langsvr/render/voxel_math.h"
#include "langsvr/util/parallel.h"

namespace langsvr {

void VoxelScene::check_invariants() const {
    grid.check_invariants();
    const size_t n = grid.num_voxels();
    if (fields.density.size() != grid.num_points() || fields.sh.size() != n * kShCoefficients * 3 ||
        fields.feature.size() != n * size_t(fields.feature_dim) || fields.confidence.size() != n)
        throw Error(Status::internal, "scene: field sizes disagree with the grid");
}

void reset_fields(VoxelScene& scene, int feature_dim) {
    if (feature_dim < 0 || feature_dim > 4096)
        throw Error(Status::invalid_argument, fmt::format("feature dimension {} out of range 0..4096", feature_dim));
    const size_t n = scene.grid.num_voxels();
    scene.fields.feature_dim = feature_dim;
    scene.fields.density.assign(scene.grid.num_points(), kEmptyDensity);
    scene.fields.sh.assign(n * kShCoefficients * 3, 0.0f);  // DC 0 means colour 0.5
    scene.fields.feature.assign(n * size_t(feature_dim), 0.0f);
    scene.fields.confidence.assign(n, 0.0f);
}

std::vector<float> gather_corner_density(const Grid& grid, const std::vector<float>& point_density) {
    std::vector<float> out(grid.corners.size());
    for (size_t e = 0; e < out.size(); ++e) out[e] = point_density[grid.corners[e]];
    return out;
}

std::vector<float> average_into_points(const Grid& grid, const std::vector<float>& corner_values) {
    std::vector<double> sum(grid.num_points(), 0.0);
    std::vector<uint32_t> count(grid.num_points(), 0);
    for (size_t e = 0; e < grid.corners.size(); ++e) {
        sum[grid.corners[e]] += corner_values[e];
        count[grid.corners[e]] += 1;
    }
    std::vector<float> out(grid.num_points());
    for (size_t p = 0; p < out.size(); ++p) out[p] = count[p] ? float(sum[p] / count[p]) : kEmptyDensity;
    return out;
}

namespace {

/// Copies per-voxel rows of `stride` floats from `src` (indexed by source voxel) into a new array
/// whose row n comes from source row `source[n]`.
std::vector<float> gather_rows(const std::vector<float>& src, size_t stride, const std::vector<uint32_t>& source) {
    std::vector<float> out(source.size() * stride);
    for (size_t n = 0; n < source.size(); ++n)
        std::copy_n(src.begin() + ptrdiff_t(source[n] * stride), stride, out.begin() + ptrdiff_t(n * stride));
    return out;
}

/// The voxel list a structure change builds: per new voxel its path, level, the old voxel whose
/// per-voxel values it takes, and its 8 corner densities.
struct NewVoxels {
    std::vector<uint64_t> paths;
    std::vector<uint8_t> levels;
    std::vector<uint32_t> source;
    std::vector<float> corner_values;

    void add(uint64_t path, uint8_t level, uint32_t from, const float* corners) {
        paths.push_back(path);
        levels.push_back(level);
        source.push_back(from);
        corner_values.insert(corner_values.end(), corners, corners + 8);
    }
};

/// Rebuilds the grid from per-voxel lists and carries every field along; `source[i]` names the old
/// voxel the i-th new voxel takes its per-voxel values from, `corner_values` its 8 densities.
void rebuild_scene(VoxelScene& scene, NewVoxels nv) {
    const std::vector<uint32_t>& source = nv.source;
    const std::vector<float>& corner_values = nv.corner_values;
    std::vector<uint32_t> order;
    scene.grid.assign(std::move(nv.paths), std::move(nv.levels), &order);
    std::vector<uint32_t> sorted_source(order.size());
    std::vector<float> sorted_corners(order.size() * 8);
    for (size_t n = 0; n < order.size(); ++n) {
        sorted_source[n] = source[order[n]];
        std::copy_n(corner_values.begin() + ptrdiff_t(order[n] * 8), 8, sorted_corners.begin() + ptrdiff_t(n * 8));
    }
    Fields& f = scene.fields;
    f.sh = gather_rows(f.sh, kShCoefficients * 3, sorted_source);
    f.feature = gather_rows(f.feature, size_t(f.feature_dim), sorted_source);
    f.confidence = gather_rows(f.confidence, 1, sorted_source);
    f.density = average_into_points(scene.grid, sorted_corners);
}

}  // namespace

void subdivide_voxels(VoxelScene& scene, const std::vector<uint8_t>& mask) {
    const Grid& g = scene.grid;
    const size_t n = g.num_voxels();
    if (mask.size() != n) throw Error(Status::internal, "subdivide: mask size differs from voxel count");
    const std::vector<float> corner = gather_corner_density(g, scene.fields.density);
    NewVoxels nv;
    for (size_t v = 0; v < n; ++v) {
        const float* gc = &corner[v * 8];
        if (!mask[v] || g.levels[v] >= kMaxLevel) {
            nv.add(g.paths[v], g.levels[v], uint32_t(v), gc);
            continue;
        }
        const int child_level = g.levels[v] + 1;
        for (uint32_t c = 0; c < 8; ++c) {
            float child[8];
            // Child corner (dx,dy,dz) sits at parent-local ((cx+dx)/2, ...): sample the parent's trilinear field.
            for (uint32_t d = 0; d < 8; ++d) {
                const double u[3] = {0.5 * (((c >> 2) & 1) + ((d >> 2) & 1)), 0.5 * (((c >> 1) & 1) + ((d >> 1) & 1)),
                                     0.5 * ((c & 1) + (d & 1))};
                double value = 0;
                for (uint32_t p = 0; p < 8; ++p) {
                    const double w = (((p >> 2) & 1) ? u[0] : 1 - u[0]) * (((p >> 1) & 1) ? u[1] : 1 - u[1]) *
                                     ((p & 1) ? u[2] : 1 - u[2]);
                    value += w * gc[p];
                }
                child[d] = float(value);
            }
            nv.add(g.paths[v] | (uint64_t(c) << (3 * (kMaxLevel - child_level))), uint8_t(child_level), uint32_t(v), child);
        }
    }
    rebuild_scene(scene, std::move(nv));
}

void prune_voxels(VoxelScene& scene, const std::vector<uint8_t>& keep) {
    const Grid& g = scene.grid;
    const size_t n = g.num_voxels();
    if (keep.size() != n) throw Error(Status::internal, "prune: mask size differs from voxel count");
    const std::vector<float> corner = gather_corner_density(g, scene.fields.density);
    NewVoxels nv;
    for (size_t v = 0; v < n; ++v)
        if (keep[v]) nv.add(g.paths[v], g.levels[v], uint32_t(v), &corner[v * 8]);
    rebuild_scene(scene, std::move(nv));
}

namespace {

/// Max footprint (pixels) of cubes given by minimum corner and side over all cameras. A cube is
/// seen by a camera when part of it is in front of the near plane and its projection overlaps
/// the image; the bounding sphere keeps the test conservative.
std::vector<float> footprint_of_cubes(const std::vector<Vec3d>& mins, const std::vector<double>& sizes,
                                      const std::vector<Camera>& cameras, double near_plane) {
    std::vector<float> out(mins.size(), 0.0f);
    parallel_for(mins.size(), [&](size_t v, int) {
        const double s = sizes[v];
        const Vec3d c = mins[v] + Vec3d{s, s, s} * 0.5;
        const double radius = 0.8660254037844386 * s;
        float best = 0;
        for (const Camera& cam : cameras) {
            const Vec3d q = cam.to_camera(c);
            if (q.z + radius <= near_plane) continue;
            const double z = std::max(q.z, near_plane);
            const double u = cam.fx * q.x / z + cam.cx, w = cam.fy * q.y / z + cam.cy;
            const double r_px = radius * std::max(cam.fx, cam.fy) / z;
            const bool inside_sphere = norm(q) < radius;  // camera inside the cube's sphere: visible
            if (!inside_sphere && (u + r_px < 0 || u - r_px > cam.width || w + r_px < 0 || w - r_px > cam.height)) continue;
            best = std::max(best, float(s * std::max(cam.fx, cam.fy) / z));
        }
        out[v] = best;
    }, 1024);
    return out;
}

}  // namespace

std::vector<float> max_screen_footprint(const Grid& grid, const std::vector<Camera>& cameras, double near_plane) {
    std::vector<Vec3d> mins(grid.num_voxels());
    std::vector<double> sizes(grid.num_voxels());
    for (size_t v = 0; v < mins.size(); ++v) {
        mins[v] = grid.voxel_min(v);
        sizes[v] = grid.voxel_size(v);
    }
    return footprint_of_cubes(mins, sizes, cameras, near_plane);
}

VoxelScene initialize_scene(const SceneBounds& bounds, const std::vector<Camera>& cameras, const GridInitOptions& options) {
    const int L = options.init_level, B = options.background_levels;
    if (L < 1 || L > 9) throw Error(Status::invalid_argument, fmt::format("init_level {} out of range 1..9", L));
    if (B < 0 || B + L > kMaxLevel) throw Error(Status::invalid_argument, fmt::format("background_levels {} out of range", B));
    if (!(bounds.radius > 0) || !std::isfinite(bounds.radius))
        throw Error(Status::invalid_argument, fmt::format("scene bounds radius {} is not positive", bounds.radius));
    VoxelScene scene;
    scene.inside_center = bounds.center;
    scene.inside_extent = 2.0 * bounds.radius;
    scene.unbounded = B > 0;
    const double extent = scene.inside_extent * double(1u << B);
    const Vec3d scene_min = bounds.center - Vec3d{extent, extent, extent} * 0.5;

    std::vector<uint64_t> paths;
    std::vector<uint8_t> levels;
    // The inside cube at level B+L: its cells start at 2^(B+L-1) - 2^(L-1) on each axis.
    const int inside_level = B + L;
    const uint32_t res = 1u << L, offset = (1u << (inside_level - 1)) - (res >> 1);
    for (uint32_t i = 0; i < res; ++i)
        for (uint32_t j = 0; j < res; ++j)
            for (uint32_t k = 0; k < res; ++k) {
                paths.push_back(path_from_ijk(offset + i, offset + j, offset + k, inside_level));
                levels.push_back(uint8_t(inside_level));
            }
    const size_t num_inside = paths.size();

    // Background shells: at shell lv (1..B) the 4^3 - 2^3 = 56 voxels of level lv+1 between the
    // cube of side E/2^(lv-1) and the cube of side E/2^lv.
    std::vector<uint64_t> bg_paths;
    std::vector<uint8_t> bg_levels;
    for (int lv = 1; lv <= B; ++lv) {
        const uint32_t base = (1u << lv) - 2;
        for (uint32_t i = 0; i < 4; ++i)
            for (uint32_t j = 0; j < 4; ++j)
                for (uint32_t k = 0; k < 4; ++k) {
                    const bool inner = (i == 1 || i == 2) && (j == 1 || j == 2) && (k == 1 || k == 2);
                    if (inner) continue;
                    bg_paths.push_back(path_from_ijk(base + i, base + j, base + k, lv + 1));
                    bg_levels.push_back(uint8_t(lv + 1));
                }
    }
    auto cube_of = [&](uint64_t path, int level, Vec3d& mn, double& size) {
        uint32_t i, j, k;
        ijk_from_path(path, level, i, j, k);
        size = extent / double(1u << level);
        mn = scene_min + Vec3d{i * size, j * size, k * size};
    };
    auto footprints = [&](const std::vector<uint64_t>& p, const std::vector<uint8_t>& l) {
        std::vector<Vec3d> mins(p.size());
        std::vector<double> sizes(p.size());
        for (size_t v = 0; v < p.size(); ++v) cube_of(p[v], l[v], mins[v], sizes[v]);
        return footprint_of_cubes(mins, sizes, cameras, 0.02);
    };
    // Refine the background where it is seen at high resolution (at most 10% per round).
    const size_t target = size_t(options.background_ratio * double(num_inside));
    for (int round = 0; B > 0 && round < 64; ++round) {
        std::vector<float> fp = footprints(bg_paths, bg_levels);
        std::vector<uint64_t> kept_p;
        std::vector<uint8_t> kept_l;
        std::vector<float> kept_fp;
        for (size_t v = 0; v < bg_paths.size(); ++v)
            if (fp[v] > 0) {
                kept_p.push_back(bg_paths[v]);
                kept_l.push_back(bg_levels[v]);
                kept_fp.push_back(fp[v]);
            }
        bg_paths.swap(kept_p);
        bg_levels.swap(kept_l);
        if (bg_paths.size() >= target) break;
        const size_t budget = (target - bg_paths.size()) / 7 + 1;
        std::vector<size_t> candidates;
        for (size_t v = 0; v < bg_paths.size(); ++v)
            if (bg_levels[v] < inside_level) candidates.push_back(v);
        if (candidates.empty()) break;
        std::sort(candidates.begin(), candidates.end(), [&](size_t a, size_t b) { return kept_fp[a] > kept_fp[b]; });
        const size_t take = std::min({budget, candidates.size(), std::max<size_t>(1, candidates.size() / 10)});
        std::vector<uint8_t> split(bg_paths.size(), 0);
        for (size_t n = 0; n < take; ++n) split[candidates[n]] = 1;
        std::vector<uint64_t> next_p;
        std::vector<uint8_t> next_l;
        for (size_t v = 0; v < bg_paths.size(); ++v) {
            if (!split[v]) {
                next_p.push_back(bg_paths[v]);
                next_l.push_back(bg_levels[v]);
                continue;
            }
            const int cl = bg_levels[v] + 1;
            for (uint64_t c = 0; c < 8; ++c) {
                next_p.push_back(bg_paths[v] | (c << (3 * (kMaxLevel - cl))));
                next_l.push_back(uint8_t(cl));
            }
        }
        bg_paths.swap(next_p);
        bg_levels.swap(next_l);
    }
    paths.insert(paths.end(), bg_paths.begin(), bg_paths.end());
    levels.insert(levels.end(), bg_levels.begin(), bg_levels.end());

    // Drop what no camera sees.
    if (!cameras.empty()) {
        const std::vector<float> fp = footprints(paths, levels);
        std::vector<uint64_t> vis_p;
        std::vector<uint8_t> vis_l;
        for (size_t v = 0; v < paths.size(); ++v)
            if (fp[v] > 0) {
                vis_p.push_back(paths[v]);
                vis_l.push_back(levels[v]);
            }
        if (vis_p.empty()) throw Error(Status::invalid_argument, "scene initialization: no voxel is visible from any camera (check poses and bounds)");
        paths.swap(vis_p);
        levels.swap(vis_l);
    }
    scene.grid.center = bounds.center;
    scene.grid.extent = extent;
    scene.grid.assign(std::move(paths), std::move(levels));
    reset_fields(scene, options.feature_dim);
    return scene;
}

std::array<uint8_t, 3> voxel_base_color8(const VoxelScene& scene, size_t v) {
    std::array<uint8_t, 3> rgb{};
    for (int ch = 0; ch < 3; ++ch) {
        double c = 0.5 + raster::kShC0 * double(scene.fields.sh[v * size_t(kShCoefficients) * 3 + size_t(ch)]);
        if (!(c >= 0.0)) c = 0.0;  // also maps NaN to 0
        if (c > 1.0) c = 1.0;
        rgb[size_t(ch)] = uint8_t(std::lround(c * 255.0));
    }
    return rgb;
}

}  // namespace langsvr
