// SPDX-License-Identifier: Apache-2.0
#include "langsvr/train/data_source.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>

#include "langsvr/io/loading.h"
#include "langsvr/synth/procedural_scene.h"

namespace langsvr {

Dataset open_dataset(const std::string& spec, const DataSourceOptions& options, const std::function<void(size_t, size_t)>& progress) {
    if (spec == "synth" || spec.rfind("synth:", 0) == 0) {
        synth::SynthOptions so;
        if (spec.size() >= 6) {
            char* end = nullptr;
            const std::string seed = spec.substr(6);
            so.seed = std::strtoull(seed.c_str(), &end, 10);
            if (seed.empty() || *end) throw Error(Status::invalid_argument, fmt::format("{}: the seed must be a whole number", spec));
        }
        so.num_views = options.synth_views;
        so.width = options.synth_width;
        so.height = options.synth_height;
        so.test_every = options.files.test_every;
        Dataset d = synth::make_synth_scene(so).dataset;
        d.source = spec;
        return d;
    }
    return load_dataset(spec, options.files, progress ? LoadProgress(progress) : LoadProgress{});
}

TrainOptions default_train_options(const Dataset& dataset, int iterations) {
    TrainOptions o;
    o.iterations = iterations;
    // Short runs keep the schedule's shape but need larger steps to get as far: learning rates
    // grow with the square root of the shortening, at most 2x (SVRaster's sche_mult grows them
    // linearly, which made the 10-20x shorter CPU runs noisy).
    const double shortening = std::max(1.0, 20000.0 / std::max(1, iterations));
    const double lr_scale = std::min(2.0, std::sqrt(shortening));
    o.lr_density *= lr_scale;
    o.lr_sh0 *= lr_scale;
    o.lr_shs *= lr_scale;
    // Capacity follows the data: at most one voxel per 5 observed training pixels (SVRaster's 10M
    // cap is about that for 100 views at 800x800). More voxels than that fit the training views
    // but lose held-out quality (docs/benchmarks.md).
    double pixels = 0;
    for (const View& v : dataset.train) pixels += double(v.camera.width) * v.camera.height;
    o.max_voxels = size_t(std::clamp(pixels / 5.0, 1000.0, 10e6));
    // Language features on every training view: distil them (LangSVR's k = 32 latent).
    const bool has_language = !dataset.train.empty() &&
                              std::all_of(dataset.train.begin(), dataset.train.end(), [](const View& v) { return v.language.has_value(); });
    if (has_language) o.feature_dim = kDefaultFeatureDim;
    if (dataset.unbounded) {
        o.lambda_t_inside = 0.01;
    } else if (dataset.background >= 0) {
        // Objects on a constant background (NeRF-synthetic).
        o.sh_degree_start = 0;
        o.lambda_t_concentrate = 0.1;
        o.subdivide_all_first = true;
        o.subdivide_min_pixels = 0.5;
        if (iterations < 20000) o.init_level = 5;  // 32^3 -> 262k after the first split: CPU-sized
        o.prune_threshold_end = 0.01;  // as for the room: 0.05 pruned weakly seen surface voxels
    } else {
        // An enclosed scene (the procedural room): every ray ends on a surface, colours are
        // view-independent.
        o.sh_degree_start = 0;
        o.sh_degree_max = 1;
        o.init_level = 5;
        o.lambda_distortion = 0;
        // Pruning up to max weight 0.05 removed weakly seen surface voxels and cost ~4 dB held-out.
        o.prune_threshold_end = 0.01;
    }
    return o;
}

}  // namespace langsvr
