// SPDX-License-Identifier: Apache-2.0
// Scene meshes (mesh/scene_mesh.h): a voxel scene holding a dense ball is rendered, fused and
// meshed back onto the ball's surface; query parts split the triangles by instance.
#include <cmath>
#include <random>
#include <set>
#include <vector>

#include <nlohmann/json.hpp>

#include "../io/mesh_fixtures.h"
#include "langsvr/io/mesh_io.h"
#include "langsvr/mesh/scene_mesh.h"
#include "langsvr/query/scene_query.h"
#include "test_support.h"

using namespace langsvr;

namespace {

/// A dense level-5 grid over [-1, 1]^3 whose corner densities are opaque inside a ball of radius
/// `radius` around `centre` and empty outside, with a random base colour per voxel.
VoxelScene ball_scene(Vec3d centre, double radius, uint64_t seed) {
    VoxelScene scene;
    scene.grid = Grid::dense({0, 0, 0}, 2.0, 5);
    reset_fields(scene, 0);
    scene.inside_center = {0, 0, 0};
    scene.inside_extent = 2.0;
    for (size_t p = 0; p < scene.grid.num_points(); ++p)
        scene.fields.density[p] = norm(scene.grid.point_position(p) - centre) < radius ? 3.0f : kEmptyDensity;
    std::mt19937_64 rng(seed);
    for (size_t v = 0; v < scene.num_voxels(); ++v)
        for (int ch = 0; ch < 3; ++ch) scene.fields.sh[v * 48 + size_t(ch)] = float(int(rng() % 200) - 100) / 100.0f;
    scene.active_sh_degree = 0;
    return scene;
}

std::vector<Camera> ring_cameras(int count, double distance) {
    std::vector<Camera> cams;
    for (int i = 0; i < count; ++i) {
        const double a = 2 * 3.14159265358979 * i / count, z = (i % 2 ? 0.6 : -0.4);
        cams.push_back(Camera::look_at({distance * std::cos(a), distance * std::sin(a), z}, {0, 0, 0}, {0, 0, 1}, 64, 64, 0.9));
    }
    return cams;
}

}  // namespace

TEST_CASE("extract_scene_mesh: a ball of opaque voxels meshes onto its surface, coloured by its voxels") {
    for (uint64_t seed : {1ull, 2ull}) {
        CAPTURE(seed);
        std::mt19937_64 rng(seed);
        const Vec3d centre{double(int(rng() % 21) - 10) / 100.0, double(int(rng() % 21) - 10) / 100.0, 0.0};
        const double radius = 0.45 + double(rng() % 20) / 100.0, h = 2.0 / 32;
        const VoxelScene scene = ball_scene(centre, radius, seed);
        size_t reports = 0;
        const SceneMesh m = extract_scene_mesh(scene, ring_cameras(12, 3.0), {}, [&](size_t, size_t, const char*) { ++reports; });
        CHECK(reports == 13);  // one per view, one for the mesh
        REQUIRE(m.mesh.num_triangles() > 200);
        CHECK(m.triangle_voxel.size() == m.mesh.num_triangles());
        REQUIRE(m.vertex_voxel.size() == m.mesh.num_vertices());
        REQUIRE(m.mesh.colors.size() == m.mesh.num_vertices());
        // The opaque region is the ball grown by up to one voxel (a corner inside makes the voxel
        // dense near it). The median depth is the midpoint of the voxel segment where T crosses
        // 0.5, so the fused surface may also sit up to about a voxel inside the ball.
        double worst_inside = 0, worst_outside = 0;
        size_t inward = 0;
        double mean_facing = 0;
        for (size_t i = 0; i < m.mesh.num_vertices(); ++i) {
            const double r = norm(Vec3d(m.mesh.positions[i]) - centre);
            worst_inside = std::max(worst_inside, radius - r);
            worst_outside = std::max(worst_outside, r - radius);
            CHECK(m.mesh.colors[i] == voxel_base_color8(scene, m.vertex_voxel[i]));
            const double facing = dot(Vec3d(m.mesh.normals[i]), normalized(Vec3d(m.mesh.positions[i]) - centre));
            inward += facing <= 0;
            mean_facing += facing / double(m.mesh.num_vertices());
        }
        // Normals point away from the ball, towards the free space the cameras look from. The
        // median depth is that of one voxel segment's midpoint, so the fused surface has bumps of
        // about a voxel and a few vertices on their flanks lean inwards.
        MESSAGE("normals: mean cosine to the radial direction " << mean_facing << ", " << inward << " of "
                                                                << m.mesh.num_vertices() << " vertices lean inwards");
        CHECK(mean_facing > 0.8);
        CHECK(double(inward) < 0.02 * double(m.mesh.num_vertices()));
        MESSAGE("radius " << radius << ": vertices between " << -worst_inside / h << " and " << worst_outside / h
                          << " voxels off the sphere");
        CHECK(worst_inside < 1.0 * h);
        CHECK(worst_outside < 1.5 * h);
    }
    CHECK_THROWS_WITH_AS(extract_scene_mesh(ball_scene({0, 0, 0}, 0.5, 1), {}), doctest::Contains("no cameras"), Error);
    std::vector<Camera> bad = ring_cameras(3, 3.0);
    bad[2].fx = -1;
    CHECK_THROWS_WITH_AS(extract_scene_mesh(ball_scene({0, 0, 0}, 0.5, 1), bad), doctest::Contains("camera 2"), Error);
}

TEST_CASE("query_mesh_parts: one part per instance plus the rest, partitioning the triangles with their attributes") {
    const VoxelScene scene = ball_scene({0, 0, 0}, 0.6, 3);
    const SceneMesh m = extract_scene_mesh(scene, ring_cameras(8, 3.0));
    REQUIRE(m.mesh.num_triangles() > 100);
    // Two fake instances: voxels with x > 0.2 and voxels with x < -0.2, relevancy = x.
    query::SceneQueryResult q;
    q.voxel_relevancy.resize(scene.num_voxels());
    q.voxel_instance.assign(scene.num_voxels(), -1);
    q.instances.resize(2);
    for (size_t v = 0; v < scene.num_voxels(); ++v) {
        const double x = scene.grid.voxel_center(v).x;
        q.voxel_relevancy[v] = float(x);
        if (x > 0.2) q.voxel_instance[v] = 0;
        if (x < -0.2) q.voxel_instance[v] = 1;
    }
    const std::vector<MeshPart> parts = query_mesh_parts(m, q, true);
    REQUIRE(parts.size() == 3);
    CHECK(parts[0].name == "instance_0");
    CHECK(parts[1].label == 1);
    CHECK(parts[2].name == "rest");
    size_t triangles = 0;
    for (const MeshPart& part : parts) {
        CAPTURE(part.name);
        CHECK(part.mesh.num_triangles() > 0);
        triangles += part.mesh.num_triangles();
        REQUIRE(part.mesh.relevancy.size() == part.mesh.num_vertices());
        REQUIRE(part.mesh.labels.size() == part.mesh.num_vertices());
        REQUIRE(part.mesh.colors.size() == part.mesh.num_vertices());
        std::set<uint32_t> used(part.mesh.indices.begin(), part.mesh.indices.end());
        CHECK(used.size() == part.mesh.num_vertices());  // no unused vertices
        for (size_t t = 0; t < part.mesh.num_triangles(); ++t) {
            // The triangle's centroid is on its instance's side (vertices may straddle the cut).
            double cx = 0;
            for (int c = 0; c < 3; ++c) cx += part.mesh.positions[part.mesh.indices[t * 3 + size_t(c)]].x / 3.0;
            if (part.label == 0) CHECK(cx > 0.2 - 2.0 / 32);
            if (part.label == 1) CHECK(cx < -0.2 + 2.0 / 32);
        }
    }
    CHECK(triangles == m.mesh.num_triangles());
    CHECK(query_mesh_parts(m, q, false).size() == 2);

    // The parts as files: a valid glTF (bounds, indices, counts) with one node per part whose
    // attributes read back exactly, and a PLY with every vertex and the label property.
    test::TempDir dir;
    const std::string glb = dir.file("query.glb"), ply = dir.file("query.ply");
    write_mesh(glb, parts);
    write_mesh(ply, parts);
    const tinygltf::Model model = test::check_gltf_valid(glb);
    CHECK(model.nodes.size() == 3);
    const std::vector<MeshPart> back = read_mesh_gltf(glb);
    REQUIRE(back.size() == parts.size());
    for (size_t i = 0; i < parts.size(); ++i) {
        CHECK(back[i].name == parts[i].name);
        CHECK(back[i].mesh.indices == parts[i].mesh.indices);
        CHECK(back[i].mesh.labels == parts[i].mesh.labels);
        CHECK(back[i].mesh.relevancy == parts[i].mesh.relevancy);
    }
    const test::PlyFile file = test::read_ply(ply);
    size_t vertices = 0;
    for (const MeshPart& part : parts) vertices += part.mesh.num_vertices();
    CHECK(file.vertex.at("x").size() == vertices);
    CHECK(file.vertex.count("label") == 1);
    CHECK(file.faces.size() == triangles);
    CHECK_THROWS_WITH_AS(write_mesh(dir.file("query.obj"), parts), doctest::Contains("query.obj"), Error);
    // A part is one object: every vertex carries the part's label.
    for (const MeshPart& part : parts)
        for (int32_t l : part.mesh.labels) REQUIRE(l == part.label);
    // A label in a file that no 32-bit integer holds is a format error, not undefined behaviour.
    const std::string gltf = dir.file("labels.gltf");
    write_mesh(gltf, {parts[1]});
    nlohmann::json doc = nlohmann::json::parse(read_file_text(gltf));
    REQUIRE(doc["nodes"][0]["extras"]["label"] == 1);
    doc["nodes"][0]["extras"]["label"] = 1e30;
    const std::string text = doc.dump();
    write_file_atomically(gltf, text.data(), text.size());
    CHECK_THROWS_WITH_AS(read_mesh_gltf(gltf), doctest::Contains("not a 32-bit integer"), Error);
    // Inconsistent inputs are refused.
    SceneMesh broken = m;
    broken.triangle_voxel.pop_back();
    CHECK_THROWS_WITH_AS(query_mesh_parts(broken, q, true), doctest::Contains("triangle voxels"), Error);
    CHECK_THROWS_WITH_AS(select_triangles(m.mesh, std::vector<uint8_t>(3, 1)), doctest::Contains("keep flags"), Error);
    q.voxel_instance.pop_back();
    CHECK_THROWS_WITH_AS(query_mesh_parts(m, q, true), doctest::Contains("instance labels"), Error);
}
