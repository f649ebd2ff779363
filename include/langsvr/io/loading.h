// SPDX-License-Identifier: Apache-2.0
/// @file loading.h
/// @brief Pieces shared by the dataset loaders: lens undistortion, resizing, camera-based
/// scene bounds, natural file-name order, and load_dataset with a progress callback.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "langsvr/camera.h"
#include "langsvr/dataset.h"
#include "langsvr/image.h"

namespace langsvr {

/// Progress of a load: `done` of `total` images. Called from loader threads, one call at a time.
using LoadProgress = std::function<void(size_t done, size_t total)>;

/// load_dataset with progress reports.
Dataset load_dataset(const std::string& path, const DatasetOptions& options, const LoadProgress& progress);

/// Radial-tangential (Brown / OpenCV "OPENCV") distortion in normalized camera coordinates:
/// r2 = x^2 + y^2, radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3,
/// xd = x radial + 2 p1 x y + p2 (r2 + 2 x^2),  yd = y radial + p1 (r2 + 2 y^2) + 2 p2 x y.
struct Distortion {
    double k1 = 0, k2 = 0, k3 = 0, p1 = 0, p2 = 0;

    bool is_zero() const { return k1 == 0 && k2 == 0 && k3 == 0 && p1 == 0 && p2 == 0; }
    /// Distorted normalized coordinates of the ideal normalized point (x, y).
    void apply(double x, double y, double& xd, double& yd) const {
        const double r2 = x * x + y * y;
        const double radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3));
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
    }
};

/// The ideal pinhole image (same size and intrinsics as `camera`) of a photo taken through
/// `distortion`: each output pixel centre is pushed through the forward model and the photo is
/// sampled bilinearly there; samples beyond the photo's border repeat its edge pixels.
Image8 undistort_image(const Image8& image, const Camera& camera, const Distortion& distortion);

/// Size after DatasetOptions::downscale (rounded) and max_width (aspect kept).
/// Throws Error(invalid_argument) on a non-positive downscale or negative max_width.
std::pair<int, int> scaled_size(int width, int height, const DatasetOptions& options);

/// Turns a decoded photo into a training view: gray -> RGB, RGBA / gray+alpha composited on
/// `background` (sets `had_alpha`), distortion removed, then resized per `options`.
/// `camera` describes the photo as stored; the returned view's camera matches its image.
View make_view(std::string name, Image8 image, const Camera& camera, const Distortion& distortion,
               const DatasetOptions& options, float background, bool& had_alpha);

/// Camera-based bounds for captures without a known scene box. Center: the least-squares point
/// nearest to every camera's optical axis (where the cameras look); radius: the median distance
/// of the cameras to it. Falls back to the camera centroid when the axes are (nearly) parallel.
SceneBounds bounds_from_cameras(const std::vector<Camera>& cameras);

/// "Natural" file-name order: digit runs compare by value (r_2 < r_10), the rest bytewise.
bool natural_less(const std::string& a, const std::string& b);

/// The folder of per-view files a DatasetOptions field names for the dataset at `dataset_path`:
/// `option` "auto" (or "") gives `<dataset folder>/<default_name>` when it exists, else "";
/// "none" gives ""; anything else is the folder itself, which must exist (else Error(io_error)
/// naming it as `what`).
std::string dataset_subfolder(const std::string& dataset_path, const std::string& option, const char* default_name, const char* what);

/// Bytes a view's pixel data holds: image, priors and language feature maps and rows.
uint64_t view_bytes(const View& view);
/// view_bytes summed over the training and held-out views.
uint64_t dataset_bytes(const Dataset& dataset);
/// The memory a load may fill: options.memory_budget_bytes, or for 0, 80% of the memory
/// available now (0, no limit, where that is unknown).
uint64_t dataset_memory_budget(const DatasetOptions& options);

/// Stops a load early when it will not fit in memory. One pass loads n items (images, priors,
/// feature maps); after each item the pass's total is extrapolated from the items so far, and
/// when `held` (what earlier passes hold) plus that exceeds `limit` the load fails with
/// Error(out_of_memory) naming `source`, long before the memory is actually used.
struct LoadBudget {
    std::string source;   ///< the dataset, for the message
    uint64_t limit = 0;   ///< 0: no limit
    uint64_t held = 0;    ///< bytes held before this pass
    std::string what;     ///< what one item is, for the message ("images")
};

/// Runs load(i) for i in [0, n) on the CPU threads; load returns the bytes item i now holds
/// (checked against `budget` when given). The first failure (lowest index) is rethrown after
/// all threads stop; later items are skipped once one has failed.
void parallel_load(size_t n, const std::function<uint64_t(size_t)>& load, const LoadProgress& progress,
                   const LoadBudget* budget = nullptr);

}  // namespace langsvr
