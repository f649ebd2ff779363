// SPDX-License-Identifier: Apache-2.0
/// @file dataset.h
/// @brief Posed views that training consumes, whatever file format they came from.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "langsvr/camera.h"
#include "langsvr/image.h"

namespace langsvr {

/// LangSplat-layout language features of one view: `rows` holds `num_rows` feature vectors of
/// `dim` floats (CLIP space, 512 for CLIP ViT-B/16), and `levels` mask-index maps (default, s,
/// m, l) give, per pixel, the row of the mask covering it or -1.
struct LanguageFeatures {
    int dim = 0;
    int num_rows = 0;
    std::vector<float> rows;         ///< [num_rows, dim]
    std::vector<ImageT<int32_t>> levels;  ///< each width x height x 1
};

/// One posed photo and whatever per-view priors the dataset provides.
struct View {
    std::string name;     ///< file stem, used in messages and outputs
    Camera camera;        ///< ideal pinhole (distortion already removed)
    Image8 image;         ///< RGB, camera.width x camera.height
    ImageF depth_prior;   ///< optional monocular depth (any affine scale), 1 channel
    ImageF geometry_features;  ///< optional geometry-foundation-model features, C channels
    std::optional<LanguageFeatures> language;  ///< optional LangSplat features
};

/// Where the scene lives: a cube around `center` with half side `radius`. Unbounded scenes add
/// background shells around it (see Grid).
struct SceneBounds {
    Vec3d center{};
    double radius = 1.0;
};

/// Which text encoder maps queries into the space of a dataset's language features.
struct TextEncoderId {
    std::string kind;        ///< "lexicon" (the procedural scene's, not CLIP), "clip", or "" (none)
    std::string model;       ///< e.g. "ViT-B-16/laion2b_s34b_b88k" for CLIP
    int dim = 0;             ///< output width (512)
    uint64_t salt = 0;       ///< lexicon salt
};

struct Dataset {
    std::string source;            ///< path or "synth:<seed>" for messages
    std::vector<View> train;
    std::vector<View> test;        ///< held-out views (every 8th in file-name order by default)
    SceneBounds bounds;            ///< suggested main region
    bool unbounded = false;        ///< true for real captures with background (adds shells)
    float background = -1.0f;      ///< constant background value (1 white, 0 black), <0: none
    TextEncoderId text_encoder;    ///< what produced the views' language features (if any)
};

/// Options for loading datasets from disk.
struct DatasetOptions {
    int downscale = 1;             ///< integer factor applied to the stored images
    int max_width = 0;             ///< if > 0, further downscale so that width <= max_width
    int test_every = 8;            ///< every n-th view (sorted by file name) is held out; 0: none
    bool white_background = true;  ///< NeRF-synthetic RGBA: composite on white (else black)
    bool undistort = true;         ///< remove lens distortion at load (else ignore it)
    /// LangSplat feature files (io/langsplat_features.h): "auto" reads the dataset folder's
    /// `language_features/` when it exists, "none" reads none, anything else names the folder.
    std::string language_features = "auto";
    /// Depth priors and geometry features (io/view_priors.h), the same way: "auto" reads the
    /// dataset folder's `depth_priors/` and `geometry_features/` when they exist.
    std::string depth_priors = "auto";
    std::string geometry_features = "auto";
    /// Memory the loaded views may take, in bytes. Images are decoded one per thread and
    /// reduced to the training size (downscale, max_width) at once, so only the reduced views
    /// stay; a load whose views would exceed the budget fails early with Error(out_of_memory)
    /// (io/loading.h LoadBudget). 0: 80% of the memory available when loading starts.
    uint64_t memory_budget_bytes = 0;
};

/// Loads a dataset, detecting its kind: a folder or file with transforms*.json (NeRF /
/// instant-ngp), or a COLMAP model (folder with sparse/0, or a folder holding cameras.{txt,bin}
/// and images.{txt,bin}). Throws Error naming the file and the problem.
Dataset load_dataset(const std::string& path, const DatasetOptions& options = {});

/// Splits `views` (already in file-name order) into train and test, every `test_every`-th.
void split_train_test(std::vector<View> views, int test_every, Dataset& out);

}  // namespace langsvr
