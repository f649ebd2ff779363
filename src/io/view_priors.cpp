// SPDX-License-Identifier: Apache-2.0
// Depth priors and geometry features per view, from .npy, .exr and .png files.
#include "langsvr/io/view_priors.h"
#include "langsvr/util/files.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "langsvr/common.h"
#include "langsvr/io/loading.h"
#include "langsvr/io/npy.h"

namespace langsvr {

namespace fs = std::filesystem;

namespace {

constexpr int64_t kMaxSide = 65535;
constexpr int64_t kMaxChannels = 4096;

std::string shape_text(const std::vector<int64_t>& s) {
    std::string t;
    for (size_t i = 0; i < s.size(); ++i) t += fmt::format("{}{}", i ? ", " : "", s[i]);
    return "(" + t + ")";
}

void check_side(const std::string& path, int64_t v) {
    if (v < 1 || v > kMaxSide) throw Error(Status::format_error, fmt::format("{}: image side {} is out of range", path, v));
}

/// Nearest pixel centre (depth: no blending across edges).
ImageF resample_nearest(const ImageF& in, int width, int height) {
    if (in.width == width && in.height == height) return in;
    ImageF out(width, height, in.channels);
    for (int y = 0; y < height; ++y) {
        const int sy = std::min(in.height - 1, int((y + 0.5) * in.height / height));
        for (int x = 0; x < width; ++x) {
            const int sx = std::min(in.width - 1, int((x + 0.5) * in.width / width));
            for (int c = 0; c < in.channels; ++c) out.at(x, y, c) = in.at(sx, sy, c);
        }
    }
    return out;
}

/// Bilinear at pixel centres, clamped at the borders (features vary smoothly).
ImageF resample_bilinear(const ImageF& in, int width, int height) {
    if (in.width == width && in.height == height) return in;
    ImageF out(width, height, in.channels);
    for (int y = 0; y < height; ++y) {
        const double fy = std::clamp((y + 0.5) * in.height / height - 0.5, 0.0, double(in.height - 1));
        const int y0 = int(fy), y1 = std::min(in.height - 1, y0 + 1);
        const double ty = fy - y0;
        for (int x = 0; x < width; ++x) {
            const double fx = std::clamp((x + 0.5) * in.width / width - 0.5, 0.0, double(in.width - 1));
            const int x0 = int(fx), x1 = std::min(in.width - 1, x0 + 1);
            const double tx = fx - x0;
            for (int c = 0; c < in.channels; ++c) {
                const double top = (1 - tx) * in.at(x0, y0, c) + tx * in.at(x1, y0, c);
                const double bottom = (1 - tx) * in.at(x0, y1, c) + tx * in.at(x1, y1, c);
                out.at(x, y, c) = float((1 - ty) * top + ty * bottom);
            }
        }
    }
    return out;
}

std::string find_stem_file(const std::string& dir, const std::string& stem, std::initializer_list<const char*> extensions) {
    std::error_code ec;
    for (const char* e : extensions) {
        const fs::path p = fs::path(dir) / (stem + e);
        if (fs::is_regular_file(p, ec)) return p.string();
    }
    return "";
}

}  // namespace

ImageF read_depth_prior(const std::string& path, int width, int height) {
    if (width < 1 || height < 1) throw Error(Status::invalid_argument, fmt::format("{}: bad target size {}x{}", path, width, height));
    const std::string ext = lower_extension(path);
    ImageF depth;
    if (ext == ".npy") {
        const NpyArray a = read_npy(path);
        std::vector<int64_t> s = a.shape;
        if (s.size() == 3 && s[2] == 1) s.pop_back();
        else if (s.size() == 3 && s[0] == 1) s.erase(s.begin());
        if (s.size() != 2)
            throw Error(Status::format_error, fmt::format("{}: a depth prior must be (H, W), (H, W, 1) or (1, H, W), got {}", path, shape_text(a.shape)));
        check_side(path, s[0]);
        check_side(path, s[1]);
        depth = ImageF(int(s[1]), int(s[0]), 1);
        depth.data = npy_as_float(a);
    } else if (ext == ".exr" || ext == ".png") {
        depth = read_image_float(path);
        if (depth.channels != 1)
            throw Error(Status::format_error, fmt::format("{}: a depth prior must have one channel, this image has {}", path, depth.channels));
    } else {
        throw Error(Status::unsupported, fmt::format("{}: depth priors are read from .npy, .exr or .png", path));
    }
    // Pixels <= 0 carry no prior (the trainer's rule); non-finite ones become 0 to say so.
    for (float& v : depth.data)
        if (!std::isfinite(v)) v = 0;
    return resample_nearest(depth, width, height);
}

ImageF read_geometry_features(const std::string& path, int width, int height) {
    if (width < 1 || height < 1) throw Error(Status::invalid_argument, fmt::format("{}: bad target size {}x{}", path, width, height));
    const std::string ext = lower_extension(path);
    ImageF f;
    if (ext == ".npy") {
        const NpyArray a = read_npy(path);
        const auto& s = a.shape;
        if (s.size() != 3 && s.size() != 2)
            throw Error(Status::format_error, fmt::format("{}: geometry features must be (H, W, C) or (C, H, W), got {}", path, shape_text(s)));
        const std::vector<float> values = npy_as_float(a);
        const bool channels_first = s.size() == 3 && s[0] < std::min(s[1], s[2]);
        const int64_t H = channels_first ? s[1] : s[0], W = channels_first ? s[2] : s[1];
        const int64_t C = s.size() == 2 ? 1 : channels_first ? s[0] : s[2];
        check_side(path, H);
        check_side(path, W);
        if (C < 1 || C > kMaxChannels)
            throw Error(Status::format_error, fmt::format("{}: {} feature channels (at most {})", path, C, kMaxChannels));
        f = ImageF(int(W), int(H), int(C));
        if (channels_first) {
            const size_t plane = size_t(W) * size_t(H);
            for (size_t c = 0; c < size_t(C); ++c)
                for (size_t p = 0; p < plane; ++p) f.data[p * size_t(C) + c] = values[c * plane + p];
        } else {
            f.data = values;
        }
    } else if (ext == ".exr") {
        f = read_image_float(path);
    } else {
        throw Error(Status::unsupported, fmt::format("{}: geometry features are read from .npy or .exr", path));
    }
    for (size_t i = 0; i < f.data.size(); ++i)
        if (!std::isfinite(f.data[i]))
            throw Error(Status::format_error, fmt::format("{}: non-finite value at pixel {} channel {}", path, i / size_t(f.channels),
                                                          i % size_t(f.channels)));
    return resample_bilinear(f, width, height);
}

void attach_view_priors(Dataset& dataset, const std::string& depth_dir, const std::string& feature_dir, uint64_t memory_budget_bytes) {
    std::vector<View*> views;
    for (View& v : dataset.train) views.push_back(&v);
    for (View& v : dataset.test) views.push_back(&v);
    const uint64_t before = dataset_bytes(dataset);
    const LoadBudget budget{dataset.source, memory_budget_bytes, before, "views' depth priors and geometry features"};
    parallel_load(views.size(), [&](size_t i) -> uint64_t {
        View& v = *views[i];
        if (!depth_dir.empty()) {
            const std::string p = find_stem_file(depth_dir, v.name, {".npy", ".exr", ".png"});
            if (!p.empty()) v.depth_prior = read_depth_prior(p, v.camera.width, v.camera.height);
        }
        if (!feature_dir.empty()) {
            const std::string p = find_stem_file(feature_dir, v.name, {".npy", ".exr"});
            if (!p.empty()) v.geometry_features = read_geometry_features(p, v.camera.width, v.camera.height);
        }
        return (v.depth_prior.data.size() + v.geometry_features.data.size()) * sizeof(float);
    }, {}, &budget);
}

}  // namespace langsvr
