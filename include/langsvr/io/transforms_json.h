// SPDX-License-Identifier: Apache-2.0
/// @file transforms_json.h
/// @brief NeRF-synthetic (Blender) and instant-ngp `transforms*.json` datasets.
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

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

/// One frame of a transforms*.json file as written, before its image is read.
struct TransformsFrame {
    size_t index = 0;       ///< position in the file's "frames"
    std::string file_path;  ///< as written (relative to the file's folder, maybe without extension)
    Camera pose;            ///< rotation and position only, converted to OpenCV axes; intrinsics unset
    /// Intrinsics, the frame's value over the file's (a frame's own camera_angle_x also drops the
    /// file's fl_x; fl_x wins where both remain); empty where the file leaves them to the image.
    std::optional<double> fl_x, fl_y, camera_angle_x, camera_angle_y, cx, cy;
    int width = 0, height = 0;  ///< 0 where the file gives no w / h
    Distortion distortion;
};

/// What a transforms*.json file says, without reading any image.
struct TransformsFile {
    std::vector<TransformsFrame> frames;  ///< at least one, in natural file_path order
    bool nerf_synthetic = false;          ///< camera_angle_x and no fl_x at the top level
    std::optional<SceneBounds> bounds;    ///< langsvr's "langsvr_bounds": a bounded scene in this cube
};

/// Parses the JSON text of a transforms*.json file; `source` names it in messages. Checks
/// everything load_transforms_dataset checks before it reads images: the JSON, the frames,
/// poses, focal lengths, fields of view, sizes and distortion. Throws Error(format_error), or
/// Error(unsupported) for fisheye and equirectangular cameras, naming the file (and frame).
/// load_transforms_dataset reads its files through this.
TransformsFile parse_transforms_json(const std::string& text, const std::string& source);

}  // namespace langsvr
