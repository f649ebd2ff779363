// SPDX-License-Identifier: Apache-2.0
/// @file geometry_metrics.h
/// @brief Geometry evaluation: depth and normal errors of rendered maps against ground truth, and
/// point-set distances (Chamfer, precision / recall / F-score) between a reconstructed surface and
/// a reference surface, both given as point samples.
///
/// Everything here is deterministic: results do not depend on the thread count.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "langsvr/camera.h"
#include "langsvr/image.h"
#include "langsvr/math.h"
#include "langsvr/mesh/triangle_mesh.h"

namespace langsvr {

namespace synth {
class ProceduralScene;
}

// ---- per-pixel metrics -------------------------------------------------------------------------

/// Mean absolute relative depth error, mean of |p - t| / t over the pixels where the truth t is
/// finite and > 0, the prediction p is finite, and `valid` (if given) is non-zero. A predicted 0
/// (nothing rendered there) counts, with error 1: holes are penalized, not skipped.
/// `predicted` and `truth` are one-channel maps of the same size; `valid` has that size and one
/// channel. Throws Error(invalid_argument) naming both shapes (WxHxC) on a mismatch, and when no
/// pixel qualifies.
double depth_abs_rel(const ImageF& predicted, const ImageF& truth, const ImageT<uint8_t>* valid = nullptr);

/// Mean angle in degrees between predicted and true normals (3 channels, any length; both are
/// normalized). Pixels count where the truth is finite and non-zero, the prediction finite, and
/// `valid` (if given) non-zero. A zero-length prediction (nothing rendered there) counts as 90
/// degrees, the mean error of a random direction, so holes are penalized, not skipped.
/// Shapes and errors as for depth_abs_rel.
double normal_angle_error_degrees(const ImageF& predicted, const ImageF& truth,
                                  const ImageT<uint8_t>* valid = nullptr);

// ---- point sets --------------------------------------------------------------------------------

/// `count` points drawn uniformly over the mesh surface: a triangle with probability proportional
/// to its area, then a uniform point inside it. Deterministic from `seed` on every platform
/// (synth::Rng). Degenerate triangles are never chosen. Throws Error(invalid_argument) if count > 0
/// and the mesh has no triangle of positive area, if an index is out of range or the index count
/// is not a multiple of 3, or if the total area is not finite.
std::vector<Vec3f> sample_mesh_surface(const TriangleMesh& mesh, size_t count, uint64_t seed);

/// Distances between a predicted and a reference ("truth") surface, both as point samples.
/// Distances are Euclidean, to the nearest sample of the other set (exact, not approximate).
struct SurfaceDistance {
    double chamfer = 0;       ///< (accuracy + completeness) / 2
    double accuracy = 0;      ///< mean distance from each predicted point to the truth set
    double completeness = 0;  ///< mean distance from each truth point to the predicted set
    double precision = 0;     ///< fraction of predicted points closer than threshold to the truth
    double recall = 0;        ///< fraction of truth points closer than threshold to the prediction
    double fscore = 0;        ///< 2 precision recall / (precision + recall); 0 when both are 0
    double threshold = 0;     ///< the distance threshold used
};

/// Chamfer distance and F-score at `threshold` (> 0, finite; "closer than" is strict: d < threshold).
/// Both sets must be non-empty and finite, else Error(invalid_argument).
SurfaceDistance surface_distance(const std::vector<Vec3f>& predicted, const std::vector<Vec3f>& truth,
                                 double threshold);

/// For each query, the exact Euclidean distance to its nearest reference point. The search is a
/// k-d tree over `reference` (median splits, buckets of a few points), walked nearer child first
/// and pruned by the distance to each node's bounding box, so it is exact for any query, far
/// outliers included, at roughly logarithmic cost whatever the distance (a uniform grid would
/// visit O((d / cell)^3) cells for a query at distance d). Queries run in parallel; each result is
/// a minimum over squared distances computed in double from the float coordinates, so it equals a
/// brute-force search bit for bit. Throws Error(invalid_argument) if `reference` is empty or has
/// 2^32 points or more, or a point of either set is not finite.
std::vector<double> nearest_distances(const std::vector<Vec3f>& queries, const std::vector<Vec3f>& reference);

/// Reference surface points of the analytic scene: the first hit of the ray through the centre of
/// every stride-th pixel (x % stride == 0 and y % stride == 0) of each camera, i.e. the surfaces
/// the cameras see (room surfaces included), in camera order and then row-major order.
/// Per-pixel samples are dense near the cameras and repeat where views overlap; with
/// min_spacing > 0 they are thinned to the first sample in each cube cell of that side (cells of
/// a world-aligned grid through the origin), which makes the density roughly uniform over the
/// seen area, as a Chamfer reference wants. Throws Error(invalid_argument) for stride < 1,
/// min_spacing < 0 or not finite, or a bad camera.
std::vector<Vec3f> sample_visible_surface(const synth::ProceduralScene& scene, const std::vector<Camera>& cameras,
                                          int stride, double min_spacing = 0.0);

}  // namespace langsvr
