// SPDX-License-Identifier: Apache-2.0
/// @file scene_mesh.h
/// @brief A trained scene's surface as a triangle mesh (SVRaster's extraction: median depth of
/// every view fused into a TSDF at the grid points, then marching cubes inside each voxel), with
/// vertex colours, and the per-object meshes of a text query.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include "langsvr/camera.h"
#include "langsvr/grid/voxel_scene.h"
#include "langsvr/mesh/mesh_extraction.h"
#include "langsvr/mesh/triangle_mesh.h"

namespace langsvr {

namespace query {
struct SceneQueryResult;
}

struct SceneMeshOptions {
    TsdfOptions tsdf;             ///< band (0: adaptive, 3 x the largest voxel at each point), alpha threshold, border crop
    /// Only voxels inside the scene's main cube (inside_center, inside_extent) are meshed, so the
    /// background shells of unbounded scenes give no far-away sheets. false: every voxel.
    bool inside_only = true;
    bool colors = true;           ///< vertex colours: the base colour of the vertex's voxel (voxel_base_color8)
};

/// A scene mesh with, for each triangle and vertex, the voxel it came from.
struct SceneMesh {
    TriangleMesh mesh;
    std::vector<uint32_t> triangle_voxel;  ///< [triangles]
    std::vector<uint32_t> vertex_voxel;    ///< [vertices]
};

/// Called after each rendered view (done of total views) and once more when meshing is done
/// (done == total); stage is "render" or "mesh".
using MeshProgress = std::function<void(size_t done, size_t total, const char* stage)>;

/// Extracts the surface of `scene` seen from `cameras` (typically its training views):
///  1. renders the median depth and opacity of each camera (rasterizer channel_median_depth);
///  2. fuses them at the grid points (fuse_tsdf with options.tsdf);
///  3. runs marching_cubes at iso 0 with the fused weights, so unseen voxels give nothing.
/// Throws Error(invalid_argument) for no cameras or an invalid camera (naming its index).
SceneMesh extract_scene_mesh(const VoxelScene& scene, const std::vector<Camera>& cameras,
                             const SceneMeshOptions& options = {}, const MeshProgress& progress = nullptr);

/// The query's 3D answer on the mesh: every vertex gets the relevancy of its voxel and, in
/// `labels`, the instance index of its voxel (-1 outside every instance). Throws
/// Error(invalid_argument) if the result's per-voxel arrays do not cover the mesh's voxels.
void apply_query(SceneMesh& scene_mesh, const query::SceneQueryResult& result);

/// The mesh labelled by apply_query, split by instance by each triangle's voxel; a part's vertices
/// all carry its label (a vertex shared with a neighbouring instance is repeated). Returns one part per
/// instance, "instance_<i>" (best match first) with label i, holding the triangles whose voxel is
/// in instance i (vertices renumbered, attributes kept), then, if include_rest, a part "rest"
/// (label -1) with the remaining triangles. Errors as apply_query.
std::vector<MeshPart> query_mesh_parts(const SceneMesh& scene_mesh, const query::SceneQueryResult& result, bool include_rest);

/// The sub-mesh of the triangles with keep[t] != 0 (vertices renumbered in order of first use,
/// every attribute carried over). Error(invalid_argument) if keep does not hold one entry per
/// triangle or an index is out of range.
TriangleMesh select_triangles(const TriangleMesh& mesh, const std::vector<uint8_t>& keep);

}  // namespace langsvr
