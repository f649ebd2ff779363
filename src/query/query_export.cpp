// SPDX-License-Identifier: Apache-2.0
// The voxels of a query answer as files: boxes (PLY, glTF, GLB) or a PLY point cloud.
#include <fmt/format.h>

#include <algorithm>
#include <filesystem>

#include "langsvr/io/voxel_export.h"
#include "langsvr/query/scene_query.h"

namespace langsvr::query {

namespace {

std::vector<size_t> checked_voxels(const std::string& path, const Scene& scene, const SceneQueryResult& result) {
    const size_t n = scene.voxels.num_voxels();
    if (result.voxel_mask.size() != n || result.voxel_relevancy.size() != n || result.voxel_instance.size() != n)
        throw Error(Status::invalid_argument, fmt::format("{}: the query result does not belong to this scene ({} voxels)", path, n));
    return voxels_from_mask(result.voxel_mask);
}

}  // namespace

void write_query_voxels(const std::string& path, const Scene& scene, const SceneQueryResult& result) {
    const std::vector<size_t> voxels = checked_voxels(path, scene, result);
    std::string ext = std::filesystem::path(path).extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
    if (ext == ".ply") write_voxels_ply(path, scene.voxels, voxels, &result.voxel_relevancy, &result.voxel_instance);
    else if (ext == ".gltf" || ext == ".glb") write_voxels_gltf(path, scene.voxels, voxels, &result.voxel_relevancy, &result.voxel_instance);
    else throw Error(Status::invalid_argument, fmt::format("{}: query voxels are written as .ply, .gltf or .glb", path));
}

void write_query_ply(const std::string& path, const Scene& scene, const SceneQueryResult& result) {
    const std::vector<size_t> voxels = checked_voxels(path, scene, result);
    VoxelExportOptions points;
    points.cubes = false;
    points.ply_label_property = "instance";  // the property name docs/c-api.md promises
    write_voxels_ply(path, scene.voxels, voxels, &result.voxel_relevancy, &result.voxel_instance, points);
}

}  // namespace langsvr::query
