// SPDX-License-Identifier: Apache-2.0
/// @file triangle_mesh.h
/// @brief The mesh type shared by mesh extraction, mesh export (PLY, glTF) and the geometry
/// metrics: an indexed triangle list in world space with optional per-vertex attributes.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "langsvr/math.h"

namespace langsvr {

/// An indexed triangle mesh (or, with no indices, a point set) in world space.
/// Every attribute array is either empty (absent) or holds one entry per vertex.
/// Triangles are wound counter-clockwise seen from the side their normal points to.
struct TriangleMesh {
    std::vector<Vec3f> positions;
    std::vector<Vec3f> normals;                  ///< unit vertex normals
    std::vector<std::array<uint8_t, 3>> colors;  ///< 8-bit RGB, encoded like the PNG renders
    std::vector<float> relevancy;                ///< a scalar per vertex (e.g. text-query relevancy)
    std::vector<int32_t> labels;                 ///< an object label per vertex (-1: none)
    std::vector<uint32_t> indices;               ///< 3 per triangle

    size_t num_vertices() const { return positions.size(); }
    size_t num_triangles() const { return indices.size() / 3; }
};

/// One named piece of an exported scene (one glTF node), e.g. one object of a text query.
struct MeshPart {
    std::string name;
    int label = -1;  ///< the object label it stands for; -1 if none
    TriangleMesh mesh;
};

}  // namespace langsvr
