// SPDX-License-Identifier: Apache-2.0
#include "langsvr/io/mesh_io.h"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>

#include "io/tinygltf_config.h"
#include "langsvr/common.h"
#include "langsvr/langsvr_version.h"
#include "langsvr/util/files.h"

namespace langsvr {

static_assert(std::endian::native == std::endian::little, "PLY and glTF buffers are written in host byte order");

namespace {

constexpr double kMaxExactLabel = 16777216.0;  // 2^24: every integer up to this is exact in float

/// Which optional vertex attributes a mesh has.
struct Attributes {
    bool normals = false, colors = false, relevancy = false, labels = false;
    bool operator==(const Attributes&) const = default;
};

Attributes attributes_of(const TriangleMesh& m) {
    return {!m.normals.empty(), !m.colors.empty(), !m.relevancy.empty(), !m.labels.empty()};
}

std::string describe(const Attributes& a) {
    std::string s = "positions";
    if (a.normals) s += ", normals";
    if (a.colors) s += ", colours";
    if (a.relevancy) s += ", relevancy";
    if (a.labels) s += ", labels";
    return s;
}

/// "part <i> '<name>'"; messages about one part start with "<path>: part <i> '<name>'".
std::string part_name(size_t i, const MeshPart& part) { return fmt::format("part {} '{}'", i, part.name); }
std::string part_what(const std::string& path, size_t i, const MeshPart& part) {
    return path + ": " + part_name(i, part);
}

template <class T>
void append_bytes(std::vector<uint8_t>& out, const T* data, size_t count) {
    const auto* p = reinterpret_cast<const uint8_t*>(data);
    out.insert(out.end(), p, p + count * sizeof(T));
}

/// True for ".glb", false for ".gltf" (case-insensitive); anything else is invalid_argument.
bool gltf_is_binary(const std::string& path) {
    const std::string ext = lower_extension(path);
    if (ext == ".glb") return true;
    if (ext == ".gltf") return false;
    throw Error(Status::invalid_argument,
                fmt::format("{}: unknown extension '{}' for a glTF file (expected .gltf or .glb)", path, ext));
}

// ---- glTF writing ---------------------------------------------------------------------------------

/// JSON (node_extras) to tinygltf's value type. Nulls become null values, which tinygltf omits.
tinygltf::Value to_value(const nlohmann::json& j) {
    switch (j.type()) {
    case nlohmann::json::value_t::boolean: return tinygltf::Value(j.get<bool>());
    case nlohmann::json::value_t::number_integer:
    case nlohmann::json::value_t::number_unsigned: {
        // tinygltf's integers are int; larger ones go as doubles, like any JSON reader sees them.
        const double d = j.get<double>();
        if (d >= double(std::numeric_limits<int>::min()) && d <= double(std::numeric_limits<int>::max()))
            return tinygltf::Value(j.get<int>());
        return tinygltf::Value(d);
    }
    case nlohmann::json::value_t::number_float: return tinygltf::Value(j.get<double>());
    case nlohmann::json::value_t::string: return tinygltf::Value(j.get<std::string>());
    case nlohmann::json::value_t::array: {
        tinygltf::Value::Array a;
        for (const auto& x : j) a.push_back(to_value(x));
        return tinygltf::Value(std::move(a));
    }
    case nlohmann::json::value_t::object: {
        tinygltf::Value::Object o;
        for (const auto& [key, x] : j.items()) o[key] = to_value(x);
        return tinygltf::Value(std::move(o));
    }
    default: return tinygltf::Value();
    }
}

/// Bytes of the part's data in the glTF buffer, each view padded to 4 bytes.
size_t gltf_part_bytes(const TriangleMesh& m) {
    auto padded = [](size_t n) { return (n + 3) / 4 * 4; };
    const size_t n = m.num_vertices();
    size_t bytes = n * 12;
    if (!m.normals.empty()) bytes += n * 12;
    if (!m.colors.empty()) bytes += padded(n * 4);
    if (!m.relevancy.empty()) bytes += n * 4;
    if (!m.labels.empty()) bytes += n * 4;
    return bytes + m.indices.size() * 4;
}

/// Appends buffer views and accessors to a model with one buffer (its data in m_bin).
class GltfBuilder {
public:
    explicit GltfBuilder(tinygltf::Model& model) : m_model(model) {}

    /// Adds `count` elements of `type` from `data` (tightly packed) as a view and an accessor.
    int add_accessor(const void* data, size_t count, int type, int component_type, size_t element_bytes, int target,
                     bool normalized = false) {
        while (m_bin.size() % 4) m_bin.push_back(0);  // vertex attributes must start 4-byte aligned
        tinygltf::BufferView view;
        view.buffer = 0;
        view.byteOffset = m_bin.size();
        view.byteLength = count * element_bytes;
        view.target = target;
        append_bytes(m_bin, static_cast<const uint8_t*>(data), view.byteLength);
        m_model.bufferViews.push_back(view);

        tinygltf::Accessor a;
        a.bufferView = int(m_model.bufferViews.size() - 1);
        a.byteOffset = 0;
        a.componentType = component_type;
        a.count = count;
        a.type = type;
        a.normalized = normalized;
        m_model.accessors.push_back(a);
        return int(m_model.accessors.size() - 1);
    }

    /// Adds the part's primitive as a new mesh; returns the mesh index.
    int add_mesh(const MeshPart& part, int material) {
        const TriangleMesh& m = part.mesh;
        const size_t n = m.num_vertices();
        tinygltf::Primitive prim;
        prim.material = material;
        prim.mode = m.indices.empty() ? TINYGLTF_MODE_POINTS : TINYGLTF_MODE_TRIANGLES;

        std::vector<float> xyz(n * 3);
        std::vector<double> lo(3, std::numeric_limits<double>::infinity());
        std::vector<double> hi(3, -std::numeric_limits<double>::infinity());
        for (size_t i = 0; i < n; ++i)
            for (int k = 0; k < 3; ++k) {
                const float x = m.positions[i][k];
                xyz[i * 3 + size_t(k)] = x;
                lo[size_t(k)] = std::min(lo[size_t(k)], double(x));
                hi[size_t(k)] = std::max(hi[size_t(k)], double(x));
            }
        const int pos = add_accessor(xyz.data(), n, TINYGLTF_TYPE_VEC3, TINYGLTF_COMPONENT_TYPE_FLOAT, 12,
                                     TINYGLTF_TARGET_ARRAY_BUFFER);
        m_model.accessors[size_t(pos)].minValues = lo;  // required for POSITION; exact (float -> double)
        m_model.accessors[size_t(pos)].maxValues = hi;
        prim.attributes["POSITION"] = pos;
        if (!m.normals.empty()) {
            for (size_t i = 0; i < n; ++i)
                for (int k = 0; k < 3; ++k) xyz[i * 3 + size_t(k)] = m.normals[i][k];
            prim.attributes["NORMAL"] = add_accessor(xyz.data(), n, TINYGLTF_TYPE_VEC3, TINYGLTF_COMPONENT_TYPE_FLOAT,
                                                     12, TINYGLTF_TARGET_ARRAY_BUFFER);
        }
        if (!m.colors.empty()) {
            std::vector<uint8_t> rgba(n * 4);
            for (size_t i = 0; i < n; ++i) {
                for (size_t k = 0; k < 3; ++k) rgba[i * 4 + k] = m.colors[i][k];
                rgba[i * 4 + 3] = 255;
            }
            prim.attributes["COLOR_0"] = add_accessor(rgba.data(), n, TINYGLTF_TYPE_VEC4,
                                                      TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE, 4,
                                                      TINYGLTF_TARGET_ARRAY_BUFFER, true);
        }
        if (!m.relevancy.empty())
            prim.attributes["_RELEVANCY"] =
                add_accessor(m.relevancy.data(), n, TINYGLTF_TYPE_SCALAR, TINYGLTF_COMPONENT_TYPE_FLOAT, 4,
                             TINYGLTF_TARGET_ARRAY_BUFFER);
        if (!m.labels.empty()) {
            const std::vector<float> as_float(m.labels.begin(), m.labels.end());
            prim.attributes["_LABEL"] = add_accessor(as_float.data(), n, TINYGLTF_TYPE_SCALAR,
                                                     TINYGLTF_COMPONENT_TYPE_FLOAT, 4, TINYGLTF_TARGET_ARRAY_BUFFER);
        }
        if (!m.indices.empty())
            prim.indices = add_accessor(m.indices.data(), m.indices.size(), TINYGLTF_TYPE_SCALAR,
                                        TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT, 4, TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER);
        tinygltf::Mesh mesh;
        mesh.name = part.name;
        mesh.primitives.push_back(std::move(prim));
        m_model.meshes.push_back(std::move(mesh));
        return int(m_model.meshes.size() - 1);
    }

    /// Puts the collected bytes into the model's one buffer (none if there are no bytes).
    void finish() {
        if (m_bin.empty()) return;
        tinygltf::Buffer buffer;
        buffer.data = std::move(m_bin);
        m_model.buffers.push_back(std::move(buffer));
    }

private:
    tinygltf::Model& m_model;
    std::vector<uint8_t> m_bin;
};

// ---- glTF reading ---------------------------------------------------------------------------------

/// The values of one accessor as doubles (count * components, normalization not applied).
struct AccessorValues {
    std::vector<double> values;
    size_t count = 0;
    int components = 0;
    int component_type = 0;
    bool normalized = false;
};

size_t component_bytes(int component_type) {
    switch (component_type) {
    case TINYGLTF_COMPONENT_TYPE_BYTE:
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: return 1;
    case TINYGLTF_COMPONENT_TYPE_SHORT:
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: return 2;
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT:
    case TINYGLTF_COMPONENT_TYPE_FLOAT: return 4;
    default: return 0;  // not a glTF 2.0 accessor component type
    }
}

double component_value(int component_type, const uint8_t* p) {
    auto get = [&](auto x) {
        std::memcpy(&x, p, sizeof x);
        return double(x);
    };
    switch (component_type) {
    case TINYGLTF_COMPONENT_TYPE_BYTE: return get(int8_t());
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: return get(uint8_t());
    case TINYGLTF_COMPONENT_TYPE_SHORT: return get(int16_t());
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: return get(uint16_t());
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT: return get(uint32_t());
    default: return get(float());
    }
}

/// Reads accessor `index`; `what` names it in errors. Checks that it lies inside its view and buffer.
AccessorValues read_accessor(const tinygltf::Model& model, int index, const std::string& what) {
    if (index < 0 || size_t(index) >= model.accessors.size())
        throw Error(Status::format_error, fmt::format("{}: accessor {} does not exist", what, index));
    const tinygltf::Accessor& a = model.accessors[size_t(index)];
    if (a.sparse.isSparse)
        throw Error(Status::unsupported, fmt::format("{}: accessor {} is sparse, which is not supported", what, index));
    AccessorValues out;
    out.count = a.count;
    out.components = tinygltf::GetNumComponentsInType(uint32_t(a.type));
    out.component_type = a.componentType;
    out.normalized = a.normalized;
    const size_t size = component_bytes(a.componentType);
    if (out.components <= 0 || size == 0)
        throw Error(Status::format_error,
                    fmt::format("{}: accessor {} has type {} and component type {}, not a glTF 2.0 accessor type",
                                what, index, a.type, a.componentType));
    const size_t components = size_t(out.components);
    if (a.bufferView < 0)  // all zeros by the spec; we never write such accessors
        throw Error(Status::unsupported,
                    fmt::format("{}: accessor {} has no buffer view, which is not supported", what, index));
    if (size_t(a.bufferView) >= model.bufferViews.size())
        throw Error(Status::format_error, fmt::format("{}: accessor {} names buffer view {}, which does not exist",
                                                      what, index, a.bufferView));
    const tinygltf::BufferView& view = model.bufferViews[size_t(a.bufferView)];
    if (view.buffer < 0 || size_t(view.buffer) >= model.buffers.size())
        throw Error(Status::format_error, fmt::format("{}: buffer view {} names buffer {}, which does not exist", what,
                                                      a.bufferView, view.buffer));
    const std::vector<unsigned char>& data = model.buffers[size_t(view.buffer)].data;
    const size_t element = components * size;
    const size_t stride = view.byteStride ? view.byteStride : element;
    // count <= byteLength first (an element has at least one byte), so the products cannot overflow.
    const bool fits = view.byteOffset <= data.size() && view.byteLength <= data.size() - view.byteOffset &&
                      a.byteOffset <= view.byteLength && a.count <= view.byteLength &&
                      (a.count == 0 || a.byteOffset + (a.count - 1) * stride + element <= view.byteLength);
    if (!fits)
        throw Error(
            Status::format_error,
            fmt::format("{}: accessor {} ({} elements of {} bytes, stride {}, offset {}) does not fit in buffer "
                        "view {} ({} bytes at {} of a {}-byte buffer)",
                        what, index, a.count, element, stride, a.byteOffset, a.bufferView, view.byteLength,
                        view.byteOffset, data.size()));
    out.values.resize(a.count * components);
    const uint8_t* base = data.data() + view.byteOffset + a.byteOffset;
    for (size_t i = 0; i < a.count; ++i)
        for (size_t k = 0; k < components; ++k)
            out.values[i * components + k] = component_value(a.componentType, base + i * stride + k * size);
    return out;
}

/// Largest raw value of a normalized integer component type (the one that maps to 1).
double normalized_max(int component_type) {
    switch (component_type) {
    case TINYGLTF_COMPONENT_TYPE_BYTE: return 127.0;
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: return 255.0;
    case TINYGLTF_COMPONENT_TYPE_SHORT: return 32767.0;
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: return 65535.0;
    default: return 0.0;
    }
}

/// Accepts and ignores images: the reader wants geometry only, and this build decodes none.
bool ignore_image(tinygltf::Image*, const int, std::string*, std::string*, int, int, const unsigned char*, int, void*) {
    return true;
}

bool is_identity_transform(const tinygltf::Node& node) {
    static const std::vector<double> kIdentity{1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
    const bool matrix = node.matrix.empty() || node.matrix == kIdentity;
    const bool translation = node.translation.empty() || node.translation == std::vector<double>{0, 0, 0};
    const bool rotation = node.rotation.empty() || node.rotation == std::vector<double>{0, 0, 0, 1};
    const bool scale = node.scale.empty() || node.scale == std::vector<double>{1, 1, 1};
    return matrix && translation && rotation && scale;
}

/// Appends primitive `p` to `mesh`; `what` names the primitive in errors.
void read_primitive(const tinygltf::Model& model, const tinygltf::Primitive& p, const std::string& what,
                    TriangleMesh& mesh) {
    if (p.mode != TINYGLTF_MODE_TRIANGLES && p.mode != TINYGLTF_MODE_POINTS)
        throw Error(Status::unsupported,
                    fmt::format("{}: mode {} is not supported (only TRIANGLES and POINTS)", what, p.mode));
    const auto pos_it = p.attributes.find("POSITION");
    if (pos_it == p.attributes.end()) throw Error(Status::format_error, fmt::format("{}: no POSITION attribute", what));
    const size_t first = mesh.num_vertices();
    auto attribute = [&](const char* name, int type, const std::vector<int>& component_types) {
        const AccessorValues v = read_accessor(model, p.attributes.at(name), what + " " + name);
        if (v.components != tinygltf::GetNumComponentsInType(uint32_t(type)) ||
            std::find(component_types.begin(), component_types.end(), v.component_type) == component_types.end())
            throw Error(Status::unsupported, fmt::format("{} {}: {} components of component type {} are not "
                                                         "supported here", what, name, v.components, v.component_type));
        return v;
    };
    const AccessorValues pos = attribute("POSITION", TINYGLTF_TYPE_VEC3, {TINYGLTF_COMPONENT_TYPE_FLOAT});
    const size_t n = pos.count;
    if (first + n > size_t(std::numeric_limits<uint32_t>::max()))
        throw Error(Status::unsupported, fmt::format("{}: the mesh has more vertices than 32-bit indices reach", what));
    auto check_count = [&](const AccessorValues& v, const char* name) {
        if (v.count != n)
            throw Error(Status::format_error,
                        fmt::format("{} {}: {} values for {} vertices", what, name, v.count, n));
    };
    // Every primitive of a mesh must carry the same attributes, since TriangleMesh arrays are all-or-nothing.
    const bool had_vertices = first > 0;
    auto check_presence = [&](bool here, bool before, const char* name) {
        if (had_vertices && here != before)
            throw Error(Status::unsupported,
                        fmt::format("{}: {} {} while earlier primitives of the mesh do{}", what,
                                    here ? "has" : "lacks", name, here ? " not" : ""));
    };
    check_presence(p.attributes.count("NORMAL") > 0, !mesh.normals.empty(), "NORMAL");
    check_presence(p.attributes.count("COLOR_0") > 0, !mesh.colors.empty(), "COLOR_0");
    check_presence(p.attributes.count("_RELEVANCY") > 0, !mesh.relevancy.empty(), "_RELEVANCY");
    check_presence(p.attributes.count("_LABEL") > 0, !mesh.labels.empty(), "_LABEL");

    for (size_t i = 0; i < n; ++i)
        mesh.positions.push_back(
            {float(pos.values[i * 3]), float(pos.values[i * 3 + 1]), float(pos.values[i * 3 + 2])});
    if (p.attributes.count("NORMAL")) {
        const AccessorValues v = attribute("NORMAL", TINYGLTF_TYPE_VEC3, {TINYGLTF_COMPONENT_TYPE_FLOAT});
        check_count(v, "NORMAL");
        for (size_t i = 0; i < n; ++i)
            mesh.normals.push_back({float(v.values[i * 3]), float(v.values[i * 3 + 1]), float(v.values[i * 3 + 2])});
    }
    if (p.attributes.count("COLOR_0")) {
        const int t = p.attributes.at("COLOR_0");
        const bool vec4 =
            t >= 0 && size_t(t) < model.accessors.size() && model.accessors[size_t(t)].type == TINYGLTF_TYPE_VEC4;
        const AccessorValues v = attribute("COLOR_0", vec4 ? TINYGLTF_TYPE_VEC4 : TINYGLTF_TYPE_VEC3,
                                           {TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE,
                                            TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT});
        check_count(v, "COLOR_0");
        if (v.component_type != TINYGLTF_COMPONENT_TYPE_FLOAT && !v.normalized)
            throw Error(Status::format_error, fmt::format("{} COLOR_0: integer colours must be normalized", what));
        const size_t c = size_t(v.components);
        for (size_t i = 0; i < n; ++i) {
            std::array<uint8_t, 3> rgb{};
            for (size_t k = 0; k < 3; ++k) {
                const double x = v.values[i * c + k];
                if (v.component_type == TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE) {
                    rgb[k] = uint8_t(x);  // exact: what we write
                } else {
                    double unit = v.component_type == TINYGLTF_COMPONENT_TYPE_FLOAT ? x : x / 65535.0;
                    if (!(unit >= 0.0)) unit = 0.0;  // also maps NaN to 0
                    if (unit > 1.0) unit = 1.0;
                    rgb[k] = uint8_t(std::lround(unit * 255.0));
                }
            }
            mesh.colors.push_back(rgb);
        }
    }
    if (p.attributes.count("_RELEVANCY")) {
        const AccessorValues v = read_accessor(model, p.attributes.at("_RELEVANCY"), what + " _RELEVANCY");
        if (v.components != 1)
            throw Error(Status::format_error,
                        fmt::format("{} _RELEVANCY: {} components, expected a SCALAR", what, v.components));
        check_count(v, "_RELEVANCY");
        const double scale = v.normalized ? normalized_max(v.component_type) : 0.0;  // 0: plain values
        for (size_t i = 0; i < n; ++i)
            mesh.relevancy.push_back(float(scale > 0.0 ? std::max(v.values[i] / scale, -1.0) : v.values[i]));
    }
    if (p.attributes.count("_LABEL")) {
        const AccessorValues v = read_accessor(model, p.attributes.at("_LABEL"), what + " _LABEL");
        if (v.components != 1 || v.normalized)
            throw Error(Status::format_error,
                        fmt::format("{} _LABEL: expected a SCALAR of plain (not normalized) values", what));
        check_count(v, "_LABEL");
        for (size_t i = 0; i < n; ++i) {
            const double x = v.values[i];
            if (!(x == std::floor(x) && std::abs(x) <= double(std::numeric_limits<int32_t>::max())))
                throw Error(Status::format_error,
                            fmt::format("{} _LABEL: value {} of vertex {} is not an int32 label", what, x, i));
            mesh.labels.push_back(int32_t(x));
        }
    }
    if (p.indices >= 0) {
        if (p.mode == TINYGLTF_MODE_POINTS)
            throw Error(Status::unsupported, fmt::format("{}: indexed POINTS are not supported", what));
        const AccessorValues v = read_accessor(model, p.indices, what + " indices");
        if (v.components != 1 || v.normalized ||
            (v.component_type != TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE &&
             v.component_type != TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT &&
             v.component_type != TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT))
            throw Error(Status::format_error, fmt::format("{} indices: expected a SCALAR of unsigned integers", what));
        for (size_t i = 0; i < v.count; ++i) {
            if (v.values[i] >= double(n))
                throw Error(
                    Status::format_error,
                    fmt::format("{} indices: index {} (entry {}) is out of range: the primitive has {} vertices", what,
                                v.values[i], i, n));
            mesh.indices.push_back(uint32_t(first + size_t(v.values[i])));
        }
    } else if (p.mode == TINYGLTF_MODE_TRIANGLES) {
        for (size_t i = 0; i < n; ++i) mesh.indices.push_back(uint32_t(first + i));  // non-indexed triangles
    }
    if (mesh.indices.size() % 3)
        throw Error(Status::format_error,
                    fmt::format("{}: {} indices are not whole triangles", what, mesh.indices.size()));
}

}  // namespace

void validate_mesh(const TriangleMesh& mesh, const std::string& what) {
    const size_t n = mesh.num_vertices();
    auto check_size = [&](size_t size, const char* name) {
        if (size != 0 && size != n)
            throw Error(Status::invalid_argument,
                        fmt::format("{}: the {} array has {} entries for {} vertices (expected 0 or {})", what, name,
                                    size, n, n));
    };
    check_size(mesh.normals.size(), "normals");
    check_size(mesh.colors.size(), "colors");
    check_size(mesh.relevancy.size(), "relevancy");
    check_size(mesh.labels.size(), "labels");
    if (mesh.indices.size() % 3)
        throw Error(Status::invalid_argument,
                    fmt::format("{}: {} indices are not a multiple of 3 (3 per triangle)", what, mesh.indices.size()));
    for (size_t i = 0; i < mesh.indices.size(); ++i)
        if (mesh.indices[i] >= n)
            throw Error(Status::invalid_argument,
                        fmt::format("{}: index {} (entry {}) is out of range: the mesh has {} vertices", what,
                                    mesh.indices[i], i, n));
    for (size_t i = 0; i < n; ++i) {
        const Vec3f& p = mesh.positions[i];
        if (!(std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z)))
            throw Error(Status::invalid_argument,
                        fmt::format("{}: vertex {} has a non-finite position ({}, {}, {})", what, i, p.x, p.y, p.z));
    }
}

void write_mesh_ply(const std::string& path, const std::vector<MeshPart>& parts, const MeshPlyOptions& options) {
    const std::string& name = options.label_property;
    if (name.empty() || std::any_of(name.begin(), name.end(), [](unsigned char c) { return c <= ' ' || c > '~'; }))
        throw Error(Status::invalid_argument,
                    fmt::format("{}: option label_property '{}' is not a PLY name", path, name));
    if (options.comment.find_first_of("\r\n") != std::string::npos)
        throw Error(Status::invalid_argument, fmt::format("{}: the PLY comment must be one line", path));

    // Every part with vertices must have the same attributes: PLY has one vertex layout.
    Attributes have;
    size_t reference = parts.size();  // the first part with vertices
    size_t vertices = 0, triangles = 0;
    for (size_t i = 0; i < parts.size(); ++i) {
        const TriangleMesh& m = parts[i].mesh;
        validate_mesh(m, part_what(path, i, parts[i]));
        if (m.num_vertices() == 0) continue;
        const Attributes a = attributes_of(m);
        if (reference == parts.size()) {
            reference = i;
            have = a;
        } else if (a != have) {
            throw Error(Status::invalid_argument,
                        fmt::format("{} has {} but {} has {}: the parts of a PLY file need the same vertex attributes",
                                    part_what(path, i, parts[i]), describe(a), part_name(reference, parts[reference]),
                                    describe(have)));
        }
        vertices += m.num_vertices();
        triangles += m.num_triangles();
    }
    constexpr size_t kMaxInt = size_t(std::numeric_limits<int32_t>::max());
    if (vertices > kMaxInt || triangles > kMaxInt)
        throw Error(Status::unsupported,
                    fmt::format("{}: {} vertices and {} triangles exceed the PLY writer's 32-bit int indices and "
                                "counts", path, vertices, triangles));

    std::string header = "ply\nformat binary_little_endian 1.0\n";
    header += fmt::format("comment langsvr {}{}{}\n", LANGSVR_VERSION_STRING, options.comment.empty() ? "" : " ",
                          options.comment);
    header += fmt::format("element vertex {}\nproperty float x\nproperty float y\nproperty float z\n", vertices);
    if (have.normals) header += "property float nx\nproperty float ny\nproperty float nz\n";
    if (have.colors) header += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
    if (have.relevancy) header += "property float relevancy\n";
    if (have.labels) header += "property int " + name + "\n";
    if (triangles > 0 || options.faces_when_empty)
        header += fmt::format("element face {}\nproperty list uchar int vertex_indices\n", triangles);
    header += "end_header\n";

    const size_t vertex_bytes = 12 + (have.normals ? 12 : 0) + (have.colors ? 3 : 0) + (have.relevancy ? 4 : 0) +
                                (have.labels ? 4 : 0);
    std::vector<uint8_t> out(header.begin(), header.end());
    out.reserve(out.size() + vertices * vertex_bytes + triangles * 13);
    for (const MeshPart& part : parts) {
        const TriangleMesh& m = part.mesh;
        for (size_t i = 0; i < m.num_vertices(); ++i) {
            const float xyz[3] = {m.positions[i].x, m.positions[i].y, m.positions[i].z};
            append_bytes(out, xyz, 3);
            if (have.normals) {
                const float nxyz[3] = {m.normals[i].x, m.normals[i].y, m.normals[i].z};
                append_bytes(out, nxyz, 3);
            }
            if (have.colors) append_bytes(out, m.colors[i].data(), 3);
            if (have.relevancy) append_bytes(out, &m.relevancy[i], 1);
            if (have.labels) append_bytes(out, &m.labels[i], 1);
        }
    }
    size_t offset = 0;  // the part's first vertex in the concatenated mesh
    for (const MeshPart& part : parts) {
        const TriangleMesh& m = part.mesh;
        for (size_t t = 0; t < m.num_triangles(); ++t) {
            out.push_back(3);
            for (size_t k = 0; k < 3; ++k) {
                const int32_t index = int32_t(offset + m.indices[t * 3 + k]);
                append_bytes(out, &index, 1);
            }
        }
        offset += m.num_vertices();
    }
    write_file_atomically(path, out.data(), out.size());
}

void write_mesh_ply(const std::string& path, const TriangleMesh& mesh, const MeshPlyOptions& options) {
    write_mesh_ply(path, std::vector<MeshPart>{MeshPart{"mesh", -1, mesh}}, options);
}

void write_mesh_gltf(const std::string& path, const std::vector<MeshPart>& parts, const MeshGltfOptions& options) {
    const bool binary = gltf_is_binary(path);
    if (!options.node_extras.empty() && options.node_extras.size() != parts.size())
        throw Error(Status::invalid_argument,
                    fmt::format("{}: {} node_extras for {} parts (expected none or one per part)", path,
                                options.node_extras.size(), parts.size()));
    for (size_t i = 0; i < options.node_extras.size(); ++i)
        if (!options.node_extras[i].is_object() && !options.node_extras[i].is_null())
            throw Error(Status::invalid_argument,
                        fmt::format("{}: node_extras[{}] is not a JSON object", path, i));
    size_t buffer_bytes = 0;
    bool triangles = false, points = false;
    for (size_t i = 0; i < parts.size(); ++i) {
        const TriangleMesh& m = parts[i].mesh;
        const std::string what = part_what(path, i, parts[i]);
        validate_mesh(m, what);
        for (size_t v = 0; v < m.labels.size(); ++v)
            if (std::abs(double(m.labels[v])) > kMaxExactLabel)
                throw Error(Status::invalid_argument,
                            fmt::format("{}: label {} of vertex {} cannot be stored exactly in glTF's float _LABEL "
                                        "attribute (|label| must be at most 2^24)", what, m.labels[v], v));
        if (m.num_vertices() > size_t(std::numeric_limits<uint32_t>::max()))
            throw Error(Status::unsupported,
                        fmt::format("{}: {} vertices exceed glTF's 32-bit indices", what, m.num_vertices()));
        buffer_bytes += gltf_part_bytes(m);
        triangles = triangles || !m.indices.empty();
        points = points || (m.num_vertices() > 0 && m.indices.empty());
    }
    // The buffer's byteLength, tinygltf's base64 coder and the GLB chunk lengths are 32-bit.
    if (buffer_bytes > size_t(std::numeric_limits<uint32_t>::max()) - 1024)
        throw Error(Status::unsupported,
                    fmt::format("{}: the geometry ({} bytes) exceeds glTF's 4 GiB buffer limit", path, buffer_bytes));

    tinygltf::Model model;
    model.asset.version = "2.0";
    model.asset.generator =
        options.generator.empty() ? std::string("langsvr " LANGSVR_VERSION_STRING) : options.generator;
    tinygltf::Material material;
    material.name = options.name;
    material.doubleSided = false;
    material.pbrMetallicRoughness.baseColorFactor = {1.0, 1.0, 1.0, 1.0};  // COLOR_0 is the colour
    material.pbrMetallicRoughness.metallicFactor = 0.0;
    material.pbrMetallicRoughness.roughnessFactor = 1.0;
    if (points && !triangles) {
        // Points have no normals to light them; viewers that know the extension show the colours as they are.
        material.extensions["KHR_materials_unlit"] = tinygltf::Value(tinygltf::Value::Object());
        model.extensionsUsed.push_back("KHR_materials_unlit");
    }
    model.materials.push_back(material);

    tinygltf::Scene scene;
    scene.name = options.name;
    GltfBuilder builder(model);
    for (size_t i = 0; i < parts.size(); ++i) {
        const MeshPart& part = parts[i];
        tinygltf::Node node;
        node.name = part.name;
        if (part.mesh.num_vertices() > 0) node.mesh = builder.add_mesh(part, 0);
        tinygltf::Value::Object extras;
        if (part.label >= 0) extras["label"] = tinygltf::Value(part.label);
        if (!options.node_extras.empty() && options.node_extras[i].is_object())
            for (const auto& [key, value] : options.node_extras[i].items()) extras[key] = to_value(value);
        if (!extras.empty()) node.extras = tinygltf::Value(std::move(extras));
        model.nodes.push_back(std::move(node));
        scene.nodes.push_back(int(model.nodes.size() - 1));
    }
    builder.finish();
    model.scenes.push_back(scene);
    model.defaultScene = 0;

    // tinygltf writes straight into the temporary file, so the whole file is never one more copy in memory.
    write_file_atomically(path, [&](const std::string& temp) {
        std::ofstream out(temp, std::ios::binary | std::ios::trunc);
        if (!out)
            throw Error(Status::io_error, fmt::format("{}: cannot open for writing: {}", path, std::strerror(errno)));
        tinygltf::TinyGLTF writer;
        const bool ok = writer.WriteGltfSceneToStream(&model, out, !binary, binary);
        out.flush();
        if (!ok || !out) throw Error(Status::io_error, fmt::format("{}: write failed (disk full?)", path));
        const auto size = uint64_t(out.tellp());
        if (binary && size > uint64_t(std::numeric_limits<uint32_t>::max()))  // the GLB header's length is 32-bit
            throw Error(Status::unsupported,
                        fmt::format("{}: {} bytes exceed the GLB container's 4 GiB limit", path, size));
    });
}

void write_mesh_gltf(const std::string& path, const TriangleMesh& mesh, const MeshGltfOptions& options) {
    write_mesh_gltf(path, std::vector<MeshPart>{MeshPart{"mesh", -1, mesh}}, options);
}

std::vector<MeshPart> read_mesh_gltf(const std::string& path) {
    const bool binary = gltf_is_binary(path);
    tinygltf::TinyGLTF loader;
    loader.SetImageLoader(ignore_image, nullptr);
    tinygltf::Model model;
    std::string err, warn;
    const bool ok = binary ? loader.LoadBinaryFromFile(&model, &err, &warn, path)
                           : loader.LoadASCIIFromFile(&model, &err, &warn, path);
    if (!ok) {
        while (!err.empty() && std::isspace(static_cast<unsigned char>(err.back()))) err.pop_back();
        throw Error(Status::io_error, fmt::format("{}: tinygltf cannot load the file: {}", path,
                                                  err.empty() ? std::string("(no message)") : err));
    }
    std::vector<MeshPart> parts;
    for (size_t i = 0; i < model.nodes.size(); ++i) {
        const tinygltf::Node& node = model.nodes[i];
        const std::string what = fmt::format("{}: node {} '{}'", path, i, node.name);
        if (!is_identity_transform(node))
            throw Error(Status::unsupported,
                        fmt::format("{} has a transform; read_mesh_gltf reads untransformed nodes only", what));
        MeshPart part;
        part.name = node.name;
        // Value::Get(key) asserts an object: extras may be absent (null) or any JSON value.
        static const tinygltf::Value kNoLabel;
        const tinygltf::Value& label = node.extras.IsObject() ? node.extras.Get("label") : kNoLabel;
        if (label.IsNumber()) {
            // Read as a double: tinygltf's int conversion is undefined for values out of range.
            const double value = label.GetNumberAsDouble();
            if (!(value == std::floor(value) && std::abs(value) <= 2147483647.0))
                throw Error(Status::format_error, fmt::format("{}: extras label {} is not a 32-bit integer", what, value));
            part.label = int(value);
        }
        if (node.mesh >= 0) {
            if (size_t(node.mesh) >= model.meshes.size())
                throw Error(Status::format_error, fmt::format("{}: mesh {} does not exist", what, node.mesh));
            const tinygltf::Mesh& mesh = model.meshes[size_t(node.mesh)];
            for (size_t k = 0; k < mesh.primitives.size(); ++k)
                read_primitive(model, mesh.primitives[k], fmt::format("{} mesh {} primitive {}", what, node.mesh, k),
                               part.mesh);
            try {
                validate_mesh(part.mesh, what);
            } catch (const Error& e) {
                throw Error(Status::format_error, e.what());  // the file's fault, not the caller's
            }
        }
        parts.push_back(std::move(part));
    }
    return parts;
}

void write_mesh(const std::string& path, const std::vector<MeshPart>& parts) {
    const std::string ext = lower_extension(path);
    if (ext == ".ply") return write_mesh_ply(path, parts);
    if (ext == ".gltf" || ext == ".glb") return write_mesh_gltf(path, parts);
    throw Error(Status::invalid_argument,
                fmt::format("{}: unknown extension '{}' for a mesh (expected .ply, .gltf or .glb)", path, ext));
}

}  // namespace langsvr
