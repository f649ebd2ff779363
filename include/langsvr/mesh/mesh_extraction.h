// SPDX-License-Identifier: Apache-2.0
/// @file mesh_extraction.h
/// @brief Surface extraction from a sparse-voxel grid: TSDF fusion of depth maps at the grid
/// points, then marching cubes on each voxel's 8 corner values.
///
/// The usual pipeline: render depth and alpha for every training view, fuse them into a
/// truncated signed distance at the grid points (fuse_tsdf), and run marching_cubes at iso 0 with
/// the fused weights, so voxels that no view saw produce nothing.
#pragma once

#include <cstdint>
#include <vector>

#include "langsvr/camera.h"
#include "langsvr/grid/octree_grid.h"
#include "langsvr/image.h"
#include "langsvr/mesh/triangle_mesh.h"

namespace langsvr {

/// One view to fuse: a camera and what was rendered (or measured) from it.
struct DepthView {
    Camera camera;
    /// z-depth along the camera axis (camera-space z, not ray length), 1 channel, camera.width x
    /// camera.height. A value <= 0 or non-finite means "no data" at that pixel.
    ImageF depth;
    /// Opacity 1 - T, 1 channel, same size as depth; empty means 1 everywhere.
    ImageF alpha;
};

struct TsdfOptions {
    /// Truncation distance in world units; 0: adaptive, band_voxels x the side of the largest voxel
    /// that has the point as a corner (a fixed band narrower than a coarse voxel would clamp all
    /// its corners to +1 or drop them, and the surface through it would vanish).
    double band = 0;
    double band_voxels = 3;    ///< the adaptive band in voxel sides (> 0); 3 exceeds a voxel's diagonal
    double min_alpha = 0.5;    ///< observations with alpha below this are discarded
    double border_crop = 0.01; ///< fraction of the width (height) ignored at the left and right (top, bottom)
};

/// Fused truncated signed distance, one entry per grid point (Grid::num_points()).
struct TsdfField {
    /// Truncated signed distance in world units, in [-band, band] with the point's band (see
    /// TsdfOptions); positive in front of the surface (free space). World units, not band units:
    /// the corners of one voxel can have different bands, and marching cubes interpolates them.
    std::vector<float> sdf;
    std::vector<float> weight;  ///< sum of the weights (alphas) of the views that observed the point; 0: never observed
};

/// Fuses depth maps into a truncated signed distance at every grid point.
///
/// For each grid point and each view (in view order):
///   - the point is projected; it is skipped if it is not in front of the camera (z <= 0) or its
///     continuous pixel coordinate (u, v) is outside [c*W, W - c*W) x [c*H, H - c*H), c = border_crop;
///   - depth is sampled bilinearly between the 4 pixel centres around (u, v) (taps outside the
///     image are clamped to its edge); the view is skipped if any of the 4 holds no data (depth
///     next to a hole, such as a silhouette against the background, is unreliable);
///   - sdf = (depth - z) / band (the point's band, see TsdfOptions); the view is skipped if sdf < -1 (the point is hidden behind the
///     surface), else sdf is clamped to at most 1;
///   - the view's weight is the alpha of the pixel that contains (u, v) (1 if alpha is empty; a
///     non-finite alpha counts as 0); the view is skipped if that is below min_alpha or not > 0.
/// Result per point: sdf = band x the weighted mean of the kept views' (clamped) sdf, weight = the
/// sum of their weights; sdf = band and weight = 0 where no view was kept. The result does not depend on the thread count.
///
/// Throws Error(invalid_argument) naming the view index if a camera is invalid, a depth map is
/// not 1 channel or its size differs from camera.width x camera.height (resize the camera with
/// Camera::resized to match), or the alpha map is neither empty nor 1 channel of the depth size;
/// and if options are out of range (band < 0 or non-finite, band_voxels not > 0, min_alpha non-finite, border_crop
/// outside [0, 0.5)).
TsdfField fuse_tsdf(const Grid& grid, const std::vector<DepthView>& views, const TsdfOptions& options = {});

/// Output of marching_cubes.
struct MarchingCubesResult {
    /// positions, unit normals and indices; no colours or other attributes.
    TriangleMesh mesh;
    std::vector<uint32_t> triangle_voxel;  ///< [num_triangles] the voxel that produced each triangle
    std::vector<uint32_t> vertex_voxel;    ///< [num_vertices] the lowest-index voxel that produced each vertex
};

/// Marching cubes on each voxel's 8 corner values, one cube per voxel.
///
/// A voxel is skipped if voxel_mask (when given) is 0 for it, any corner weight (when given) is
/// not > 0, or any corner value is not finite. Corners with value > iso are "outside" (for a TSDF:
/// free space), the others inside. The triangles of a cube come from a 256-case table keyed by
/// the corner signs; on a face with two diagonally opposite outside corners the outside corners
/// are kept apart (the inside ones connect across the face), a rule that depends on the face's
/// corners only, so two voxels of one level that share a face produce matching edges there.
///
/// Vertices lie on voxel edges that join an inside and an outside corner, at the linearly
/// interpolated iso crossing, computed from the endpoint with the smaller grid-point index. A
/// vertex is identified by its edge's pair of grid-point indices, so neighbouring voxels of one
/// level share it exactly (same index, bit-identical position). Where voxels of different levels
/// meet, their edges have different endpoints, so the surface has cracks (T-junctions) there;
/// that is accepted.
///
/// Triangles are wound counter-clockwise seen from the outside (value > iso). A vertex normal is
/// the normalized sum, over the voxels that produced the vertex, of the gradient of the voxel's
/// trilinear field at the vertex: it points towards larger values (outside). Triangles are
/// ordered by voxel index and vertices by first use, so the result does not depend on the thread
/// count.
///
/// Throws Error(invalid_argument) if point_values or point_weights do not hold grid.num_points()
/// entries, voxel_mask does not hold grid.num_voxels() entries, iso is not finite, or the mesh
/// would exceed 2^32 - 1 vertices.
MarchingCubesResult marching_cubes(const Grid& grid, const std::vector<float>& point_values, float iso,
                                   const std::vector<float>* point_weights = nullptr,
                                   const std::vector<uint8_t>* voxel_mask = nullptr);

}  // namespace langsvr
