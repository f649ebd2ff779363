// SPDX-License-Identifier: Apache-2.0
// LangSplat feature files (<stem>_f.npy rows, <stem>_s.npy mask-index maps) and the optional
// text_encoder.json beside them.
#include "langsvr/io/langsplat_features.h"

#include <fmt/format.h>

#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "langsvr/common.h"
#include "langsvr/io/npy.h"
#include "langsvr/util/files.h"

namespace langsvr {

namespace fs = std::filesystem;

namespace {

constexpr int kLevels = 4;              // default, s, m, l
constexpr int64_t kMaxFeatureDim = 8192;
constexpr int64_t kMaxRows = 1 << 22;   // far above the few hundred masks of an image

std::string shape_string(const std::vector<int64_t>& shape) {
    std::string s = "(";
    for (size_t i = 0; i < shape.size(); ++i) s += fmt::format("{}{}", i ? ", " : "", shape[i]);
    return s + (shape.size() == 1 ? ",)" : ")");
}

}  // namespace

LanguageFeatures read_langsplat_features(const std::string& dir, const std::string& stem, int width, int height) {
    if (width < 1 || height < 1)
        throw Error(Status::invalid_argument, fmt::format("read_langsplat_features: bad view size {}x{}", width, height));
    const std::string f_path = (fs::path(dir) / (stem + "_f.npy")).string();
    const std::string s_path = (fs::path(dir) / (stem + "_s.npy")).string();

    const NpyArray f = read_npy(f_path);
    if (f.shape.size() != 2 || f.shape[0] < 0 || f.shape[0] > kMaxRows || f.shape[1] < 1 || f.shape[1] > kMaxFeatureDim)
        throw Error(Status::format_error, fmt::format("{}: expected feature rows of shape (N, D) with 1 <= D <= {}, got {}", f_path,
                                                      kMaxFeatureDim, shape_string(f.shape)));
    if (f.dtype[1] != 'f')
        throw Error(Status::format_error, fmt::format("{}: feature rows must be floating point, got dtype {}", f_path, f.dtype));
    LanguageFeatures out;
    out.num_rows = int(f.shape[0]);
    out.dim = int(f.shape[1]);
    out.rows = npy_as_float(f);
    for (size_t i = 0; i < out.rows.size(); ++i)
        if (!std::isfinite(out.rows[i]))
            throw Error(Status::format_error, fmt::format("{}: row {} has a non-finite value", f_path, i / size_t(out.dim)));

    const NpyArray s = read_npy(s_path);
    if (s.shape.size() != 3 || s.shape[0] != kLevels || s.shape[1] < 1 || s.shape[2] < 1)
        throw Error(Status::format_error, fmt::format("{}: expected mask-index maps of shape (4, H, W) for levels default, s, m, l, got {}",
                                                      s_path, shape_string(s.shape)));
    const int mh = int(s.shape[1]), mw = int(s.shape[2]);
    std::vector<float> maps;
    if (s.dtype[1] == 'f') {
        maps = npy_as_float(s);
    } else {
        const std::vector<int32_t> ints = npy_as_int32(s);
        maps.assign(ints.begin(), ints.end());
    }
    // Validate every stored index once, then resample by nearest pixel centre.
    const char* level_names[kLevels] = {"default", "s", "m", "l"};
    const size_t plane = size_t(mw) * mh;
    for (size_t i = 0; i < maps.size(); ++i) {
        const float v = maps[i];
        if (!(v == std::floor(v)) || v < -1.0f || v > float(out.num_rows - 1)) {
            const size_t level = i / plane, p = i % plane;
            throw Error(Status::format_error,
                        fmt::format("{}: level {} pixel ({}, {}) holds {}, not a row index in [-1, {}] (the rows are in {})", s_path,
                                    level_names[level], p % size_t(mw), p / size_t(mw), v, out.num_rows - 1, f_path));
        }
    }
    out.levels.assign(kLevels, ImageT<int32_t>(width, height, 1, -1));
    for (int level = 0; level < kLevels; ++level) {
        const float* src = maps.data() + size_t(level) * plane;
        ImageT<int32_t>& dst = out.levels[size_t(level)];
        for (int y = 0; y < height; ++y) {
            const int sy = std::min(mh - 1, int((y + 0.5) * mh / height));
            for (int x = 0; x < width; ++x) {
                const int sx = std::min(mw - 1, int((x + 0.5) * mw / width));
                dst.at(x, y, 0) = int32_t(src[size_t(sy) * mw + sx]);
            }
        }
    }
    return out;
}

void write_langsplat_features(const std::string& dir, const std::string& stem, const LanguageFeatures& features) {
    const LanguageFeatures& f = features;
    if (f.dim < 1 || f.num_rows < 0 || f.rows.size() != size_t(f.num_rows) * size_t(f.dim) || f.levels.size() != size_t(kLevels))
        throw Error(Status::invalid_argument,
                    fmt::format("write_langsplat_features({}): need {} rows of {} values and 4 level maps", stem, f.num_rows, f.dim));
    const int w = f.levels[0].width, h = f.levels[0].height;
    std::vector<float> maps;
    maps.reserve(size_t(kLevels) * w * h);
    for (const ImageT<int32_t>& level : f.levels) {
        if (level.width != w || level.height != h || level.channels != 1)
            throw Error(Status::invalid_argument, fmt::format("write_langsplat_features({}): the level maps differ in size", stem));
        for (int32_t v : level.data) maps.push_back(float(v));
    }
    std::error_code ec;
    fs::create_directories(dir, ec);
    write_npy((fs::path(dir) / (stem + "_f.npy")).string(), {f.num_rows, f.dim}, f.rows.data());
    write_npy((fs::path(dir) / (stem + "_s.npy")).string(), {kLevels, h, w}, maps.data());
}

TextEncoderId read_language_encoder_id(const std::string& dir, int dim) {
    const fs::path path = fs::path(dir) / "text_encoder.json";
    TextEncoderId id;
    std::error_code ec;
    if (!fs::exists(path, ec)) {
        id.kind = "clip";
        id.model = kLangSplatClipModel;
        id.dim = dim;
        return id;
    }
    const std::string where = path.string();
    try {
        const nlohmann::json j = nlohmann::json::parse(read_file_text(where));
        id.kind = j.at("kind").get<std::string>();
        id.model = j.value("model", std::string());
        id.dim = j.at("dim").get<int>();
        id.salt = j.value("salt", uint64_t(0));
    } catch (const nlohmann::json::exception& e) {
        throw Error(Status::format_error, fmt::format("{}: not a text encoder description: {}", where, e.what()));
    }
    if (id.kind != "clip" && id.kind != "lexicon")
        throw Error(Status::format_error, fmt::format("{}: unknown text encoder kind '{}' (expected clip or lexicon)", where, id.kind));
    if (id.dim != dim)
        throw Error(Status::format_error, fmt::format("{}: says the features are {}-d, the feature files hold {}-d rows", where, id.dim, dim));
    return id;
}

void write_language_encoder_id(const std::string& dir, const TextEncoderId& id) {
    const nlohmann::json j = {{"kind", id.kind}, {"model", id.model}, {"dim", id.dim}, {"salt", id.salt}};
    const std::string text = j.dump(2) + "\n";
    std::error_code ec;
    fs::create_directories(dir, ec);
    write_file_atomically((fs::path(dir) / "text_encoder.json").string(), text.data(), text.size());
}

void attach_langsplat_features(Dataset& dataset, const std::string& dir, const LoadProgress& progress, uint64_t memory_budget_bytes) {
    std::vector<View*> views;
    std::vector<char> required;
    for (View& v : dataset.train) views.push_back(&v), required.push_back(1);
    for (View& v : dataset.test) {
        std::error_code ec;
        if (fs::exists(fs::path(dir) / (v.name + "_f.npy"), ec)) views.push_back(&v), required.push_back(0);
    }
    for (size_t i = 0; i < views.size(); ++i) {
        const fs::path f = fs::path(dir) / (views[i]->name + "_f.npy"), s = fs::path(dir) / (views[i]->name + "_s.npy");
        std::error_code ec;
        for (const fs::path& p : {f, s})
            if (!fs::exists(p, ec))
                throw Error(Status::io_error, fmt::format("{}: missing: every training view needs its LangSplat feature pair in {} "
                                                          "(view '{}')", p.string(), dir, views[i]->name));
    }
    const LoadBudget budget{dir, memory_budget_bytes, dataset_bytes(dataset), "views' language features"};
    parallel_load(views.size(), [&](size_t i) {
        View& v = *views[i];
        v.language = read_langsplat_features(dir, v.name, v.camera.width, v.camera.height);
        uint64_t bytes = v.language->rows.size() * sizeof(float);
        for (const auto& level : v.language->levels) bytes += level.data.size() * sizeof(int32_t);
        return bytes;
    }, progress, &budget);
    int dim = 0;
    for (const View* v : views) {
        if (dim == 0) dim = v->language->dim;
        if (v->language->dim != dim)
            throw Error(Status::format_error, fmt::format("{}: view '{}' has {}-d feature rows, others {}-d",
                                                          (fs::path(dir) / (v->name + "_f.npy")).string(), v->name, v->language->dim, dim));
    }
    if (dim > 0) dataset.text_encoder = read_language_encoder_id(dir, dim);
}

}  // namespace langsvr
