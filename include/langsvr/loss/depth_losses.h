// SPDX-License-Identifier: Apache-2.0
/// @file depth_losses.h
/// @brief Geometric distillation losses: depth correlation against a monocular depth prior (scale
/// and shift invariant, whole image or patch-wise) and pattern consistency against a geometry
/// foundation model's features (LangSVR's L_d and L_p), and the depth-normal consistency
/// regularizer (rendered normals against the normals the rendered median depth implies).
#pragma once

#include <cstddef>
#include <vector>

#include "langsvr/camera.h"

namespace langsvr::loss {

/// L_d = mean over valid pixels of (1 - zscore(D_r) * zscore(D_d)) = 1 - Pearson(D_r, D_d),
/// where zscore uses the mean and (population) standard deviation over the valid pixels. A pixel
/// is valid where valid == nullptr or valid[i] != 0. Returns 0 (and adds no gradient) when fewer
/// than two pixels are valid or either map is constant there. If dL_drendered is non-null,
/// ADDS weight * dL/dD_r into it. Accumulates in double.
template <class T>
double depth_correlation_loss(const T* rendered, const T* prior, const unsigned char* valid, size_t count,
                              T* dL_drendered, double weight = 1.0);

/// Patch-wise L_d: the width x height image is cut into patch x patch tiles (the last row and
/// column of tiles may be smaller) and L_d is the mean of depth_correlation_loss over the tiles
/// that have at least two valid pixels and non-constant maps; 0 if none has. The correlation is
/// then only asked to hold locally, which tolerates a prior whose scale drifts across the image.
/// ADDS weight * dL/dD_r into dL_drendered when non-null.
template <class T>
double patch_depth_correlation_loss(const T* rendered, const T* prior, const unsigned char* valid, int width, int height,
                                    int patch, T* dL_drendered, double weight = 1.0);

/// L_d as training applies it: on the expected depth along each ray, E = D / (1 - T) (the
/// composited depth over the opacity), over the pixels whose prior is positive and whose opacity
/// 1 - T is at least min_opacity; whole image (patch = 0) or patch-wise (patch >= 2). On D itself
/// the correlation can also be raised by thinning the opacity in a pattern, which leaves holes;
/// on E it cannot. All maps are [width * height]. ADDS weight * dL/dD into dL_ddepth and
/// weight * dL/dT into dL_dtransmittance (dE/dD = 1 / (1 - T), dE/dT = D / (1 - T)^2) when non-null.
template <class T>
double expected_depth_correlation_loss(const T* depth, const T* transmittance, const T* prior, int width, int height, int patch,
                                       double min_opacity, T* dL_ddepth, T* dL_dtransmittance, double weight = 1.0);

/// Neighbourhood of the pattern-consistency loss: each pixel with its right, lower-right, lower
/// and lower-left neighbours, i.e. every pair of 8-connected pixels counted once.
inline constexpr int kPatternOffsets[4][2] = {{1, 0}, {1, 1}, {0, 1}, {-1, 1}};

/// L_p = mean over 8-connected pixel pairs (p, q), both valid, of |cos(f_p, f_q) - cos(g_p, g_q)|,
/// with f the rendered features (channels_f per pixel, interleaved) and g the geometry features
/// (channels_g, any width: only each map's own similarities are compared). The cosine is
/// a.b / (n(a) n(b)) with n(a) = sqrt(a.a + 1e-12), so zero vectors give 0, not NaN. Returns 0 for
/// no valid pair. ADDS weight * dL/df into dL_dfeatures when non-null (the geometry features are
/// a fixed target). Accumulates in double; deterministic (single pass in pixel order).
template <class T>
double pattern_consistency_loss(const T* features, int channels_f, const T* geometry, int channels_g, const unsigned char* valid,
                                int width, int height, T* dL_dfeatures, double weight = 1.0);

/// World-space unit normals implied by a z-depth map: pixel (x, y) is unprojected through its
/// centre at its depth, P(x, y) = position + R * (((x + 0.5 - cx) / fx, (y + 0.5 - cy) / fy, 1) * z),
/// and n = normalize(cross(P(x+1, y) - P(x-1, y), P(x, y+1) - P(x, y-1))), flipped to face the
/// camera. [H, W, 3]; (0, 0, 0) on the image border, where the pixel or one of its four
/// neighbours has a depth that is not positive and finite, and where the cross product vanishes.
std::vector<float> normals_from_depth(const float* depth, const Camera& camera);

/// Depth-normal consistency (SVRaster's normal / median-depth term): mean over the pixels whose
/// target is non-zero of 1 - <N_r, N_d>, with N_r the rendered normal (composited, so its length
/// is at most 1 and the loss also asks for opaque surfaces) and N_d the fixed target, typically
/// normals_from_depth of the rendered median depth (the depth side takes no gradient). Both are
/// [pixels, 3]. Returns 0 with no valid pixel. ADDS weight * dL/dN_r into dL_dnormal when non-null.
template <class T>
double depth_normal_loss(const T* rendered_normal, const float* depth_normal, size_t pixels, T* dL_dnormal,
                         double weight = 1.0);

}  // namespace langsvr::loss
