// SPDX-License-Identifier: Apache-2.0
// NeRF-synthetic / instant-ngp transforms*.json loader.
#include "langsvr/io/transforms_json.h"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <numbers>
#include <optional>

#include "langsvr/common.h"
#include "langsvr/util/files.h"

namespace langsvr {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

bool is_file(const fs::path& p) {
    std::error_code ec;
    return fs::is_regular_file(p, ec);
}

// One frame as parsed, with its image found on disk.
struct FrameSpec {
    TransformsFrame frame;
    std::string image_path;  // resolved on disk
    std::string what;        // "<json>: frame <i> (<file_path>)" for messages
};

// One file's frames with their images.
struct FileSpec {
    TransformsFile file;
    std::vector<FrameSpec> frames;
};

std::string frame_what(const std::string& json_path, size_t index, const std::string& file_path) {
    return fmt::format("{}: frame {} ({})", json_path, index, file_path);
}

// A camera made from a file's values that fails validate_camera means a malformed file:
// format_error, not the invalid_argument that a caller's bad camera gets.
void validate_file_camera(const Camera& c, const std::string& what) {
    try {
        validate_camera(c, what);
    } catch (const Error& e) {
        throw Error(Status::format_error, e.what());
    }
}

std::optional<double> number(const json& obj, const char* key, const std::string& what) {
    if (!obj.is_object()) return std::nullopt;
    const auto it = obj.find(key);
    if (it == obj.end() || it->is_null()) return std::nullopt;
    if (!it->is_number()) throw Error(Status::format_error, fmt::format("{}: '{}' must be a number", what, key));
    return it->get<double>();
}

// Frame value if present, else the file's top-level value.
std::optional<double> lookup(const json& frame, const json& top, const char* key, const std::string& frame_what,
                             const std::string& file_what) {
    if (auto v = number(frame, key, frame_what)) return v;
    return number(top, key, file_what);
}

int image_dimension(std::optional<double> v, const char* key, const std::string& what) {
    if (!v) return 0;
    if (!std::isfinite(*v) || *v < 1 || *v > 65535 || std::abs(*v - std::round(*v)) > 1e-6)
        throw Error(Status::format_error, fmt::format("{}: '{}' = {} is not a valid image size", what, key, *v));
    return int(std::lround(*v));
}

std::string resolve_image(const fs::path& base, const std::string& file_path, const std::string& what) {
    const fs::path p = base / file_path;
    if (is_file(p)) return p.string();
    // NeRF-synthetic stores "./train/r_0" without an extension.
    static const char* const kExts[] = {".png", ".jpg", ".jpeg", ".PNG", ".JPG", ".JPEG"};
    for (const char* ext : kExts) {
        fs::path q = p;
        q += ext;
        if (is_file(q)) return q.string();
    }
    throw Error(Status::io_error,
                fmt::format("{}: image file not found: {} (also tried .png, .jpg, .jpeg, .PNG, .JPG, .JPEG)", what, p.string()));
}

TransformsFile parse_json(const std::string& text, const std::string& json_path) {
    json doc;
    try {
        doc = json::parse(text);
    } catch (const json::exception& e) {
        throw Error(Status::format_error, fmt::format("{}: invalid JSON: {}", json_path, e.what()));
    }
    if (!doc.is_object()) throw Error(Status::format_error, fmt::format("{}: expected a JSON object at the top level", json_path));
    const auto frames_it = doc.find("frames");
    if (frames_it == doc.end() || !frames_it->is_array())
        throw Error(Status::format_error, fmt::format("{}: missing 'frames' array", json_path));
    if (frames_it->empty()) throw Error(Status::format_error, fmt::format("{}: 'frames' is empty", json_path));

    TransformsFile spec;
    spec.nerf_synthetic = number(doc, "camera_angle_x", json_path).has_value() && !number(doc, "fl_x", json_path).has_value();
    if (const auto b = doc.find("langsvr_bounds"); b != doc.end()) {
        // Written by write_synth_dataset: a bounded scene (no background shells) in this cube.
        const std::string what = fmt::format("{}: 'langsvr_bounds'", json_path);
        const auto c = b->is_object() ? b->find("center") : b->end();
        const std::optional<double> r = number(*b, "radius", what);
        if (!b->is_object() || c == b->end() || !c->is_array() || c->size() != 3 || !(*c)[0].is_number() || !(*c)[1].is_number() ||
            !(*c)[2].is_number() || !r)
            throw Error(Status::format_error, fmt::format("{} must be {{\"center\": [x, y, z], \"radius\": r}}", what));
        SceneBounds sb;
        sb.center = {(*c)[0].get<double>(), (*c)[1].get<double>(), (*c)[2].get<double>()};
        sb.radius = *r;
        if (!std::isfinite(sb.center.x) || !std::isfinite(sb.center.y) || !std::isfinite(sb.center.z) || !std::isfinite(sb.radius) ||
            !(sb.radius > 0))
            throw Error(Status::format_error, fmt::format("{}: centre and radius must be finite, radius positive", what));
        spec.bounds = sb;
    }
    if (doc.contains("is_fisheye") && doc["is_fisheye"].is_boolean() && doc["is_fisheye"].get<bool>())
        throw Error(Status::unsupported, fmt::format("{}: fisheye cameras are not supported", json_path));
    if (doc.contains("camera_model") && doc["camera_model"].is_string()) {
        const std::string model = doc["camera_model"].get<std::string>();
        if (model.find("FISHEYE") != std::string::npos || model.find("EQUIRECT") != std::string::npos)
            throw Error(Status::unsupported, fmt::format("{}: camera model '{}' is not supported", json_path, model));
    }

    for (size_t i = 0; i < frames_it->size(); ++i) {
        const json& f = (*frames_it)[i];
        TransformsFrame fr;
        fr.index = i;
        const std::string index_what = fmt::format("{}: frame {}", json_path, i);
        if (!f.is_object()) throw Error(Status::format_error, fmt::format("{}: not a JSON object", index_what));
        const auto fp = f.find("file_path");
        if (fp == f.end() || !fp->is_string() || fp->get<std::string>().empty())
            throw Error(Status::format_error, fmt::format("{}: missing 'file_path'", index_what));
        fr.file_path = fp->get<std::string>();
        const std::string what = frame_what(json_path, i, fr.file_path);

        // Pose: 4x4 (or 3x4) camera-to-world in OpenGL axes (x right, y up, z backward).
        const auto tm = f.find("transform_matrix");
        if (tm == f.end()) throw Error(Status::format_error, fmt::format("{}: missing 'transform_matrix'", what));
        double m[3][4];
        bool ok = tm->is_array() && (tm->size() == 4 || tm->size() == 3);
        for (size_t r = 0; ok && r < 3; ++r) {
            const json& row = (*tm)[r];
            ok = row.is_array() && row.size() == 4;
            for (size_t c = 0; ok && c < 4; ++c) {
                ok = row[c].is_number();
                if (ok) m[r][c] = row[c].get<double>();
            }
        }
        if (!ok) throw Error(Status::format_error, fmt::format("{}: 'transform_matrix' must be a 4x4 array of numbers", what));
        // OpenCV axes (y down, z forward): negate the camera y and z columns.
        for (int r = 0; r < 3; ++r) {
            fr.pose.rotation[size_t(r * 3 + 0)] = m[r][0];
            fr.pose.rotation[size_t(r * 3 + 1)] = -m[r][1];
            fr.pose.rotation[size_t(r * 3 + 2)] = -m[r][2];
        }
        fr.pose.position = {m[0][3], m[1][3], m[2][3]};
        // Check the pose now, before any image is read; placeholder intrinsics pass the checks.
        Camera probe = fr.pose;
        probe.width = probe.height = 1;
        probe.fx = probe.fy = 1;
        validate_file_camera(probe, what);

        fr.fl_x = lookup(f, doc, "fl_x", what, json_path);
        fr.fl_y = lookup(f, doc, "fl_y", what, json_path);
        fr.camera_angle_x = lookup(f, doc, "camera_angle_x", what, json_path);
        fr.camera_angle_y = lookup(f, doc, "camera_angle_y", what, json_path);
        // A frame's own focal of either kind wins over the file's.
        if (number(f, "camera_angle_x", what) && !number(f, "fl_x", what)) fr.fl_x.reset();
        if (number(f, "camera_angle_y", what) && !number(f, "fl_y", what)) fr.fl_y.reset();
        if (!fr.fl_x && !fr.camera_angle_x)
            throw Error(Status::format_error, fmt::format("{}: no focal length ('fl_x' or 'camera_angle_x')", what));
        for (const auto& v : {fr.fl_x, fr.fl_y, fr.camera_angle_x, fr.camera_angle_y})
            if (v && !(std::isfinite(*v) && *v > 0))
                throw Error(Status::format_error, fmt::format("{}: focal length / field of view must be positive and finite", what));
        for (const auto& v : {fr.camera_angle_x, fr.camera_angle_y})
            if (v && *v >= std::numbers::pi) throw Error(Status::format_error, fmt::format("{}: field of view must be below pi", what));
        fr.cx = lookup(f, doc, "cx", what, json_path);
        fr.cy = lookup(f, doc, "cy", what, json_path);
        fr.width = image_dimension(lookup(f, doc, "w", what, json_path), "w", what);
        fr.height = image_dimension(lookup(f, doc, "h", what, json_path), "h", what);
        fr.distortion.k1 = lookup(f, doc, "k1", what, json_path).value_or(0.0);
        fr.distortion.k2 = lookup(f, doc, "k2", what, json_path).value_or(0.0);
        fr.distortion.k3 = lookup(f, doc, "k3", what, json_path).value_or(0.0);
        fr.distortion.p1 = lookup(f, doc, "p1", what, json_path).value_or(0.0);
        fr.distortion.p2 = lookup(f, doc, "p2", what, json_path).value_or(0.0);
        for (double v : {fr.distortion.k1, fr.distortion.k2, fr.distortion.k3, fr.distortion.p1, fr.distortion.p2})
            if (!std::isfinite(v)) throw Error(Status::format_error, fmt::format("{}: distortion coefficients must be finite", what));
        spec.frames.push_back(std::move(fr));
    }
    std::stable_sort(spec.frames.begin(), spec.frames.end(),
                     [](const TransformsFrame& a, const TransformsFrame& b) { return natural_less(a.file_path, b.file_path); });
    return spec;
}

// Parses a file and finds each frame's image beside it.
FileSpec parse_file(const std::string& json_path) {
    FileSpec spec;
    spec.file = parse_transforms_json(read_file_text(json_path), json_path);
    const fs::path base = fs::path(json_path).parent_path();
    for (const TransformsFrame& f : spec.file.frames) {
        FrameSpec fr;
        fr.frame = f;
        fr.what = frame_what(json_path, f.index, f.file_path);
        fr.image_path = resolve_image(base, f.file_path, fr.what);
        spec.frames.push_back(std::move(fr));
    }
    return spec;
}

View load_frame(const FrameSpec& spec, const DatasetOptions& options, float background, bool& had_alpha) {
    const TransformsFrame& fr = spec.frame;
    Image8 image;
    try {
        image = read_image8(spec.image_path);
    } catch (const Error& e) {
        throw Error(e.status(), fmt::format("{}: {}", spec.what, e.what()));
    }
    if ((fr.width && image.width != fr.width) || (fr.height && image.height != fr.height))
        throw Error(Status::format_error, fmt::format("{}: image {} is {}x{} but the file says {}x{}", spec.what, spec.image_path,
                                                      image.width, image.height, fr.width ? fr.width : image.width,
                                                      fr.height ? fr.height : image.height));
    Camera cam = fr.pose;
    cam.width = image.width;
    cam.height = image.height;
    cam.fx = fr.fl_x ? *fr.fl_x : 0.5 * cam.width / std::tan(0.5 * *fr.camera_angle_x);
    if (fr.fl_y) cam.fy = *fr.fl_y;
    else if (fr.camera_angle_y) cam.fy = 0.5 * cam.height / std::tan(0.5 * *fr.camera_angle_y);
    else cam.fy = cam.fx;
    cam.cx = fr.cx.value_or(0.5 * cam.width);
    cam.cy = fr.cy.value_or(0.5 * cam.height);
    validate_file_camera(cam, spec.what);
    return make_view(fs::path(fr.file_path).stem().string(), std::move(image), cam, fr.distortion, options, background,
                     had_alpha);
}

}  // namespace

TransformsFile parse_transforms_json(const std::string& text, const std::string& source) { return parse_json(text, source); }

bool has_transforms_json(const std::string& folder) {
    return is_file(fs::path(folder) / "transforms.json") || is_file(fs::path(folder) / "transforms_train.json");
}

Dataset load_transforms_dataset(const std::string& path, const DatasetOptions& options, const LoadProgress& progress) {
    (void)scaled_size(1, 1, options);  // reject bad options before any work
    std::error_code ec;
    std::string train_file, test_file;
    if (fs::is_directory(path, ec)) {
        const fs::path dir(path);
        if (is_file(dir / "transforms_train.json")) {
            train_file = (dir / "transforms_train.json").string();
            if (is_file(dir / "transforms_test.json")) test_file = (dir / "transforms_test.json").string();
        } else if (is_file(dir / "transforms.json")) {
            train_file = (dir / "transforms.json").string();
        } else {
            throw Error(Status::io_error, fmt::format("{}: no transforms.json or transforms_train.json in this folder", path));
        }
    } else if (is_file(path)) {
        train_file = path;
        const fs::path p(path);
        if (p.filename() == "transforms_train.json" && is_file(p.parent_path() / "transforms_test.json"))
            test_file = (p.parent_path() / "transforms_test.json").string();
    } else {
        throw Error(Status::io_error, fmt::format("{}: file or folder not found", path));
    }

    FileSpec train = parse_file(train_file);
    FileSpec test;
    if (!test_file.empty()) test = parse_file(test_file);

    std::vector<const FrameSpec*> all;
    for (const auto& f : train.frames) all.push_back(&f);
    for (const auto& f : test.frames) all.push_back(&f);
    const float background = options.white_background ? 1.0f : 0.0f;
    std::vector<View> views(all.size());
    std::vector<char> alpha(all.size(), 0);
    const LoadBudget budget{path, dataset_memory_budget(options), 0, "images"};
    parallel_load(all.size(), [&](size_t i) {
        bool a = false;
        views[i] = load_frame(*all[i], options, background, a);
        alpha[i] = a;
        return view_bytes(views[i]);
    }, progress, &budget);

    Dataset ds;
    ds.source = path;
    std::vector<View> train_views(std::make_move_iterator(views.begin()),
                                  std::make_move_iterator(views.begin() + std::ptrdiff_t(train.frames.size())));
    if (test_file.empty()) {
        split_train_test(std::move(train_views), options.test_every, ds);
    } else {
        ds.train = std::move(train_views);
        ds.test.assign(std::make_move_iterator(views.begin() + std::ptrdiff_t(train.frames.size())),
                       std::make_move_iterator(views.end()));
    }
    if (std::any_of(alpha.begin(), alpha.end(), [](char a) { return a != 0; })) ds.background = background;
    if (train.file.bounds) {
        ds.unbounded = false;
        ds.bounds = *train.file.bounds;
    } else if (train.file.nerf_synthetic) {
        ds.unbounded = false;
        ds.bounds.center = {0, 0, 0};
        ds.bounds.radius = 1.5;
    } else {
        ds.unbounded = true;
        std::vector<Camera> cams;
        for (const auto& v : ds.train) cams.push_back(v.camera);
        for (const auto& v : ds.test) cams.push_back(v.camera);
        ds.bounds = bounds_from_cameras(cams);
    }
    return ds;
}

}  // namespace langsvr
