// SPDX-License-Identifier: Apache-2.0
#include "langsvr/io/voxel_export.h"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <bit>
#include <cctype>
#include <cmath>
#include <filesystem>
#include <limits>
#include <map>

#include "langsvr/common.h"
#include "langsvr/langsvr_version.h"
#include "langsvr/render/voxel_math.h"
#include "langsvr/util/files.h"

namespace langsvr {

static_assert(std::endian::native == std::endian::little, "PLY and glTF buffers are written in host byte order");

namespace {

constexpr int kBoxVertices = 24;
constexpr int kBoxTriangles = 12;
constexpr double kMaxExactLabel = 16777216.0;  // 2^24: every integer up to this is exact in float

// glTF constants (glTF 2.0 specification).
constexpr int kGltfFloat = 5126;
constexpr int kGltfUnsignedByte = 5121;
constexpr int kGltfUnsignedInt = 5125;
constexpr int kGltfArrayBuffer = 34962;
constexpr int kGltfElementArrayBuffer = 34963;
constexpr int kGltfPoints = 0;
constexpr int kGltfTriangles = 4;

/// Checks the arguments shared by both formats; throws Error naming `path`.
void validate(const std::string& path, const VoxelScene& scene, const std::vector<size_t>& voxels,
              const std::vector<float>* scalar, const std::vector<int>* labels, const VoxelExportOptions& options) {
    if (!(options.box_scale > 0.0 && options.box_scale <= 1.0))
        throw Error(Status::invalid_argument,
                    fmt::format("{}: option box_scale must be in (0, 1], got {}", path, options.box_scale));
    const std::string& name = options.ply_label_property;
    if (name.empty() || std::any_of(name.begin(), name.end(), [](unsigned char c) { return c <= ' ' || c > '~'; }))
        throw Error(Status::invalid_argument, fmt::format("{}: option ply_label_property '{}' is not a PLY name", path, name));
    const size_t n = scene.num_voxels();
    if (scene.fields.sh.size() != n * size_t(kShCoefficients) * 3)
        throw Error(Status::invalid_argument,
                    fmt::format("{}: the scene has {} SH values for {} voxels (expected {})", path,
                                scene.fields.sh.size(), n, n * size_t(kShCoefficients) * 3));
    if (scalar && scalar->size() != n)
        throw Error(Status::invalid_argument,
                    fmt::format("{}: the relevancy array has {} values, expected one per scene voxel ({})", path,
                                scalar->size(), n));
    if (labels && labels->size() != n)
        throw Error(Status::invalid_argument,
                    fmt::format("{}: the label array has {} values, expected one per scene voxel ({})", path,
                                labels->size(), n));
    for (size_t i = 0; i < voxels.size(); ++i)
        if (voxels[i] >= n)
            throw Error(Status::invalid_argument,
                        fmt::format("{}: voxel index {} (selection entry {}) is out of range: the scene has {} voxels",
                                    path, voxels[i], i, n));
}

/// 8-bit view-independent colour of voxel v: round(255 * clamp(0.5 + C0 * sh_dc, 0, 1)).
void base_color(const VoxelScene& scene, size_t v, uint8_t rgb[3]) {
    for (int ch = 0; ch < 3; ++ch) {
        double c = 0.5 + raster::kShC0 * double(scene.fields.sh[v * size_t(kShCoefficients) * 3 + size_t(ch)]);
        if (!(c >= 0.0)) c = 0.0;  // also maps NaN to 0
        if (c > 1.0) c = 1.0;
        rgb[ch] = uint8_t(std::lround(c * 255.0));
    }
}

/// Vertex data of one set of voxels, in structure-of-arrays form.
struct Geometry {
    size_t num_vertices = 0;
    std::vector<float> position;   // [V, 3]
    std::vector<float> normal;     // [V, 3] (boxes with normals)
    std::vector<uint8_t> color;    // [V, 4] RGBA (colors)
    std::vector<float> relevancy;  // [V] (scalar given)
    std::vector<int32_t> label;    // [V] (labels given)
    std::vector<uint32_t> index;   // [T, 3] (boxes)
    float lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};
};

Geometry build_geometry(const VoxelScene& scene, const std::vector<size_t>& voxels, const std::vector<float>* scalar,
                        const std::vector<int>* labels, const VoxelExportOptions& options) {
    const Grid& grid = scene.grid;
    const size_t per_voxel = options.cubes ? kBoxVertices : 1;
    const bool normals = options.cubes && options.normals;
    Geometry g;
    g.num_vertices = voxels.size() * per_voxel;
    g.position.reserve(g.num_vertices * 3);
    if (normals) g.normal.reserve(g.num_vertices * 3);
    if (options.colors) g.color.reserve(g.num_vertices * 4);
    if (scalar) g.relevancy.reserve(g.num_vertices);
    if (labels) g.label.reserve(g.num_vertices);
    if (options.cubes) g.index.reserve(voxels.size() * kBoxTriangles * 3);
    for (int k = 0; k < 3; ++k) {
        g.lo[k] = std::numeric_limits<float>::infinity();
        g.hi[k] = -std::numeric_limits<float>::infinity();
    }
    auto add_position = [&](const float p[3]) {
        for (int k = 0; k < 3; ++k) {
            g.position.push_back(p[k]);
            g.lo[k] = std::min(g.lo[k], p[k]);
            g.hi[k] = std::max(g.hi[k], p[k]);
        }
    };
    for (const size_t v : voxels) {
        const Vec3d c = grid.voxel_center(v);
        if (options.cubes) {
            const double half = 0.5 * options.box_scale * grid.voxel_size(v);
            // Face (axis a, sign s): corners in the face's (u, v) = (a+1, a+2) plane. e_u x e_v = e_a,
            // so (0,0) (1,0) (1,1) (0,1) runs counter-clockwise seen from +a; reversed for -a.
            for (int a = 0; a < 3; ++a) {
                for (int s = -1; s <= 1; s += 2) {
                    static constexpr int kPlus[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
                    static constexpr int kMinus[4][2] = {{0, 0}, {0, 1}, {1, 1}, {1, 0}};
                    const auto& uv = s > 0 ? kPlus : kMinus;
                    const int u = (a + 1) % 3, w = (a + 2) % 3;
                    const uint32_t first = uint32_t(g.position.size() / 3);
                    for (int q = 0; q < 4; ++q) {
                        double p[3];
                        p[a] = c[a] + s * half;
                        p[u] = c[u] + (uv[q][0] ? half : -half);
                        p[w] = c[w] + (uv[q][1] ? half : -half);
                        const float pf[3] = {float(p[0]), float(p[1]), float(p[2])};
                        add_position(pf);
                        if (normals)
                            for (int k = 0; k < 3; ++k) g.normal.push_back(k == a ? float(s) : 0.0f);
                    }
                    for (const uint32_t t : {0u, 1u, 2u, 0u, 2u, 3u}) g.index.push_back(first + t);
                }
            }
        } else {
            const float pf[3] = {float(c.x), float(c.y), float(c.z)};
            add_position(pf);
        }
        uint8_t rgb[3];
        if (options.colors) base_color(scene, v, rgb);
        for (size_t q = 0; q < per_voxel; ++q) {
            if (options.colors) g.color.insert(g.color.end(), {rgb[0], rgb[1], rgb[2], uint8_t(255)});
            if (scalar) g.relevancy.push_back((*scalar)[v]);
            if (labels) g.label.push_back(int32_t((*labels)[v]));
        }
    }
    return g;
}

template <class T>
void append_bytes(std::vector<uint8_t>& out, const T* data, size_t count) {
    const auto* p = reinterpret_cast<const uint8_t*>(data);
    out.insert(out.end(), p, p + count * sizeof(T));
}

std::string base64(const std::vector<uint8_t>& bytes) {
    static constexpr char kAlphabet[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    std::string out;
    out.reserve((bytes.size() + 2) / 3 * 4);
    size_t i = 0;
    for (; i + 3 <= bytes.size(); i += 3) {
        const uint32_t x = uint32_t(bytes[i]) << 16 | uint32_t(bytes[i + 1]) << 8 | uint32_t(bytes[i + 2]);
        for (int k = 3; k >= 0; --k) out.push_back(kAlphabet[(x >> (6 * k)) & 63]);
    }
    const size_t rest = bytes.size() - i;
    if (rest) {
        uint32_t x = uint32_t(bytes[i]) << 16;
        if (rest == 2) x |= uint32_t(bytes[i + 1]) << 8;
        out.push_back(kAlphabet[(x >> 18) & 63]);
        out.push_back(kAlphabet[(x >> 12) & 63]);
        out.push_back(rest == 2 ? kAlphabet[(x >> 6) & 63] : '=');
        out.push_back('=');
    }
    return out;
}

/// Builds the glTF JSON and the binary buffer for the groups of voxels.
class GltfBuilder {
public:
    explicit GltfBuilder(bool points) {
        m_json["asset"] = {{"version", "2.0"}, {"generator", "langsvr " LANGSVR_VERSION_STRING " voxel export"}};
        nlohmann::json material = {{"name", "langsvr_voxels"},
                                   {"pbrMetallicRoughness",
                                    {{"baseColorFactor", {1.0, 1.0, 1.0, 1.0}}, {"metallicFactor", 0.0}, {"roughnessFactor", 1.0}}}};
        if (points) {
            // Points have no normals to light them; viewers that know the extension show the colours as they are.
            material["extensions"] = {{"KHR_materials_unlit", nlohmann::json::object()}};
            m_json["extensionsUsed"] = {"KHR_materials_unlit"};
        }
        m_json["materials"] = nlohmann::json::array({material});
        m_json["scene"] = 0;
    }

    void add_node(const std::string& name, const Geometry& g, bool points, const nlohmann::json& extras) {
        nlohmann::json attributes = nlohmann::json::object();
        nlohmann::json pos = accessor(g.position.data(), g.position.size(), sizeof(float), kGltfFloat, "VEC3",
                                      g.num_vertices, kGltfArrayBuffer);
        pos["min"] = {double(g.lo[0]), double(g.lo[1]), double(g.lo[2])};
        pos["max"] = {double(g.hi[0]), double(g.hi[1]), double(g.hi[2])};
        attributes["POSITION"] = push_accessor(std::move(pos));
        if (!g.normal.empty())
            attributes["NORMAL"] = push_accessor(accessor(g.normal.data(), g.normal.size(), sizeof(float), kGltfFloat,
                                                          "VEC3", g.num_vertices, kGltfArrayBuffer));
        if (!g.color.empty()) {
            nlohmann::json col = accessor(g.color.data(), g.color.size(), 1, kGltfUnsignedByte, "VEC4", g.num_vertices,
                                          kGltfArrayBuffer);
            col["normalized"] = true;
            attributes["COLOR_0"] = push_accessor(std::move(col));
        }
        if (!g.relevancy.empty())
            attributes["_RELEVANCY"] = push_accessor(accessor(g.relevancy.data(), g.relevancy.size(), sizeof(float),
                                                              kGltfFloat, "SCALAR", g.num_vertices, kGltfArrayBuffer));
        if (!g.label.empty()) {
            std::vector<float> as_float(g.label.begin(), g.label.end());
            attributes["_LABEL"] = push_accessor(accessor(as_float.data(), as_float.size(), sizeof(float), kGltfFloat,
                                                          "SCALAR", g.num_vertices, kGltfArrayBuffer));
        }
        nlohmann::json primitive = {{"attributes", attributes}, {"material", 0}, {"mode", points ? kGltfPoints : kGltfTriangles}};
        if (!points)
            primitive["indices"] = push_accessor(accessor(g.index.data(), g.index.size(), sizeof(uint32_t),
                                                          kGltfUnsignedInt, "SCALAR", g.index.size(),
                                                          kGltfElementArrayBuffer));
        const size_t mesh = m_json["meshes"].size();
        m_json["meshes"].push_back({{"name", name}, {"primitives", nlohmann::json::array({primitive})}});
        const size_t node = m_json["nodes"].size();
        m_json["nodes"].push_back({{"name", name}, {"mesh", mesh}, {"extras", extras}});
        m_scene_nodes.push_back(node);
    }

    /// Finishes the JSON; `uri` is set on the buffer unless empty (GLB).
    nlohmann::json finish(const std::string& uri) {
        nlohmann::json scene = {{"name", "langsvr_voxels"}};
        if (!m_scene_nodes.empty()) scene["nodes"] = m_scene_nodes;
        m_json["scenes"] = nlohmann::json::array({scene});
        if (!m_bin.empty()) {
            nlohmann::json buffer = {{"byteLength", m_bin.size()}};
            if (!uri.empty()) buffer["uri"] = uri;
            m_json["buffers"] = nlohmann::json::array({buffer});
        }
        return m_json;
    }
    const std::vector<uint8_t>& bin() const { return m_bin; }

private:
    template <class T>
    nlohmann::json accessor(const T* data, size_t values, size_t value_size, int component_type, const char* type,
                            size_t count, int target) {
        while (m_bin.size() % 4) m_bin.push_back(0);  // vertex attributes must start 4-byte aligned
        const size_t offset = m_bin.size();
        append_bytes(m_bin, data, values);
        const size_t length = values * value_size;
        const size_t view = m_json["bufferViews"].size();
        m_json["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", offset}, {"byteLength", length}, {"target", target}});
        return {{"bufferView", view}, {"componentType", component_type}, {"count", count}, {"type", type}};
    }
    size_t push_accessor(nlohmann::json a) {
        m_json["accessors"].push_back(std::move(a));
        return m_json["accessors"].size() - 1;
    }

    nlohmann::json m_json;
    std::vector<uint8_t> m_bin;
    std::vector<size_t> m_scene_nodes;
};

}  // namespace

std::vector<size_t> voxels_from_mask(const std::vector<uint8_t>& mask) {
    std::vector<size_t> out;
    for (size_t v = 0; v < mask.size(); ++v)
        if (mask[v]) out.push_back(v);
    return out;
}

void write_voxels_ply(const std::string& path, const VoxelScene& scene, const std::vector<size_t>& voxels,
                      const std::vector<float>* scalar, const std::vector<int>* labels, const VoxelExportOptions& options) {
    validate(path, scene, voxels, scalar, labels, options);
    if (voxels.size() > size_t(std::numeric_limits<int32_t>::max()) / kBoxVertices)
        throw Error(Status::unsupported,
                    fmt::format("{}: {} voxels exceed the PLY writer's 32-bit vertex indices", path, voxels.size()));
    const Geometry g = build_geometry(scene, voxels, scalar, labels, options);
    const bool normals = !g.normal.empty();
    const size_t triangles = g.index.size() / 3;

    std::string header = "ply\nformat binary_little_endian 1.0\n";
    header += fmt::format("comment langsvr {} voxel export: {} voxels as {}\n", LANGSVR_VERSION_STRING, voxels.size(),
                          options.cubes ? "boxes" : "centre points");
    header += fmt::format("element vertex {}\nproperty float x\nproperty float y\nproperty float z\n", g.num_vertices);
    if (normals) header += "property float nx\nproperty float ny\nproperty float nz\n";
    if (options.colors) header += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
    if (scalar) header += "property float relevancy\n";
    if (labels) header += "property int " + options.ply_label_property + "\n";
    if (options.cubes) header += fmt::format("element face {}\nproperty list uchar int vertex_indices\n", triangles);
    header += "end_header\n";

    const size_t vertex_bytes = 12 + (normals ? 12 : 0) + (options.colors ? 3 : 0) + (scalar ? 4 : 0) + (labels ? 4 : 0);
    std::vector<uint8_t> out(header.begin(), header.end());
    out.reserve(out.size() + g.num_vertices * vertex_bytes + triangles * 13);
    for (size_t i = 0; i < g.num_vertices; ++i) {
        append_bytes(out, &g.position[i * 3], 3);
        if (normals) append_bytes(out, &g.normal[i * 3], 3);
        if (options.colors) append_bytes(out, &g.color[i * 4], 3);
        if (scalar) append_bytes(out, &g.relevancy[i], 1);
        if (labels) append_bytes(out, &g.label[i], 1);
    }
    for (size_t t = 0; t < triangles; ++t) {
        out.push_back(3);
        for (int k = 0; k < 3; ++k) {
            const int32_t index = int32_t(g.index[t * 3 + size_t(k)]);
            append_bytes(out, &index, 1);
        }
    }
    write_file_atomically(path, out.data(), out.size());
}

void write_voxels_gltf(const std::string& path, const VoxelScene& scene, const std::vector<size_t>& voxels,
                       const std::vector<float>* scalar, const std::vector<int>* labels, const VoxelExportOptions& options) {
    const std::string ext = lower_extension(path);
    const bool binary = ext == ".glb";
    if (!binary && ext != ".gltf")
        throw Error(Status::invalid_argument,
                    fmt::format("{}: unknown extension '{}' for a glTF export (expected .gltf or .glb)", path, ext));
    validate(path, scene, voxels, scalar, labels, options);

    // Groups: one per distinct label (ascending), or all voxels in one.
    std::map<int, std::vector<size_t>> groups;
    if (labels) {
        for (const size_t v : voxels) {
            const int label = (*labels)[v];
            if (std::abs(double(label)) > kMaxExactLabel)
                throw Error(Status::invalid_argument,
                            fmt::format("{}: label {} of voxel {} cannot be stored exactly in glTF's float _LABEL "
                                        "attribute (|label| must be at most 2^24)", path, label, v));
            groups[label].push_back(v);
        }
    } else if (!voxels.empty()) {
        groups[0] = voxels;
    }
    const size_t per_voxel = options.cubes ? kBoxVertices : 1;
    for (const auto& [label, members] : groups)
        if (members.size() > size_t(std::numeric_limits<uint32_t>::max()) / per_voxel)
            throw Error(Status::unsupported,
                        fmt::format("{}: {} voxels in one primitive exceed glTF's 32-bit indices", path, members.size()));

    GltfBuilder builder(!options.cubes);
    for (const auto& [label, members] : groups) {
        const Geometry g = build_geometry(scene, members, scalar, labels, options);
        const std::string name = labels ? fmt::format("instance_{}", label) : std::string("voxels");
        nlohmann::json extras = {{"voxels", members.size()}};
        if (labels) extras["label"] = label;
        builder.add_node(name, g, !options.cubes, extras);
        if (builder.bin().size() > size_t(std::numeric_limits<uint32_t>::max()) - 1024)
            throw Error(Status::unsupported,
                        fmt::format("{}: the geometry exceeds glTF's 4 GiB buffer limit", path));
    }

    if (!binary) {
        const std::string uri = builder.bin().empty() ? std::string()
                                                      : "data:application/octet-stream;base64," + base64(builder.bin());
        const std::string text = builder.finish(uri).dump(1) + "\n";
        write_file_atomically(path, text.data(), text.size());
        return;
    }
    // GLB: 12-byte header, a JSON chunk padded with spaces, a BIN chunk padded with zeros.
    std::string json = builder.finish("").dump();
    while (json.size() % 4) json.push_back(' ');
    std::vector<uint8_t> bin = builder.bin();
    while (bin.size() % 4) bin.push_back(0);
    const size_t total = 12 + 8 + json.size() + (bin.empty() ? 0 : 8 + bin.size());
    if (total > size_t(std::numeric_limits<uint32_t>::max()))
        throw Error(Status::unsupported, fmt::format("{}: {} bytes exceed the GLB container's 4 GiB limit", path, total));
    std::vector<uint8_t> out;
    out.reserve(total);
    auto put_u32 = [&](uint32_t x) { append_bytes(out, &x, 1); };
    put_u32(0x46546C67u);  // "glTF"
    put_u32(2);
    put_u32(uint32_t(total));
    put_u32(uint32_t(json.size()));
    put_u32(0x4E4F534Au);  // "JSON"
    out.insert(out.end(), json.begin(), json.end());
    if (!bin.empty()) {
        put_u32(uint32_t(bin.size()));
        put_u32(0x004E4942u);  // "BIN\0"
        out.insert(out.end(), bin.begin(), bin.end());
    }
    write_file_atomically(path, out.data(), out.size());
}

void write_voxels_ply(const std::string& path, const VoxelScene& scene, const VoxelExportItem& item,
                      const VoxelExportOptions& options) {
    write_voxels_ply(path, scene, item.voxels, item.relevancy ? &*item.relevancy : nullptr,
                     item.labels ? &*item.labels : nullptr, options);
}

void write_voxels_gltf(const std::string& path, const VoxelScene& scene, const VoxelExportItem& item,
                       const VoxelExportOptions& options) {
    write_voxels_gltf(path, scene, item.voxels, item.relevancy ? &*item.relevancy : nullptr,
                      item.labels ? &*item.labels : nullptr, options);
}

}  // namespace langsvr
