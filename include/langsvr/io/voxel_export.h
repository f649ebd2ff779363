// SPDX-License-Identifier: Apache-2.0
/// @file voxel_export.h
/// @brief Exports a set of voxels (for example the voxels a text query matched) as a mesh of
/// boxes or a point cloud, in binary little-endian PLY or glTF 2.0 (.gltf with an embedded
/// base64 buffer, or binary .glb), for viewing in MeshLab, Blender or a glTF viewer. The voxels
/// become TriangleMesh parts (mesh/triangle_mesh.h) and io/mesh_io.h writes the files
/// (write_mesh_ply, write_mesh_gltf; read_mesh_gltf reads a glTF export back).
///
/// Contract:
/// - Geometry is in world space, from the grid: a voxel becomes an axis-aligned box centred on
///   Grid::voxel_center(v) with side `box_scale * Grid::voxel_size(v)` (options.cubes), or one
///   point at its centre. A box has 24 vertices (4 per face, so each face has its own flat
///   outward normal) and 12 triangles, wound counter-clockwise seen from outside. Box k of the
///   output owns vertices [24k, 24k + 24) and triangles [12k, 12k + 12); voxels appear in the
///   order of `voxels` (within each instance, for glTF).
/// - Colour: the voxel's view-independent colour from its SH DC term,
///   rgb = clamp(0.5 + kShC0 * sh_dc, 0, 1), stored as 8-bit values round(255 * rgb)
///   (PLY red/green/blue uchar; glTF COLOR_0, normalized unsigned byte VEC4 with alpha 255).
/// - `scalar` (relevancy) and `labels`, when given, hold one value per *scene* voxel (size
///   scene.num_voxels(), indexed by voxel index, like SceneQueryResult::voxel_relevancy); each
///   output vertex carries the value of its voxel: PLY `relevancy` float / `label` int, glTF
///   `_RELEVANCY` / `_LABEL` float SCALAR attributes (glTF has no 32-bit signed integer
///   accessors, and floats hold every label with |label| <= 2^24 exactly).
/// - glTF layout: one material, one mesh with one primitive per node. With labels, there is one
///   node (and mesh) per distinct label of the selected voxels, in ascending label order, named
///   "instance_<label>" (extras: label, voxels); without labels, one node named "voxels". Boxes
///   are indexed TRIANGLES (unsigned int indices); points are POINTS without indices. POSITION has
///   exact min/max. An empty selection gives a valid file with no nodes (PLY: zero vertices).
/// - PLY layout: `element vertex` with x y z float, [nx ny nz float], [red green blue uchar],
///   [relevancy float], [label int]; for boxes, `element face` with `list uchar int
///   vertex_indices` (triangles). The header has a comment naming langsvr.
/// - Writes are atomic (write_file_atomically): a failed export leaves `path` as it was.
/// - A voxel index may appear more than once (its geometry is then repeated).
///
/// Errors (messages name `path`, then the problem): Error(invalid_argument) for a voxel index
/// out of range, a scalar or label array whose size is not scene.num_voxels(), a box_scale
/// outside (0, 1], a scene whose SH array does not match its grid, a label outside +-2^24 (glTF
/// only) or a glTF path whose extension is neither .gltf nor .glb; Error(unsupported) for
/// output beyond the formats' 32-bit counts; Error(io_error) when the file cannot be written
/// (missing or unwritable folder).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "langsvr/grid/voxel_scene.h"

namespace langsvr {

struct VoxelExportOptions {
    bool cubes = true;        ///< one box per voxel (24 vertices, 12 triangles); false: one point per voxel centre
    double box_scale = 1.0;   ///< box side relative to the voxel side, in (0, 1]; below 1 leaves gaps between boxes
    bool normals = true;      ///< boxes only: flat per-face normals (glTF NORMAL, PLY nx ny nz)
    bool colors = true;       ///< SH DC colour per vertex (glTF COLOR_0, PLY red green blue)
    /// PLY name of the int label property (glTF always says _LABEL); a PLY identifier.
    std::string ply_label_property = "label";
};

/// A selection of voxels and its optional per-voxel values, for the overloads below.
struct VoxelExportItem {
    std::vector<size_t> voxels;                   ///< indices into the scene, in output order
    std::optional<std::vector<float>> relevancy;  ///< [scene.num_voxels()] scalar per scene voxel
    std::optional<std::vector<int>> labels;       ///< [scene.num_voxels()] instance label per scene voxel
};

/// Indices v with mask[v] != 0, ascending (for example of SceneQueryResult::voxel_mask).
std::vector<size_t> voxels_from_mask(const std::vector<uint8_t>& mask);

/// Writes the selected voxels as a binary little-endian PLY file (see the file comment).
/// `scalar` and `labels` may be null.
void write_voxels_ply(const std::string& path, const VoxelScene& scene, const std::vector<size_t>& voxels,
                      const std::vector<float>* scalar, const std::vector<int>* labels,
                      const VoxelExportOptions& options = {});
void write_voxels_ply(const std::string& path, const VoxelScene& scene, const VoxelExportItem& item,
                      const VoxelExportOptions& options = {});

/// Writes the selected voxels as glTF 2.0: ".gltf" (JSON with the buffer embedded as a base64
/// data URI) or ".glb" (binary container), chosen by the extension of `path` (case-insensitive).
/// `scalar` and `labels` may be null.
void write_voxels_gltf(const std::string& path, const VoxelScene& scene, const std::vector<size_t>& voxels,
                       const std::vector<float>* scalar, const std::vector<int>* labels,
                       const VoxelExportOptions& options = {});
void write_voxels_gltf(const std::string& path, const VoxelScene& scene, const VoxelExportItem& item,
                       const VoxelExportOptions& options = {});

}  // namespace langsvr
