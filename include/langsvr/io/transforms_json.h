// SPDX-License-Identifier: Apache-2.0
/// @file transforms_json.h
/// @brief NeRF-synthetic (Blender) and instant-ngp `transforms*.json` datasets.
#pragma once

#include <string>

#include "langsvr/dataset.h"
#include "langsvr/io/loading.h"

namespace langsvr {

/// True if `folder` holds transforms.json or transforms_train.json.
bool has_transforms_json(const std::string& folder);

/// Loads a transforms*.json dataset. `path` is a .json file or a folder. A folder with
/// transforms_train.json and transforms_test.json (or that train file given directly, with the
/// test file beside it) uses them as train and test; a lone transforms.json or
/// transforms_train.json is split with split_train_test(options.test_every) in natural file-name
/// order.
///
/// Intrinsics: fl_x/fl_y or camera_angle_x/camera_angle_y (fy = fx when neither y value is
/// given), cx/cy (default w/2, h/2), w/h (default: the image's size; if given, the image must
/// match), radial-tangential k1 k2 k3 p1 p2; every key may be overridden per frame. Poses are 4x4 (or 3x4)
/// camera-to-world in OpenGL axes, converted to OpenCV axes. NeRF-synthetic files (camera_angle_x
/// and no fl_x) are bounded with center 0 and radius 1.5; instant-ngp files are unbounded with
/// bounds_from_cameras. Throws Error naming the file (and frame) and the problem.
Dataset load_transforms_dataset(const std::string& path, const DatasetOptions& options = {},
                                const LoadProgress& progress = {});

}  // namespace langsvr
