// SPDX-License-Identifier: Apache-2.0
// TSDF fusion and marching cubes (mesh/mesh_extraction.h): analytic fields with known surfaces,
// every cube case in closed and two-voxel settings, mixed-level grids, and depth maps rendered
// analytically from random cameras.
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <random>
#include <set>
#include <utility>
#include <vector>

#include "langsvr/mesh/mesh_extraction.h"
#include "langsvr/util/parallel.h"
#include "test_support.h"

using namespace langsvr;

namespace {

constexpr double kPi = 3.14159265358979323846;

Vec3d to_d(Vec3f v) { return Vec3d(v); }

std::vector<float> sphere_sdf(const Grid& grid, Vec3d centre, double radius) {
    std::vector<float> values(grid.num_points());
    for (size_t p = 0; p < values.size(); ++p) values[p] = float(norm(grid.point_position(p) - centre) - radius);
    return values;
}

Vec3d triangle_area_vector(const TriangleMesh& mesh, size_t t) {
    const Vec3d a = to_d(mesh.positions[mesh.indices[3 * t]]);
    const Vec3d b = to_d(mesh.positions[mesh.indices[3 * t + 1]]);
    const Vec3d c = to_d(mesh.positions[mesh.indices[3 * t + 2]]);
    return cross(b - a, c - a) * 0.5;
}

double total_area(const TriangleMesh& mesh) {
    double area = 0;
    for (size_t t = 0; t < mesh.num_triangles(); ++t) area += norm(triangle_area_vector(mesh, t));
    return area;
}

/// Edge use of a triangle soup: how many directed edges are used more than once, how many
/// undirected edges are used by one triangle only (boundary), by two triangles in the same
/// direction (inconsistent winding) or by more than two.
struct EdgeReport {
    size_t undirected = 0;
    size_t boundary = 0;
    size_t bad = 0;  // used by > 2 triangles, or twice in the same direction
    std::vector<std::pair<uint32_t, uint32_t>> boundary_edges;
};

EdgeReport edge_report(const TriangleMesh& mesh) {
    std::map<std::pair<uint32_t, uint32_t>, std::array<int, 2>> uses;  // (lo, hi) -> {lo->hi count, hi->lo count}
    for (size_t t = 0; t < mesh.num_triangles(); ++t)
        for (int k = 0; k < 3; ++k) {
            const uint32_t a = mesh.indices[3 * t + k], b = mesh.indices[3 * t + (k + 1) % 3];
            auto& u = uses[{std::min(a, b), std::max(a, b)}];
            u[a < b ? 0 : 1] += 1;
        }
    EdgeReport r;
    r.undirected = uses.size();
    for (const auto& [edge, u] : uses) {
        if (u[0] + u[1] == 1) {
            r.boundary += 1;
            r.boundary_edges.push_back(edge);
        } else if (!(u[0] == 1 && u[1] == 1)) {
            r.bad += 1;
        }
    }
    return r;
}

/// Connected components of the mesh's vertices through its triangles; returns a label per triangle.
std::vector<uint32_t> triangle_components(const TriangleMesh& mesh, size_t& count) {
    std::vector<uint32_t> parent(mesh.num_vertices());
    std::iota(parent.begin(), parent.end(), 0u);
    auto find = [&](uint32_t x) {
        while (parent[x] != x) x = parent[x] = parent[parent[x]];
        return x;
    };
    for (size_t t = 0; t < mesh.num_triangles(); ++t)
        for (int k = 1; k < 3; ++k) parent[find(mesh.indices[3 * t + k])] = find(mesh.indices[3 * t]);
    std::map<uint32_t, uint32_t> label_of_root;
    std::vector<uint32_t> labels(mesh.num_triangles());
    for (size_t t = 0; t < mesh.num_triangles(); ++t) {
        const uint32_t root = find(mesh.indices[3 * t]);
        labels[t] = label_of_root.try_emplace(root, uint32_t(label_of_root.size())).first->second;
    }
    count = label_of_root.size();
    return labels;
}

/// Signed volume enclosed by each component (positive where the triangles face away from it).
std::vector<double> component_volumes(const TriangleMesh& mesh) {
    size_t count = 0;
    const std::vector<uint32_t> labels = triangle_components(mesh, count);
    std::vector<double> volume(count, 0.0);
    for (size_t t = 0; t < mesh.num_triangles(); ++t) {
        const Vec3d a = to_d(mesh.positions[mesh.indices[3 * t]]);
        const Vec3d b = to_d(mesh.positions[mesh.indices[3 * t + 1]]);
        const Vec3d c = to_d(mesh.positions[mesh.indices[3 * t + 2]]);
        volume[labels[t]] += dot(a, cross(b, c)) / 6.0;
    }
    return volume;
}

/// Distance from x to the segment [a, b] and the segment parameter of the closest point.
double distance_to_segment(Vec3d x, Vec3d a, Vec3d b, double& t) {
    const Vec3d d = b - a;
    t = std::clamp(dot(x - a, d) / dot(d, d), 0.0, 1.0);
    return norm(a + d * t - x);
}

/// A random value of the given sign, magnitude in [0.1, 1.1] so no corner sits on the iso-surface.
float signed_value(bool outside, std::mt19937_64& rng) {
    std::uniform_real_distribution<float> magnitude(0.1f, 1.1f);
    return outside ? magnitude(rng) : -magnitude(rng);
}

/// Depth (camera z) and alpha of a sphere seen by `cam`: the analytic render of the scene.
DepthView render_sphere(const Camera& cam, Vec3d centre, double radius) {
    DepthView view;
    view.camera = cam;
    view.depth = ImageF(cam.width, cam.height, 1, 0.f);
    view.alpha = ImageF(cam.width, cam.height, 1, 0.f);
    for (int py = 0; py < cam.height; ++py)
        for (int px = 0; px < cam.width; ++px) {
            // camera_direction has z = 1, so the ray parameter t is the camera z-depth.
            const Vec3d d = cam.to_world_direction(cam.camera_direction(px + 0.5, py + 0.5));
            const Vec3d o = cam.position - centre;
            const double a = dot(d, d), b = 2 * dot(o, d), c = dot(o, o) - radius * radius;
            const double disc = b * b - 4 * a * c;
            if (disc < 0) continue;
            const double t = (-b - std::sqrt(disc)) / (2 * a);
            if (t <= 0) continue;
            view.depth.at(px, py, 0) = float(t);
            view.alpha.at(px, py, 0) = 1.f;
        }
    return view;
}

/// Cameras around `centre` at distance `distance`, looking at it: the 6 axis and 8 diagonal
/// directions of a cube, randomly rotated and jittered, so every part of a sphere is seen.
std::vector<Camera> cameras_around(Vec3d centre, double distance, int width, int height, std::mt19937_64& rng) {
    std::normal_distribution<double> n(0, 1);
    std::vector<Vec3d> dirs;
    for (int a = 0; a < 3; ++a)
        for (double s : {-1.0, 1.0}) {
            Vec3d d{};
            d[a] = s;
            dirs.push_back(d);
        }
    for (int c = 0; c < 8; ++c)
        dirs.push_back(normalized(Vec3d{c & 4 ? 1.0 : -1.0, c & 2 ? 1.0 : -1.0, c & 1 ? 1.0 : -1.0}));
    // A random rotation from a random orthonormal frame.
    const Vec3d e0 = normalized(Vec3d{n(rng), n(rng), n(rng)});
    const Vec3d e1 = normalized(cross(e0, Vec3d{n(rng), n(rng), n(rng)}));
    const Vec3d e2 = cross(e0, e1);
    std::vector<Camera> cams;
    for (const Vec3d& d : dirs) {
        const Vec3d r = normalized(e0 * d.x + e1 * d.y + e2 * d.z + Vec3d{n(rng), n(rng), n(rng)} * 0.05);
        const Vec3d up = std::abs(r.z) < 0.9 ? Vec3d{0, 0, 1} : Vec3d{1, 0, 0};
        cams.push_back(Camera::look_at(centre + r * distance, centre, up, width, height, 50.0 * kPi / 180.0));
    }
    return cams;
}

/// A camera at `position` with the identity rotation (looking along +z).
Camera axis_camera(Vec3d position, int width, int height, double focal) {
    Camera cam;
    cam.width = width;
    cam.height = height;
    cam.fx = cam.fy = focal;
    cam.cx = 0.5 * width;
    cam.cy = 0.5 * height;
    cam.position = position;
    return cam;
}

}  // namespace

TEST_CASE("marching cubes of a sphere SDF is a closed, outward, accurate sphere") {
    for (uint64_t seed : {1, 2, 3, 4}) {
        CAPTURE(seed);
        std::mt19937_64 rng(seed);
        std::uniform_real_distribution<double> shift(-0.1, 0.1), radius_dist(0.3, 0.75);
        const Vec3d grid_centre{shift(rng) * 5, shift(rng) * 5, shift(rng) * 5};
        const Grid grid = Grid::dense(grid_centre, 2.0, 5);
        const double h = grid.level_size(5);
        const Vec3d centre = grid_centre + Vec3d{shift(rng), shift(rng), shift(rng)};
        const double r = radius_dist(rng);
        const std::vector<float> values = sphere_sdf(grid, centre, r);
        const MarchingCubesResult mc = marching_cubes(grid, values, 0.f);
        const TriangleMesh& mesh = mc.mesh;
        REQUIRE(mesh.num_triangles() > 100);
        REQUIRE(mesh.normals.size() == mesh.num_vertices());
        REQUIRE(mc.triangle_voxel.size() == mesh.num_triangles());
        REQUIRE(mc.vertex_voxel.size() == mesh.num_vertices());

        // Vertices on the sphere: linear interpolation of the SDF along an edge is off by at most
        // about h^2 / (8 r) in value.
        double worst = 0;
        for (size_t i = 0; i < mesh.num_vertices(); ++i) {
            const Vec3d x = to_d(mesh.positions[i]);
            worst = std::max(worst, std::abs(norm(x - centre) - r));
            // Normals point outward (towards positive SDF), close to the radial direction.
            CHECK(dot(to_d(mesh.normals[i]), normalized(x - centre)) > 0.95);
            CHECK(std::abs(norm(to_d(mesh.normals[i])) - 1) < 1e-5);
        }
        CHECK(worst < h * h / (4 * r) + 1e-5);

        // Triangles face away from the centre.
        for (size_t t = 0; t < mesh.num_triangles(); ++t) {
            Vec3d centroid{};
            for (int k = 0; k < 3; ++k) centroid = centroid + to_d(mesh.positions[mesh.indices[3 * t + k]]) / 3.0;
            CHECK(dot(triangle_area_vector(mesh, t), centroid - centre) > 0);
        }

        // Closed and consistently wound, one sphere: Euler characteristic 2.
        const EdgeReport edges = edge_report(mesh);
        CHECK(edges.boundary == 0);
        CHECK(edges.bad == 0);
        const long euler = long(mesh.num_vertices()) - long(edges.undirected) + long(mesh.num_triangles());
        CHECK(euler == 2);
        CHECK(total_area(mesh) == doctest::Approx(4 * kPi * r * r).epsilon(0.02));

        // Exact dedup: no two vertices share a position.
        std::set<std::array<float, 3>> unique_positions;
        for (const Vec3f& p : mesh.positions) unique_positions.insert({p.x, p.y, p.z});
        CHECK(unique_positions.size() == mesh.num_vertices());

        // Provenance: a triangle lies in its voxel; a vertex lies on its voxel and that voxel is
        // the lowest-index one among the triangles using the vertex.
        auto in_box = [&](Vec3d x, size_t v) {
            const Vec3d lo = grid.voxel_min(v);
            const double s = grid.voxel_size(v), eps = 1e-6;
            return x.x >= lo.x - eps && x.y >= lo.y - eps && x.z >= lo.z - eps && x.x <= lo.x + s + eps &&
                   x.y <= lo.y + s + eps && x.z <= lo.z + s + eps;
        };
        std::vector<uint32_t> lowest(mesh.num_vertices(), UINT32_MAX);
        for (size_t t = 0; t < mesh.num_triangles(); ++t)
            for (int k = 0; k < 3; ++k) {
                const uint32_t i = mesh.indices[3 * t + k];
                CHECK(in_box(to_d(mesh.positions[i]), mc.triangle_voxel[t]));
                lowest[i] = std::min(lowest[i], mc.triangle_voxel[t]);
            }
        CHECK(std::is_sorted(mc.triangle_voxel.begin(), mc.triangle_voxel.end()));
        for (size_t i = 0; i < mesh.num_vertices(); ++i) CHECK(mc.vertex_voxel[i] == lowest[i]);

        // A voxel mask removes exactly the masked voxels' triangles; the rest are unchanged.
        std::vector<uint8_t> mask(grid.num_voxels());
        for (auto& m : mask) m = uint8_t(rng() % 2);
        const MarchingCubesResult masked = marching_cubes(grid, values, 0.f, nullptr, &mask);
        std::vector<std::array<float, 9>> expected_tris, got_tris;
        auto triangle_key = [](const TriangleMesh& m, size_t t) {
            std::array<float, 9> key{};
            for (int k = 0; k < 3; ++k) {
                const Vec3f p = m.positions[m.indices[3 * t + k]];
                key[3 * k] = p.x, key[3 * k + 1] = p.y, key[3 * k + 2] = p.z;
            }
            return key;
        };
        for (size_t t = 0; t < mesh.num_triangles(); ++t)
            if (mask[mc.triangle_voxel[t]]) expected_tris.push_back(triangle_key(mesh, t));
        for (size_t t = 0; t < masked.mesh.num_triangles(); ++t) {
            CHECK(mask[masked.triangle_voxel[t]] == 1);
            got_tris.push_back(triangle_key(masked.mesh, t));
        }
        CHECK(got_tris == expected_tris);

        // Weights: a zero-weight point removes every voxel that has it as a corner.
        std::vector<float> weights(grid.num_points(), 1.f);
        const uint32_t dropped = mesh.indices.empty() ? 0 : grid.corners[size_t(mc.triangle_voxel[0]) * 8];
        weights[dropped] = 0.f;
        const MarchingCubesResult weighted = marching_cubes(grid, values, 0.f, &weights);
        CHECK(weighted.mesh.num_triangles() < mesh.num_triangles());
        for (uint32_t v : weighted.triangle_voxel)
            for (int c = 0; c < 8; ++c) CHECK(grid.corners[size_t(v) * 8 + c] != dropped);
    }
}

TEST_CASE("every cube case gives a closed surface with the inside enclosed") {
    // Put each of the 256 sign patterns on the central voxel of a 4^3 grid whose other points all
    // have one sign: the surface is then closed, and each component must enclose the region of
    // the opposite sign (positive signed volume around inside blobs, negative around outside ones).
    const Grid grid = Grid::dense({0, 0, 0}, 1.0, 2);
    uint32_t centre_voxel = 0;
    for (size_t v = 0; v < grid.num_voxels(); ++v) {
        uint32_t i, j, k;
        ijk_from_path(grid.paths[v], 2, i, j, k);
        if (i == 1 && j == 1 && k == 1) centre_voxel = uint32_t(v);
    }
    for (uint64_t seed : {11, 12}) {
        std::mt19937_64 rng(seed);
        for (bool surround_outside : {true, false}) {
            for (int cube_case = 0; cube_case < 256; ++cube_case) {
                CAPTURE(seed);
                CAPTURE(surround_outside);
                CAPTURE(cube_case);
                std::vector<float> values(grid.num_points());
                for (auto& v : values) v = signed_value(surround_outside, rng);
                bool sign_of[8];
                for (int c = 0; c < 8; ++c) {
                    sign_of[c] = ((cube_case >> c) & 1) != 0;
                    values[grid.corners[size_t(centre_voxel) * 8 + c]] = signed_value(sign_of[c], rng);
                }
                const MarchingCubesResult mc = marching_cubes(grid, values, 0.f);
                const TriangleMesh& mesh = mc.mesh;
                int outside_count = 0;
                for (bool s : sign_of) outside_count += s;
                if ((surround_outside && outside_count == 8) || (!surround_outside && outside_count == 0)) {
                    CHECK(mesh.num_triangles() == 0);
                    continue;
                }
                const EdgeReport edges = edge_report(mesh);
                CHECK(edges.boundary == 0);
                CHECK(edges.bad == 0);
                // Each vertex lies on an edge of its voxel whose endpoints straddle the iso value,
                // at the linear crossing.
                for (size_t i = 0; i < mesh.num_vertices(); ++i) {
                    const size_t v = mc.vertex_voxel[i];
                    bool on_sign_change_edge = false;
                    for (int c0 = 0; c0 < 8; ++c0)
                        for (int axis = 0; axis < 3; ++axis) {
                            const int bit = 4 >> axis;
                            if (c0 & bit) continue;
                            const uint32_t pa = grid.corners[v * 8 + c0], pb = grid.corners[v * 8 + (c0 | bit)];
                            double t = 0;
                            const double d = distance_to_segment(to_d(mesh.positions[i]), grid.point_position(pa),
                                                                 grid.point_position(pb), t);
                            const double fa = values[pa], fb = values[pb];
                            if (d < 1e-6 && (fa > 0) != (fb > 0) && std::abs(fa + t * (fb - fa)) < 1e-5)
                                on_sign_change_edge = true;
                        }
                    CHECK(on_sign_change_edge);
                }
                for (double volume : component_volumes(mesh)) {
                    if (surround_outside) CHECK(volume > 0);
                    else CHECK(volume < 0);
                }
            }
        }
    }
}

TEST_CASE("two voxels sharing a face match along it for every sign pattern") {
    // All 2^12 sign patterns of the 12 corners of two face-neighbours, for each axis. Edges used by
    // one triangle only must lie on the outer boundary of the two-voxel box; every other edge is
    // used twice with opposite directions, so the shared face has no crack.
    const Grid grid = Grid::dense({0, 0, 0}, 2.0, 1);  // voxel index = i<<2 | j<<1 | k, size 1
    std::mt19937_64 rng(21);
    for (int axis = 0; axis < 3; ++axis) {
        const uint32_t a = 0, b = uint32_t(4 >> axis);
        std::vector<uint32_t> points;
        for (uint32_t v : {a, b})
            for (int c = 0; c < 8; ++c) points.push_back(grid.corners[v * 8 + c]);
        std::sort(points.begin(), points.end());
        points.erase(std::unique(points.begin(), points.end()), points.end());
        REQUIRE(points.size() == 12);
        std::vector<uint8_t> mask(grid.num_voxels(), 0);
        mask[a] = mask[b] = 1;
        // The box spans [-1, 0] on the other axes and [-1, 1] on this one.
        auto on_outer_face = [](Vec3d x, int face_axis, double plane) {
            return std::abs(x[face_axis] - plane) < 1e-6;
        };
        for (int pattern = 0; pattern < 4096; ++pattern) {
            CAPTURE(axis);
            CAPTURE(pattern);
            std::vector<float> values(grid.num_points(), 0.f);
            for (size_t n = 0; n < points.size(); ++n) values[points[n]] = signed_value((pattern >> n) & 1, rng);
            const MarchingCubesResult mc = marching_cubes(grid, values, 0.f, nullptr, &mask);
            const EdgeReport edges = edge_report(mc.mesh);
            CHECK(edges.bad == 0);
            for (const auto& [i, j] : edges.boundary_edges) {
                const Vec3d x = to_d(mc.mesh.positions[i]), y = to_d(mc.mesh.positions[j]);
                bool on_boundary = false;
                for (int f = 0; f < 3; ++f)
                    for (double plane : {-1.0, f == axis ? 1.0 : 0.0})
                        if (on_outer_face(x, f, plane) && on_outer_face(y, f, plane)) on_boundary = true;
                CHECK(on_boundary);
            }
        }
    }
}

TEST_CASE("random fields on a dense grid give closed, consistently wound surfaces") {
    for (uint64_t seed : {31, 32, 33}) {
        CAPTURE(seed);
        std::mt19937_64 rng(seed);
        const Grid grid = Grid::dense({0, 0, 0}, 1.0, 3);
        std::vector<float> values(grid.num_points());
        std::bernoulli_distribution coin(0.5);
        for (size_t p = 0; p < values.size(); ++p) {
            const Vec3d x = grid.point_position(p);
            const bool border = std::max({std::abs(x.x), std::abs(x.y), std::abs(x.z)}) > 0.49;
            values[p] = signed_value(border || coin(rng), rng);  // outside at the grid border
        }
        const MarchingCubesResult mc = marching_cubes(grid, values, 0.f);
        REQUIRE(mc.mesh.num_triangles() > 50);
        const EdgeReport edges = edge_report(mc.mesh);
        CHECK(edges.boundary == 0);
        CHECK(edges.bad == 0);
        // Closed orientable surfaces have even Euler characteristic; the enclosed volume is positive.
        const long euler = long(mc.mesh.num_vertices()) - long(edges.undirected) + long(mc.mesh.num_triangles());
        CHECK(euler % 2 == 0);
        double volume = 0;
        for (double v : component_volumes(mc.mesh)) volume += v;
        CHECK(volume > 0);
    }
}

TEST_CASE("marching cubes on a mixed-level grid puts vertices on a planar field's zero set") {
    for (uint64_t seed : {41, 42, 43}) {
        CAPTURE(seed);
        std::mt19937_64 rng(seed);
        // A dense level-3 grid with about one voxel in five split into 8 children.
        const Grid coarse = Grid::dense({0.2, -0.1, 0.3}, 1.0, 3);
        std::vector<uint64_t> paths;
        std::vector<uint8_t> levels;
        for (size_t v = 0; v < coarse.num_voxels(); ++v) {
            if (rng() % 5 == 0) {
                for (uint64_t c = 0; c < 8; ++c) {
                    paths.push_back(coarse.paths[v] | (c << (3 * (kMaxLevel - 4))));
                    levels.push_back(4);
                }
            } else {
                paths.push_back(coarse.paths[v]);
                levels.push_back(3);
            }
        }
        Grid grid;
        grid.center = coarse.center;
        grid.extent = coarse.extent;
        grid.assign(paths, levels);
        grid.check_invariants();

        std::normal_distribution<double> n(0, 1);
        const Vec3d normal = normalized(Vec3d{n(rng), n(rng), n(rng)});
        const double offset = dot(normal, grid.center) + std::uniform_real_distribution<double>(-0.2, 0.2)(rng);
        std::vector<float> values(grid.num_points());
        for (size_t p = 0; p < values.size(); ++p) values[p] = float(dot(normal, grid.point_position(p)) - offset);
        const MarchingCubesResult mc = marching_cubes(grid, values, 0.f);
        const TriangleMesh& mesh = mc.mesh;
        REQUIRE(mesh.num_triangles() > 20);
        // The trilinear field of a linear function is the function itself, so vertices, normals
        // and triangles are exact up to float rounding.
        for (size_t i = 0; i < mesh.num_vertices(); ++i) {
            CHECK(std::abs(dot(normal, to_d(mesh.positions[i])) - offset) < 1e-5);
            CHECK(dot(to_d(mesh.normals[i]), normal) > 1 - 1e-5);
        }
        size_t fine_triangles = 0;
        for (size_t t = 0; t < mesh.num_triangles(); ++t) {
            const Vec3d area = triangle_area_vector(mesh, t);
            if (norm(area) > 1e-8) CHECK(dot(normalized(area), normal) > 0.999);
            fine_triangles += grid.levels[mc.triangle_voxel[t]] == 4;
        }
        CHECK(fine_triangles > 0);
        // Cracks are only allowed where levels meet: away from level changes every edge is shared.
        const EdgeReport edges = edge_report(mesh);
        CHECK(edges.bad == 0);
    }
}

TEST_CASE("marching cubes argument errors") {
    const Grid grid = Grid::dense({0, 0, 0}, 1.0, 2);
    const std::vector<float> values(grid.num_points(), 1.f);
    LANGSVR_CHECK_ERROR_CONTAINS(marching_cubes(grid, std::vector<float>(3, 0.f), 0.f), "point values");
    const std::vector<float> weights(5, 1.f);
    LANGSVR_CHECK_ERROR_CONTAINS(marching_cubes(grid, values, 0.f, &weights), "point weights");
    const std::vector<uint8_t> mask(7, 1);
    LANGSVR_CHECK_ERROR_CONTAINS(marching_cubes(grid, values, 0.f, nullptr, &mask), "voxel mask");
    LANGSVR_CHECK_ERROR_CONTAINS(marching_cubes(grid, values, std::nanf("")), "iso");
    // Non-finite corner values skip the voxel instead of producing NaN vertices.
    std::vector<float> with_nan = sphere_sdf(grid, {0, 0, 0}, 0.3);
    with_nan[grid.corners[0]] = std::nanf("");
    const MarchingCubesResult mc = marching_cubes(grid, with_nan, 0.f);
    for (const Vec3f& p : mc.mesh.positions) CHECK(std::isfinite(p.x + p.y + p.z));
    for (uint32_t v : mc.triangle_voxel) CHECK(v != 0);
}

TEST_CASE("TSDF fusion of analytic sphere renders recovers the sphere") {
    for (uint64_t seed : {51, 52, 53}) {
        CAPTURE(seed);
        std::mt19937_64 rng(seed);
        std::uniform_real_distribution<double> u(-1, 1);
        const Vec3d centre{u(rng), u(rng), u(rng)};
        const double radius = 0.5 + 0.3 * std::abs(u(rng));
        const Grid grid = Grid::dense(centre + Vec3d{u(rng), u(rng), u(rng)} * (0.1 * radius), 2.5 * radius, 6);
        const double h = grid.level_size(6);
        std::vector<DepthView> views;
        for (const Camera& cam : cameras_around(centre, 3.5 * radius, 120, 100, rng))
            views.push_back(render_sphere(cam, centre, radius));

        const TsdfField field = fuse_tsdf(grid, views);
        REQUIRE(field.sdf.size() == grid.num_points());
        REQUIRE(field.weight.size() == grid.num_points());
        const double band = TsdfOptions{}.band_voxels * h;  // the default adaptive band on a dense grid
        size_t unseen = 0;
        for (size_t p = 0; p < grid.num_points(); ++p) {
            const double dist = norm(grid.point_position(p) - centre) - radius;
            CAPTURE(dist / band);
            CHECK(field.sdf[p] >= -float(band));  // world units, within the point's band
            CHECK(field.sdf[p] <= float(band));
            if (field.weight[p] == 0) {
                // Never observed: deep inside, or free space that every view sees against the
                // background (no depth there).
                unseen += 1;
                CHECK(field.sdf[p] == float(band));
            }
            // The cameras surround the sphere, so every point near its surface is observed.
            if (std::abs(dist) < 0.5 * band) CHECK(field.weight[p] > 0);
            // Deeper inside than the band (in z-depth, which is up to 1/cos(angle off the
            // axis) shorter than along the ray): hidden from every view.
            if (dist < -1.3 * band) CHECK(field.weight[p] == 0);
            // Farther outside than the band: free space for every view that has depth there.
            if (dist > 1.3 * band && field.weight[p] > 0) CHECK(field.sdf[p] > 0);
        }
        CHECK(unseen > 0);

        const MarchingCubesResult mc = marching_cubes(grid, field.sdf, 0.f, &field.weight);
        REQUIRE(mc.mesh.num_triangles() > 500);
        // Distance errors in voxel sizes. Projective distances from views that graze the surface
        // make the fused field slightly asymmetric across it, so the surface comes out a few
        // hundredths of a voxel too large on average (the signed mean), up to about half a voxel
        // at worst.
        std::vector<double> errors;
        double signed_sum = 0;
        for (const Vec3f& p : mc.mesh.positions) {
            const double e = (norm(to_d(p) - centre) - radius) / h;
            errors.push_back(std::abs(e));
            signed_sum += e;
        }
        std::sort(errors.begin(), errors.end());
        const double mean = std::accumulate(errors.begin(), errors.end(), 0.0) / double(errors.size());
        const double bias = signed_sum / double(errors.size());
        const double p99 = errors[errors.size() * 99 / 100], worst = errors.back();
        MESSAGE("seed " << seed << ": " << errors.size() << " vertices, error in voxel sizes: mean " << mean
                        << ", signed mean " << bias << ", 99th percentile " << p99 << ", worst " << worst);
        CHECK(mean < 0.08);
        CHECK(std::abs(bias) < 0.05);
        CHECK(p99 < 0.35);
        CHECK(worst < 0.75);
        CHECK(total_area(mc.mesh) == doctest::Approx(4 * kPi * radius * radius).epsilon(0.03));
        const EdgeReport edges = edge_report(mc.mesh);
        CHECK(edges.boundary == 0);
        CHECK(edges.bad == 0);
    }
}

TEST_CASE("TSDF fusion: the adaptive band meshes coarse voxels that a fine fixed band loses") {
    // A wall at depth 2 seen head-on, on a grid of coarse voxels (level 3, side 1/8) with a few
    // subdivided twice (side 1/32). The wall crosses coarse voxels away from their corners.
    Grid grid = Grid::dense({0.01, -0.02, 2.06}, 1.0, 3);  // coarse voxel faces 6.5 cm before and 6 cm behind the wall
    for (int split = 0; split < 2; ++split) {
        std::vector<uint64_t> paths;
        std::vector<uint8_t> levels;
        for (size_t v = 0; v < grid.num_voxels(); ++v) {
            const bool refine = v % 13 == 0 && grid.levels[v] < 5;
            if (!refine) {
                paths.push_back(grid.paths[v]);
                levels.push_back(grid.levels[v]);
                continue;
            }
            for (uint64_t child = 0; child < 8; ++child) {
                paths.push_back(grid.paths[v] << 3 | child);
                levels.push_back(uint8_t(grid.levels[v] + 1));
            }
        }
        grid.assign(paths, levels);
    }
    const int W = 96, H = 96;
    DepthView wall;
    wall.camera = axis_camera({0, 0, 0}, W, H, 96);
    wall.depth = ImageF(W, H, 1, 2.f);
    auto straddling_coarse_voxels = [&](const MarchingCubesResult& mc) {
        std::set<uint32_t> with_triangles(mc.triangle_voxel.begin(), mc.triangle_voxel.end());
        size_t straddling = 0, meshed = 0;
        for (size_t v = 0; v < grid.num_voxels(); ++v) {
            if (grid.levels[v] != 3) continue;
            const Vec3d lo = grid.voxel_min(v);
            const double side = grid.voxel_size(v);
            // Wholly inside the view (with a margin) and cut by the wall.
            if (!(lo.z < 2 && lo.z + side > 2)) continue;
            bool inside = true;
            for (double x : {lo.x, lo.x + side})
                for (double y : {lo.y, lo.y + side})
                    for (double z : {lo.z, lo.z + side}) inside &= std::abs(x / z) < 0.45 && std::abs(y / z) < 0.45;
            if (!inside) continue;
            ++straddling;
            meshed += with_triangles.count(uint32_t(v));
        }
        return std::make_pair(straddling, meshed);
    };
    const TsdfField adaptive = fuse_tsdf(grid, {wall});
    const MarchingCubesResult mesh = marching_cubes(grid, adaptive.sdf, 0.f, &adaptive.weight);
    const auto [straddling, meshed] = straddling_coarse_voxels(mesh);
    REQUIRE(straddling > 4);
    CHECK(meshed == straddling);
    // Every vertex is on the wall, also in fine voxels whose corners have coarse neighbours' bands
    // (the distance is linear within the band, and the fused values are in world units).
    double worst = 0;
    for (const Vec3f& v : mesh.mesh.positions) worst = std::max(worst, std::abs(double(v.z) - 2.0));
    CHECK(mesh.mesh.num_vertices() > 50);
    CHECK(worst < 1e-4);
    TsdfOptions fine;
    fine.band = grid.level_size(5);  // a quarter of a coarse voxel: its corners clamp or drop
    const TsdfField fixed = fuse_tsdf(grid, {wall}, fine);
    CHECK(straddling_coarse_voxels(marching_cubes(grid, fixed.sdf, 0.f, &fixed.weight)).second < straddling / 2);
    fine.band_voxels = 0;
    CHECK_THROWS_WITH_AS(fuse_tsdf(grid, {wall}, fine), doctest::Contains("band_voxels"), Error);
}

TEST_CASE("TSDF fusion: truncation, occlusion, alpha threshold, border crop and weighted mean") {
    // One camera at the origin looking along +z at a wall at depth 2; grid points span z in
    // [1.5, 2.5] and all project into the image.
    const Grid grid = Grid::dense({0, 0, 2}, 1.0, 3);
    const int W = 64, H = 64;
    const Camera cam = axis_camera({0, 0, 0}, W, H, 64);
    const double band = 0.2;
    DepthView wall;
    wall.camera = cam;
    wall.depth = ImageF(W, H, 1, 2.f);
    wall.alpha = ImageF(W, H, 1, 0.8f);
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < W / 2; ++x) wall.alpha.at(x, y, 0) = 0.3f;  // left half: below min_alpha
    TsdfOptions options;
    options.band = band;
    options.min_alpha = 0.5;
    options.border_crop = 0.0;

    SUBCASE("one view: each point by the documented rule") {
        const TsdfField field = fuse_tsdf(grid, {wall}, options);
        size_t kept = 0, occluded = 0, low_alpha = 0, clamped = 0;
        for (size_t p = 0; p < grid.num_points(); ++p) {
            const Vec3d x = grid.point_position(p);
            const double u = 64 * x.x / x.z + 32;
            const double sdf = (2 - x.z) / band;
            CAPTURE(x.x);
            CAPTURE(x.z);
            if (u < 32) {
                CHECK(field.weight[p] == 0.f);  // alpha 0.3 < 0.5
                CHECK(field.sdf[p] == float(band));
                low_alpha += 1;
            } else if (sdf < -1) {
                CHECK(field.weight[p] == 0.f);  // hidden behind the wall
                CHECK(field.sdf[p] == float(band));
                occluded += 1;
            } else {
                CHECK(field.weight[p] == doctest::Approx(0.8));
                CHECK(field.sdf[p] == doctest::Approx(band * std::min(sdf, 1.0)).epsilon(1e-5));
                kept += 1;
                clamped += sdf > 1;
            }
        }
        CHECK(kept > 0);
        CHECK(occluded > 0);
        CHECK(low_alpha > 0);
        CHECK(clamped > 0);

        // With min_alpha 0.2 the left half counts too, with its own alpha.
        TsdfOptions permissive = options;
        permissive.min_alpha = 0.2;
        const TsdfField all = fuse_tsdf(grid, {wall}, permissive);
        for (size_t p = 0; p < grid.num_points(); ++p) {
            const Vec3d x = grid.point_position(p);
            if ((2 - x.z) / band >= -1) CHECK(all.weight[p] == doctest::Approx(64 * x.x / x.z + 32 < 32 ? 0.3 : 0.8));
        }
    }

    SUBCASE("two views: weighted mean, and a view that sees a point only counts where it is not occluded") {
        DepthView farther = wall;
        farther.depth = ImageF(W, H, 1, 2.1f);
        farther.alpha = ImageF(W, H, 1, 0.6f);
        const TsdfField field = fuse_tsdf(grid, {wall, farther}, options);
        for (size_t p = 0; p < grid.num_points(); ++p) {
            const Vec3d x = grid.point_position(p);
            if (64 * x.x / x.z + 32 < 32) continue;  // the first view's low-alpha half
            const double s1 = (2 - x.z) / band, s2 = (2.1 - x.z) / band;
            double w = 0, ws = 0;
            if (s1 >= -1) w += 0.8, ws += 0.8 * std::min(s1, 1.0);
            if (s2 >= -1) w += 0.6, ws += 0.6 * std::min(s2, 1.0);
            CAPTURE(x.z);
            CHECK(field.weight[p] == doctest::Approx(w));
            CHECK(field.sdf[p] == doctest::Approx(band * (w > 0 ? ws / w : 1.0)).epsilon(1e-5));
        }
    }

    SUBCASE("border crop and points behind the camera are never observed") {
        TsdfOptions cropped = options;
        cropped.border_crop = 0.25;
        cropped.min_alpha = 0;
        // Move the camera into the grid: points with z <= 1.9 are behind it.
        DepthView inside = wall;
        inside.camera.position = {0, 0, 1.9};
        inside.depth = ImageF(W, H, 1, 0.1f);
        const TsdfField field = fuse_tsdf(grid, {inside}, cropped);
        size_t behind = 0, cropped_out = 0, seen = 0;
        for (size_t p = 0; p < grid.num_points(); ++p) {
            const Vec3d x = grid.point_position(p);
            const double z = x.z - 1.9;
            const double u = 64 * x.x / z + 32, v = 64 * x.y / z + 32;
            if (z <= 0) {
                behind += 1;
                CHECK(field.weight[p] == 0.f);
                CHECK(field.sdf[p] == float(band));
            } else if (u < 16 || u >= 48 || v < 16 || v >= 48) {
                cropped_out += 1;
                CHECK(field.weight[p] == 0.f);
            } else if ((0.1 - z) / band >= -1) {
                seen += 1;
                CHECK(field.weight[p] > 0.f);
            }
        }
        CHECK(behind > 0);
        CHECK(cropped_out > 0);
        CHECK(seen > 0);
    }
}

TEST_CASE("TSDF depth sampling: bilinear between 4 taps, none next to holes") {
    // depth(px, py) = 2 + 0.01 px, with a hole at pixel (40, 30). The grid point at the origin is
    // placed at chosen pixel coordinates by moving the camera.
    const Grid grid = Grid::dense({0, 0, 0}, 2.0, 1);
    size_t origin = grid.num_points();
    for (size_t p = 0; p < grid.num_points(); ++p)
        if (norm(grid.point_position(p)) < 1e-12) origin = p;
    REQUIRE(origin < grid.num_points());
    const int W = 64, H = 48;
    DepthView view;
    view.depth = ImageF(W, H, 1);
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) view.depth.at(x, y, 0) = float(2 + 0.01 * x);
    view.depth.at(40, 30, 0) = 0.f;
    TsdfOptions options;
    options.band = 1.0;
    options.border_crop = 0;
    const double focal = 50, z = 2;
    auto fused_at = [&](double u, double v, float& weight) {
        // Place the camera so the origin projects to (u, v) at depth z.
        view.camera = axis_camera({-z * (u - W / 2.0) / focal, -z * (v - H / 2.0) / focal, -z}, W, H, focal);
        const TsdfField f = fuse_tsdf(grid, {view}, options);
        weight = f.weight[origin];
        return f.sdf[origin];
    };
    float weight = 0;
    // All 4 taps valid: bilinear reproduces the linear ramp at u - 0.5.
    CHECK(fused_at(20.3, 10.7, weight) == doctest::Approx(0.01 * (20.3 - 0.5)).epsilon(1e-4));
    CHECK(weight == 1.f);
    // One of the 4 taps is the hole: no observation, although the containing pixel (41, 30) has data.
    CHECK(fused_at(41.2, 30.2, weight) == 1.f);
    CHECK(weight == 0.f);
    // Taps (41..42, 29..30) clear the hole.
    CHECK(fused_at(41.6, 30.2, weight) == doctest::Approx(0.01 * (41.6 - 0.5)).epsilon(1e-4));
    CHECK(weight == 1.f);
    // At the image border the taps are clamped to the edge pixels.
    CHECK(fused_at(0.2, 0.3, weight) == doctest::Approx(0.0).epsilon(1e-4));
    CHECK(weight == 1.f);
    // Negative and non-finite depths are no data too.
    for (float bad : {-1.f, std::numeric_limits<float>::infinity(), std::nanf("")}) {
        view.depth.at(20, 10, 0) = bad;
        CHECK(fused_at(20.3, 10.7, weight) == 1.f);
        CHECK(weight == 0.f);
    }
}

TEST_CASE("TSDF fusion argument errors") {
    const Grid grid = Grid::dense({0, 0, 0}, 1.0, 2);
    DepthView good;
    good.camera = axis_camera({0, 0, -2}, 32, 24, 30);
    good.depth = ImageF(32, 24, 1, 2.f);
    DepthView small = good;
    small.depth = ImageF(16, 12, 1, 2.f);
    LANGSVR_CHECK_ERROR_CONTAINS(fuse_tsdf(grid, {good, small}), "view 1");
    try {
        fuse_tsdf(grid, {good, small});
    } catch (const Error& e) {
        CHECK(e.status() == Status::invalid_argument);
    }
    DepthView rgb = good;
    rgb.depth = ImageF(32, 24, 3, 2.f);
    LANGSVR_CHECK_ERROR_CONTAINS(fuse_tsdf(grid, {rgb}), "view 0: depth map must have 1 channel");
    DepthView bad_alpha = good;
    bad_alpha.alpha = ImageF(31, 24, 1, 1.f);
    LANGSVR_CHECK_ERROR_CONTAINS(fuse_tsdf(grid, {good, good, bad_alpha}), "view 2: alpha map");
    DepthView bad_camera = good;
    bad_camera.camera.fx = -1;
    LANGSVR_CHECK_ERROR_CONTAINS(fuse_tsdf(grid, {bad_camera}), "view 0");
    TsdfOptions options;
    options.band = -1;
    LANGSVR_CHECK_ERROR_CONTAINS(fuse_tsdf(grid, {good}, options), "band");
    options = {};
    options.border_crop = 0.5;
    LANGSVR_CHECK_ERROR_CONTAINS(fuse_tsdf(grid, {good}, options), "border_crop");
    // No views: nothing observed.
    const TsdfField none = fuse_tsdf(grid, {});
    CHECK(std::all_of(none.weight.begin(), none.weight.end(), [](float w) { return w == 0.f; }));
    CHECK(std::all_of(none.sdf.begin(), none.sdf.end(), [](float s) { return s > 0.f; }));  // a band in front
}

TEST_CASE("timing: fuse and marching cubes on a dense 128^3 sphere") {
    std::mt19937_64 rng(61);
    const Vec3d centre{0.1, -0.05, 0.02};
    const double radius = 0.6;
    std::vector<DepthView> views;
    for (const Camera& cam : cameras_around(centre, 3.0, 256, 256, rng))
        views.push_back(render_sphere(cam, centre, radius));
    const Grid grid = Grid::dense({0, 0, 0}, 2.0, 7);
    const double h = grid.level_size(7);
    using clock = std::chrono::steady_clock;
    const auto t0 = clock::now();
    const TsdfField field = fuse_tsdf(grid, views);
    const auto t1 = clock::now();
    const MarchingCubesResult mc = marching_cubes(grid, field.sdf, 0.f, &field.weight);
    const auto t2 = clock::now();
    double worst = 0, sum = 0;
    for (const Vec3f& p : mc.mesh.positions) {
        const double e = std::abs(norm(to_d(p) - centre) - radius) / h;
        worst = std::max(worst, e);
        sum += e;
    }
    MESSAGE("128^3 dense grid (" << grid.num_points() << " points), " << views.size() << " views of 256x256: fuse "
                                 << std::chrono::duration<double>(t1 - t0).count() << " s, marching cubes "
                                 << std::chrono::duration<double>(t2 - t1).count() << " s; " << mc.mesh.num_vertices()
                                 << " vertices, " << mc.mesh.num_triangles() << " triangles, error in voxel sizes: mean "
                                 << sum / double(mc.mesh.num_vertices()) << ", worst " << worst << "; "
                                 << num_threads() << " threads");
    CHECK(mc.mesh.num_triangles() > 10000);
    CHECK(worst < 0.75);
}
