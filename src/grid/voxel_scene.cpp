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
    parallel_for(source.size(), [&](size_t n, int) {
        std::copy_n(src.begin() + ptrdiff_t(source[n] * stride), stride, out.begin() + ptrdiff_t(n * stride));
    }, 4096);
    return out;
}

/// kChildCornerWeight[c][d][p]: the weight of parent corner p in the trilinear field at corner d
/// of child c. Child corner (dx,dy,dz) sits at parent-local ((cx+dx)/2, (cy+dy)/2, (cz+dz)/2).
struct ChildCornerWeights {
    double w[8][8][8];
    ChildCornerWeights() {
        for (uint32_t c = 0; c < 8; ++c)
            for (uint32_t d = 0; d < 8; ++d) {
                const double u[3] = {0.5 * (((c >> 2) & 1) + ((d >> 2) & 1)), 0.5 * (((c >> 1) & 1) + ((d >> 1) & 1)),
                                     0.5 * ((c & 1) + (d & 1))};
                for (uint32_t p = 0; p < 8; ++p)
                    w[c][d][p] = (((p >> 2) & 1) ? u[0] : 1 - u[0]) * (((p >> 1) & 1) ? u[1] : 1 - u[1]) *
                                 ((p & 1) ? u[2] : 1 - u[2]);
            }
    }
};
const ChildCornerWeights kChildCornerWeight;

}  // namespace

void restructure_voxels(VoxelScene& scene, const std::vector<uint8_t>* keep, const std::vector<uint8_t>* split) {
    const Grid& g = scene.grid;
    const size_t n = g.num_voxels();
    if ((keep && keep->size() != n) || (split && split->size() != n))
        throw Error(Status::internal, "restructure: mask size differs from voxel count");
    // What each old voxel becomes: nothing, itself, or its 8 children (in path order, so the new
    // list is sorted as the old one was).
    auto outputs = [&](size_t v) -> uint32_t {
        if (keep && !(*keep)[v]) return 0;
        return split && (*split)[v] && g.levels[v] < kMaxLevel ? 8 : 1;
    };
    std::vector<size_t> first(n + 1, 0);
    for (size_t v = 0; v < n; ++v) first[v + 1] = first[v] + outputs(v);
    const size_t total = first[n];
    if (total > size_t(UINT32_MAX) / 8)  // before allocating: rebuild_corners numbers corner slots in 32 bits
        throw Error(Status::out_of_memory,
                    fmt::format("restructure: {} voxels; corner slots are numbered in 32 bits (at most 536870911 voxels)", total));
    std::vector<uint64_t> paths(total);
    std::vector<uint8_t> levels(total);
    std::vector<uint32_t> source(total);
    std::vector<float> corner_values(total * 8);
    parallel_for(n, [&](size_t v, int) {
        const size_t count = first[v + 1] - first[v];
        if (count == 0) return;
        float gc[8];
        for (int c = 0; c < 8; ++c) gc[c] = scene.fields.density[g.corners[v * 8 + size_t(c)]];
        const size_t at = first[v];
        if (count == 1) {
            paths[at] = g.paths[v];
            levels[at] = g.levels[v];
            source[at] = uint32_t(v);
            std::copy_n(gc, 8, &corner_values[at * 8]);
            return;
        }
        const int child_level = g.levels[v] + 1;
        for (uint32_t c = 0; c < 8; ++c) {
            paths[at + c] = g.paths[v] | (uint64_t(c) << (3 * (kMaxLevel - child_level)));
            levels[at + c] = uint8_t(child_level);
            source[at + c] = uint32_t(v);
            // The parent's trilinear field sampled at the child's corners.
            for (uint32_t d = 0; d < 8; ++d) {
                double value = 0;
                for (uint32_t p = 0; p < 8; ++p) value += kChildCornerWeight.w[c][d][p] * gc[p];
                corner_values[(at + c) * 8 + d] = float(value);
            }
        }
    }, 4096);

    // Old voxels are in path order and a voxel's children follow its path in order, so the new list
    // is sorted: source and corner_values need no permutation.
    if (!std::is_sorted(paths.begin(), paths.end())) throw Error(Status::internal, "restructure: voxel paths out of order");
    scene.grid.assign(std::move(paths), std::move(levels));
    Fields& f = scene.fields;
    f.sh = gather_rows(f.sh, kShCoefficients * 3, source);
    f.feature = gather_rows(f.feature, size_t(f.feature_dim), source);
    f.confidence = gather_rows(f.confidence, 1, source);
    f.density = average_into_points(scene.grid, corner_values);
}

void subdivide_voxels(VoxelScene& scene, const std::vector<uint8_t>& mask) { restructure_voxels(scene, nullptr, &mask); }

void prune_voxels(VoxelScene& scene, const std::vector<uint8_t>& keep) { restructure_voxels(scene, &keep, nullptr); }

namespace {

/// Max footprint (pixels) of cubes given by minimum corner and side over all cameras. A cube is
/// seen by a camera when part of it is in front of the near plane and its projection overlaps
/// the image; the bounding sphere keeps the test conservative.
std::vector<float> footprint_of_cubes(const std::vector<Vec3d>& mins, const std::vector<double>& sizes,
                                      const std::vector<Camera>& cameras, double near_plane,
                                      const std::vector<uint8_t>* only = nullptr) {
    std::vector<float> out(mins.size(), 0.0f);
    parallel_for(mins.size(), [&](size_t v, int) {
        if (only && !(*only)[v]) return;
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

std::vector<float> max_screen_footprint(const Grid& grid, const std::vector<Camera>& cameras, double near_plane,
                                        const std::vector<uint8_t>* only) {
    if (only && only->size() != grid.num_voxels())
        throw Error(Status::internal, "max_screen_footprint: mask size differs from voxel count");
    std::vector<Vec3d> mins(grid.num_voxels());
    std::vector<double> sizes(grid.num_voxels());
    parallel_for(mins.size(), [&](size_t v, int) {
        mins[v] = grid.voxel_min(v);
        sizes[v] = grid.voxel_size(v);
    }, 4096);
    return footprint_of_cubes(mins, sizes, cameras, near_plane, only);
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
