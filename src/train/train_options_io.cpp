// SPDX-License-Identifier: Apache-2.0
#include "langsvr/train/train_options_io.h"

#include <fmt/format.h>

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <type_traits>
#include <variant>

namespace langsvr {

namespace {

/// A field of TrainOptions (or of its RenderSettings), reached through a getter so that nested
/// fields need no special case.
using FieldRef = std::variant<int*, uint64_t*, double*, bool*, std::string*>;
static_assert(std::is_same_v<size_t, uint64_t>, "size_t fields are stored as uint64_t");

struct Field {
    const char* name;
    FieldRef (*get)(TrainOptions&);
};

#define LANGSVR_FIELD(name, expr) {name, [](TrainOptions& o) -> FieldRef { return &(expr); }}

const std::vector<Field>& fields() {
    static const std::vector<Field> table = {
        LANGSVR_FIELD("iterations", o.iterations),
        LANGSVR_FIELD("backend", o.backend),
        LANGSVR_FIELD("cuda_device", o.cuda_device),
        LANGSVR_FIELD("seed", o.seed),
        LANGSVR_FIELD("init_level", o.init_level),
        LANGSVR_FIELD("background_levels", o.background_levels),
        LANGSVR_FIELD("bounds_scale", o.bounds_scale),
        LANGSVR_FIELD("feature_dim", o.feature_dim),
        LANGSVR_FIELD("language_levels", o.language_levels),
        LANGSVR_FIELD("lambda_feature", o.lambda_feature),
        LANGSVR_FIELD("lambda_confidence", o.lambda_confidence),
        LANGSVR_FIELD("lr_feature", o.lr_feature),
        LANGSVR_FIELD("clip_model_path", o.clip_model_path),
        LANGSVR_FIELD("lr_confidence", o.lr_confidence),
        LANGSVR_FIELD("modulation", o.modulation),
        LANGSVR_FIELD("lr_modulation", o.lr_modulation),
        LANGSVR_FIELD("modulation_init", o.modulation_init),
        LANGSVR_FIELD("lambda_raw_rgb", o.lambda_raw_rgb),
        LANGSVR_FIELD("codec", o.codec),
        LANGSVR_FIELD("codec_hidden", o.codec_hidden),
        LANGSVR_FIELD("codec_max_steps", o.codec_max_steps),
        LANGSVR_FIELD("codec_epochs", o.codec_epochs),
        LANGSVR_FIELD("codec_batch_size", o.codec_batch_size),
        LANGSVR_FIELD("codec_lr", o.codec_lr),
        LANGSVR_FIELD("codec_heldout_fraction", o.codec_heldout_fraction),
        LANGSVR_FIELD("language_moves_geometry", o.language_moves_geometry),
        LANGSVR_FIELD("language_stage_from", o.language_stage_from),
        LANGSVR_FIELD("lr_density", o.lr_density),
        LANGSVR_FIELD("lr_sh0", o.lr_sh0),
        LANGSVR_FIELD("lr_shs", o.lr_shs),
        LANGSVR_FIELD("lr_decay_at", o.lr_decay_at),
        LANGSVR_FIELD("lambda_ssim", o.lambda_ssim),
        LANGSVR_FIELD("lambda_t_concentrate", o.lambda_t_concentrate),
        LANGSVR_FIELD("lambda_t_inside", o.lambda_t_inside),
        LANGSVR_FIELD("lambda_distortion", o.lambda_distortion),
        LANGSVR_FIELD("distortion_from", o.distortion_from),
        LANGSVR_FIELD("lambda_color_concentration", o.lambda_color_concentration),
        LANGSVR_FIELD("lambda_depth_prior", o.lambda_depth_prior),
        LANGSVR_FIELD("depth_patch", o.depth_patch),
        LANGSVR_FIELD("lambda_pattern", o.lambda_pattern),
        LANGSVR_FIELD("lambda_depth_normal", o.lambda_depth_normal),
        LANGSVR_FIELD("depth_normal_from", o.depth_normal_from),
        LANGSVR_FIELD("adapt_every", o.adapt_every),
        LANGSVR_FIELD("prune_until", o.prune_until),
        LANGSVR_FIELD("subdivide_until", o.subdivide_until),
        LANGSVR_FIELD("prune_threshold_start", o.prune_threshold_start),
        LANGSVR_FIELD("prune_threshold_end", o.prune_threshold_end),
        LANGSVR_FIELD("subdivide_fraction", o.subdivide_fraction),
        LANGSVR_FIELD("subdivide_min_pixels", o.subdivide_min_pixels),
        LANGSVR_FIELD("supersample_max", o.supersample_max),
        LANGSVR_FIELD("supersample_from", o.supersample_from),
        LANGSVR_FIELD("subdivide_all_first", o.subdivide_all_first),
        LANGSVR_FIELD("max_voxels", o.max_voxels),
        LANGSVR_FIELD("memory_budget_bytes", o.memory_budget_bytes),
        LANGSVR_FIELD("sh_degree_start", o.sh_degree_start),
        LANGSVR_FIELD("sh_degree_max", o.sh_degree_max),
        LANGSVR_FIELD("render.samples_per_voxel", o.render.samples_per_voxel),
        LANGSVR_FIELD("render.density_scale", o.render.density_scale),
        LANGSVR_FIELD("render.near_plane", o.render.near_plane),
        LANGSVR_FIELD("log_every", o.log_every),
        LANGSVR_FIELD("checkpoint_every", o.checkpoint_every),
    };
    return table;
}

#undef LANGSVR_FIELD

[[noreturn]] void bad_value(const std::string& name, const std::string& value, const char* what) {
    throw Error(Status::invalid_argument, fmt::format("training option {}: '{}' is not {}", name, value, what));
}

long long parse_integer(const std::string& name, const std::string& value, long long lo, long long hi) {
    errno = 0;
    char* end = nullptr;
    const long long v = std::strtoll(value.c_str(), &end, 10);
    if (value.empty() || *end || errno == ERANGE || v < lo || v > hi) bad_value(name, value, "a whole number in range");
    return v;
}

}  // namespace

std::vector<std::string> train_option_names() {
    std::vector<std::string> names;
    for (const Field& f : fields()) names.push_back(f.name);
    return names;
}

void set_train_option(TrainOptions& options, const std::string& name, const std::string& value) {
    for (const Field& f : fields()) {
        if (name != f.name) continue;
        const FieldRef ref = f.get(options);
        if (auto p = std::get_if<int*>(&ref)) **p = int(parse_integer(name, value, INT32_MIN, INT32_MAX));
        else if (auto p = std::get_if<uint64_t*>(&ref)) **p = uint64_t(parse_integer(name, value, 0, INT64_MAX));
        else if (auto p = std::get_if<std::string*>(&ref)) **p = value;
        else if (auto p = std::get_if<bool*>(&ref)) {
            if (value == "true" || value == "1") **p = true;
            else if (value == "false" || value == "0") **p = false;
            else bad_value(name, value, "true or false");
        } else {
            char* end = nullptr;
            const double v = std::strtod(value.c_str(), &end);
            if (value.empty() || *end || !std::isfinite(v)) bad_value(name, value, "a finite number");
            *std::get<double*>(ref) = v;
        }
        return;
    }
    std::string known;
    for (const Field& f : fields()) known += std::string(known.empty() ? "" : ", ") + f.name;
    throw Error(Status::invalid_argument, fmt::format("unknown training option '{}' (known: {})", name, known));
}

void set_train_option(TrainOptions& options, const std::string& assignment) {
    const size_t eq = assignment.find('=');
    if (eq == std::string::npos || eq == 0)
        throw Error(Status::invalid_argument, fmt::format("training option '{}': expected name=value", assignment));
    set_train_option(options, assignment.substr(0, eq), assignment.substr(eq + 1));
}

nlohmann::json train_options_to_json(const TrainOptions& options) {
    TrainOptions copy = options;  // the getters take a mutable reference
    nlohmann::json j = nlohmann::json::object();
    for (const Field& f : fields()) std::visit([&](auto* p) { j[f.name] = *p; }, f.get(copy));
    return j;
}

}  // namespace langsvr
