// SPDX-License-Identifier: Apache-2.0
// Voxels become TriangleMesh parts (boxes, or index-less point sets); io/mesh_io.h writes them.
#include "langsvr/io/voxel_export.h"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <map>

#include "langsvr/common.h"
#include "langsvr/io/mesh_io.h"
#include "langsvr/langsvr_version.h"
#include "langsvr/render/voxel_math.h"

namespace langsvr {

namespace {

constexpr int kBoxVertices = 24;
constexpr int kBoxTriangles = 12;
constexpr double kMaxExactLabel = 16777216.0;  // 2^24: every integer up to this is exact in float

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

/// The voxels as one mesh: 24 vertices and 12 triangles per box, or one index-less point each.
TriangleMesh build_mesh(const VoxelScene& scene, const std::vector<size_t>& voxels, const std::vector<float>* scalar,
                        const std::vector<int>* labels, const VoxelExportOptions& options) {
    const Grid& grid = scene.grid;
    const size_t per_voxel = options.cubes ? kBoxVertices : 1;
    const bool normals = options.cubes && options.normals;
    const size_t num_vertices = voxels.size() * per_voxel;
    TriangleMesh m;
    m.positions.reserve(num_vertices);
    if (normals) m.normals.reserve(num_vertices);
    if (options.colors) m.colors.reserve(num_vertices);
    if (scalar) m.relevancy.reserve(num_vertices);
    if (labels) m.labels.reserve(num_vertices);
    if (options.cubes) m.indices.reserve(voxels.size() * kBoxTriangles * 3);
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
                    const uint32_t first = uint32_t(m.positions.size());
                    for (int q = 0; q < 4; ++q) {
                        Vec3d p;
                        p[a] = c[a] + s * half;
                        p[u] = c[u] + (uv[q][0] ? half : -half);
                        p[w] = c[w] + (uv[q][1] ? half : -half);
                        m.positions.push_back(Vec3f(p));
                        if (normals) {
                            Vec3f n;
                            n[a] = float(s);
                            m.normals.push_back(n);
                        }
                    }
                    for (const uint32_t t : {0u, 1u, 2u, 0u, 2u, 3u}) m.indices.push_back(first + t);
                }
            }
        } else {
            m.positions.push_back(Vec3f(c));
        }
        const std::array<uint8_t, 3> rgb = options.colors ? voxel_base_color8(scene, v) : std::array<uint8_t, 3>{};
        for (size_t q = 0; q < per_voxel; ++q) {
            if (options.colors) m.colors.push_back(rgb);
            if (scalar) m.relevancy.push_back((*scalar)[v]);
            if (labels) m.labels.push_back(int32_t((*labels)[v]));
        }
    }
    return m;
}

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
    MeshPlyOptions ply;
    ply.comment = fmt::format("voxel export: {} voxels as {}", voxels.size(), options.cubes ? "boxes" : "centre points");
    ply.label_property = options.ply_label_property;
    ply.faces_when_empty = options.cubes;  // boxes always say they are a triangle mesh
    write_mesh_ply(path, {MeshPart{"voxels", -1, build_mesh(scene, voxels, scalar, labels, options)}}, ply);
}

void write_voxels_gltf(const std::string& path, const VoxelScene& scene, const std::vector<size_t>& voxels,
                       const std::vector<float>* scalar, const std::vector<int>* labels, const VoxelExportOptions& options) {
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

    std::vector<MeshPart> parts;
    MeshGltfOptions gltf;
    gltf.generator = "langsvr " LANGSVR_VERSION_STRING " voxel export";
    gltf.name = "langsvr_voxels";
    for (const auto& [label, members] : groups) {
        MeshPart part;
        part.name = labels ? fmt::format("instance_{}", label) : std::string("voxels");
        part.label = labels ? label : -1;
        part.mesh = build_mesh(scene, members, scalar, labels, options);
        parts.push_back(std::move(part));
        // "label" also for negative labels (the part's label only goes in when >= 0).
        nlohmann::json extras = {{"voxels", members.size()}};
        if (labels) extras["label"] = label;
        gltf.node_extras.push_back(std::move(extras));
    }
    write_mesh_gltf(path, parts, gltf);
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
