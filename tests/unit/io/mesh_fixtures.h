// SPDX-License-Identifier: Apache-2.0
// Readers and checks for the mesh files the io tests write: a small binary PLY reader, and
// check_gltf_valid, a validator-equivalent check of a glTF/GLB file through tinygltf's loader.
// Kept apart from io_fixtures.h so that only the tests that need tiny_gltf.h compile it.
#pragma once

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "io/tinygltf_config.h"
#include "langsvr/util/files.h"
#include "test_support.h"

namespace langsvr::test {

// ---- PLY ----------------------------------------------------------------------------------------

struct PlyProperty {
    std::string name, type, count_type;  // count_type set for lists
};
struct PlyElement {
    std::string name;
    size_t count = 0;
    std::vector<PlyProperty> properties;
};
struct PlyFile {
    std::string format;
    std::vector<std::string> comments;
    std::vector<PlyElement> elements;
    std::map<std::string, std::vector<double>> vertex;  // property name -> values
    std::vector<std::vector<int64_t>> faces;
};

inline size_t ply_type_size(const std::string& t) {
    if (t == "char" || t == "uchar" || t == "int8" || t == "uint8") return 1;
    if (t == "short" || t == "ushort" || t == "int16" || t == "uint16") return 2;
    if (t == "int" || t == "uint" || t == "float" || t == "int32" || t == "uint32" || t == "float32") return 4;
    if (t == "double" || t == "float64") return 8;
    FAIL("unknown PLY type " << t);
    return 0;
}

inline double ply_value(const std::string& t, const uint8_t* p) {
    auto get = [&](auto x) {
        std::memcpy(&x, p, sizeof x);
        return double(x);
    };
    if (t == "char" || t == "int8") return get(int8_t());
    if (t == "uchar" || t == "uint8") return get(uint8_t());
    if (t == "short" || t == "int16") return get(int16_t());
    if (t == "ushort" || t == "uint16") return get(uint16_t());
    if (t == "int" || t == "int32") return get(int32_t());
    if (t == "uint" || t == "uint32") return get(uint32_t());
    if (t == "float" || t == "float32") return get(float());
    return get(double());
}

/// A binary little-endian PLY reader: header, every element, and no bytes left over. Vertex
/// properties are kept as doubles (exact for every PLY scalar type but 64-bit ones).
inline PlyFile read_ply(const std::string& path) {
    const std::vector<uint8_t> bytes = read_file_bytes(path);
    const std::string text(bytes.begin(), bytes.end());
    const size_t end = text.find("end_header\n");
    REQUIRE(end != std::string::npos);
    PlyFile ply;
    std::istringstream header(text.substr(0, end));
    std::string line;
    REQUIRE(std::getline(header, line));
    REQUIRE(line == "ply");
    while (std::getline(header, line)) {
        std::istringstream words(line);
        std::string word;
        words >> word;
        if (word == "format") {
            std::string version;
            words >> ply.format >> version;
            CHECK(version == "1.0");
        } else if (word == "comment") {
            ply.comments.push_back(line.substr(8));
        } else if (word == "element") {
            PlyElement e;
            words >> e.name >> e.count;
            ply.elements.push_back(e);
        } else if (word == "property") {
            REQUIRE(!ply.elements.empty());
            PlyProperty p;
            words >> p.type;
            if (p.type == "list") words >> p.count_type >> p.type;
            words >> p.name;
            ply.elements.back().properties.push_back(p);
        } else {
            FAIL("unexpected header line: " << line);
        }
    }
    REQUIRE(ply.format == "binary_little_endian");
    size_t pos = end + std::string("end_header\n").size();
    for (const PlyElement& e : ply.elements) {
        for (size_t i = 0; i < e.count; ++i) {
            for (const PlyProperty& p : e.properties) {
                if (p.count_type.empty()) {
                    const size_t size = ply_type_size(p.type);
                    REQUIRE(pos + size <= bytes.size());
                    const double x = ply_value(p.type, &bytes[pos]);
                    pos += size;
                    if (e.name == "vertex") ply.vertex[p.name].push_back(x);
                } else {
                    const size_t count_size = ply_type_size(p.count_type);
                    REQUIRE(pos + count_size <= bytes.size());
                    const size_t count = size_t(ply_value(p.count_type, &bytes[pos]));
                    pos += count_size;
                    const size_t size = ply_type_size(p.type);
                    REQUIRE(pos + count * size <= bytes.size());
                    std::vector<int64_t> list;
                    for (size_t k = 0; k < count; ++k)
                        list.push_back(int64_t(ply_value(p.type, &bytes[pos + k * size])));
                    pos += count * size;
                    if (e.name == "face") ply.faces.push_back(list);
                }
            }
        }
    }
    CHECK(pos == bytes.size());
    return ply;
}

// ---- glTF ---------------------------------------------------------------------------------------

/// Component values of accessor `a` (count * components, raw: normalization not applied), read
/// through its view's stride. The caller has checked that it lies in its buffer.
inline std::vector<double> gltf_accessor_values(const tinygltf::Model& model, const tinygltf::Accessor& a) {
    const tinygltf::BufferView& view = model.bufferViews[size_t(a.bufferView)];
    const uint8_t* base = model.buffers[size_t(view.buffer)].data.data() + view.byteOffset + a.byteOffset;
    const size_t components = size_t(tinygltf::GetNumComponentsInType(uint32_t(a.type)));
    const size_t size = size_t(tinygltf::GetComponentSizeInBytes(uint32_t(a.componentType)));
    const size_t stride = view.byteStride ? view.byteStride : components * size;
    std::vector<double> out(a.count * components);
    for (size_t i = 0; i < a.count; ++i)
        for (size_t k = 0; k < components; ++k) {
            const uint8_t* p = base + i * stride + k * size;
            auto get = [&](auto x) {
                std::memcpy(&x, p, sizeof x);
                return double(x);
            };
            double& v = out[i * components + k];
            switch (a.componentType) {
            case TINYGLTF_COMPONENT_TYPE_BYTE: v = get(int8_t()); break;
            case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: v = get(uint8_t()); break;
            case TINYGLTF_COMPONENT_TYPE_SHORT: v = get(int16_t()); break;
            case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: v = get(uint16_t()); break;
            case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT: v = get(uint32_t()); break;
            default: v = get(float()); break;
            }
        }
    return out;
}

/// The validator-equivalent check of a .gltf/.glb file: loads it with tinygltf and checks what
/// the Khronos glTF validator would report as errors for the files we write: the GLB container
/// (header, chunk types, lengths and alignment) or the embedded data URIs; buffer views inside
/// their buffers (strides, targets, not shared by vertex and index data); accessors inside their
/// views, aligned, with counts >= 1, valid types, and min/max (required on POSITION) equal to the
/// bounds of the data; primitives with the same count for every attribute, known or
/// underscore-prefixed attribute names, the attribute types the spec allows, unit normals,
/// indices in range, whole triangles; valid mesh, material, node and scene references, and every
/// used extension listed in extensionsUsed. Returns the model for further checks.
inline tinygltf::Model check_gltf_valid(const std::string& path) {
    INFO("glTF file: " << path);
    std::string ext = std::filesystem::path(path).extension().string();
    for (char& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
    const bool binary = ext == ".glb";
    REQUIRE((binary || ext == ".gltf"));

    tinygltf::TinyGLTF loader;
    tinygltf::Model model;
    std::string err, warn;
    const bool ok = binary ? loader.LoadBinaryFromFile(&model, &err, &warn, path)
                           : loader.LoadASCIIFromFile(&model, &err, &warn, path);
    INFO("tinygltf error: " << err << " warning: " << warn);
    REQUIRE(ok);
    CHECK(warn.empty());
    CHECK(model.asset.version == "2.0");

    // The container: GLB header and chunks, or data URIs only (we write self-contained files).
    const std::vector<uint8_t> bytes = read_file_bytes(path);
    if (binary) {
        REQUIRE(bytes.size() >= 20);
        uint32_t h[5];
        std::memcpy(h, bytes.data(), sizeof h);
        CHECK(h[0] == 0x46546C67u);  // "glTF"
        CHECK(h[1] == 2u);
        CHECK(h[2] == bytes.size());
        CHECK(h[3] % 4 == 0);
        CHECK(h[4] == 0x4E4F534Au);  // "JSON"
        const size_t bin_at = 20 + size_t(h[3]);
        REQUIRE(bin_at <= bytes.size());
        if (bin_at < bytes.size()) {
            REQUIRE(bin_at + 8 <= bytes.size());
            uint32_t c[2];
            std::memcpy(c, bytes.data() + bin_at, sizeof c);
            CHECK(c[0] % 4 == 0);
            CHECK(c[1] == 0x004E4942u);  // "BIN\0"
            CHECK(bin_at + 8 + c[0] == bytes.size());
            REQUIRE(!model.buffers.empty());
            CHECK(model.buffers[0].uri.empty());
            CHECK(model.buffers[0].data.size() <= c[0]);
        } else {
            CHECK(model.buffers.empty());
        }
    } else {
        for (const auto& b : model.buffers) CHECK(b.uri.rfind("data:application/octet-stream;base64,", 0) == 0);
    }
    for (const auto& b : model.buffers) CHECK(!b.data.empty());

    // Buffer views.
    std::vector<int> view_use(model.bufferViews.size(), 0);  // 1: vertex data, 2: indices
    for (size_t i = 0; i < model.bufferViews.size(); ++i) {
        INFO("bufferView " << i);
        const tinygltf::BufferView& v = model.bufferViews[i];
        REQUIRE(v.buffer >= 0);
        REQUIRE(size_t(v.buffer) < model.buffers.size());
        CHECK(v.byteLength >= 1);
        CHECK(v.byteOffset + v.byteLength <= model.buffers[size_t(v.buffer)].data.size());
        CHECK((v.byteStride == 0 || (v.byteStride >= 4 && v.byteStride <= 252 && v.byteStride % 4 == 0)));
        CHECK((v.target == 0 || v.target == TINYGLTF_TARGET_ARRAY_BUFFER ||
               v.target == TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER));
    }

    // Accessors: in range, aligned, min/max equal to the data.
    std::vector<std::vector<double>> values(model.accessors.size());
    for (size_t i = 0; i < model.accessors.size(); ++i) {
        INFO("accessor " << i);
        const tinygltf::Accessor& a = model.accessors[i];
        CHECK(!a.sparse.isSparse);
        REQUIRE(a.bufferView >= 0);
        REQUIRE(size_t(a.bufferView) < model.bufferViews.size());
        CHECK(a.count >= 1);
        const int components = tinygltf::GetNumComponentsInType(uint32_t(a.type));
        REQUIRE(components > 0);
        const int csize = tinygltf::GetComponentSizeInBytes(uint32_t(a.componentType));
        REQUIRE(csize > 0);
        CHECK(a.componentType != TINYGLTF_COMPONENT_TYPE_DOUBLE);
        CHECK(a.componentType != TINYGLTF_COMPONENT_TYPE_INT);  // not a glTF 2.0 accessor type
        if (a.normalized)
            CHECK((a.componentType != TINYGLTF_COMPONENT_TYPE_FLOAT &&
                   a.componentType != TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT));
        const tinygltf::BufferView& v = model.bufferViews[size_t(a.bufferView)];
        const size_t element = size_t(components) * size_t(csize);
        const size_t stride = v.byteStride ? v.byteStride : element;
        CHECK(a.byteOffset % size_t(csize) == 0);
        CHECK((v.byteOffset + a.byteOffset) % size_t(csize) == 0);
        REQUIRE(a.byteOffset + (a.count - 1) * stride + element <= v.byteLength);
        REQUIRE(v.byteOffset + v.byteLength <= model.buffers[size_t(v.buffer)].data.size());
        values[i] = gltf_accessor_values(model, a);
        const bool has_min = !a.minValues.empty(), has_max = !a.maxValues.empty();
        if (has_min) REQUIRE(a.minValues.size() == size_t(components));
        if (has_max) REQUIRE(a.maxValues.size() == size_t(components));
        for (size_t k = 0; k < size_t(components); ++k) {
            double lo = INFINITY, hi = -INFINITY;
            for (size_t e = 0; e < a.count; ++e) {
                lo = std::min(lo, values[i][e * size_t(components) + k]);
                hi = std::max(hi, values[i][e * size_t(components) + k]);
            }
            if (has_min) CHECK(a.minValues[k] == lo);
            if (has_max) CHECK(a.maxValues[k] == hi);
        }
    }

    // Meshes and primitives.
    static const std::set<std::string> kSemantics{"POSITION", "NORMAL", "TANGENT"};
    static const std::vector<std::string> kIndexed{"TEXCOORD_", "COLOR_", "JOINTS_", "WEIGHTS_"};
    for (size_t m = 0; m < model.meshes.size(); ++m) {
        const tinygltf::Mesh& mesh = model.meshes[m];
        CHECK(!mesh.primitives.empty());
        for (size_t pi = 0; pi < mesh.primitives.size(); ++pi) {
            INFO("mesh " << m << " primitive " << pi);
            const tinygltf::Primitive& p = mesh.primitives[pi];
            CHECK((p.mode >= TINYGLTF_MODE_POINTS && p.mode <= TINYGLTF_MODE_TRIANGLE_FAN));
            REQUIRE(p.attributes.count("POSITION"));
            if (p.material >= 0) CHECK(size_t(p.material) < model.materials.size());
            CHECK(p.material >= -1);
            size_t vertices = 0;
            bool first = true;
            for (const auto& attribute : p.attributes) {
                // Not a structured binding: clang 14 cannot capture one in INFO's lambda.
                const std::string& name = attribute.first;
                const int index = attribute.second;
                INFO("attribute " << name);
                bool known = kSemantics.count(name) > 0 || name.rfind('_', 0) == 0;
                for (const auto& prefix : kIndexed)
                    known = known || (name.rfind(prefix, 0) == 0 && name.size() > prefix.size() &&
                                      std::all_of(name.begin() + long(prefix.size()), name.end(),
                                                  [](unsigned char c) { return std::isdigit(c); }));
                CHECK(known);
                REQUIRE(index >= 0);
                REQUIRE(size_t(index) < model.accessors.size());
                const tinygltf::Accessor& a = model.accessors[size_t(index)];
                if (first) vertices = a.count;
                CHECK(a.count == vertices);  // every attribute has one value per vertex
                first = false;
                const tinygltf::BufferView& v = model.bufferViews[size_t(a.bufferView)];
                CHECK((v.target == 0 || v.target == TINYGLTF_TARGET_ARRAY_BUFFER));
                CHECK((v.byteOffset + a.byteOffset) % 4 == 0);  // vertex attributes are 4-byte aligned
                CHECK((v.byteStride == 0 || v.byteStride % 4 == 0));
                view_use[size_t(a.bufferView)] |= 1;
                if (name == "POSITION" || name == "NORMAL") {
                    CHECK(a.type == TINYGLTF_TYPE_VEC3);
                    CHECK(a.componentType == TINYGLTF_COMPONENT_TYPE_FLOAT);
                }
                if (name == "POSITION") {
                    CHECK(a.minValues.size() == 3);  // required
                    CHECK(a.maxValues.size() == 3);
                }
                if (name == "NORMAL") {
                    size_t not_unit = 0;
                    const auto& n = values[size_t(index)];
                    for (size_t e = 0; e + 2 < n.size(); e += 3)
                        not_unit +=
                            std::abs(std::sqrt(n[e] * n[e] + n[e + 1] * n[e + 1] + n[e + 2] * n[e + 2]) - 1.0) > 1e-3;
                    CHECK(not_unit == 0);
                }
                if (name.rfind("COLOR_", 0) == 0) {
                    CHECK((a.type == TINYGLTF_TYPE_VEC3 || a.type == TINYGLTF_TYPE_VEC4));
                    CHECK((a.componentType == TINYGLTF_COMPONENT_TYPE_FLOAT ||
                           (a.normalized && (a.componentType == TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE ||
                                             a.componentType == TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT))));
                }
            }
            if (p.indices >= 0) {
                REQUIRE(size_t(p.indices) < model.accessors.size());
                const tinygltf::Accessor& a = model.accessors[size_t(p.indices)];
                CHECK(a.type == TINYGLTF_TYPE_SCALAR);
                CHECK((a.componentType == TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE ||
                       a.componentType == TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT ||
                       a.componentType == TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT));
                CHECK(!a.normalized);
                const tinygltf::BufferView& v = model.bufferViews[size_t(a.bufferView)];
                CHECK((v.target == 0 || v.target == TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER));
                CHECK(v.byteStride == 0);
                view_use[size_t(a.bufferView)] |= 2;
                size_t out_of_range = 0;
                for (const double i : values[size_t(p.indices)]) out_of_range += !(i >= 0 && i < double(vertices));
                CHECK(out_of_range == 0);
                if (p.mode == TINYGLTF_MODE_TRIANGLES) CHECK(a.count % 3 == 0);
            } else if (p.mode == TINYGLTF_MODE_TRIANGLES) {
                CHECK(vertices % 3 == 0);
            }
        }
    }
    for (size_t i = 0; i < view_use.size(); ++i) {
        INFO("bufferView " << i);
        CHECK(view_use[i] != 3);  // never both vertex and index data
    }

    // Nodes, scenes, materials and extensions.
    for (size_t i = 0; i < model.nodes.size(); ++i) {
        const tinygltf::Node& n = model.nodes[i];
        CHECK(n.mesh >= -1);
        if (n.mesh >= 0) CHECK(size_t(n.mesh) < model.meshes.size());
        for (const int c : n.children) CHECK((c >= 0 && size_t(c) < model.nodes.size() && size_t(c) != i));
    }
    if (!model.scenes.empty()) {
        CHECK(model.defaultScene >= 0);
        CHECK(size_t(model.defaultScene) < model.scenes.size());
    }
    for (const auto& s : model.scenes) {
        std::set<int> seen;
        for (const int n : s.nodes) {
            CHECK((n >= 0 && size_t(n) < model.nodes.size()));
            CHECK(seen.insert(n).second);
        }
    }
    const std::set<std::string> used(model.extensionsUsed.begin(), model.extensionsUsed.end());
    for (const auto& mat : model.materials) {
        CHECK((mat.pbrMetallicRoughness.metallicFactor >= 0 && mat.pbrMetallicRoughness.metallicFactor <= 1));
        CHECK((mat.pbrMetallicRoughness.roughnessFactor >= 0 && mat.pbrMetallicRoughness.roughnessFactor <= 1));
        for (const auto& [name, value] : mat.extensions) CHECK(used.count(name) == 1);
    }
    return model;
}

}  // namespace langsvr::test
