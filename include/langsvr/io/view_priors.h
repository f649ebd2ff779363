// SPDX-License-Identifier: Apache-2.0
/// @file view_priors.h
/// @brief Per-view priors from foundation models, read from files: monocular depth (LangSVR's
/// L_d target) and geometry features (L_p target).
///
/// Layout, beside the images in the dataset folder, one file per image named by its stem:
///  - `depth_priors/<stem>.npy` ((H, W), (H, W, 1) or (1, H, W), any numeric dtype), a one-channel
///    `.exr`, or a 16-bit (or 8-bit) one-channel `.png` (integer values
///    kept: the loss ignores scale and shift). Values <= 0 or non-finite mark pixels without a prior.
///    Resampled to the view's size by nearest pixel centre (no blending across depth edges).
///  - `geometry_features/<stem>.npy` ((H, W, C), or (C, H, W) when the first dimension is smaller
///    than both others) or a multi-channel `.exr`; any C and resolution, resampled bilinearly
///    (pixel centres, clamped at the borders). Non-finite values are an error.
/// Views without a file keep an empty prior (the trainer then skips that term for the view).
#pragma once

#include <cstdint>
#include <string>

#include "langsvr/dataset.h"

namespace langsvr {

inline constexpr const char* kDepthPriorsFolder = "depth_priors";
inline constexpr const char* kGeometryFeaturesFolder = "geometry_features";

/// Reads one depth prior and resamples it to width x height. Error(io_error) for a missing file,
/// Error(format_error) naming the file for a bad shape or channel count, Error(unsupported) for
/// another extension.
ImageF read_depth_prior(const std::string& path, int width, int height);
/// Reads one geometry-feature map and resamples it to width x height (C channels kept).
ImageF read_geometry_features(const std::string& path, int width, int height);

/// Attaches what `depth_dir` and `feature_dir` hold (either may be "" for none) to every view of
/// the dataset whose stem has a file there. Files are read on the CPU threads. A load that would
/// take the dataset past `memory_budget_bytes` (0: no limit) fails early (io/loading.h LoadBudget).
void attach_view_priors(Dataset& dataset, const std::string& depth_dir, const std::string& feature_dir,
                        uint64_t memory_budget_bytes = 0);

}  // namespace langsvr
