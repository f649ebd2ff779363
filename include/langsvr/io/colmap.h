// SPDX-License-Identifier: Apache-2.0
/// @file colmap.h
/// @brief COLMAP sparse models (text and binary) and datasets built from them.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "langsvr/dataset.h"
#include "langsvr/io/loading.h"

namespace langsvr {

/// One COLMAP camera as stored. `model` is COLMAP's name ("PINHOLE", "OPENCV", ...).
struct ColmapCamera {
    int id = 0;
    int model_id = -1;
    std::string model;
    int64_t width = 0, height = 0;
    std::vector<double> params;
};

/// One COLMAP image: world-to-camera rotation quaternion (w, x, y, z) and translation.
struct ColmapImage {
    int id = 0;
    std::array<double, 4> qvec{1, 0, 0, 0};
    std::array<double, 3> tvec{0, 0, 0};
    int camera_id = 0;
    std::string name;
};

struct ColmapModel {
    std::string folder;                    ///< folder the model was read from
    bool binary = false;                   ///< read from .bin (else .txt)
    std::map<int, ColmapCamera> cameras;   ///< by camera id
    std::vector<ColmapImage> images;       ///< in file order
    int64_t num_points3D = -1;             ///< -1 if points3D is absent
};

/// COLMAP's model name for a model id ("UNKNOWN" for ids it does not define).
std::string colmap_model_name(int model_id);

/// The folder holding the model under `root`: root/sparse/0, root/colmap/sparse/0, root/sparse,
/// or root itself, whichever first holds cameras.{bin,txt} and images.{bin,txt}. Empty if none.
std::string find_colmap_model(const std::string& root);

/// Reads cameras, images and the points3D count from `folder` (binary preferred when both
/// kinds are complete). Error(format_error) naming the file (and line, for text) if malformed
/// or truncated; Error(unsupported) for camera model ids COLMAP does not define.
ColmapModel read_colmap_model(const std::string& folder);

/// The single model files, parsed from memory; `source` names the file in messages. Errors as
/// for read_colmap_model, which reads its files through these. Counts in binary files are
/// checked against the bytes that remain before anything is reserved.
std::map<int, ColmapCamera> parse_colmap_cameras_txt(const std::string& text, const std::string& source);
std::vector<ColmapImage> parse_colmap_images_txt(const std::string& text, const std::string& source);
/// The number of points (content lines) of a points3D.txt.
int64_t parse_colmap_points3d_txt(const std::string& text, const std::string& source);
std::map<int, ColmapCamera> parse_colmap_cameras_bin(const uint8_t* data, size_t size, const std::string& source);
std::vector<ColmapImage> parse_colmap_images_bin(const uint8_t* data, size_t size, const std::string& source);
/// The point count stored at the start of a points3D.bin (checked against the file's size; the
/// points themselves are not read).
int64_t parse_colmap_points3d_bin(const uint8_t* data, size_t size, const std::string& source);

/// The ideal pinhole and distortion of a COLMAP camera. Supported: SIMPLE_PINHOLE, PINHOLE,
/// SIMPLE_RADIAL, RADIAL, OPENCV; others give Error(unsupported) naming `what` and the model.
void colmap_camera_to_pinhole(const ColmapCamera& cam, const std::string& what, Camera& camera, Distortion& distortion);

/// Loads a COLMAP dataset. `root` is a scene folder (the model found by find_colmap_model) or a
/// model folder. Images come from `images_folder` (relative to root, or absolute; default
/// "images", also looked for beside the model folder's parents). A folder named images_<N> may
/// hold images downscaled N times from the model's size. Images are in natural name order and
/// split with options.test_every; the scene is unbounded with bounds_from_cameras.
Dataset load_colmap_dataset(const std::string& root, const DatasetOptions& options = {},
                            const std::string& images_folder = "", const LoadProgress& progress = {});

}  // namespace langsvr
