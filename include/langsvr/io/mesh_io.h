// SPDX-License-Identifier: Apache-2.0
/// @file mesh_io.h
/// @brief Mesh files: writes TriangleMesh parts as binary little-endian PLY or glTF 2.0 (".gltf"
/// with the buffer embedded as a base64 data URI, or binary ".glb"), and reads glTF back. This is
/// the one place the library writes meshes; io/voxel_export.h builds its boxes and points as
/// meshes and writes them here. glTF goes through tinygltf, compiled into the library.
///
/// Contract:
/// - PLY: the parts are concatenated into one mesh (part k's indices are offset by the vertices
///   of the parts before it; names and part labels are not stored). `element vertex` has x y z
///   float, [nx ny nz float], [red green blue uchar], [relevancy float], [label int] (the name
///   is MeshPlyOptions::label_property); `element face` with `list uchar int vertex_indices`
///   follows when there are triangles (or MeshPlyOptions::faces_when_empty). The header has a
///   comment naming langsvr. An attribute is written when the parts have it; every part with
///   vertices must have the same attributes.
/// - glTF: one node and one mesh (one primitive) per part, in order, both named part.name; the
///   node's extras hold {"label": label} when label >= 0, plus MeshGltfOptions::node_extras. One
///   material: vertex colours (COLOR_0) times a white base colour, metallic 0, roughness 1, not
///   double-sided; unlit (KHR_materials_unlit) when the parts are point sets only, which have no
///   normals to light them. Attributes: POSITION (float VEC3, exact min/max), NORMAL (float VEC3),
///   COLOR_0 (normalized unsigned byte VEC4, alpha 255), _RELEVANCY and _LABEL (float SCALAR:
///   glTF has no 32-bit signed integer accessors, and a float holds every |label| <= 2^24
///   exactly). A part with indices is TRIANGLES with unsigned int indices; one without is
///   POINTS without indices; one without vertices is a node without a mesh. No parts give a
///   valid file with one empty scene.
/// - Writes are atomic (write_file_atomically): a failed write leaves `path` as it was.
///
/// Errors (messages start with `path`, then the problem): Error(invalid_argument) for a part that
/// fails validate_mesh, parts whose attributes differ (PLY), a label beyond +-2^24 (glTF), bad
/// options, or a glTF path whose extension is neither .gltf nor .glb (case-insensitive);
/// Error(unsupported) for output beyond the formats' 32-bit counts (PLY int indices, glTF
/// unsigned int indices, the 4 GiB buffer and GLB limits); Error(io_error) when the file cannot
/// be written (missing or unwritable folder).
#pragma once

#include <nlohmann/json.hpp>

#include <string>
#include <vector>

#include "langsvr/mesh/triangle_mesh.h"

namespace langsvr {

struct MeshPlyOptions {
    std::string comment;                    ///< appended to the "comment langsvr <version>" line; one line
    std::string label_property = "label";   ///< PLY name of the int label property; a PLY identifier
    bool faces_when_empty = false;          ///< write `element face` (count 0) even without triangles
};

struct MeshGltfOptions {
    std::string generator;                  ///< asset.generator; empty: "langsvr <version>"
    std::string name = "langsvr_mesh";      ///< the scene's and the material's name
    /// Empty, or one JSON object per part, merged into that part's node extras (its keys win over
    /// "label"), e.g. {"voxels": 12}.
    std::vector<nlohmann::json> node_extras;
};

/// Checks that every attribute array is empty or has one entry per vertex, that there are 3
/// indices per triangle, all in range, and that every position is finite. Throws
/// Error(invalid_argument) whose message starts with `what` (e.g. "<path>: part 2 'chair'").
void validate_mesh(const TriangleMesh& mesh, const std::string& what);

/// Writes the parts, concatenated, as a binary little-endian PLY file (see the file comment).
void write_mesh_ply(const std::string& path, const std::vector<MeshPart>& parts, const MeshPlyOptions& options = {});
void write_mesh_ply(const std::string& path, const TriangleMesh& mesh, const MeshPlyOptions& options = {});

/// Writes the parts as glTF 2.0, ".gltf" or ".glb" by the extension of `path` (see the file comment).
void write_mesh_gltf(const std::string& path, const std::vector<MeshPart>& parts, const MeshGltfOptions& options = {});
/// One part named "mesh".
void write_mesh_gltf(const std::string& path, const TriangleMesh& mesh, const MeshGltfOptions& options = {});

/// Writes the parts in the format the extension of `path` names (case-insensitive): ".ply"
/// (write_mesh_ply), ".gltf" or ".glb" (write_mesh_gltf); Error(invalid_argument) naming `path`
/// for any other extension.
void write_mesh(const std::string& path, const std::vector<MeshPart>& parts);

/// Reads a .gltf or .glb file (by extension) with tinygltf: one part per node, in file order,
/// named after the node, its label from the node's extras "label" (else -1), its mesh from the
/// node's mesh (primitives concatenated; none: an empty mesh). Reads POSITION, NORMAL, COLOR_0
/// (float, normalized unsigned byte or short; to 8-bit RGB), _RELEVANCY, _LABEL (integer values)
/// and indices of any integer component type; other attributes are ignored. Node transforms are
/// not applied: a node with one is Error(unsupported), as are modes other than TRIANGLES and
/// POINTS, indexed POINTS and sparse accessors. Error(io_error) when the file cannot be read or
/// tinygltf rejects it (its error text follows), Error(format_error) for accessors outside
/// their buffers, mismatched counts or indices out of range, Error(invalid_argument) for an
/// extension other than .gltf or .glb. Messages start with `path`.
std::vector<MeshPart> read_mesh_gltf(const std::string& path);

}  // namespace langsvr
