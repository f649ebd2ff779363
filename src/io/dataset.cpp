// SPDX-License-Identifier: Apache-2.0
// Dataset kind detection and the train/test split.
#include "langsvr/dataset.h"

#include <fmt/format.h>

#include <filesystem>

#include "langsvr/common.h"
#include "langsvr/io/colmap.h"
#include "langsvr/io/langsplat_features.h"
#include "langsvr/io/loading.h"
#include "langsvr/io/transforms_json.h"
#include "langsvr/io/view_priors.h"

namespace langsvr {

namespace fs = std::filesystem;

namespace {

Dataset load_views(const std::string& path, const DatasetOptions& options, const LoadProgress& progress) {
    std::error_code ec;
    const fs::path p(path);
    if (!fs::exists(p, ec)) throw Error(Status::io_error, fmt::format("{}: dataset path not found", path));
    if (fs::is_regular_file(p, ec)) {
        if (p.extension() == ".json") return load_transforms_dataset(path, options, progress);
        // A model file given directly: load the folder it sits in.
        const std::string name = p.filename().string();
        if (name == "cameras.bin" || name == "cameras.txt" || name == "images.bin" || name == "images.txt")
            return load_colmap_dataset(p.parent_path().string(), options, "", progress);
        throw Error(Status::format_error,
                    fmt::format("{}: not a dataset file (expected a transforms*.json or a COLMAP folder)", path));
    }
    if (!fs::is_directory(p, ec)) throw Error(Status::io_error, fmt::format("{}: not a file or folder", path));
    if (has_transforms_json(path)) return load_transforms_dataset(path, options, progress);
    if (!find_colmap_model(path).empty()) return load_colmap_dataset(path, options, "", progress);
    throw Error(Status::format_error,
                fmt::format("{}: no dataset found: looked for transforms.json, transforms_train.json, and a COLMAP model "
                            "(cameras.bin + images.bin or cameras.txt + images.txt) in sparse/0, colmap/sparse/0, sparse "
                            "or the folder itself",
                            path));
}

}  // namespace

Dataset load_dataset(const std::string& path, const DatasetOptions& options, const LoadProgress& progress) {
    // Bad folder options fail before the (slow) image loading.
    const std::string features = dataset_subfolder(path, options.language_features, kLanguageFeaturesFolder, "language feature");
    const std::string depth = dataset_subfolder(path, options.depth_priors, kDepthPriorsFolder, "depth prior");
    const std::string geometry = dataset_subfolder(path, options.geometry_features, kGeometryFeaturesFolder, "geometry feature");
    // One budget for every pass, taken before any is loaded (the later passes count what the
    // earlier ones hold).
    const uint64_t budget = dataset_memory_budget(options);
    Dataset ds = load_views(path, options, progress);
    if (!features.empty()) attach_langsplat_features(ds, features, progress, budget);
    if (!depth.empty() || !geometry.empty()) attach_view_priors(ds, depth, geometry, budget);
    return ds;
}

Dataset load_dataset(const std::string& path, const DatasetOptions& options) { return load_dataset(path, options, {}); }

void split_train_test(std::vector<View> views, int test_every, Dataset& out) {
    if (test_every < 0)
        throw Error(Status::invalid_argument, fmt::format("split_train_test: test_every must be >= 0, got {}", test_every));
    out.train.clear();
    out.test.clear();
    for (size_t i = 0; i < views.size(); ++i) {
        // Views 0, n, 2n, ... are held out (the convention of NeRF/3DGS/SVRaster evaluations).
        if (test_every > 0 && i % size_t(test_every) == 0) out.test.push_back(std::move(views[i]));
        else out.train.push_back(std::move(views[i]));
    }
}

}  // namespace langsvr
