// SPDX-License-Identifier: Apache-2.0
#include "langsvr/mesh/scene_mesh.h"

#include <fmt/format.h>

#include <cmath>
#include <string>

#include "langsvr/common.h"
#include "langsvr/query/scene_query.h"
#include "langsvr/render/rasterizer.h"
#include "langsvr/render/scene_render.h"

namespace langsvr {

SceneMesh extract_scene_mesh(const VoxelScene& scene, const std::vector<Camera>& cameras, const SceneMeshOptions& options,
                             const MeshProgress& progress) {
    if (cameras.empty()) throw Error(Status::invalid_argument, "extract_scene_mesh: no cameras to fuse");
    for (size_t i = 0; i < cameras.size(); ++i) validate_camera(cameras[i], fmt::format("extract_scene_mesh: camera {}", i));

    // 1. Median depth and opacity of every view.
    const raster::RenderSettings settings = render_settings_for(scene);
    std::vector<DepthView> views(cameras.size());
    for (size_t i = 0; i < cameras.size(); ++i) {
        raster::RenderResult<float> r;
        raster::render_forward(scene.grid, params_of(scene), cameras[i], settings, raster::channel_median_depth, r);
        DepthView& view = views[i];
        view.camera = cameras[i];
        view.depth = ImageF(cameras[i].width, cameras[i].height, 1);
        view.depth.data = std::move(r.median_depth);
        view.alpha = ImageF(cameras[i].width, cameras[i].height, 1);
        for (size_t p = 0; p < view.alpha.data.size(); ++p) view.alpha.data[p] = 1.0f - r.transmittance[p];
        if (progress) progress(i + 1, cameras.size(), "render");
    }

    // 2. and 3. Fuse, then mesh the voxels that were seen (and, by default, lie in the main cube).
    const TsdfField tsdf = fuse_tsdf(scene.grid, views, options.tsdf);
    std::vector<uint8_t> mask;
    if (options.inside_only) {
        mask.assign(scene.num_voxels(), 0);
        const double half = 0.5 * scene.inside_extent;
        for (size_t v = 0; v < mask.size(); ++v) {
            const Vec3d c = scene.grid.voxel_center(v) - scene.inside_center;
            mask[v] = std::abs(c.x) < half && std::abs(c.y) < half && std::abs(c.z) < half;
        }
    }
    MarchingCubesResult mc = marching_cubes(scene.grid, tsdf.sdf, 0.0f, &tsdf.weight, options.inside_only ? &mask : nullptr);
    SceneMesh out;
    out.mesh = std::move(mc.mesh);
    out.triangle_voxel = std::move(mc.triangle_voxel);
    out.vertex_voxel = std::move(mc.vertex_voxel);
    if (options.colors) {
        out.mesh.colors.resize(out.mesh.num_vertices());
        for (size_t i = 0; i < out.mesh.colors.size(); ++i) out.mesh.colors[i] = voxel_base_color8(scene, out.vertex_voxel[i]);
    }
    if (progress) progress(cameras.size(), cameras.size(), "mesh");
    return out;
}

TriangleMesh select_triangles(const TriangleMesh& mesh, const std::vector<uint8_t>& keep) {
    if (keep.size() != mesh.num_triangles())
        throw Error(Status::invalid_argument,
                    fmt::format("select_triangles: {} keep flags for {} triangles", keep.size(), mesh.num_triangles()));
    for (uint32_t v : mesh.indices)
        if (v >= mesh.num_vertices())
            throw Error(Status::invalid_argument,
                        fmt::format("select_triangles: vertex index {} out of range ({} vertices)", v, mesh.num_vertices()));
    TriangleMesh out;
    std::vector<int64_t> new_index(mesh.num_vertices(), -1);
    auto copy_vertex = [&](uint32_t v) {
        if (new_index[v] >= 0) return uint32_t(new_index[v]);
        new_index[v] = int64_t(out.positions.size());
        out.positions.push_back(mesh.positions[v]);
        if (!mesh.normals.empty()) out.normals.push_back(mesh.normals[v]);
        if (!mesh.colors.empty()) out.colors.push_back(mesh.colors[v]);
        if (!mesh.relevancy.empty()) out.relevancy.push_back(mesh.relevancy[v]);
        if (!mesh.labels.empty()) out.labels.push_back(mesh.labels[v]);
        return uint32_t(new_index[v]);
    };
    for (size_t t = 0; t < mesh.num_triangles(); ++t) {
        if (!keep[t]) continue;
        for (int c = 0; c < 3; ++c) out.indices.push_back(copy_vertex(mesh.indices[t * 3 + size_t(c)]));
    }
    return out;
}

void apply_query(SceneMesh& scene_mesh, const query::SceneQueryResult& result) {
    const size_t n = result.voxel_relevancy.size();
    if (result.voxel_instance.size() != n)
        throw Error(Status::invalid_argument, fmt::format("query mesh: the query result has {} relevancy values but {} instance labels",
                                                          n, result.voxel_instance.size()));
    for (uint32_t v : scene_mesh.vertex_voxel)
        if (v >= n)
            throw Error(Status::invalid_argument,
                        fmt::format("query mesh: the mesh refers to voxel {} but the query result covers {} voxels "
                                    "(was it made for another scene?)",
                                    v, n));
    TriangleMesh& mesh = scene_mesh.mesh;
    mesh.relevancy.resize(mesh.num_vertices());
    mesh.labels.resize(mesh.num_vertices());
    for (size_t i = 0; i < mesh.num_vertices(); ++i) {
        mesh.relevancy[i] = result.voxel_relevancy[scene_mesh.vertex_voxel[i]];
        mesh.labels[i] = result.voxel_instance[scene_mesh.vertex_voxel[i]];
    }
}

std::vector<MeshPart> query_mesh_parts(const SceneMesh& scene_mesh, const query::SceneQueryResult& result, bool include_rest) {
    if (scene_mesh.triangle_voxel.size() != scene_mesh.mesh.num_triangles())
        throw Error(Status::invalid_argument, fmt::format("query mesh: {} triangle voxels for {} triangles",
                                                          scene_mesh.triangle_voxel.size(), scene_mesh.mesh.num_triangles()));
    SceneMesh labelled_mesh = scene_mesh;
    apply_query(labelled_mesh, result);
    const TriangleMesh& labelled = labelled_mesh.mesh;
    const size_t n = result.voxel_relevancy.size();
    for (uint32_t v : scene_mesh.triangle_voxel)
        if (v >= n)
            throw Error(Status::invalid_argument,
                        fmt::format("query mesh: a triangle of voxel {} but the query result covers {} voxels", v, n));
    std::vector<MeshPart> parts;
    const size_t triangles = labelled.num_triangles();
    std::vector<uint8_t> in_instance(triangles, 0);
    for (size_t i = 0; i < result.instances.size(); ++i) {
        std::vector<uint8_t> keep(triangles, 0);
        for (size_t t = 0; t < triangles; ++t) {
            const uint32_t v = scene_mesh.triangle_voxel[t];
            keep[t] = result.voxel_instance[v] == int(i);
            in_instance[t] |= keep[t];
        }
        parts.push_back({fmt::format("instance_{}", i), int(i), select_triangles(labelled, keep)});
    }
    if (include_rest) {
        for (auto& k : in_instance) k = !k;
        parts.push_back({"rest", -1, select_triangles(labelled, in_instance)});
    }
    // A part is one object: its vertices take its label, also those shared with a neighbour.
    for (MeshPart& part : parts) std::fill(part.mesh.labels.begin(), part.mesh.labels.end(), part.label);
    return parts;
}

}  // namespace langsvr
