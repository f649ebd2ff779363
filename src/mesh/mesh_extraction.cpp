// SPDX-License-Identifier: Apache-2.0
#include "langsvr/mesh/mesh_extraction.h"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <string>
#include <unordered_map>

#include "langsvr/common.h"
#include "langsvr/util/parallel.h"

namespace langsvr {

namespace {

// ---- TSDF fusion ---------------------------------------------------------------------------------

bool has_depth(float d) { return std::isfinite(d) && d > 0; }

/// Depth at continuous pixel coordinate (u, v): bilinear between the 4 surrounding pixel
/// centres. Returns false if any of them holds no data: next to a hole (the silhouette against
/// the background) the depth changes abruptly, and a nearest-pixel fallback there measurably
/// inflated fused surfaces (mean error about 0.11 voxel sizes instead of 0.04 in the sphere test).
bool sample_depth(const ImageF& depth, double u, double v, double& out) {
    const int w = depth.width, h = depth.height;
    // Pixel px has its centre at px + 0.5, so the taps are the pixels around (u - 0.5, v - 0.5).
    const double x = u - 0.5, y = v - 0.5;
    const double x0f = std::floor(x), y0f = std::floor(y);
    const double tx = x - x0f, ty = y - y0f;
    const int x0 = int(x0f), y0 = int(y0f);
    const int xa = std::clamp(x0, 0, w - 1), xb = std::clamp(x0 + 1, 0, w - 1);
    const int ya = std::clamp(y0, 0, h - 1), yb = std::clamp(y0 + 1, 0, h - 1);
    const float d00 = depth.at(xa, ya, 0), d10 = depth.at(xb, ya, 0);
    const float d01 = depth.at(xa, yb, 0), d11 = depth.at(xb, yb, 0);
    if (!has_depth(d00) || !has_depth(d10) || !has_depth(d01) || !has_depth(d11)) return false;
    out = (1 - ty) * ((1 - tx) * d00 + tx * d10) + ty * ((1 - tx) * d01 + tx * d11);
    return true;
}

void check_view(const DepthView& view, size_t index) {
    const std::string what = fmt::format("fuse_tsdf: view {}", index);
    validate_camera(view.camera, what);
    const ImageF& d = view.depth;
    if (d.channels != 1 || d.data.size() != d.num_pixels())
        throw Error(Status::invalid_argument,
                    fmt::format("{}: depth map must have 1 channel (has {})", what, d.channels));
    if (d.width != view.camera.width || d.height != view.camera.height)
        throw Error(Status::invalid_argument,
                    fmt::format("{}: depth map is {}x{} but the camera is {}x{} (resize the camera to the depth map)",
                                what, d.width, d.height, view.camera.width, view.camera.height));
    const ImageF& a = view.alpha;
    const bool alpha_ok =
        a.channels == 1 && a.width == d.width && a.height == d.height && a.data.size() == a.num_pixels();
    if (!a.empty() && !alpha_ok)
        throw Error(Status::invalid_argument,
                    fmt::format("{}: alpha map is {}x{}x{}, expected empty or {}x{}x1", what, a.width, a.height,
                                a.channels, d.width, d.height));
}

// ---- marching cubes case table -----------------------------------------------------------------
//
// Rather than transcribing a 256 x 16 table, the table is built once from the rule it encodes,
// so every entry can be followed: on each cube face the iso-contour is a set of segments between
// the face's sign-change edges; the segments of the 6 faces join into closed loops on the cube's
// surface, and each loop is triangulated.

/// Corner slot c of a cube sits at ((c >> 2) & 1, (c >> 1) & 1, c & 1), the grid's corner order.
/// The 12 cube edges as (corner with the lower coordinate, corner with the higher one).
constexpr int kEdgeCorners[12][2] = {
    {0, 4}, {1, 5}, {2, 6}, {3, 7},  // along x
    {0, 2}, {1, 3}, {4, 6}, {5, 7},  // along y
    {0, 1}, {2, 3}, {4, 5}, {6, 7},  // along z
};

/// The 6 cube faces, each as its 4 corners in counter-clockwise order seen from outside the cube.
constexpr int kFaceCorners[6][4] = {
    {0, 1, 3, 2},  // x = 0
    {4, 6, 7, 5},  // x = 1
    {0, 4, 5, 1},  // y = 0
    {2, 3, 7, 6},  // y = 1
    {0, 2, 6, 4},  // z = 0
    {1, 5, 7, 3},  // z = 1
};

int edge_between(int a, int b) {
    for (int e = 0; e < 12; ++e)
        if (std::min(a, b) == kEdgeCorners[e][0] && std::max(a, b) == kEdgeCorners[e][1]) return e;
    throw Error(Status::internal, "marching cubes: corners do not share an edge");
}

bool edges_share_face(int e1, int e2) {
    for (const auto& q : kFaceCorners) {
        auto on_face = [&](int corner) { return std::find(std::begin(q), std::end(q), corner) != std::end(q); };
        if (on_face(kEdgeCorners[e1][0]) && on_face(kEdgeCorners[e1][1]) && on_face(kEdgeCorners[e2][0]) &&
            on_face(kEdgeCorners[e2][1]))
            return true;
    }
    return false;
}

/// Midpoint of cube edge e in unit-cube coordinates.
Vec3d edge_midpoint(int e) {
    auto corner = [](int c) { return Vec3d{double((c >> 2) & 1), double((c >> 1) & 1), double(c & 1)}; };
    return (corner(kEdgeCorners[e][0]) + corner(kEdgeCorners[e][1])) * 0.5;
}

/// Triangles of each case (bit c of the case set = corner c is outside) as triples of edge indices.
using CaseTable = std::array<std::vector<std::array<uint8_t, 3>>, 256>;

/// Triangulates one contour loop (cube edges in order) and appends the triangles, wound like the
/// loop. A loop can cross an ambiguous face twice; a diagonal between two vertices on one face
/// would lie in that face and clash with the neighbour's triangles, so such diagonals are
/// forbidden. Among the remaining triangulations the one with the shortest total diagonal
/// length (between edge midpoints) is taken: the classic minimum-weight polygon triangulation.
void triangulate_loop(const std::vector<int>& loop, int cube_case, std::vector<std::array<uint8_t, 3>>& out) {
    const int n = int(loop.size());
    const double forbidden = std::numeric_limits<double>::infinity();
    auto chord_cost = [&](int i, int j) {
        if (j == i + 1 || (i == 0 && j == n - 1)) return 0.0;  // a side of the loop, not a diagonal
        if (edges_share_face(loop[i], loop[j])) return forbidden;
        return norm(edge_midpoint(loop[i]) - edge_midpoint(loop[j]));
    };
    // cost[i][j]: cheapest triangulation of the sub-polygon i, i+1, ..., j; apex[i][j]: its third vertex on chord i-j.
    std::vector<std::vector<double>> cost(n, std::vector<double>(n, 0.0));
    std::vector<std::vector<int>> apex(n, std::vector<int>(n, -1));
    for (int span = 2; span < n; ++span)
        for (int i = 0; i + span < n; ++i) {
            const int j = i + span;
            cost[i][j] = forbidden;
            for (int k = i + 1; k < j; ++k) {
                const double c = cost[i][k] + cost[k][j] + chord_cost(i, k) + chord_cost(k, j);
                if (c < cost[i][j]) {
                    cost[i][j] = c;
                    apex[i][j] = k;
                }
            }
        }
    if (n < 3 || apex[0][n - 1] < 0)
        throw Error(Status::internal, fmt::format("marching cubes: no valid triangulation for case {}", cube_case));
    std::vector<std::pair<int, int>> pending{{0, n - 1}};
    while (!pending.empty()) {
        const auto [i, j] = pending.back();
        pending.pop_back();
        if (j - i < 2) continue;
        const int k = apex[i][j];
        out.push_back({uint8_t(loop[i]), uint8_t(loop[k]), uint8_t(loop[j])});
        pending.push_back({k, j});
        pending.push_back({i, k});
    }
}

CaseTable build_case_table() {
    CaseTable table;
    for (int cube_case = 0; cube_case < 256; ++cube_case) {
        auto outside = [&](int corner) { return ((cube_case >> corner) & 1) != 0; };
        // next_edge[e]: where the contour continues after crossing edge e. Seen from outside the
        // cube, each face segment is directed so that the outside corners lie on its left; then
        // the loops run counter-clockwise seen from the outside region, and so do their triangles.
        int next_edge[12];
        std::fill(std::begin(next_edge), std::end(next_edge), -1);
        for (const auto& q : kFaceCorners) {
            for (int i = 0; i < 4; ++i) {
                const int i_next = (i + 1) % 4;
                if (!outside(q[i]) || outside(q[i_next])) continue;
                // Edge q[i] -> q[i_next] leaves the outside corners. The segment goes to the edge
                // where the walk, going backwards from q[i], enters them. Stopping at the first
                // inside corner keeps diagonally opposite outside corners apart (the ambiguous
                // face); the rule looks at this face's corners only, so the neighbour sharing the
                // face draws the same segment.
                int j = i;
                while (outside(q[(j + 3) % 4])) j = (j + 3) % 4;
                next_edge[edge_between(q[i], q[i_next])] = edge_between(q[(j + 3) % 4], q[j]);
            }
        }
        bool used[12] = {};
        for (int start = 0; start < 12; ++start) {
            if (next_edge[start] < 0 || used[start]) continue;
            std::vector<int> loop;
            for (int e = start; !used[e]; e = next_edge[e]) {
                used[e] = true;
                loop.push_back(e);
            }
            triangulate_loop(loop, cube_case, table[cube_case]);
        }
    }
    return table;
}

const CaseTable& case_table() {
    static const CaseTable table = build_case_table();
    return table;
}

/// Gradient of voxel v's trilinear field (corner values f) at world point x.
Vec3d trilinear_gradient(const Grid& grid, size_t v, const float* f, Vec3d x) {
    const double size = grid.voxel_size(v);
    const Vec3d t = (x - grid.voxel_min(v)) / size;
    Vec3d g{};
    for (int c = 0; c < 8; ++c) {
        const int bx = (c >> 2) & 1, by = (c >> 1) & 1, bz = c & 1;
        const double wx = bx ? t.x : 1 - t.x, wy = by ? t.y : 1 - t.y, wz = bz ? t.z : 1 - t.z;
        const double sx = bx ? 1 : -1, sy = by ? 1 : -1, sz = bz ? 1 : -1;
        g = g + Vec3d{sx * wy * wz, wx * sy * wz, wx * wy * sz} * double(f[c]);
    }
    return g / size;
}

}  // namespace

TsdfField fuse_tsdf(const Grid& grid, const std::vector<DepthView>& views, const TsdfOptions& options) {
    if (!std::isfinite(options.band) || options.band < 0)
        throw Error(Status::invalid_argument, fmt::format("fuse_tsdf: band must be >= 0 (is {})", options.band));
    if (!std::isfinite(options.min_alpha))
        throw Error(Status::invalid_argument, "fuse_tsdf: min_alpha is not finite");
    if (!(options.border_crop >= 0 && options.border_crop < 0.5))
        throw Error(Status::invalid_argument,
                    fmt::format("fuse_tsdf: border_crop must be in [0, 0.5) (is {})", options.border_crop));
    for (size_t i = 0; i < views.size(); ++i) check_view(views[i], i);

    if (!(options.band_voxels > 0) || !std::isfinite(options.band_voxels))
        throw Error(Status::invalid_argument, fmt::format("fuse_tsdf: band_voxels must be > 0 (is {})", options.band_voxels));
    const size_t num_points = grid.num_points();
    // The band at each point: fixed, or band_voxels x the largest voxel that has it as a corner, so
    // a coarse voxel's corners see the surface inside it instead of all clamping to +1.
    std::vector<double> point_band(num_points, options.band);
    if (options.band == 0) {
        std::vector<uint8_t> coarsest(num_points, uint8_t(255));
        for (size_t v = 0; v < grid.num_voxels(); ++v)
            for (int c = 0; c < 8; ++c) {
                uint8_t& level = coarsest[grid.corners[v * 8 + size_t(c)]];
                level = std::min(level, grid.levels[v]);
            }
        for (size_t p = 0; p < num_points; ++p)
            point_band[p] = coarsest[p] == 255 ? 0.0 : options.band_voxels * grid.level_size(coarsest[p]);
    }

    TsdfField field;
    field.sdf.assign(num_points, 1.f);
    field.weight.assign(num_points, 0.f);
    parallel_for(num_points, [&](size_t p, int) {
        const double band = point_band[p];
        if (!(band > 0)) return;
        field.sdf[p] = float(band);  // unobserved: as far in front as the band reaches
        const Vec3d x = grid.point_position(p);
        // Views are visited in order and summed in double, so the result is the same on any thread.
        double weight_sum = 0, weighted_sdf = 0;
        for (const DepthView& view : views) {
            const Camera& cam = view.camera;
            const Vec3d q = cam.to_camera(x);
            if (!(q.z > 0)) continue;
            const double u = cam.fx * q.x / q.z + cam.cx, v = cam.fy * q.y / q.z + cam.cy;
            const double crop_u = options.border_crop * cam.width, crop_v = options.border_crop * cam.height;
            if (!(u >= crop_u && u < cam.width - crop_u && v >= crop_v && v < cam.height - crop_v)) continue;
            double depth = 0;
            if (!sample_depth(view.depth, u, v, depth)) continue;
            const double sdf = (depth - q.z) / band;
            if (sdf < -1) continue;  // hidden behind the observed surface: this view says nothing
            double alpha = 1;
            if (!view.alpha.empty()) {
                const int px = std::clamp(int(std::floor(u)), 0, cam.width - 1);
                const int py = std::clamp(int(std::floor(v)), 0, cam.height - 1);
                const float a = view.alpha.at(px, py, 0);
                alpha = std::isfinite(a) ? double(a) : 0.0;
            }
            if (alpha < options.min_alpha || !(alpha > 0)) continue;
            weight_sum += alpha;
            weighted_sdf += alpha * std::min(sdf, 1.0);
        }
        if (weight_sum > 0) {
            // Stored in world units: corners of one voxel may have different bands, and marching
            // cubes interpolates between them.
            field.sdf[p] = float(band * weighted_sdf / weight_sum);
            field.weight[p] = float(weight_sum);
        }
    }, 256);
    return field;
}

MarchingCubesResult marching_cubes(const Grid& grid, const std::vector<float>& point_values, float iso,
                                   const std::vector<float>* point_weights, const std::vector<uint8_t>* voxel_mask) {
    const size_t num_voxels = grid.num_voxels(), num_points = grid.num_points();
    if (point_values.size() != num_points)
        throw Error(Status::invalid_argument, fmt::format("marching_cubes: {} point values for {} grid points",
                                                          point_values.size(), num_points));
    if (point_weights && point_weights->size() != num_points)
        throw Error(Status::invalid_argument, fmt::format("marching_cubes: {} point weights for {} grid points",
                                                          point_weights->size(), num_points));
    if (voxel_mask && voxel_mask->size() != num_voxels)
        throw Error(Status::invalid_argument, fmt::format("marching_cubes: voxel mask has {} entries for {} voxels",
                                                          voxel_mask->size(), num_voxels));
    if (!std::isfinite(iso)) throw Error(Status::invalid_argument, "marching_cubes: iso value is not finite");
    const CaseTable& table = case_table();

    // Pass 1 (parallel): each voxel's case, 0 (no triangles) for skipped voxels.
    std::vector<uint8_t> voxel_case(num_voxels, 0);
    parallel_for(num_voxels, [&](size_t v, int) {
        if (voxel_mask && !(*voxel_mask)[v]) return;
        int cube_case = 0;
        for (int c = 0; c < 8; ++c) {
            const uint32_t p = grid.corners[v * 8 + c];
            const float value = point_values[p];
            if (!std::isfinite(value)) return;
            if (point_weights && !((*point_weights)[p] > 0)) return;
            if (value > iso) cube_case |= 1 << c;
        }
        voxel_case[v] = uint8_t(cube_case);
    }, 4096);

    // Pass 2 (in voxel order, so indices do not depend on threads): create each vertex the first
    // time its edge is met, then emit the voxel's triangles.
    MarchingCubesResult result;
    TriangleMesh& mesh = result.mesh;
    std::unordered_map<uint64_t, uint32_t> vertex_of_edge;
    std::vector<Vec3d> positions;     // double copies, for the gradients
    std::vector<Vec3d> gradient_sum;  // per vertex, over the voxels that produced it
    for (size_t v = 0; v < num_voxels; ++v) {
        const auto& triangles = table[voxel_case[v]];
        if (triangles.empty()) continue;
        const uint32_t* corner_points = &grid.corners[v * 8];
        float corner_values[8];
        for (int c = 0; c < 8; ++c) corner_values[c] = point_values[corner_points[c]];
        uint32_t edge_vertex[12];
        for (int e = 0; e < 12; ++e) {
            const int ca = kEdgeCorners[e][0], cb = kEdgeCorners[e][1];
            if ((corner_values[ca] > iso) == (corner_values[cb] > iso)) continue;
            // Key and interpolate from the smaller grid-point index, so every voxel sharing the
            // edge gets the same vertex, bit for bit.
            const uint32_t lo = std::min(corner_points[ca], corner_points[cb]);
            const uint32_t hi = std::max(corner_points[ca], corner_points[cb]);
            const uint64_t key = (uint64_t(lo) << 32) | hi;
            auto [it, inserted] = vertex_of_edge.try_emplace(key, uint32_t(positions.size()));
            if (inserted) {
                if (positions.size() >= std::numeric_limits<uint32_t>::max())
                    throw Error(Status::invalid_argument, "marching_cubes: more than 2^32 - 1 vertices");
                const double f_lo = point_values[lo], f_hi = point_values[hi];
                const double t = (double(iso) - f_lo) / (f_hi - f_lo);
                const Vec3d p_lo = grid.point_position(lo), p_hi = grid.point_position(hi);
                positions.push_back(p_lo + (p_hi - p_lo) * t);
                gradient_sum.push_back({});
                result.vertex_voxel.push_back(uint32_t(v));
            }
            edge_vertex[e] = it->second;
            gradient_sum[it->second] =
                gradient_sum[it->second] + trilinear_gradient(grid, v, corner_values, positions[it->second]);
        }
        for (const auto& tri : triangles) {
            for (uint8_t e : tri) mesh.indices.push_back(edge_vertex[e]);
            result.triangle_voxel.push_back(uint32_t(v));
        }
    }

    mesh.positions.resize(positions.size());
    mesh.normals.resize(positions.size());
    for (size_t i = 0; i < positions.size(); ++i) {
        mesh.positions[i] = Vec3f(positions[i]);
        // The gradient's component along the vertex's edge has the same sign in every voxel
        // sharing it and is never 0 (the edge changes sign), so the sum is never 0.
        mesh.normals[i] = Vec3f(normalized(gradient_sum[i]));
    }
    return result;
}

}  // namespace langsvr
