// SPDX-License-Identifier: Apache-2.0
#include "langsvr/viewer/scene_viewer.h"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <deque>
#include <filesystem>
#include <mutex>
#include <random>

#include "langsvr/render/rasterizer.h"
#include "langsvr/render/rasterizer_cuda.h"
#include "langsvr/render/scene_render.h"
#include "langsvr/util/files.h"
#include "langsvr/util/parallel.h"

namespace langsvr::viewer {

namespace fs = std::filesystem;

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDefaultFovDegrees = 50.0;
/// Pixels whose opacity is below this show the viewer's background in the geometry channels.
constexpr float kMinShownOpacity = 0.05f;
constexpr std::array<uint8_t, 3> kBoxColor{255, 220, 0};
constexpr float kBackgroundGray = 0.12f;

double milliseconds_since(std::chrono::steady_clock::time_point start) {
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
}

/// The value at fraction q of the sorted values (nearest rank); values must be non-empty.
float quantile(std::vector<float> values, double q) {
    const size_t k = std::min(values.size() - 1, size_t(q * double(values.size() - 1) + 0.5));
    std::nth_element(values.begin(), values.begin() + long(k), values.end());
    return values[k];
}

/// Blends a colour image over the viewer's background by per-pixel opacity.
Image8 over_background(const Image8& color, const std::vector<float>& opacity) {
    Image8 out = color;
    const float bg = 255.0f * kBackgroundGray;
    parallel_for(opacity.size(), [&](size_t p, int) {
        const float a = opacity[p] < kMinShownOpacity ? 0.0f : std::min(1.0f, opacity[p]);
        for (int c = 0; c < 3; ++c) {
            uint8_t& v = out.data[p * 3 + size_t(c)];
            v = uint8_t(std::lround(a * float(v) + (1.0f - a) * bg));
        }
    }, 16384);
    return out;
}

}  // namespace

Channel parse_channel(const std::string& name) {
    for (Channel c : {Channel::rgb, Channel::depth, Channel::normal, Channel::confidence, Channel::relevancy})
        if (name == channel_name(c)) return c;
    throw Error(Status::invalid_argument,
                fmt::format("unknown channel '{}' (use rgb, depth, normal, confidence or relevancy)", name));
}

const char* channel_name(Channel channel) {
    switch (channel) {
        case Channel::rgb: return "rgb";
        case Channel::depth: return "depth";
        case Channel::normal: return "normal";
        case Channel::confidence: return "confidence";
        case Channel::relevancy: return "relevancy";
    }
    return "?";
}

struct SceneViewer::Impl {
    Scene scene;
    ViewerOptions options;
    raster::RenderSettings settings;
    std::unique_ptr<TextEncoder> encoder;  // created on the first query

    // The GPU backend: one resident copy of the scene whose 1-channel "feature" is the relevancy
    // of the query last rendered (relevancy_text), so a relevancy frame is one ordinary pass.
    std::unique_ptr<raster::CudaRasterizer> gpu;
    std::string gpu_relevancy_text;
    std::mutex gpu_mutex;

    std::mutex query_mutex;  // guards encoder and cache
    std::deque<std::shared_ptr<const QueryAnswer>> cache;

    std::string backend_name;

    /// The scene's up direction: +z without cameras; otherwise the mean of the stored cameras'
    /// up axes (image rows run down camera +y, so a camera's up is its -y axis; one
    /// inward-looking camera alone is tilted).
    Vec3d world_up() const {
        Vec3d sum{};
        for (const SceneCamera& c : scene.cameras) sum = sum + c.camera.to_world_direction({0, -1, 0});
        if (norm(sum) > 1e-6) return normalized(sum);
        return scene.cameras.empty() ? Vec3d{0, 0, 1} : scene.cameras.front().camera.to_world_direction({0, -1, 0});
    }

    raster::SceneParams<float> params_with_feature(const float* feature, int dim) const {
        raster::SceneParams<float> p = params_of(scene.voxels);
        p.feature = feature;
        p.feature_dim = dim;
        return p;
    }
};

SceneViewer::SceneViewer(Scene scene, ViewerOptions options) : m(std::make_unique<Impl>()) {
    scene.check_invariants();
    m->scene = std::move(scene);
    m->options = std::move(options);
    m->options.query.camera.reset();
    m->settings = render_settings_for(m->scene.voxels);
    const std::string& backend = m->options.backend;
    if (backend != "auto" && backend != "cpu" && backend != "cuda")
        throw Error(Status::invalid_argument, fmt::format("viewer backend '{}' is not auto, cpu or cuda", backend));
    std::string reason;
    m->backend_name = fmt::format("CPU, {} threads", num_threads());
    if (backend == "cuda" || (backend == "auto" && raster::cuda_device_available(&reason))) {
        try {
            m->gpu = std::make_unique<raster::CudaRasterizer>(0);  // throws Error(unsupported) with the reason
            const std::vector<float> no_relevancy(m->scene.voxels.num_voxels(), 0.0f);
            m->gpu->upload(m->scene.voxels.grid, m->params_with_feature(no_relevancy.data(), 1));
            m->backend_name = "CUDA: " + raster::cuda_device_description(0);
        } catch (const Error& e) {
            if (backend == "cuda") throw;
            // "auto": a GPU that cannot hold the scene (memory, size) leaves the CPU.
            m->gpu.reset();
            m->backend_name += fmt::format(" (the GPU could not be used: {})", e.what());
        }
    }
    // The cache holds per-voxel arrays (relevancy, mask, instance: 9 bytes a voxel per answer):
    // at most about 512 MiB of them.
    const size_t per_answer = std::max<size_t>(1, m->scene.voxels.num_voxels() * 9);
    m->options.query_cache = std::clamp<size_t>(std::min(m->options.query_cache, (size_t(512) << 20) / per_answer), 1, 1024);
}

SceneViewer::~SceneViewer() = default;

const Scene& SceneViewer::scene() const { return m->scene; }
std::string SceneViewer::backend_name() const { return m->backend_name; }
bool SceneViewer::has_language() const { return m->scene.language.has_value(); }

Camera SceneViewer::default_camera(int width, int height) const {
    const VoxelScene& v = m->scene.voxels;
    const Vec3d target = v.inside_center;
    Vec3d eye = m->scene.cameras.empty() ? target + Vec3d{0.0, -1.6, 0.9} * v.inside_extent : m->scene.cameras.front().camera.position;
    if (norm(eye - target) < 1e-9) eye = target + Vec3d{0, 0, 1} * v.inside_extent;
    return Camera::look_at(eye, target, m->world_up(), width, height, kDefaultFovDegrees * kPi / 180.0);
}

nlohmann::json SceneViewer::info() const {
    const VoxelScene& v = m->scene.voxels;
    const double h = 0.5 * v.inside_extent;
    const Vec3d c = v.inside_center;
    const Camera cam = default_camera(64, 64);
    const Vec3d up = m->world_up();
    nlohmann::json channels = {"rgb", "depth", "normal"};
    if (has_language()) {
        channels.push_back("confidence");
        channels.push_back("relevancy");
    }
    nlohmann::json cameras = nlohmann::json::array();
    for (const SceneCamera& sc : m->scene.cameras)
        cameras.push_back({{"name", sc.name}, {"split", sc.split}, {"eye", {sc.camera.position.x, sc.camera.position.y, sc.camera.position.z}}});
    return {
        {"voxels", v.num_voxels()},
        {"unbounded", v.unbounded},
        {"bounds", {{"min", {c.x - h, c.y - h, c.z - h}}, {"max", {c.x + h, c.y + h, c.z + h}}}},
        {"backend", m->backend_name},
        {"channels", channels},
        {"language", has_language()},
        {"text_encoder", has_language() ? m->scene.language->text_encoder.kind : ""},
        {"cameras", cameras},
        {"default_view",
         {{"target", {c.x, c.y, c.z}},
          {"eye", {cam.position.x, cam.position.y, cam.position.z}},
          {"up", {up.x, up.y, up.z}},
          {"fov_x_degrees", kDefaultFovDegrees}}},
    };
}

std::shared_ptr<const QueryAnswer> SceneViewer::query(const std::string& text) {
    if (!has_language())
        throw Error(Status::invalid_argument, "this scene has no language features (it was trained RGB-only), so it cannot be queried");
    if (text.empty()) throw Error(Status::invalid_argument, "the query text is empty");
    std::lock_guard<std::mutex> lock(m->query_mutex);
    for (auto it = m->cache.begin(); it != m->cache.end(); ++it) {
        if ((*it)->text != text) continue;
        std::shared_ptr<const QueryAnswer> hit = *it;
        m->cache.erase(it);
        m->cache.push_front(hit);
        return hit;
    }
    const auto start = std::chrono::steady_clock::now();
    if (!m->encoder) m->encoder = make_text_encoder(m->scene.language->text_encoder, m->options.text);
    auto answer = std::make_shared<QueryAnswer>();
    answer->text = text;
    answer->result = query::query_scene(m->scene, query::embed_text(*m->encoder, text), m->options.query);
    // The heat scale tops out at the highest peak of any instance (instance 0 is the largest
    // group, not necessarily the brightest).
    if (!answer->result.instances.empty()) {
        float peak = 0.0f;
        for (const query::QueryInstance& q : answer->result.instances) peak = std::max(peak, q.peak_relevancy);
        answer->display_high = std::max(answer->display_low + 1e-3f, peak);
    }
    answer->milliseconds = milliseconds_since(start);
    m->cache.push_front(answer);
    while (m->cache.size() > m->options.query_cache) m->cache.pop_back();
    return answer;
}

Frame SceneViewer::render(const FrameRequest& request) {
    const auto start = std::chrono::steady_clock::now();
    const Camera& cam = request.camera;
    validate_camera(cam, "viewer camera");
    std::shared_ptr<const QueryAnswer> answer;
    if (!request.query.empty()) answer = query(request.query);
    if (request.channel == Channel::relevancy && !answer)
        throw Error(Status::invalid_argument, "the relevancy view needs a query text");
    if ((request.channel == Channel::confidence || request.channel == Channel::relevancy) && !has_language())
        throw Error(Status::invalid_argument, fmt::format("the {} view needs a scene with language features", channel_name(request.channel)));

    uint32_t channels = raster::channel_rgb;
    switch (request.channel) {
        case Channel::rgb: break;
        case Channel::depth: channels = raster::channel_depth; break;
        case Channel::normal: channels = raster::channel_normal; break;
        case Channel::confidence: channels = raster::channel_confidence; break;
        case Channel::relevancy: channels |= raster::channel_feature; break;
    }
    const bool relevancy = request.channel == Channel::relevancy;
    raster::RenderResult<float> r;
    const auto render_start = std::chrono::steady_clock::now();
    if (m->gpu) {
        std::lock_guard<std::mutex> lock(m->gpu_mutex);
        if (relevancy && m->gpu_relevancy_text != answer->text) {
            raster::SceneParams<float> p{};
            p.feature = answer->result.voxel_relevancy.data();
            p.feature_dim = 1;
            m->gpu->update_params(p);
            m->gpu_relevancy_text = answer->text;
        }
        m->gpu->render_forward(cam, m->settings, channels);
        m->gpu->download(r);
    } else {
        const float* feature = relevancy ? answer->result.voxel_relevancy.data() : nullptr;
        raster::render_forward(m->scene.voxels.grid, m->params_with_feature(feature, relevancy ? 1 : 0), cam, m->settings, channels, r);
    }
    Frame frame;
    frame.render_ms = milliseconds_since(render_start);

    const size_t pixels = size_t(cam.width) * size_t(cam.height);
    // Per-pixel work runs over the threads in blocks (kPixelBlock): a 1280x720 frame is 0.9 M pixels.
    constexpr size_t kPixelBlock = 16384;
    std::vector<float> opacity(pixels);
    parallel_for(pixels, [&](size_t p, int) { opacity[p] = 1.0f - r.transmittance[p]; }, kPixelBlock);
    ImageF values(cam.width, cam.height, 1);
    switch (request.channel) {
        case Channel::rgb: {
            ImageF rgb(cam.width, cam.height, 3);
            rgb.data = std::move(r.rgb);
            frame.image = to_image8(rgb);
            break;
        }
        case Channel::relevancy: {
            ImageF rgb(cam.width, cam.height, 3);
            rgb.data = std::move(r.rgb);
            // The composited relevancy over the opacity is the mean relevancy of what the ray hit.
            const float lo = answer->display_low, hi = answer->display_high;
            parallel_for(pixels, [&](size_t p, int) {
                const float mean = opacity[p] > kMinShownOpacity ? r.feature[p] / opacity[p] : lo;
                values.data[p] = std::clamp((mean - lo) / (hi - lo), 0.0f, 1.0f);
            }, kPixelBlock);
            frame.image = overlay_heat(to_image8(rgb), values);
            break;
        }
        case Channel::depth: {
            // Expected depth over the opacity, coloured between the 2nd and 98th percentiles of
            // the visible pixels, so the colours follow the view.
            std::vector<float> visible;
            for (size_t p = 0; p < pixels; ++p) {
                values.data[p] = opacity[p] > kMinShownOpacity ? r.depth[p] / opacity[p] : 0.0f;
                if (opacity[p] > 0.5f && std::isfinite(values.data[p])) visible.push_back(values.data[p]);
            }
            const float lo = visible.empty() ? 0.0f : quantile(visible, 0.02);
            const float hi = visible.empty() ? 1.0f : std::max(lo + 1e-6f, quantile(visible, 0.98));
            frame.image = over_background(colorize(values, lo, hi), opacity);
            break;
        }
        case Channel::normal: {
            Image8 img(cam.width, cam.height, 3);
            parallel_for(pixels, [&](size_t p, int) {
                const float a = std::max(opacity[p], 1e-6f);
                for (int c = 0; c < 3; ++c)
                    img.data[p * 3 + size_t(c)] = uint8_t(std::lround(255.0f * std::clamp(0.5f + 0.5f * r.normal[p * 3 + size_t(c)] / a, 0.0f, 1.0f)));
            }, kPixelBlock);
            frame.image = over_background(img, opacity);
            break;
        }
        case Channel::confidence: {
            // sigmoid of the composited raw confidence, as the C ABI reports it.
            parallel_for(pixels, [&](size_t p, int) { values.data[p] = 1.0f / (1.0f + std::exp(-r.confidence[p])); }, kPixelBlock);
            frame.image = over_background(colorize(values, 0.0f, 1.0f), opacity);
            break;
        }
    }
    if (answer && request.draw_box && !answer->result.instances.empty()) {
        const query::QueryInstance& best = answer->result.instances.front();
        draw_world_box(frame.image, cam, best.box_min, best.box_max, kBoxColor);
    }
    frame.total_ms = milliseconds_since(start);
    return frame;
}

std::vector<uint8_t> SceneViewer::export_matches(const std::string& text, const std::string& format) {
    if (format != "ply" && format != "glb")
        throw Error(Status::invalid_argument, fmt::format("export format '{}' is not ply or glb", format));
    const std::shared_ptr<const QueryAnswer> answer = query(text);
    // The exporters write files (atomically); a private temporary one is read back and removed.
    std::random_device rd;
    const fs::path path = fs::temp_directory_path() / fmt::format("langsvr-export-{:016x}.{}", (uint64_t(rd()) << 32) ^ rd(), format);
    try {
        query::write_query_voxels(path.string(), m->scene, answer->result);
        std::vector<uint8_t> bytes = read_file_bytes(path.string());
        std::error_code ec;
        fs::remove(path, ec);
        return bytes;
    } catch (...) {
        std::error_code ec;
        fs::remove(path, ec);
        throw;
    }
}

nlohmann::json to_json(const QueryAnswer& answer) {
    size_t matched = 0;
    for (uint8_t v : answer.result.voxel_mask) matched += v;
    nlohmann::json instances = nlohmann::json::array();
    for (const query::QueryInstance& q : answer.result.instances)
        instances.push_back({{"box_min", {q.box_min.x, q.box_min.y, q.box_min.z}},
                             {"box_max", {q.box_max.x, q.box_max.y, q.box_max.z}},
                             {"center", {q.center.x, q.center.y, q.center.z}},
                             {"voxels", q.voxels},
                             {"peak_relevancy", q.peak_relevancy}});
    return {{"text", answer.text}, {"matched_voxels", matched}, {"milliseconds", answer.milliseconds}, {"instances", instances}};
}

void draw_world_box(Image8& image, const Camera& camera, const Vec3d& box_min, const Vec3d& box_max,
                    const std::array<uint8_t, 3>& color, int thickness) {
    if (image.channels != 3 || image.width != camera.width || image.height != camera.height)
        throw Error(Status::invalid_argument, "draw_world_box: the image must be RGB of the camera's size");
    auto corner = [&](int i) {
        return Vec3d{(i & 1) ? box_max.x : box_min.x, (i & 2) ? box_max.y : box_min.y, (i & 4) ? box_max.z : box_min.z};
    };
    const double near = 1e-3;
    auto plot = [&](double u, double v) {
        const int x0 = int(std::floor(u)) - thickness / 2, y0 = int(std::floor(v)) - thickness / 2;
        for (int y = y0; y < y0 + thickness; ++y)
            for (int x = x0; x < x0 + thickness; ++x) {
                if (x < 0 || y < 0 || x >= image.width || y >= image.height) continue;
                uint8_t* px = &image.data[(size_t(y) * size_t(image.width) + size_t(x)) * 3];
                px[0] = color[0], px[1] = color[1], px[2] = color[2];
            }
    };
    for (int a = 0; a < 8; ++a)
        for (int bit = 1; bit < 8; bit <<= 1) {
            if (a & bit) continue;  // each edge once, from its lower corner
            Vec3d p = camera.to_camera(corner(a)), q = camera.to_camera(corner(a | bit));
            if (p.z < near && q.z < near) continue;
            // Clip the segment at the near plane so the projection stays finite.
            if (p.z < near) p = p + (q - p) * ((near - p.z) / (q.z - p.z));
            if (q.z < near) q = q + (p - q) * ((near - q.z) / (p.z - q.z));
            double pu = camera.fx * p.x / p.z + camera.cx, pv = camera.fy * p.y / p.z + camera.cy;
            double du = camera.fx * q.x / q.z + camera.cx - pu, dv = camera.fy * q.y / q.z + camera.cy - pv;
            // Liang-Barsky: keep the part of the segment inside the image (plus the line's width).
            double t0 = 0, t1 = 1;
            const double lo_u = -thickness, hi_u = image.width + thickness, lo_v = -thickness, hi_v = image.height + thickness;
            auto clip = [&](double denom, double num) {  // keeps t where denom * t <= num
                if (denom == 0) return num >= 0;
                const double t = num / denom;
                if (denom > 0) t1 = std::min(t1, t);
                else t0 = std::max(t0, t);
                return t0 <= t1;
            };
            if (!clip(-du, pu - lo_u) || !clip(du, hi_u - pu) || !clip(-dv, pv - lo_v) || !clip(dv, hi_v - pv)) continue;
            const double su = pu + t0 * du, sv = pv + t0 * dv;
            du *= t1 - t0;
            dv *= t1 - t0;
            const int steps = int(std::max(std::abs(du), std::abs(dv))) + 1;
            for (int s = 0; s <= steps; ++s) plot(su + du * s / steps, sv + dv * s / steps);
        }
}

}  // namespace langsvr::viewer
