// SPDX-License-Identifier: Apache-2.0
// Mesh files (io/mesh_io.h): random meshes round-trip exactly through .gltf, .glb (read back with
// read_mesh_gltf and checked with check_gltf_valid) and PLY (read back with read_ply); the file
// layouts the header promises; and the errors.

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <array>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "io/tinygltf_config.h"
#include "langsvr/grid/voxel_scene.h"
#include "langsvr/io/mesh_io.h"
#include "langsvr/io/voxel_export.h"
#include "langsvr/util/files.h"
#include "mesh_fixtures.h"
#include "test_support.h"

using namespace langsvr;
using namespace langsvr::test;

namespace {

/// Uniform in [lo, hi) from raw 64-bit words (portable, unlike std::uniform_real_distribution).
double uniform(std::mt19937_64& rng, double lo, double hi) { return lo + (hi - lo) * double(rng() >> 11) * 0x1p-53; }

/// Which optional attributes a random mesh gets.
struct Have {
    bool normals = false, colors = false, relevancy = false, labels = false;
};

Have random_have(std::mt19937_64& rng) {
    const uint64_t bits = rng();
    return {(bits & 1) != 0, (bits & 2) != 0, (bits & 4) != 0, (bits & 8) != 0};
}

/// n vertices (positions over several magnitudes, unit normals, any colour, relevancy of either
/// sign, labels up to +-2^24) and `triangles` random triangles over them.
TriangleMesh random_mesh(std::mt19937_64& rng, size_t n, size_t triangles, const Have& have) {
    TriangleMesh m;
    for (size_t i = 0; i < n; ++i) {
        const double scale = std::pow(10.0, double(rng() % 7) - 3.0);
        m.positions.push_back(Vec3f(Vec3d{uniform(rng, -scale, scale), uniform(rng, -scale, scale),
                                          uniform(rng, -scale, scale)}));
        if (have.normals) {
            Vec3d d;
            do {
                d = {uniform(rng, -1, 1), uniform(rng, -1, 1), uniform(rng, -1, 1)};
            } while (norm(d) < 0.1);
            m.normals.push_back(Vec3f(normalized(d)));
        }
        if (have.colors) m.colors.push_back({uint8_t(rng()), uint8_t(rng()), uint8_t(rng())});
        if (have.relevancy) m.relevancy.push_back(float(uniform(rng, -3.0, 3.0)));
        if (have.labels) {
            static constexpr int32_t kSpecial[4] = {-1, 0, 1 << 24, -(1 << 24)};
            m.labels.push_back(rng() % 3 ? int32_t(rng() % 1000) : kSpecial[rng() % 4]);
        }
    }
    for (size_t t = 0; t < triangles * 3; ++t) m.indices.push_back(uint32_t(rng() % n));
    return m;
}

/// 1..4 parts: triangle meshes, point sets and (glTF only) empty parts, with names JSON must escape.
std::vector<MeshPart> random_parts(uint64_t seed, bool for_ply) {
    std::mt19937_64 rng(seed);
    const Have shared = random_have(rng);  // PLY: one vertex layout for all parts
    const size_t count = 1 + rng() % 4;
    std::vector<MeshPart> parts;
    for (size_t k = 0; k < count; ++k) {
        MeshPart part;
        part.name = fmt::format("part {} \"{}\" \xc3\xbc/\\", k, seed % 1000);
        part.label = rng() % 3 ? int(rng() % 100) : -1;
        const Have have = for_ply ? shared : random_have(rng);
        const int kind = int(rng() % 5);  // 0-2: triangles, 3: points, 4: empty
        const size_t n = kind == 4 ? 0 : 1 + rng() % 200;
        const size_t triangles = kind <= 2 ? 1 + rng() % 300 : 0;
        part.mesh = random_mesh(rng, n, triangles, have);
        parts.push_back(std::move(part));
    }
    return parts;
}

/// Exact equality of every attribute (counts of mismatches, so a failure says how bad it is).
void check_same_mesh(const TriangleMesh& got, const TriangleMesh& want) {
    REQUIRE(got.positions.size() == want.positions.size());
    REQUIRE(got.normals.size() == want.normals.size());
    REQUIRE(got.colors.size() == want.colors.size());
    REQUIRE(got.relevancy.size() == want.relevancy.size());
    REQUIRE(got.labels.size() == want.labels.size());
    REQUIRE(got.indices.size() == want.indices.size());
    size_t bad_position = 0, bad_normal = 0, bad_color = 0, bad_relevancy = 0, bad_label = 0, bad_index = 0;
    for (size_t i = 0; i < got.positions.size(); ++i)
        for (int k = 0; k < 3; ++k) bad_position += got.positions[i][k] != want.positions[i][k];
    for (size_t i = 0; i < got.normals.size(); ++i)
        for (int k = 0; k < 3; ++k) bad_normal += got.normals[i][k] != want.normals[i][k];
    for (size_t i = 0; i < got.colors.size(); ++i) bad_color += got.colors[i] != want.colors[i];
    for (size_t i = 0; i < got.relevancy.size(); ++i) bad_relevancy += got.relevancy[i] != want.relevancy[i];
    for (size_t i = 0; i < got.labels.size(); ++i) bad_label += got.labels[i] != want.labels[i];
    for (size_t i = 0; i < got.indices.size(); ++i) bad_index += got.indices[i] != want.indices[i];
    CHECK(bad_position == 0);
    CHECK(bad_normal == 0);
    CHECK(bad_color == 0);
    CHECK(bad_relevancy == 0);
    CHECK(bad_label == 0);
    CHECK(bad_index == 0);
}

void check_same_parts(const std::vector<MeshPart>& got, const std::vector<MeshPart>& want) {
    REQUIRE(got.size() == want.size());
    for (size_t k = 0; k < got.size(); ++k) {
        INFO("part " << k);
        CHECK(got[k].name == want[k].name);
        CHECK(got[k].label == want[k].label);
        check_same_mesh(got[k].mesh, want[k].mesh);
    }
}

/// The parts as the one mesh a PLY file holds: indices offset by the vertices before each part.
TriangleMesh concatenate(const std::vector<MeshPart>& parts) {
    TriangleMesh all;
    for (const MeshPart& p : parts) {
        const uint32_t offset = uint32_t(all.positions.size());
        const TriangleMesh& m = p.mesh;
        all.positions.insert(all.positions.end(), m.positions.begin(), m.positions.end());
        all.normals.insert(all.normals.end(), m.normals.begin(), m.normals.end());
        all.colors.insert(all.colors.end(), m.colors.begin(), m.colors.end());
        all.relevancy.insert(all.relevancy.end(), m.relevancy.begin(), m.relevancy.end());
        all.labels.insert(all.labels.end(), m.labels.begin(), m.labels.end());
        for (const uint32_t i : m.indices) all.indices.push_back(offset + i);
    }
    return all;
}

/// The mesh of a PLY file, checking the header layout the contract promises.
TriangleMesh ply_to_mesh(const PlyFile& ply, const std::string& label_property = "label") {
    bool names_langsvr = false;
    for (const auto& c : ply.comments) names_langsvr = names_langsvr || c.find("langsvr") != std::string::npos;
    CHECK(names_langsvr);
    REQUIRE(!ply.elements.empty());
    REQUIRE(ply.elements.size() <= 2);
    const PlyElement& vertex = ply.elements[0];
    CHECK(vertex.name == "vertex");
    std::vector<std::string> names;
    for (const auto& p : vertex.properties) {
        names.push_back(p.name);
        const std::string want = p.name == "red" || p.name == "green" || p.name == "blue" ? "uchar"
                                 : p.name == label_property                                ? "int"
                                                                                           : "float";
        CHECK(p.type == want);
        CHECK(p.count_type.empty());
    }
    auto has = [&](const std::string& name) { return ply.vertex.count(name) > 0; };
    std::vector<std::string> expected{"x", "y", "z"};
    if (has("nx")) expected.insert(expected.end(), {"nx", "ny", "nz"});
    if (has("red")) expected.insert(expected.end(), {"red", "green", "blue"});
    if (has("relevancy")) expected.push_back("relevancy");
    if (has(label_property)) expected.push_back(label_property);
    CHECK(names == expected);  // this order, and nothing else

    TriangleMesh m;
    auto col = [&](const std::string& name, size_t i) { return ply.vertex.at(name)[i]; };
    for (size_t i = 0; i < vertex.count; ++i) {
        m.positions.push_back({float(col("x", i)), float(col("y", i)), float(col("z", i))});
        if (has("nx")) m.normals.push_back({float(col("nx", i)), float(col("ny", i)), float(col("nz", i))});
        if (has("red")) m.colors.push_back({uint8_t(col("red", i)), uint8_t(col("green", i)), uint8_t(col("blue", i))});
        if (has("relevancy")) m.relevancy.push_back(float(col("relevancy", i)));
        if (has(label_property)) m.labels.push_back(int32_t(col(label_property, i)));
    }
    if (ply.elements.size() == 2) {
        const PlyElement& face = ply.elements[1];
        CHECK(face.name == "face");
        REQUIRE(face.properties.size() == 1);
        CHECK(face.properties[0].name == "vertex_indices");
        CHECK(face.properties[0].count_type == "uchar");
        CHECK(face.properties[0].type == "int");
        size_t not_triangles = 0;
        for (const auto& f : ply.faces) {
            not_triangles += f.size() != 3;
            for (const int64_t i : f) m.indices.push_back(uint32_t(i));
        }
        CHECK(not_triangles == 0);
    }
    return m;
}

auto status_of = [](auto&& f) {
    try {
        f();
    } catch (const Error& e) {
        return e.status();
    }
    return Status::ok;
};

/// Files other than `keep` left in a folder (temporaries of the atomic writes).
size_t stray_files(const std::filesystem::path& dir, const std::set<std::string>& keep) {
    size_t n = 0;
    for (const auto& e : std::filesystem::directory_iterator(dir)) n += !keep.count(e.path().filename().string());
    return n;
}

/// Fixed seeds, plus one fresh one per run (printed on failure, so any failure can be replayed).
std::vector<uint64_t> seeds() {
    std::vector<uint64_t> s{1, 2, 3, 4, 5, 6, 7, 8};
    s.push_back(std::random_device{}());
    return s;
}

/// A small valid two-part mesh: a triangle with every attribute, and two points.
std::vector<MeshPart> small_parts() {
    std::mt19937_64 rng(99);
    const Have all{true, true, true, true};
    return {MeshPart{"tri", 3, random_mesh(rng, 3, 1, all)}, MeshPart{"pts", -1, random_mesh(rng, 2, 0, all)}};
}

}  // namespace

TEST_CASE("mesh io: random parts round-trip exactly through .gltf and .glb") {
    TempDir dir;
    for (const uint64_t seed : seeds()) {
        INFO("seed " << seed);
        const std::vector<MeshPart> parts = random_parts(seed, false);
        for (const std::string name : {"m.gltf", "m.glb", "UPPER.GLB"}) {
            INFO(name);
            const std::string path = dir.file(name);
            write_mesh_gltf(path, parts);
            const tinygltf::Model model = check_gltf_valid(path);
            check_same_parts(read_mesh_gltf(path), parts);

            // The layout: one node and mesh per part with geometry, in order, all in the one scene.
            REQUIRE(model.nodes.size() == parts.size());
            REQUIRE(model.scenes.size() == 1);
            CHECK(model.scenes[0].nodes.size() == parts.size());
            bool any_vertices = false;
            for (const MeshPart& part : parts) any_vertices = any_vertices || part.mesh.num_vertices() > 0;
            CHECK(model.buffers.size() == (any_vertices ? 1u : 0u));  // one buffer, none when it would be empty
            REQUIRE(model.materials.size() == 1);
            size_t meshes = 0;
            for (size_t k = 0; k < parts.size(); ++k) {
                INFO("part " << k);
                const tinygltf::Node& node = model.nodes[k];
                CHECK(model.scenes[0].nodes[k] == int(k));
                CHECK(node.name == parts[k].name);
                CHECK(node.extras.Has("label") == (parts[k].label >= 0));
                const TriangleMesh& m = parts[k].mesh;
                if (m.num_vertices() == 0) {
                    CHECK(node.mesh == -1);
                    continue;
                }
                REQUIRE(node.mesh == int(meshes++));
                const tinygltf::Mesh& mesh = model.meshes[size_t(node.mesh)];
                CHECK(mesh.name == parts[k].name);
                REQUIRE(mesh.primitives.size() == 1);
                const tinygltf::Primitive& p = mesh.primitives[0];
                CHECK(p.material == 0);
                CHECK(p.mode == (m.indices.empty() ? TINYGLTF_MODE_POINTS : TINYGLTF_MODE_TRIANGLES));
                std::set<std::string> want{"POSITION"};
                if (!m.normals.empty()) want.insert("NORMAL");
                if (!m.colors.empty()) want.insert("COLOR_0");
                if (!m.relevancy.empty()) want.insert("_RELEVANCY");
                if (!m.labels.empty()) want.insert("_LABEL");
                std::set<std::string> found;
                for (const auto& [attr, index] : p.attributes) found.insert(attr);
                CHECK(found == want);
                if (!m.colors.empty()) {
                    const auto& a = model.accessors[size_t(p.attributes.at("COLOR_0"))];
                    CHECK(a.type == TINYGLTF_TYPE_VEC4);
                    CHECK(a.componentType == TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE);
                    CHECK(a.normalized);
                    const auto rgba = gltf_accessor_values(model, a);
                    size_t bad_alpha = 0;
                    for (size_t i = 3; i < rgba.size(); i += 4) bad_alpha += rgba[i] != 255;
                    CHECK(bad_alpha == 0);
                }
                for (const char* custom : {"_RELEVANCY", "_LABEL"})
                    if (p.attributes.count(custom)) {
                        const auto& a = model.accessors[size_t(p.attributes.at(custom))];
                        CHECK(a.type == TINYGLTF_TYPE_SCALAR);
                        CHECK(a.componentType == TINYGLTF_COMPONENT_TYPE_FLOAT);
                    }
                if (m.indices.empty()) {
                    CHECK(p.indices == -1);
                } else {
                    REQUIRE(p.indices >= 0);
                    CHECK(model.accessors[size_t(p.indices)].componentType == TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT);
                }
            }
            CHECK(model.meshes.size() == meshes);
        }
        CHECK(stray_files(dir.path(), {"m.gltf", "m.glb", "UPPER.GLB"}) == 0);
    }
}

TEST_CASE("mesh io: random parts round-trip exactly through PLY, concatenated") {
    TempDir dir;
    for (const uint64_t seed : seeds()) {
        INFO("seed " << seed);
        const std::vector<MeshPart> parts = random_parts(seed, true);
        const std::string path = dir.file("m.ply");
        write_mesh_ply(path, parts);
        const PlyFile ply = read_ply(path);
        const TriangleMesh want = concatenate(parts);
        CHECK(ply.elements.size() == (want.indices.empty() ? 1u : 2u));
        check_same_mesh(ply_to_mesh(ply), want);
        CHECK(stray_files(dir.path(), {"m.ply"}) == 0);
    }
}

TEST_CASE("mesh io: single-mesh overloads, options and the material") {
    TempDir dir;
    std::mt19937_64 rng(17);
    const TriangleMesh tri = random_mesh(rng, 50, 40, {true, true, true, true});
    const TriangleMesh pts = random_mesh(rng, 30, 0, {false, true, true, false});

    SUBCASE("one triangle mesh: a lit material and a part named mesh") {
        write_mesh_gltf(dir.file("t.glb"), tri);
        const auto model = check_gltf_valid(dir.file("t.glb"));
        REQUIRE(model.materials.size() == 1);
        const tinygltf::Material& mat = model.materials[0];
        CHECK(mat.pbrMetallicRoughness.metallicFactor == 0.0);
        CHECK(mat.pbrMetallicRoughness.roughnessFactor == 1.0);
        CHECK((mat.pbrMetallicRoughness.baseColorFactor == std::vector<double>{1, 1, 1, 1}));
        CHECK(!mat.doubleSided);
        CHECK(mat.extensions.empty());
        CHECK(model.extensionsUsed.empty());
        CHECK(model.asset.generator.find("langsvr") != std::string::npos);
        const auto parts = read_mesh_gltf(dir.file("t.glb"));
        REQUIRE(parts.size() == 1);
        CHECK(parts[0].name == "mesh");
        CHECK(parts[0].label == -1);
        check_same_mesh(parts[0].mesh, tri);

        write_mesh_ply(dir.file("t.ply"), tri);
        check_same_mesh(ply_to_mesh(read_ply(dir.file("t.ply"))), tri);
    }
    SUBCASE("points only: unlit; points and triangles: lit") {
        write_mesh_gltf(dir.file("p.gltf"), pts);
        const auto model = check_gltf_valid(dir.file("p.gltf"));
        CHECK(model.materials.at(0).extensions.count("KHR_materials_unlit") == 1);
        CHECK(model.extensionsUsed == std::vector<std::string>{"KHR_materials_unlit"});
        CHECK(model.meshes.at(0).primitives.at(0).mode == TINYGLTF_MODE_POINTS);
        write_mesh_gltf(dir.file("pt.gltf"), {MeshPart{"p", -1, pts}, MeshPart{"t", -1, tri}});
        CHECK(check_gltf_valid(dir.file("pt.gltf")).materials.at(0).extensions.empty());

        write_mesh_ply(dir.file("p.ply"), pts);
        const PlyFile ply = read_ply(dir.file("p.ply"));
        CHECK(ply.elements.size() == 1);  // no face element for a point set
        check_same_mesh(ply_to_mesh(ply), pts);
    }
    SUBCASE("glTF options: generator, names, node extras merged over the label") {
        MeshGltfOptions options;
        options.generator = "langsvr test generator";
        options.name = "scene name";
        options.node_extras = {nlohmann::json{{"voxels", 12}, {"note", "a \"quoted\" text"}, {"list", {1, 2.5}}},
                               nlohmann::json{{"label", -1}}};
        write_mesh_gltf(dir.file("o.gltf"), {MeshPart{"a", 5, tri}, MeshPart{"b", 7, pts}}, options);
        const auto model = check_gltf_valid(dir.file("o.gltf"));
        CHECK(model.asset.generator == "langsvr test generator");
        CHECK(model.scenes.at(0).name == "scene name");
        CHECK(model.materials.at(0).name == "scene name");
        const tinygltf::Value& a = model.nodes.at(0).extras;
        CHECK(a.Get("label").GetNumberAsInt() == 5);
        CHECK(a.Get("voxels").GetNumberAsInt() == 12);
        CHECK(a.Get("note").Get<std::string>() == "a \"quoted\" text");
        REQUIRE(a.Get("list").ArrayLen() == 2);
        CHECK(a.Get("list").Get(1).GetNumberAsDouble() == 2.5);
        CHECK(model.nodes.at(1).extras.Get("label").GetNumberAsInt() == -1);  // node_extras win
        const auto parts = read_mesh_gltf(dir.file("o.gltf"));
        REQUIRE(parts.size() == 2);
        CHECK(parts[0].label == 5);
        CHECK(parts[1].label == -1);
    }
    SUBCASE("PLY options: comment, label property name, faces when empty") {
        MeshPlyOptions options;
        options.comment = "of a test";
        options.label_property = "instance";
        write_mesh_ply(dir.file("o.ply"), tri, options);
        const PlyFile ply = read_ply(dir.file("o.ply"));
        REQUIRE(ply.comments.size() == 1);
        CHECK(ply.comments[0].rfind("langsvr ", 0) == 0);
        CHECK(ply.comments[0].ends_with(" of a test"));
        check_same_mesh(ply_to_mesh(ply, "instance"), tri);

        options.faces_when_empty = true;
        write_mesh_ply(dir.file("e.ply"), std::vector<MeshPart>{}, options);
        const PlyFile empty = read_ply(dir.file("e.ply"));
        REQUIRE(empty.elements.size() == 2);
        CHECK(empty.elements[0].count == 0);
        CHECK(empty.elements[1].count == 0);
    }
}

TEST_CASE("mesh io: empty inputs give valid files") {
    TempDir dir;
    for (const std::string name : {"e.gltf", "e.glb"}) {
        INFO(name);
        write_mesh_gltf(dir.file(name), std::vector<MeshPart>{});
        const auto model = check_gltf_valid(dir.file(name));
        CHECK(model.nodes.empty());
        CHECK(model.meshes.empty());
        CHECK(model.accessors.empty());
        CHECK(model.buffers.empty());
        CHECK(model.scenes.size() == 1);
        CHECK(model.materials.size() == 1);
        CHECK(read_mesh_gltf(dir.file(name)).empty());

        // A part without vertices is a node without a mesh, and reads back as an empty part.
        write_mesh_gltf(dir.file(name), {MeshPart{"nothing", 4, {}}});
        const auto one = check_gltf_valid(dir.file(name));
        REQUIRE(one.nodes.size() == 1);
        CHECK(one.nodes[0].mesh == -1);
        const auto parts = read_mesh_gltf(dir.file(name));
        REQUIRE(parts.size() == 1);
        CHECK(parts[0].name == "nothing");
        CHECK(parts[0].label == 4);
        CHECK(parts[0].mesh.num_vertices() == 0);
    }
    write_mesh_ply(dir.file("e.ply"), std::vector<MeshPart>{});
    const PlyFile ply = read_ply(dir.file("e.ply"));
    REQUIRE(ply.elements.size() == 1);
    CHECK(ply.elements[0].count == 0);
}

TEST_CASE("mesh io: validate_mesh names the problem") {
    std::mt19937_64 rng(5);
    const TriangleMesh good = random_mesh(rng, 10, 6, {true, true, true, true});
    CHECK_NOTHROW(validate_mesh(good, "w"));
    CHECK_NOTHROW(validate_mesh(TriangleMesh{}, "w"));
    auto expect = [](const TriangleMesh& m, const std::string& fragment) {
        LANGSVR_CHECK_ERROR_CONTAINS(validate_mesh(m, "thing"), "thing: " + fragment);
        CHECK(status_of([&] { validate_mesh(m, "thing"); }) == Status::invalid_argument);
    };
    TriangleMesh m = good;
    m.normals.pop_back();
    expect(m, "the normals array has 9 entries for 10 vertices");
    m = good;
    m.colors.push_back({});
    expect(m, "the colors array has 11 entries");
    m = good;
    m.relevancy.resize(3);
    expect(m, "the relevancy array has 3 entries");
    m = good;
    m.labels.resize(1);
    expect(m, "the labels array has 1 entries");
    m = good;
    m.indices.pop_back();
    expect(m, "17 indices are not a multiple of 3");
    m = good;
    m.indices[7] = 10;
    expect(m, "index 10 (entry 7) is out of range: the mesh has 10 vertices");
    m = good;
    m.positions[4].y = NAN;
    expect(m, "vertex 4 has a non-finite position");
    m = good;
    m.positions[2].z = INFINITY;
    expect(m, "vertex 2 has a non-finite position");
}

TEST_CASE("mesh io: bad input throws naming the file and leaves an existing file alone") {
    TempDir dir;
    const std::vector<MeshPart> good = small_parts();
    for (const std::string name : {"x.ply", "x.gltf", "x.glb"}) {
        INFO(name);
        const std::string path = dir.file(name);
        write_file(path, "previous contents");
        const bool ply = name == "x.ply";
        auto write = [&](const std::vector<MeshPart>& parts) {
            if (ply)
                write_mesh_ply(path, parts);
            else
                write_mesh_gltf(path, parts);
        };
        auto expect = [&](const std::vector<MeshPart>& parts, const std::string& fragment, Status status) {
            LANGSVR_CHECK_ERROR_CONTAINS(write(parts), path + ": " + fragment);
            CHECK(status_of([&] { write(parts); }) == status);
            CHECK(read_file_text(path) == "previous contents");
        };
        std::vector<MeshPart> bad = good;
        bad[0].mesh.indices[1] = 3;
        expect(bad, "part 0 'tri': index 3 (entry 1) is out of range", Status::invalid_argument);
        bad = good;
        bad[1].mesh.relevancy.pop_back();
        expect(bad, "part 1 'pts': the relevancy array has 1 entries for 2 vertices", Status::invalid_argument);
        bad = good;
        bad[0].mesh.indices.push_back(0);
        expect(bad, "part 0 'tri': 4 indices are not a multiple of 3", Status::invalid_argument);
        bad = good;
        bad[1].mesh.positions[0].x = NAN;
        expect(bad, "part 1 'pts': vertex 0 has a non-finite position", Status::invalid_argument);
        if (ply) {
            bad = good;
            bad[1].mesh.normals.clear();
            expect(bad, "part 1 'pts' has positions, colours, relevancy, labels but part 0 'tri' has positions, "
                        "normals, colours, relevancy, labels", Status::invalid_argument);
            LANGSVR_CHECK_ERROR_CONTAINS(write_mesh_ply(path, good, MeshPlyOptions{"two\nlines", "label", false}),
                                         path + ": the PLY comment must be one line");
            LANGSVR_CHECK_ERROR_CONTAINS(write_mesh_ply(path, good, MeshPlyOptions{"", "bad name", false}),
                                         path + ": option label_property 'bad name' is not a PLY name");
        } else {
            bad = good;
            bad[0].mesh.labels[2] = (1 << 24) + 1;
            expect(bad, "part 0 'tri': label 16777217 of vertex 2 cannot be stored exactly", Status::invalid_argument);
            MeshGltfOptions options;
            options.node_extras = {nlohmann::json::object()};
            LANGSVR_CHECK_ERROR_CONTAINS(write_mesh_gltf(path, good, options), path + ": 1 node_extras for 2 parts");
            options.node_extras = {nlohmann::json::object(), nlohmann::json::array()};
            LANGSVR_CHECK_ERROR_CONTAINS(write_mesh_gltf(path, good, options),
                                         path + ": node_extras[1] is not a JSON object");
        }
        CHECK(read_file_text(path) == "previous contents");
        write(good);  // a valid write replaces it
        CHECK(read_file_text(path) != "previous contents");
    }
    CHECK(stray_files(dir.path(), {"x.ply", "x.gltf", "x.glb"}) == 0);
    // PLY stores any int32 label; the attributes may differ between the parts of a glTF file.
    std::vector<MeshPart> big = good;
    big[0].mesh.labels[2] = (1 << 24) + 1;
    write_mesh_ply(dir.file("y.ply"), big);
    check_same_mesh(ply_to_mesh(read_ply(dir.file("y.ply"))), concatenate(big));
    std::vector<MeshPart> mixed = good;
    mixed[1].mesh.normals.clear();
    write_mesh_gltf(dir.file("y.glb"), mixed);
    check_same_parts(read_mesh_gltf(dir.file("y.glb")), mixed);

    // The extension picks the glTF format; anything else is an error, for writing and reading.
    for (const std::string name : {"x.obj", "x.gltf.tmp", "noext", "x.ply"}) {
        INFO(name);
        const std::string path = dir.file(name + "2");
        LANGSVR_CHECK_ERROR_CONTAINS(write_mesh_gltf(path, good), path + ": unknown extension");
        CHECK(status_of([&] { write_mesh_gltf(path, good); }) == Status::invalid_argument);
        CHECK(!std::filesystem::exists(path));
        LANGSVR_CHECK_ERROR_CONTAINS(read_mesh_gltf(path), path + ": unknown extension");
    }
}

TEST_CASE("mesh io: a write that fails is an io_error and leaves the old file") {
    TempDir dir;
    const std::vector<MeshPart> parts = small_parts();
    // A missing folder.
    for (const std::string name : {"missing/x.ply", "missing/x.gltf", "missing/x.glb"}) {
        const std::string path = dir.file(name);
        auto write = [&] {
            if (name.ends_with(".ply"))
                write_mesh_ply(path, parts);
            else
                write_mesh_gltf(path, parts);
        };
        LANGSVR_CHECK_ERROR_CONTAINS(write(), path + ": cannot open for writing");
        CHECK(status_of(write) == Status::io_error);
    }
    // An existing file whose temporary sibling cannot be created: a name at the length limit
    // (works as root too, where folder permissions do not stop a write).
    for (const std::string ext : {".ply", ".gltf", ".glb"}) {
        const std::string path = dir.file(std::string(250 - ext.size(), 'n') + ext);
        write_file(path, "previous contents");
        REQUIRE(read_file_text(path) == "previous contents");
        auto write = [&] {
            if (ext == ".ply")
                write_mesh_ply(path, parts);
            else
                write_mesh_gltf(path, parts);
        };
        LANGSVR_CHECK_ERROR_CONTAINS(write(), path + ": cannot open for writing");
        CHECK(status_of(write) == Status::io_error);
        CHECK(read_file_text(path) == "previous contents");
    }
    // A read-only folder, where permissions apply (not as root).
    const std::filesystem::path ro = dir.path() / "ro";
    std::filesystem::create_directory(ro);
    write_file((ro / "x.glb").string(), "previous contents");
    std::filesystem::permissions(ro, std::filesystem::perms::owner_read | std::filesystem::perms::owner_exec);
    const bool enforced = !std::ofstream((ro / "probe").string());
    if (enforced) {
        const std::string path = (ro / "x.glb").string();
        LANGSVR_CHECK_ERROR_CONTAINS(write_mesh_gltf(path, parts), path + ": cannot open for writing");
        CHECK(read_file_text(path) == "previous contents");
    } else {
        MESSAGE("folder permissions are not enforced here (root?): read-only folder case skipped");
    }
    std::filesystem::permissions(ro, std::filesystem::perms::owner_all);
}

TEST_CASE("mesh io: read_mesh_gltf rejects missing, corrupt and inconsistent files") {
    TempDir dir;
    const std::vector<MeshPart> parts = small_parts();
    const std::string good_glb = dir.file("good.glb"), good_gltf = dir.file("good.gltf");
    write_mesh_gltf(good_glb, parts);
    write_mesh_gltf(good_gltf, parts);
    check_same_parts(read_mesh_gltf(good_glb), parts);

    auto expect_io = [&](const std::string& path) {
        LANGSVR_CHECK_ERROR_CONTAINS(read_mesh_gltf(path), path + ": tinygltf cannot load the file: ");
        CHECK(status_of([&] { read_mesh_gltf(path); }) == Status::io_error);
        try {
            read_mesh_gltf(path);
        } catch (const Error& e) {
            const std::string message = e.what();
            INFO(message);
            CHECK(message.size() > (path + ": tinygltf cannot load the file: ").size() + 3);  // tinygltf's reason
        }
    };
    expect_io(dir.file("absent.glb"));
    expect_io(dir.file("absent.gltf"));
    const std::vector<uint8_t> glb = read_file_bytes(good_glb);
    std::vector<uint8_t> bytes = glb;
    bytes.resize(bytes.size() / 2);
    write_file_atomically(dir.file("truncated.glb"), bytes.data(), bytes.size());
    expect_io(dir.file("truncated.glb"));
    bytes = glb;
    bytes[0] = 'X';  // magic
    write_file_atomically(dir.file("magic.glb"), bytes.data(), bytes.size());
    expect_io(dir.file("magic.glb"));
    bytes = glb;
    for (size_t i = 20; i < 40; ++i) bytes[i] = '#';  // the JSON chunk
    write_file_atomically(dir.file("json.glb"), bytes.data(), bytes.size());
    expect_io(dir.file("json.glb"));
    write_file(dir.file("garbage.glb"), std::string(100, '\x07'));
    expect_io(dir.file("garbage.glb"));
    write_file(dir.file("empty.glb"), "");
    expect_io(dir.file("empty.glb"));
    write_file(dir.file("text.gltf"), "{ not json");
    expect_io(dir.file("text.gltf"));

    // Files tinygltf loads but that do not hold what they claim.
    const nlohmann::json json = nlohmann::json::parse(read_file_text(good_gltf));
    auto edited = [&](const std::string& name, auto&& edit) {
        nlohmann::json j = json;
        edit(j);
        write_file(dir.file(name), j.dump());
        return dir.file(name);
    };
    const int tri_indices = json["meshes"][0]["primitives"][0]["indices"].get<int>();
    const int tri_position = json["meshes"][0]["primitives"][0]["attributes"]["POSITION"].get<int>();
    const int tri_normal = json["meshes"][0]["primitives"][0]["attributes"]["NORMAL"].get<int>();
    std::string path = edited("long.gltf", [&](nlohmann::json& j) { j["accessors"][tri_indices]["count"] = 30; });
    LANGSVR_CHECK_ERROR_CONTAINS(read_mesh_gltf(path), path + ": node 0 'tri' mesh 0 primitive 0 indices: accessor");
    path = edited("count.gltf", [&](nlohmann::json& j) {
        j["accessors"][tri_position]["count"] = 2;
        j["accessors"][tri_position]["max"] = j["accessors"][tri_position]["min"];
    });
    LANGSVR_CHECK_ERROR_CONTAINS(read_mesh_gltf(path), "NORMAL: 3 values for 2 vertices");
    CHECK(status_of([&] { read_mesh_gltf(path); }) == Status::format_error);
    path = edited("type.gltf", [&](nlohmann::json& j) { j["accessors"][tri_normal]["type"] = "VEC2"; });
    LANGSVR_CHECK_ERROR_CONTAINS(read_mesh_gltf(path), path + ": node 0 'tri' mesh 0 primitive 0 NORMAL");
    path = edited("moved.gltf", [&](nlohmann::json& j) { j["nodes"][1]["translation"] = {1.0, 0.0, 0.0}; });
    LANGSVR_CHECK_ERROR_CONTAINS(read_mesh_gltf(path), path + ": node 1 'pts' has a transform");
    CHECK(status_of([&] { read_mesh_gltf(path); }) == Status::unsupported);
    path = edited("lines.gltf", [&](nlohmann::json& j) { j["meshes"][0]["primitives"][0]["mode"] = 1; });
    LANGSVR_CHECK_ERROR_CONTAINS(read_mesh_gltf(path), "mode 1 is not supported");
    // An identity transform is fine.
    path = edited("identity.gltf", [&](nlohmann::json& j) { j["nodes"][1]["scale"] = {1.0, 1.0, 1.0}; });
    check_same_parts(read_mesh_gltf(path), parts);
}

TEST_CASE("mesh io: read_mesh_gltf reads other component types, several primitives and strides") {
    // A file we do not write ourselves: built here as a tinygltf model, one mesh of two primitives:
    // interleaved float positions and float RGB colours with unsigned short indices, then the same
    // attributes with unsigned byte indices and unsigned byte labels.
    tinygltf::Model model;
    model.asset.version = "2.0";
    std::vector<uint8_t> bin;
    auto view = [&](const void* data, size_t bytes, size_t stride, int target) {
        while (bin.size() % 4) bin.push_back(0);
        tinygltf::BufferView v;
        v.buffer = 0;
        v.byteOffset = bin.size();
        v.byteLength = bytes;
        v.byteStride = stride;
        v.target = target;
        const auto* p = static_cast<const uint8_t*>(data);
        bin.insert(bin.end(), p, p + bytes);
        model.bufferViews.push_back(v);
        return int(model.bufferViews.size() - 1);
    };
    auto accessor = [&](int v, size_t offset, size_t count, int type, int component, bool normalized = false) {
        tinygltf::Accessor a;
        a.bufferView = v;
        a.byteOffset = offset;
        a.count = count;
        a.type = type;
        a.componentType = component;
        a.normalized = normalized;
        model.accessors.push_back(a);
        return int(model.accessors.size() - 1);
    };
    // 4 vertices: x y z r g b (floats, interleaved, stride 24).
    const float vertices[4][6] = {
        {0, 0, 0, 0, 0.5f, 1}, {1, 0, 0, 1, 0, 0}, {0, 1, 0, 0.2f, 0.4f, 0.6f}, {0, 0, 1, 2, -1, 0}};
    const int vv = view(vertices, sizeof vertices, 24, TINYGLTF_TARGET_ARRAY_BUFFER);
    const int pos = accessor(vv, 0, 4, TINYGLTF_TYPE_VEC3, TINYGLTF_COMPONENT_TYPE_FLOAT);
    model.accessors[size_t(pos)].minValues = {0, 0, 0};
    model.accessors[size_t(pos)].maxValues = {1, 1, 1};
    const int col = accessor(vv, 12, 4, TINYGLTF_TYPE_VEC3, TINYGLTF_COMPONENT_TYPE_FLOAT);
    const float uv[4][2] = {{0, 0}, {1, 0}, {0, 1}, {1, 1}};  // ignored by the reader
    const int tex = accessor(view(uv, sizeof uv, 0, TINYGLTF_TARGET_ARRAY_BUFFER), 0, 4, TINYGLTF_TYPE_VEC2,
                             TINYGLTF_COMPONENT_TYPE_FLOAT);
    const uint16_t short_indices[6] = {0, 1, 2, 0, 2, 3};
    const int si = accessor(view(short_indices, sizeof short_indices, 0, TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER), 0, 6,
                            TINYGLTF_TYPE_SCALAR, TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT);
    const uint8_t byte_indices[3] = {3, 2, 1};
    const int bi = accessor(view(byte_indices, sizeof byte_indices, 0, TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER), 0, 3,
                            TINYGLTF_TYPE_SCALAR, TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE);
    const uint8_t labels[4] = {7, 0, 255, 1};
    const int lab = accessor(view(labels, sizeof labels, 0, TINYGLTF_TARGET_ARRAY_BUFFER), 0, 4, TINYGLTF_TYPE_SCALAR,
                             TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE);
    tinygltf::Buffer buffer;
    buffer.data = bin;
    model.buffers.push_back(buffer);
    tinygltf::Mesh mesh;
    tinygltf::Primitive p;
    p.mode = TINYGLTF_MODE_TRIANGLES;
    p.attributes = {{"POSITION", pos}, {"COLOR_0", col}, {"_LABEL", lab}, {"TEXCOORD_0", tex}};
    p.indices = si;
    mesh.primitives.push_back(p);
    p.indices = bi;
    mesh.primitives.push_back(p);
    model.meshes.push_back(mesh);
    tinygltf::Node node;
    node.name = "built";
    node.mesh = 0;
    model.nodes.push_back(node);
    model.scenes.push_back({});
    model.scenes[0].nodes = {0};
    model.defaultScene = 0;

    TempDir dir;
    for (const bool binary : {false, true}) {
        const std::string path = dir.file(binary ? "b.glb" : "b.gltf");
        std::ostringstream out;
        REQUIRE(tinygltf::TinyGLTF().WriteGltfSceneToStream(&model, out, false, binary));
        const std::string bytes = out.str();
        write_file_atomically(path, bytes.data(), bytes.size());
        check_gltf_valid(path);
        const auto parts = read_mesh_gltf(path);
        REQUIRE(parts.size() == 1);
        CHECK(parts[0].name == "built");
        CHECK(parts[0].label == -1);
        const TriangleMesh& m = parts[0].mesh;
        REQUIRE(m.num_vertices() == 8);  // the primitives' vertices, one after the other
        CHECK((m.indices == std::vector<uint32_t>{0, 1, 2, 0, 2, 3, 7, 6, 5}));
        CHECK(m.normals.empty());
        CHECK(m.relevancy.empty());
        REQUIRE(m.colors.size() == 8);
        REQUIRE(m.labels.size() == 8);
        for (size_t i = 0; i < 8; ++i) {
            const float* v = vertices[i % 4];
            CHECK(m.positions[i].x == v[0]);
            CHECK(m.positions[i].y == v[1]);
            CHECK(m.positions[i].z == v[2]);
            CHECK(m.labels[i] == labels[i % 4]);
        }
        // Float colours to 8 bits: round(255 * clamp(c, 0, 1)).
        CHECK((m.colors[0] == std::array<uint8_t, 3>{0, 128, 255}));
        CHECK((m.colors[2] == std::array<uint8_t, 3>{51, 102, 153}));
        CHECK((m.colors[3] == std::array<uint8_t, 3>{255, 0, 0}));
    }
}

TEST_CASE("mesh io: voxel export files pass check_gltf_valid and read back as their instances") {
    VoxelScene scene;
    scene.grid = Grid::dense({0.5, 0.0, -1.0}, 2.0, 2);
    reset_fields(scene, 0);
    std::mt19937_64 rng(3);
    for (auto& s : scene.fields.sh) s = float(uniform(rng, -1.0, 1.0));
    std::vector<size_t> sel;
    for (size_t v = 0; v < scene.num_voxels(); v += 2) sel.push_back(v);
    std::vector<float> relevancy(scene.num_voxels());
    std::vector<int> labels(scene.num_voxels());
    for (size_t v = 0; v < labels.size(); ++v) {
        relevancy[v] = float(uniform(rng, 0, 1));
        labels[v] = int(v % 3) - 1;  // -1, 0, 1
    }
    TempDir dir;
    for (const bool cubes : {true, false}) {
        VoxelExportOptions options;
        options.cubes = cubes;
        for (const std::string name : {"v.gltf", "v.glb"}) {
            INFO(name << (cubes ? " boxes" : " points"));
            write_voxels_gltf(dir.file(name), scene, sel, &relevancy, &labels, options);
            const auto model = check_gltf_valid(dir.file(name));
            CHECK(model.materials.at(0).extensions.count("KHR_materials_unlit") == (cubes ? 0u : 1u));
            const auto parts = read_mesh_gltf(dir.file(name));
            REQUIRE(parts.size() == 3);
            for (size_t k = 0; k < 3; ++k) {
                const int label = int(k) - 1;
                CHECK(parts[k].name == fmt::format("instance_{}", label));
                CHECK(parts[k].label == label);
                size_t members = 0;
                for (const size_t v : sel) members += labels[v] == label;
                CHECK(parts[k].mesh.num_vertices() == members * (cubes ? 24 : 1));
                CHECK(parts[k].mesh.num_triangles() == members * (cubes ? 12 : 0));
                size_t bad_label = 0;
                for (const int32_t l : parts[k].mesh.labels) bad_label += l != label;
                CHECK(bad_label == 0);
            }
        }
    }
}
