// SPDX-License-Identifier: Apache-2.0
// Voxel export round trips: glTF and GLB read back with tinygltf's loader, PLY with a small
// reader below; geometry, colours, relevancy and labels compared with the scene voxel by voxel.

// tinygltf's loader is the library's copy (src/io/tinygltf_impl.cpp), configured as there.
#include "io/tinygltf_config.h"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <map>
#include <numbers>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "langsvr/grid/voxel_scene.h"
#include "langsvr/io/voxel_export.h"
#include "langsvr/util/files.h"
#include "mesh_fixtures.h"  // read_ply
#include "test_support.h"

using namespace langsvr;
using namespace langsvr::test;

namespace {

constexpr double kTol = 1e-6;  // world units; the scene cube has side 2

/// Uniform in [lo, hi) from raw 64-bit words (portable, unlike std::uniform_real_distribution).
double uniform(std::mt19937_64& rng, double lo, double hi) { return lo + (hi - lo) * double(rng() >> 11) * 0x1p-53; }

/// A scene of mixed levels with holes, off the origin, with random SH whose DC terms reach both
/// clamps of the base colour.
VoxelScene make_scene(uint64_t seed) {
    std::mt19937_64 rng(seed);
    VoxelScene scene;
    scene.grid = Grid::dense({0.25, -0.5, 1.0}, 2.0, 2);
    reset_fields(scene, 0);
    std::vector<uint8_t> split(scene.num_voxels());
    for (auto& s : split) s = rng() % 5 == 0;
    subdivide_voxels(scene, split);
    std::vector<uint8_t> keep(scene.num_voxels());
    for (auto& k : keep) k = rng() % 10 != 0;
    prune_voxels(scene, keep);
    for (auto& s : scene.fields.sh) s = float(uniform(rng, -0.3, 0.3));
    for (size_t v = 0; v < scene.num_voxels(); ++v)
        for (int ch = 0; ch < 3; ++ch) scene.fields.sh[v * 48 + size_t(ch)] = float(uniform(rng, -2.6, 2.6));
    scene.check_invariants();
    return scene;
}

/// A shuffled random half of the voxels.
std::vector<size_t> random_selection(const VoxelScene& scene, uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::vector<size_t> sel;
    for (size_t v = 0; v < scene.num_voxels(); ++v)
        if (rng() % 2) sel.push_back(v);
    for (size_t i = sel.size(); i > 1; --i) std::swap(sel[i - 1], sel[rng() % i]);
    return sel;
}

std::vector<float> random_relevancy(size_t n, uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::vector<float> r(n);
    for (auto& x : r) x = float(uniform(rng, 0.0, 1.0));
    return r;
}

std::vector<int> random_labels(size_t n, uint64_t seed) {
    static constexpr int kLabels[4] = {-1, 0, 3, 12};
    std::mt19937_64 rng(seed);
    std::vector<int> l(n);
    for (auto& x : l) x = kLabels[rng() % 4];
    return l;
}

/// Expected 8-bit base colour, computed here from C0 = 1 / (2 sqrt(pi)).
std::array<uint8_t, 3> expected_color(const VoxelScene& scene, size_t v) {
    const double c0 = 0.5 / std::sqrt(std::numbers::pi);
    std::array<uint8_t, 3> rgb{};
    for (int ch = 0; ch < 3; ++ch) {
        const double c = std::clamp(0.5 + c0 * scene.fields.sh[v * 48 + size_t(ch)], 0.0, 1.0);
        rgb[size_t(ch)] = uint8_t(std::lround(c * 255.0));
    }
    return rgb;
}

struct Box {
    Vec3d lo, hi;
};
Box voxel_box(const VoxelScene& scene, size_t v, double scale) {
    const Vec3d c = scene.grid.voxel_center(v);
    const double h = 0.5 * scale * scene.grid.voxel_size(v);
    return {c - Vec3d{h, h, h}, c + Vec3d{h, h, h}};
}

/// Vertex data of one mesh as read back from a file, in a format-neutral form.
struct MeshData {
    size_t num_vertices = 0;
    std::vector<float> position;   // [V, 3]
    std::vector<float> normal;     // [V, 3] or empty
    std::vector<uint8_t> rgb;      // [V, 3] or empty
    std::vector<float> relevancy;  // [V] or empty
    std::vector<int> label;        // [V] or empty
    std::vector<int64_t> index;    // [T, 3] or empty
};

Vec3d vertex(const MeshData& m, size_t i) {
    return {m.position[i * 3], m.position[i * 3 + 1], m.position[i * 3 + 2]};
}

/// Checks a mesh against the voxels `members` (in output order), as the header's contract says.
void check_mesh(const MeshData& m, const VoxelScene& scene, const std::vector<size_t>& members,
                const std::vector<float>* scalar, const std::vector<int>* labels, const VoxelExportOptions& options) {
    const size_t per = options.cubes ? 24 : 1;
    REQUIRE(m.num_vertices == members.size() * per);
    REQUIRE(m.position.size() == m.num_vertices * 3);
    const bool normals = options.cubes && options.normals;
    CHECK(m.normal.size() == (normals ? m.num_vertices * 3 : 0));
    CHECK(m.rgb.size() == (options.colors ? m.num_vertices * 3 : 0));
    CHECK(m.relevancy.size() == (scalar ? m.num_vertices : 0));
    CHECK(m.label.size() == (labels ? m.num_vertices : 0));
    CHECK(m.index.size() == (options.cubes ? members.size() * 36 : 0));
    size_t bad_index = 0, bad_color = 0, bad_relevancy = 0, bad_label = 0, bad_position = 0, bad_normal = 0,
           bad_triangle = 0, bad_area = 0, bad_corners = 0;
    for (const int64_t i : m.index) bad_index += i < 0 || size_t(i) >= m.num_vertices;
    REQUIRE(bad_index == 0);
    for (size_t k = 0; k < members.size(); ++k) {
        const size_t v = members[k];
        for (size_t q = k * per; q < (k + 1) * per; ++q) {
            if (options.colors) {
                const auto rgb = expected_color(scene, v);
                for (size_t ch = 0; ch < 3; ++ch) bad_color += m.rgb[q * 3 + ch] != rgb[ch];
            }
            if (scalar) bad_relevancy += m.relevancy[q] != (*scalar)[v];
            if (labels) bad_label += m.label[q] != (*labels)[v];
        }
        if (!options.cubes) {
            bad_position += norm(vertex(m, k) - scene.grid.voxel_center(v)) > kTol;
            continue;
        }
        const Box box = voxel_box(scene, v, options.box_scale);
        const double side = options.box_scale * scene.grid.voxel_size(v);
        std::set<int> corners;
        for (size_t q = k * 24; q < k * 24 + 24; ++q) {
            const Vec3d p = vertex(m, q);
            int corner = 0;
            for (int a = 0; a < 3; ++a) {
                const bool at_lo = std::abs(p[a] - box.lo[a]) <= kTol, at_hi = std::abs(p[a] - box.hi[a]) <= kTol;
                bad_position += !(at_lo || at_hi);
                corner |= int(at_hi) << a;
            }
            corners.insert(corner);
            if (normals) {
                // A flat outward normal: a unit axis vector pointing to the face the vertex lies on.
                const Vec3d n{m.normal[q * 3], m.normal[q * 3 + 1], m.normal[q * 3 + 2]};
                int axes = 0;
                for (int a = 0; a < 3; ++a) {
                    if (n[a] == 0) continue;
                    ++axes;
                    bad_normal += std::abs(n[a]) != 1 || std::abs(p[a] - (n[a] > 0 ? box.hi[a] : box.lo[a])) > kTol;
                }
                bad_normal += axes != 1;
            }
        }
        bad_corners += corners.size() != 8;
        // Its 12 triangles use its own vertices, lie in one face, face outwards and cover the surface.
        double area = 0;
        std::map<int, int> per_face;
        for (size_t t = k * 12; t < k * 12 + 12; ++t) {
            size_t idx[3];
            for (int j = 0; j < 3; ++j) idx[j] = size_t(m.index[t * 3 + size_t(j)]);
            bool own = true;
            for (const size_t i : idx) own = own && i >= k * 24 && i < k * 24 + 24;
            if (!own) {
                ++bad_triangle;
                continue;
            }
            const Vec3d p0 = vertex(m, idx[0]), p1 = vertex(m, idx[1]), p2 = vertex(m, idx[2]);
            const Vec3d n = cross(p1 - p0, p2 - p0);
            area += 0.5 * norm(n);
            // The face: the axis where all three vertices share a bound.
            int face = -1;
            for (int a = 0; a < 3; ++a)
                for (int s = 0; s < 2; ++s) {
                    const double bound = s ? box.hi[a] : box.lo[a];
                    if (std::abs(p0[a] - bound) <= kTol && std::abs(p1[a] - bound) <= kTol && std::abs(p2[a] - bound) <= kTol)
                        face = a * 2 + s;
                }
            if (face < 0) {
                ++bad_triangle;
                continue;
            }
            ++per_face[face];
            const double outward = (face % 2 ? 1.0 : -1.0) * n[face / 2];
            bad_triangle += !(outward > 0.5 * side * side);  // counter-clockwise from outside
            if (normals)
                for (const size_t i : idx) bad_triangle += m.normal[i * 3 + size_t(face / 2)] != (face % 2 ? 1.0f : -1.0f);
        }
        bad_area += std::abs(area - 6 * side * side) > 1e-5 * side * side + 1e-9;
        bad_triangle += per_face.size() != 6;
        for (const auto& [face, count] : per_face) bad_triangle += count != 2;
    }
    CHECK(bad_position == 0);
    CHECK(bad_normal == 0);
    CHECK(bad_corners == 0);
    CHECK(bad_triangle == 0);
    CHECK(bad_area == 0);
    CHECK(bad_color == 0);
    CHECK(bad_relevancy == 0);
    CHECK(bad_label == 0);
}

// ---- glTF ---------------------------------------------------------------------------------------

tinygltf::Model load_gltf(const std::string& path) {
    tinygltf::TinyGLTF loader;
    tinygltf::Model model;
    std::string err, warn;
    std::string ext = std::filesystem::path(path).extension().string();
    for (char& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
    const bool binary = ext == ".glb";
    const bool ok = binary ? loader.LoadBinaryFromFile(&model, &err, &warn, path)
                           : loader.LoadASCIIFromFile(&model, &err, &warn, path);
    INFO("tinygltf error: " << err << " warning: " << warn);
    REQUIRE(ok);
    CHECK(warn.empty());
    return model;
}

/// The values of an accessor, checking its type, component type and that it lies in its buffer.
template <class T>
std::vector<T> read_accessor(const tinygltf::Model& model, int index, int type, int component_type) {
    REQUIRE(index >= 0);
    REQUIRE(size_t(index) < model.accessors.size());
    const tinygltf::Accessor& a = model.accessors[size_t(index)];
    CHECK(a.type == type);
    REQUIRE(a.componentType == component_type);
    REQUIRE(a.bufferView >= 0);
    const tinygltf::BufferView& view = model.bufferViews[size_t(a.bufferView)];
    const tinygltf::Buffer& buffer = model.buffers[size_t(view.buffer)];
    const size_t components = size_t(tinygltf::GetNumComponentsInType(uint32_t(type)));
    const size_t element = components * sizeof(T);
    const size_t stride = view.byteStride ? view.byteStride : element;
    const size_t start = view.byteOffset + a.byteOffset;
    CHECK((start % 4) == 0);
    if (a.count > 0) {
        REQUIRE(a.byteOffset + (a.count - 1) * stride + element <= view.byteLength);
        REQUIRE(view.byteOffset + view.byteLength <= buffer.data.size());
    }
    std::vector<T> out(a.count * components);
    for (size_t i = 0; i < a.count; ++i) std::memcpy(&out[i * components], &buffer.data[start + i * stride], element);
    return out;
}

/// Reads the one primitive of `mesh` into MeshData and checks the glTF-specific parts.
MeshData read_primitive(const tinygltf::Model& model, const tinygltf::Mesh& mesh, const VoxelExportOptions& options,
                        bool has_scalar, bool has_labels) {
    REQUIRE(mesh.primitives.size() == 1);
    const tinygltf::Primitive& p = mesh.primitives[0];
    CHECK(p.mode == (options.cubes ? TINYGLTF_MODE_TRIANGLES : TINYGLTF_MODE_POINTS));
    std::set<std::string> expected{"POSITION"};
    if (options.cubes && options.normals) expected.insert("NORMAL");
    if (options.colors) expected.insert("COLOR_0");
    if (has_scalar) expected.insert("_RELEVANCY");
    if (has_labels) expected.insert("_LABEL");
    std::set<std::string> found;
    for (const auto& [name, index] : p.attributes) found.insert(name);
    CHECK(found == expected);

    MeshData m;
    const int pos = p.attributes.at("POSITION");
    m.position = read_accessor<float>(model, pos, TINYGLTF_TYPE_VEC3, TINYGLTF_COMPONENT_TYPE_FLOAT);
    m.num_vertices = m.position.size() / 3;
    // POSITION must carry min/max, equal to the bounds of the values.
    const tinygltf::Accessor& pa = model.accessors[size_t(pos)];
    REQUIRE(pa.minValues.size() == 3);
    REQUIRE(pa.maxValues.size() == 3);
    for (int a = 0; a < 3; ++a) {
        float lo = INFINITY, hi = -INFINITY;
        for (size_t i = 0; i < m.num_vertices; ++i) {
            lo = std::min(lo, m.position[i * 3 + size_t(a)]);
            hi = std::max(hi, m.position[i * 3 + size_t(a)]);
        }
        CHECK(pa.minValues[size_t(a)] == lo);
        CHECK(pa.maxValues[size_t(a)] == hi);
    }
    if (found.count("NORMAL"))
        m.normal = read_accessor<float>(model, p.attributes.at("NORMAL"), TINYGLTF_TYPE_VEC3, TINYGLTF_COMPONENT_TYPE_FLOAT);
    if (found.count("COLOR_0")) {
        const int c = p.attributes.at("COLOR_0");
        CHECK(model.accessors[size_t(c)].normalized);
        const auto rgba = read_accessor<uint8_t>(model, c, TINYGLTF_TYPE_VEC4, TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE);
        size_t bad_alpha = 0;
        for (size_t i = 0; i * 4 < rgba.size(); ++i) {
            m.rgb.insert(m.rgb.end(), {rgba[i * 4], rgba[i * 4 + 1], rgba[i * 4 + 2]});
            bad_alpha += rgba[i * 4 + 3] != 255;
        }
        CHECK(bad_alpha == 0);
    }
    if (found.count("_RELEVANCY"))
        m.relevancy = read_accessor<float>(model, p.attributes.at("_RELEVANCY"), TINYGLTF_TYPE_SCALAR,
                                           TINYGLTF_COMPONENT_TYPE_FLOAT);
    if (found.count("_LABEL")) {
        const auto l = read_accessor<float>(model, p.attributes.at("_LABEL"), TINYGLTF_TYPE_SCALAR,
                                            TINYGLTF_COMPONENT_TYPE_FLOAT);
        for (const float x : l) m.label.push_back(int(x));
    }
    for (const auto& [name, index] : p.attributes) CHECK(model.accessors[size_t(index)].count == m.num_vertices);
    if (options.cubes) {
        const auto idx = read_accessor<uint32_t>(model, p.indices, TINYGLTF_TYPE_SCALAR, TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT);
        m.index.assign(idx.begin(), idx.end());
    } else {
        CHECK(p.indices == -1);
    }
    REQUIRE(p.material >= 0);
    REQUIRE(size_t(p.material) < model.materials.size());
    return m;
}

/// Checks a whole exported model: nodes per label (or one), each mesh against its voxels.
void check_gltf(const tinygltf::Model& model, const VoxelScene& scene, const std::vector<size_t>& voxels,
                const std::vector<float>* scalar, const std::vector<int>* labels, const VoxelExportOptions& options) {
    CHECK(model.asset.version == "2.0");
    CHECK(model.asset.generator.find("langsvr") != std::string::npos);
    // One non-metallic material; unlit (KHR_materials_unlit) for points, which have no normals.
    REQUIRE(model.materials.size() == 1);
    CHECK(model.materials[0].pbrMetallicRoughness.metallicFactor == 0.0);
    CHECK(model.materials[0].extensions.count("KHR_materials_unlit") == (options.cubes ? 0u : 1u));
    CHECK(std::count(model.extensionsUsed.begin(), model.extensionsUsed.end(), "KHR_materials_unlit") ==
          (options.cubes ? 0 : 1));
    std::map<int, std::vector<size_t>> groups;
    for (const size_t v : voxels) groups[labels ? (*labels)[v] : 0].push_back(v);
    REQUIRE(model.scenes.size() == 1);
    REQUIRE(model.nodes.size() == groups.size());
    REQUIRE(model.meshes.size() == groups.size());
    CHECK(model.scenes[0].nodes.size() == groups.size());
    size_t primitives = 0;
    for (const auto& mesh : model.meshes) primitives += mesh.primitives.size();
    CHECK(primitives == groups.size());  // one primitive per instance label
    size_t n = 0;
    for (const auto& [label, members] : groups) {
        const tinygltf::Node& node = model.nodes[n];
        CHECK(node.name == (labels ? fmt::format("instance_{}", label) : std::string("voxels")));
        CHECK(model.scenes[0].nodes[n] == int(n));
        REQUIRE(node.mesh >= 0);
        REQUIRE(size_t(node.mesh) < model.meshes.size());
        if (labels) CHECK(node.extras.Get("label").GetNumberAsInt() == label);
        CHECK(node.extras.Get("voxels").GetNumberAsInt() == int(members.size()));
        const MeshData m = read_primitive(model, model.meshes[size_t(node.mesh)], options, scalar, labels);
        check_mesh(m, scene, members, scalar, labels, options);
        // POSITION min/max equal the bounds of the voxels' boxes (or centres).
        const auto& a = model.accessors[size_t(model.meshes[size_t(node.mesh)].primitives[0].attributes.at("POSITION"))];
        Vec3d lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
        for (const size_t v : members) {
            const Box b = options.cubes ? voxel_box(scene, v, options.box_scale)
                                        : Box{scene.grid.voxel_center(v), scene.grid.voxel_center(v)};
            for (int k = 0; k < 3; ++k) {
                lo[k] = std::min(lo[k], b.lo[k]);
                hi[k] = std::max(hi[k], b.hi[k]);
            }
        }
        for (int k = 0; k < 3; ++k) {
            CHECK(std::abs(a.minValues[size_t(k)] - lo[k]) <= kTol);
            CHECK(std::abs(a.maxValues[size_t(k)] - hi[k]) <= kTol);
        }
        ++n;
    }
}

// ---- PLY ----------------------------------------------------------------------------------------

/// Checks the header layout the contract promises and converts the vertices and faces.
MeshData ply_mesh(const PlyFile& ply, const VoxelExportOptions& options, bool has_scalar, bool has_labels) {
    bool names_langsvr = false;
    for (const auto& c : ply.comments) names_langsvr = names_langsvr || c.find("langsvr") != std::string::npos;
    CHECK(names_langsvr);
    REQUIRE(ply.elements.size() == (options.cubes ? 2u : 1u));
    const PlyElement& vertex = ply.elements[0];
    CHECK(vertex.name == "vertex");
    std::vector<std::string> expected{"x", "y", "z"};
    const bool normals = options.cubes && options.normals;
    if (normals) expected.insert(expected.end(), {"nx", "ny", "nz"});
    if (options.colors) expected.insert(expected.end(), {"red", "green", "blue"});
    if (has_scalar) expected.push_back("relevancy");
    if (has_labels) expected.push_back("label");
    std::vector<std::string> names;
    for (const auto& p : vertex.properties) {
        names.push_back(p.name);
        const std::string want = p.name == "red" || p.name == "green" || p.name == "blue" ? "uchar"
                                 : p.name == "label"                                       ? "int"
                                                                                           : "float";
        CHECK(p.type == want);
        CHECK(p.count_type.empty());
    }
    CHECK(names == expected);
    MeshData m;
    m.num_vertices = vertex.count;
    auto column = [&](const char* name) -> const std::vector<double>& {
        static const std::vector<double> none;
        const auto it = ply.vertex.find(name);
        return it == ply.vertex.end() ? none : it->second;
    };
    for (size_t i = 0; i < vertex.count; ++i) {
        for (const char* c : {"x", "y", "z"}) m.position.push_back(float(column(c)[i]));
        if (normals)
            for (const char* c : {"nx", "ny", "nz"}) m.normal.push_back(float(column(c)[i]));
        if (options.colors)
            for (const char* c : {"red", "green", "blue"}) m.rgb.push_back(uint8_t(column(c)[i]));
        if (has_scalar) m.relevancy.push_back(float(column("relevancy")[i]));
        if (has_labels) m.label.push_back(int(column("label")[i]));
    }
    if (options.cubes) {
        const PlyElement& face = ply.elements[1];
        CHECK(face.name == "face");
        REQUIRE(face.properties.size() == 1);
        CHECK(face.properties[0].name == "vertex_indices");
        CHECK(face.properties[0].count_type == "uchar");
        CHECK(face.properties[0].type == "int");
        REQUIRE(ply.faces.size() == face.count);
        size_t not_triangles = 0;
        for (const auto& f : ply.faces) {
            not_triangles += f.size() != 3;
            m.index.insert(m.index.end(), f.begin(), f.end());
        }
        CHECK(not_triangles == 0);
    }
    return m;
}

/// Files other than `keep` left in a folder (temporaries of the atomic writes).
size_t stray_files(const std::filesystem::path& dir, const std::set<std::string>& keep) {
    size_t n = 0;
    for (const auto& e : std::filesystem::directory_iterator(dir)) n += !keep.count(e.path().filename().string());
    return n;
}

}  // namespace

TEST_CASE("voxel export: the test scene is varied enough to catch colour and label mistakes") {
    const VoxelScene scene = make_scene(7);
    const auto sel = random_selection(scene, 8);
    const auto labels = random_labels(scene.num_voxels(), 9);
    std::set<uint8_t> extremes;
    std::set<int> levels, used_labels;
    for (const size_t v : sel) {
        for (const uint8_t c : expected_color(scene, v))
            if (c == 0 || c == 255) extremes.insert(c);
        levels.insert(scene.grid.levels[v]);
        used_labels.insert(labels[v]);
    }
    CHECK(sel.size() > 30);
    CHECK(extremes.size() == 2);    // both clamps are exercised
    CHECK(levels.size() >= 2);      // mixed voxel sizes
    CHECK(used_labels.size() == 4);  // a negative label too
    CHECK(!std::is_sorted(sel.begin(), sel.end()));
}

TEST_CASE("voxel export: glTF and GLB boxes with relevancy and labels round-trip through tinygltf") {
    TempDir dir;
    const VoxelScene scene = make_scene(1);
    const auto sel = random_selection(scene, 2);
    const auto relevancy = random_relevancy(scene.num_voxels(), 3);
    const auto labels = random_labels(scene.num_voxels(), 4);
    const VoxelExportOptions options;
    for (const std::string name : {"matched.gltf", "matched.glb", "UPPER.GLB"}) {
        INFO(name);
        const std::string path = dir.file(name);
        write_voxels_gltf(path, scene, sel, &relevancy, &labels, options);
        const tinygltf::Model model = load_gltf(path);
        check_gltf(model, scene, sel, &relevancy, &labels, options);
        CHECK(model.buffers.size() == 1);
    }
    CHECK(stray_files(dir.path(), {"matched.gltf", "matched.glb", "UPPER.GLB"}) == 0);

    // .gltf: JSON with the buffer as a base64 data URI; .glb: a valid binary container.
    const auto json = nlohmann::json::parse(read_file_text(dir.file("matched.gltf")));
    CHECK(json.at("buffers").at(0).at("uri").get<std::string>().rfind("data:application/octet-stream;base64,", 0) == 0);
    const auto glb = read_file_bytes(dir.file("matched.glb"));
    REQUIRE(glb.size() > 28);
    uint32_t header[5];
    std::memcpy(header, glb.data(), sizeof header);
    CHECK(header[0] == 0x46546C67u);  // "glTF"
    CHECK(header[1] == 2u);
    CHECK(header[2] == glb.size());
    CHECK(header[3] % 4 == 0);
    CHECK(header[4] == 0x4E4F534Au);  // "JSON"
    const auto glb_json = nlohmann::json::parse(std::string(glb.begin() + 20, glb.begin() + 20 + header[3]));
    CHECK(!glb_json.at("buffers").at(0).contains("uri"));
}

TEST_CASE("voxel export: glTF variants (one node without labels, points, no colours or normals, shrunk boxes)") {
    TempDir dir;
    const VoxelScene scene = make_scene(11);
    const auto sel = random_selection(scene, 12);
    const auto relevancy = random_relevancy(scene.num_voxels(), 13);

    SUBCASE("boxes without labels: one node named voxels") {
        const VoxelExportOptions options;
        write_voxels_gltf(dir.file("a.glb"), scene, sel, &relevancy, nullptr, options);
        check_gltf(load_gltf(dir.file("a.glb")), scene, sel, &relevancy, nullptr, options);
    }
    SUBCASE("points at the voxel centres, with labels") {
        VoxelExportOptions options;
        options.cubes = false;
        const auto labels = random_labels(scene.num_voxels(), 14);
        write_voxels_gltf(dir.file("p.gltf"), scene, sel, &relevancy, &labels, options);
        const auto model = load_gltf(dir.file("p.gltf"));
        check_gltf(model, scene, sel, &relevancy, &labels, options);
    }
    SUBCASE("no colours, no normals, no values") {
        VoxelExportOptions options;
        options.colors = false;
        options.normals = false;
        write_voxels_gltf(dir.file("b.gltf"), scene, sel, nullptr, nullptr, options);
        check_gltf(load_gltf(dir.file("b.gltf")), scene, sel, nullptr, nullptr, options);
    }
    SUBCASE("boxes at half size") {
        VoxelExportOptions options;
        options.box_scale = 0.5;
        write_voxels_gltf(dir.file("h.glb"), scene, sel, &relevancy, nullptr, options);
        check_gltf(load_gltf(dir.file("h.glb")), scene, sel, &relevancy, nullptr, options);
    }
}

TEST_CASE("voxel export: PLY boxes and points read back") {
    TempDir dir;
    const VoxelScene scene = make_scene(21);
    const auto sel = random_selection(scene, 22);
    const auto relevancy = random_relevancy(scene.num_voxels(), 23);
    const auto labels = random_labels(scene.num_voxels(), 24);

    SUBCASE("boxes with every property") {
        const VoxelExportOptions options;
        write_voxels_ply(dir.file("m.ply"), scene, sel, &relevancy, &labels, options);
        const PlyFile ply = read_ply(dir.file("m.ply"));
        CHECK(ply.elements[0].count == sel.size() * 24);
        CHECK(ply.elements[1].count == sel.size() * 12);
        check_mesh(ply_mesh(ply, options, true, true), scene, sel, &relevancy, &labels, options);
        CHECK(stray_files(dir.path(), {"m.ply"}) == 0);
    }
    SUBCASE("points without values") {
        VoxelExportOptions options;
        options.cubes = false;
        write_voxels_ply(dir.file("p.ply"), scene, sel, nullptr, nullptr, options);
        const PlyFile ply = read_ply(dir.file("p.ply"));
        CHECK(ply.elements[0].count == sel.size());
        check_mesh(ply_mesh(ply, options, false, false), scene, sel, nullptr, nullptr, options);
    }
    SUBCASE("shrunk boxes without colours or normals, through VoxelExportItem") {
        VoxelExportOptions options;
        options.box_scale = 0.25;
        options.colors = false;
        options.normals = false;
        VoxelExportItem item;
        item.voxels = sel;
        item.labels = labels;
        write_voxels_ply(dir.file("s.ply"), scene, item, options);
        check_mesh(ply_mesh(read_ply(dir.file("s.ply")), options, false, true), scene, sel, nullptr, &labels, options);
    }
    SUBCASE("a repeated voxel is written twice") {
        const std::vector<size_t> twice{sel[0], sel[0]};
        const VoxelExportOptions options;
        write_voxels_ply(dir.file("t.ply"), scene, twice, &relevancy, nullptr, options);
        check_mesh(ply_mesh(read_ply(dir.file("t.ply")), options, true, false), scene, twice, &relevancy, nullptr, options);
    }
}

TEST_CASE("voxel export: a mask selection and the item overload of glTF") {
    TempDir dir;
    const VoxelScene scene = make_scene(31);
    std::vector<uint8_t> mask(scene.num_voxels(), 0);
    for (size_t v = 0; v < mask.size(); v += 3) mask[v] = 1;
    const auto sel = voxels_from_mask(mask);
    REQUIRE(sel.size() == (mask.size() + 2) / 3);
    for (size_t i = 0; i < sel.size(); ++i) CHECK(sel[i] == 3 * i);
    CHECK(voxels_from_mask({}).empty());

    VoxelExportItem item;
    item.voxels = sel;
    item.relevancy = random_relevancy(scene.num_voxels(), 32);
    item.labels = random_labels(scene.num_voxels(), 33);
    write_voxels_gltf(dir.file("i.glb"), scene, item);
    check_gltf(load_gltf(dir.file("i.glb")), scene, sel, &*item.relevancy, &*item.labels, VoxelExportOptions{});
}

TEST_CASE("voxel export: an empty selection gives valid empty files") {
    TempDir dir;
    const VoxelScene scene = make_scene(41);
    const auto labels = random_labels(scene.num_voxels(), 42);
    for (const std::string name : {"e.gltf", "e.glb"}) {
        INFO(name);
        write_voxels_gltf(dir.file(name), scene, {}, nullptr, &labels, {});
        const auto model = load_gltf(dir.file(name));
        CHECK(model.nodes.empty());
        CHECK(model.meshes.empty());
        CHECK(model.scenes.size() == 1);
    }
    write_voxels_ply(dir.file("e.ply"), scene, {}, nullptr, &labels, {});
    const PlyFile ply = read_ply(dir.file("e.ply"));
    REQUIRE(ply.elements.size() == 2);
    CHECK(ply.elements[0].count == 0);
    CHECK(ply.elements[1].count == 0);
}

TEST_CASE("voxel export: bad arguments throw naming the file and leave an existing file alone") {
    TempDir dir;
    const VoxelScene scene = make_scene(51);
    const size_t n = scene.num_voxels();
    const std::vector<size_t> sel{0, 1, 2};
    const std::vector<float> relevancy(n, 0.5f);
    const std::vector<int> labels(n, 1);
    auto status_of = [](auto&& f) {
        try {
            f();
        } catch (const Error& e) {
            return e.status();
        }
        return Status::ok;
    };

    for (const std::string name : {"x.ply", "x.glb"}) {
        INFO(name);
        const std::string path = dir.file(name);
        write_file(path, "previous contents");
        const bool ply = name == "x.ply";
        auto write = [&](const std::vector<size_t>& v, const std::vector<float>* s, const std::vector<int>* l,
                         const VoxelExportOptions& o) {
            if (ply)
                write_voxels_ply(path, scene, v, s, l, o);
            else
                write_voxels_gltf(path, scene, v, s, l, o);
        };
        const std::vector<size_t> out_of_range{0, n};
        LANGSVR_CHECK_ERROR_CONTAINS(write(out_of_range, nullptr, nullptr, {}), path + ": voxel index " + std::to_string(n));
        LANGSVR_CHECK_ERROR_CONTAINS(write(out_of_range, nullptr, nullptr, {}), "out of range");
        CHECK(status_of([&] { write(out_of_range, nullptr, nullptr, {}); }) == Status::invalid_argument);
        const std::vector<float> short_relevancy(n - 1, 0.5f);
        LANGSVR_CHECK_ERROR_CONTAINS(write(sel, &short_relevancy, nullptr, {}), path + ": the relevancy array has");
        const std::vector<int> long_labels(n + 1, 0);
        LANGSVR_CHECK_ERROR_CONTAINS(write(sel, &relevancy, &long_labels, {}), path + ": the label array has");
        CHECK(status_of([&] { write(sel, &relevancy, &long_labels, {}); }) == Status::invalid_argument);
        for (const double scale : {0.0, -1.0, 1.5, double(NAN)}) {
            VoxelExportOptions o;
            o.box_scale = scale;
            LANGSVR_CHECK_ERROR_CONTAINS(write(sel, nullptr, nullptr, o), path + ": option box_scale");
        }
        VoxelScene broken = scene;
        broken.fields.sh.pop_back();
        LANGSVR_CHECK_ERROR_CONTAINS(ply ? write_voxels_ply(path, broken, sel, nullptr, nullptr, {})
                                         : write_voxels_gltf(path, broken, sel, nullptr, nullptr, {}),
                                     path + ": the scene has");
        CHECK(read_file_text(path) == "previous contents");
        CHECK(stray_files(dir.path(), {"x.ply", "x.glb"}) == 0);
        // A valid write replaces it.
        write(sel, &relevancy, &labels, {});
        CHECK(read_file_text(path) != "previous contents");
    }

    // glTF only: the extension picks the format, and labels must be exact as floats.
    for (const std::string name : {"x.obj", "x.gltf.tmp", "noext"}) {
        LANGSVR_CHECK_ERROR_CONTAINS(write_voxels_gltf(dir.file(name), scene, sel, nullptr, nullptr, {}),
                                     dir.file(name) + ": unknown extension");
        CHECK(!std::filesystem::exists(dir.file(name)));
    }
    std::vector<int> huge = labels;
    huge[1] = (1 << 24) + 1;
    LANGSVR_CHECK_ERROR_CONTAINS(write_voxels_gltf(dir.file("h.glb"), scene, sel, nullptr, &huge, {}), "2^24");
    write_voxels_ply(dir.file("h.ply"), scene, sel, nullptr, &huge, {});  // PLY stores int32 labels as they are
    CHECK(read_ply(dir.file("h.ply")).vertex.at("label")[24] == double((1 << 24) + 1));

    // A missing folder is an io_error naming the file.
    for (const std::string name : {"missing/x.ply", "missing/x.gltf"}) {
        const std::string path = dir.file(name);
        const bool ply = name.ends_with(".ply");
        auto write = [&] {
            if (ply)
                write_voxels_ply(path, scene, sel, &relevancy, &labels, {});
            else
                write_voxels_gltf(path, scene, sel, &relevancy, &labels, {});
        };
        LANGSVR_CHECK_ERROR_CONTAINS(write(), path + ": cannot open for writing");
        CHECK(status_of(write) == Status::io_error);
    }
}
