// SPDX-License-Identifier: Apache-2.0
/// @file data_source.h
/// @brief One way to name training data everywhere (CLI, bench, C ABI): "synth" or
/// "synth:<seed>" for the built-in procedural scene, otherwise a dataset path.
#pragma once

#include <string>

#include "langsvr/dataset.h"
#include "langsvr/train/trainer.h"

namespace langsvr {

struct DataSourceOptions {
    DatasetOptions files;     ///< for datasets on disk
    int synth_views = 24;     ///< for the procedural scene
    int synth_width = 128;
    int synth_height = 128;
};

/// Opens the data named by `spec`; throws Error naming the path and the problem.
Dataset open_dataset(const std::string& spec, const DataSourceOptions& options = {},
                     const std::function<void(size_t, size_t)>& progress = {});

/// Training defaults suited to a dataset and a run length:
///  - bounded scenes with a constant background (NeRF-synthetic): SH from degree 0, transmittance
///    concentration 0.1, every splittable voxel split at the first adapt step, init level 5 for
///    runs shorter than 20k iterations, subdivision down to 0.5 px, final prune threshold 0.01;
///  - enclosed scenes without background (the procedural room): init level 5, SH capped at 1, no
///    distortion regularizer and a final prune threshold of 0.01 instead of 0.05 (both lowered
///    held-out PSNR there, see docs/benchmarks.md);
///  - unbounded captures: background shells, T_inside 0.01.
/// Learning rates grow for runs shorter than 20k iterations: x sqrt(20000 / iterations), at most x2.
/// The voxel budget is one voxel per 5 observed training pixels (at most 10M). When every
/// training view carries language features, they are distilled into a 32-d latent (feature_dim).
TrainOptions default_train_options(const Dataset& dataset, int iterations);

}  // namespace langsvr
