// SPDX-License-Identifier: Apache-2.0
#include "langsvr/io/loading.h"

#include <Eigen/Dense>
#include <fmt/format.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <exception>
#include <filesystem>
#include <mutex>

#include "langsvr/common.h"
#include "langsvr/util/parallel.h"
#include "langsvr/util/system_info.h"

namespace langsvr {

Image8 undistort_image(const Image8& image, const Camera& camera, const Distortion& d) {
    if (image.width != camera.width || image.height != camera.height || image.channels <= 0 ||
        image.data.size() != image.num_pixels() * size_t(image.channels))
        throw Error(Status::invalid_argument,
                    fmt::format("undistort_image: image {}x{}x{} does not match camera {}x{}", image.width, image.height,
                                image.channels, camera.width, camera.height));
    const int W = image.width, H = image.height, C = image.channels;
    Image8 out(W, H, C);
    const uint8_t* src = image.data.data();
    uint8_t* dst = out.data.data();
    const size_t row = size_t(W) * size_t(C);
    for (int y = 0; y < H; ++y) {
        const double yn = (y + 0.5 - camera.cy) / camera.fy;
        for (int x = 0; x < W; ++x, dst += C) {
            const double xn = (x + 0.5 - camera.cx) / camera.fx;
            double xd = 0, yd = 0;
            d.apply(xn, yn, xd, yd);
            // Continuous source position -> index space of pixel centres, clamped to the edge.
            double sx = camera.fx * xd + camera.cx - 0.5, sy = camera.fy * yd + camera.cy - 0.5;
            sx = std::isfinite(sx) ? std::clamp(sx, 0.0, double(W - 1)) : 0.0;
            sy = std::isfinite(sy) ? std::clamp(sy, 0.0, double(H - 1)) : 0.0;
            const int x0 = std::min(int(sx), W - 1), y0 = std::min(int(sy), H - 1);
            const size_t dx = x0 + 1 < W ? size_t(C) : 0, dy = y0 + 1 < H ? row : 0;
            const float ax = float(sx - x0), ay = float(sy - y0);
            const float w00 = (1 - ax) * (1 - ay), w10 = ax * (1 - ay), w01 = (1 - ax) * ay, w11 = ax * ay;
            const uint8_t* p = src + size_t(y0) * row + size_t(x0) * size_t(C);
            for (int c = 0; c < C; ++c) {
                const float v = w00 * p[c] + w10 * p[dx + size_t(c)] + w01 * p[dy + size_t(c)] + w11 * p[dx + dy + size_t(c)];
                dst[c] = uint8_t(std::min(255.0f, v + 0.5f));  // v >= 0: truncation rounds
            }
        }
    }
    return out;
}

std::pair<int, int> scaled_size(int width, int height, const DatasetOptions& options) {
    if (options.downscale < 1)
        throw Error(Status::invalid_argument, fmt::format("dataset options: downscale must be >= 1, got {}", options.downscale));
    if (options.max_width < 0)
        throw Error(Status::invalid_argument, fmt::format("dataset options: max_width must be >= 0, got {}", options.max_width));
    int w = std::max(1, int(std::lround(double(width) / options.downscale)));
    int h = std::max(1, int(std::lround(double(height) / options.downscale)));
    if (options.max_width > 0 && w > options.max_width) {
        h = std::max(1, int(std::lround(double(h) * options.max_width / w)));
        w = options.max_width;
    }
    return {w, h};
}

View make_view(std::string name, Image8 image, const Camera& camera, const Distortion& distortion,
               const DatasetOptions& options, float background, bool& had_alpha) {
    had_alpha = false;
    if (image.channels == 2 || image.channels == 4) {
        image = composite_rgba(image, background);
        had_alpha = true;
    } else if (image.channels == 1) {
        Image8 rgb(image.width, image.height, 3);
        for (size_t i = 0; i < image.num_pixels(); ++i)
            for (int c = 0; c < 3; ++c) rgb.data[i * 3 + size_t(c)] = image.data[i];
        image = std::move(rgb);
    } else if (image.channels != 3) {
        throw Error(Status::unsupported, fmt::format("{}: images with {} channels are not supported", name, image.channels));
    }
    if (options.undistort && !distortion.is_zero()) image = undistort_image(image, camera, distortion);
    View view;
    view.name = std::move(name);
    view.camera = camera;
    const auto [w, h] = scaled_size(camera.width, camera.height, options);
    if (w != image.width || h != image.height) {
        image = resize_area(image, w, h);
        view.camera = camera.resized(w, h);
    }
    view.image = std::move(image);
    return view;
}

SceneBounds bounds_from_cameras(const std::vector<Camera>& cameras) {
    SceneBounds b;
    if (cameras.empty()) return b;
    Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
    Eigen::Vector3d rhs = Eigen::Vector3d::Zero(), centroid = Eigen::Vector3d::Zero();
    for (const auto& cam : cameras) {
        const Vec3d f = normalized(cam.forward());
        const Eigen::Vector3d d(f.x, f.y, f.z), c(cam.position.x, cam.position.y, cam.position.z);
        // (I - d d^T) projects onto the plane normal to the axis: the distance of p to the axis.
        const Eigen::Matrix3d P = Eigen::Matrix3d::Identity() - d * d.transpose();
        A += P;
        rhs += P * c;
        centroid += c;
    }
    const double n = double(cameras.size());
    centroid /= n;
    Eigen::Vector3d center = centroid;
    // The eigenvalues of A/n lie in [0, 2]; a tiny one means the axes are (nearly) parallel and
    // their "intersection" is ill-defined, so keep the centroid then.
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(A / n);
    if (eig.info() == Eigen::Success && eig.eigenvalues().minCoeff() > 1e-3) {
        const Eigen::Vector3d p = A.ldlt().solve(rhs);
        if (p.allFinite()) center = p;
    }
    std::vector<double> dist;
    dist.reserve(cameras.size());
    for (const auto& cam : cameras)
        dist.push_back((Eigen::Vector3d(cam.position.x, cam.position.y, cam.position.z) - center).norm());
    std::nth_element(dist.begin(), dist.begin() + std::ptrdiff_t(dist.size() / 2), dist.end());
    double radius = dist[dist.size() / 2];
    if (!(radius > 1e-9) || !std::isfinite(radius)) radius = 1.0;
    b.center = {center.x(), center.y(), center.z()};
    b.radius = radius;
    return b;
}

bool natural_less(const std::string& a, const std::string& b) {
    auto is_digit = [](char c) { return c >= '0' && c <= '9'; };
    size_t i = 0, j = 0;
    while (i < a.size() && j < b.size()) {
        if (is_digit(a[i]) && is_digit(b[j])) {
            size_t i0 = i, j0 = j;
            while (i0 < a.size() && a[i0] == '0') ++i0;
            while (j0 < b.size() && b[j0] == '0') ++j0;
            size_t i1 = i0, j1 = j0;
            while (i1 < a.size() && is_digit(a[i1])) ++i1;
            while (j1 < b.size() && is_digit(b[j1])) ++j1;
            if (i1 - i0 != j1 - j0) return i1 - i0 < j1 - j0;
            const int cmp = a.compare(i0, i1 - i0, b, j0, j1 - j0);
            if (cmp != 0) return cmp < 0;
            i = i1;
            j = j1;
        } else {
            if (a[i] != b[j]) return (unsigned char)a[i] < (unsigned char)b[j];
            ++i;
            ++j;
        }
    }
    if ((a.size() - i) != (b.size() - j)) return a.size() - i < b.size() - j;
    return a < b;  // equal up to leading zeros: any strict, consistent order
}

std::string dataset_subfolder(const std::string& dataset_path, const std::string& option, const char* default_name, const char* what) {
    if (option == "none") return "";
    std::error_code ec;
    if (option != "auto" && !option.empty()) {
        if (!std::filesystem::is_directory(option, ec))
            throw Error(Status::io_error, fmt::format("{}: {} folder not found", option, what));
        return option;
    }
    std::filesystem::path root(dataset_path);
    if (!std::filesystem::is_directory(root, ec)) root = root.parent_path();
    const std::filesystem::path candidate = root / default_name;
    return std::filesystem::is_directory(candidate, ec) ? candidate.string() : std::string();
}

uint64_t view_bytes(const View& v) {
    uint64_t b = v.image.data.size() + v.depth_prior.data.size() * sizeof(float) + v.geometry_features.data.size() * sizeof(float);
    if (v.language) {
        b += v.language->rows.size() * sizeof(float);
        for (const auto& level : v.language->levels) b += level.data.size() * sizeof(int32_t);
    }
    return b;
}

uint64_t dataset_bytes(const Dataset& d) {
    uint64_t b = 0;
    for (const auto* views : {&d.train, &d.test})
        for (const View& v : *views) b += view_bytes(v);
    return b;
}

uint64_t dataset_memory_budget(const DatasetOptions& options) {
    if (options.memory_budget_bytes > 0) return options.memory_budget_bytes;
    return uint64_t(double(memory_info().available_bytes) * 0.8);
}

void parallel_load(size_t n, const std::function<uint64_t(size_t)>& load, const LoadProgress& progress, const LoadBudget* budget) {
    std::vector<std::exception_ptr> errors(n);
    std::atomic<bool> failed{false};
    std::mutex progress_mutex;
    size_t done = 0, charged = 0;
    uint64_t pass_bytes = 0;
    parallel_for(n, [&](size_t i, int) {
        if (failed.load(std::memory_order_relaxed)) return;
        try {
            const uint64_t bytes = load(i);
            std::lock_guard<std::mutex> lock(progress_mutex);
            pass_bytes += bytes;
            ++charged;
            // The whole pass at the average size so far: fails after the first item when the
            // items are uniformly too big, instead of after filling memory.
            const uint64_t projected = budget ? budget->held + uint64_t(double(pass_bytes) / double(charged) * double(n)) : 0;
            if (budget && budget->limit > 0 && projected > budget->limit)
                throw Error(Status::out_of_memory,
                            fmt::format("{}: the dataset would take about {} in memory ({} {} at about {} each{}), more than the "
                                        "budget of {}: load smaller images (--downscale N, --max-width W), or raise "
                                        "memory_budget_bytes",
                                        budget->source, format_bytes(projected), n, budget->what,
                                        format_bytes(pass_bytes / charged),
                                        budget->held ? fmt::format(", on top of {} already loaded", format_bytes(budget->held)) : "",
                                        format_bytes(budget->limit)));
        } catch (...) {
            errors[i] = std::current_exception();
            failed = true;
            return;
        }
        if (progress) {
            std::lock_guard<std::mutex> lock(progress_mutex);
            try {
                progress(++done, n);
            } catch (...) {
                errors[i] = std::current_exception();
                failed = true;
            }
        }
    });
    for (auto& e : errors)
        if (e) std::rethrow_exception(e);
}

}  // namespace langsvr
