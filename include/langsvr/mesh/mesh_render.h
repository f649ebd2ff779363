// SPDX-License-Identifier: Apache-2.0
/// @file mesh_render.h
/// @brief A small CPU rasterizer for looking at triangle meshes (extracted surfaces, exports) and
/// for comparing their depth with ground truth.
///
/// Rasterization contract, shared by every function here:
///  - A pixel (x, y) is sampled at its centre (x + 0.5, y + 0.5) only (no anti-aliasing).
///  - Projected vertices are snapped to 1/256 pixel and the coverage test is done in exact integer
///    arithmetic with a tie rule equivalent to the top-left rule (a centre exactly on an edge
///    counts as inside the triangle it would enter if moved an infinitesimal step right and an
///    even smaller step down): a pixel centre on an edge shared by two triangles on either side
///    belongs to exactly one of them, one on a vertex inside a fan of triangles to exactly one of
///    the fan. So a watertight mesh shows no gaps and no double hits along its edges.
///  - Depth is perspective-correct: 1/z is interpolated with screen-space barycentrics of the
///    unsnapped projections, which gives the z-depth of the triangle's plane along the pixel's
///    centre ray.
///  - Triangles are culled, not clipped: one with any vertex closer than `near_plane` (camera z),
///    a vertex that is not finite, a vertex projecting more than 2^21 pixels from the image
///    origin (outside the exact integer range), or zero projected area is dropped whole. Large
///    triangles reaching behind the camera therefore disappear; extracted meshes have small ones.
///  - Both windings are drawn (two-sided). Among triangles at the same depth on a pixel, the lower
///    triangle index wins, so results are independent of the thread count.
#pragma once

#include <array>
#include <cstdint>

#include "langsvr/camera.h"
#include "langsvr/image.h"
#include "langsvr/mesh/triangle_mesh.h"

namespace langsvr {

struct MeshRenderOptions {
    std::array<uint8_t, 3> background{0, 0, 0};       ///< RGB where no triangle is seen
    std::array<uint8_t, 3> flat_color{190, 190, 190};  ///< used when the mesh has no vertex colours
    bool use_vertex_colors = true;  ///< interpolate TriangleMesh::colors (perspective-correct) if present
    /// Shade factor = ambient + diffuse |cos| of the angle between the face normal and the pixel's
    /// view ray (a light at the camera, a "headlight"). The colour is multiplied by it, clamped.
    float ambient = 0.3f;
    float diffuse = 0.7f;
    double near_plane = 1e-3;  ///< camera-space z below which a vertex culls its triangle (> 0)
};

/// Shaded RGB render (3 channels, camera.width x camera.height). Throws Error(invalid_argument) for
/// a bad camera, bad options (near_plane <= 0 or not finite, ambient or diffuse < 0 or not
/// finite), an index count not a multiple of 3, an index out of range, or colours present with a
/// count other than the vertex count.
Image8 render_mesh(const TriangleMesh& mesh, const Camera& camera, const MeshRenderOptions& options = {});

/// Z-depth (camera axis, the convention of SynthGroundTruth::depth) of the nearest triangle per
/// pixel, 0 where no triangle covers the pixel. One channel. Errors as for render_mesh.
ImageF render_mesh_depth(const TriangleMesh& mesh, const Camera& camera, const MeshRenderOptions& options = {});

/// Debugging aid: for each pixel, how many triangles (after culling) cover its centre, with no
/// depth test. A closed mesh in front of the camera gives an even count everywhere; a planar
/// triangulated patch gives exactly 1 inside its outline. One channel.
ImageT<int32_t> render_mesh_coverage(const TriangleMesh& mesh, const Camera& camera,
                                     const MeshRenderOptions& options = {});

/// Places `right` to the right of `left` with `gap` columns of `fill` between them. The result is
/// as high as the higher input; the rest of the shorter column is `fill` too. Both must have the
/// same channel count (and consistent data); throws Error(invalid_argument) otherwise or for gap < 0.
/// Write it with write_png to compare two renders.
Image8 side_by_side(const Image8& left, const Image8& right, int gap = 0, uint8_t fill = 0);

}  // namespace langsvr
