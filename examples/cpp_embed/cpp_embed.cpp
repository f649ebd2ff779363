// SPDX-License-Identifier: Apache-2.0
// cpp_embed: how a C++ engine embeds a langsvr scene, through the header-only langsvr.hpp.
//
//     cpp_embed <scene.lsvr | synth[:SEED]> "<text>" [--frames N] [--size WxH] [--out DIR]
//               [--iterations N] [--save FILE.lsvr]
//
// A tiny host application: the Engine owns a Scene and its own RGB framebuffer, orbits a camera
// around the scene for N frames (rendering straight into the framebuffer, no per-frame
// allocation), answers the text query once, and marks the object's box centre in every frame it is
// visible in. Frames are written as binary PPM (DIR/frame_000.ppm, ...). Given a dataset instead of
// a .lsvr file ("synth" is the built-in procedural room), it trains a small scene first (and
// --save writes it out, for c_query or a later run).
#include <langsvr/langsvr.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace api = langsvr::api;

constexpr double kPi = 3.14159265358979323846;

namespace {

/// The engine's framebuffer: linear RGB floats, as langsvr renders them, plus the camera of the frame.
struct Framebuffer {
    int32_t width = 0, height = 0;
    std::vector<float> rgb;  // [height, width, 3]

    void resize(int32_t w, int32_t h) {
        width = w;
        height = h;
        rgb.assign(std::size_t(w) * std::size_t(h) * 3, 0.0f);
    }
    void put(int32_t x, int32_t y, float r, float g, float b) {
        if (x < 0 || y < 0 || x >= width || y >= height) return;
        float* p = &rgb[(std::size_t(y) * std::size_t(width) + std::size_t(x)) * 3];
        p[0] = r, p[1] = g, p[2] = b;
    }
    bool write_ppm(const std::string& path) const {
        std::ofstream f(path, std::ios::binary);
        f << "P6\n" << width << ' ' << height << "\n255\n";
        for (float v : rgb) f.put(char(std::lround(std::clamp(v, 0.0f, 1.0f) * 255.0f)));
        return bool(f);
    }
};

/// Where world point `p` lands in `cam`'s image, if in front of it and inside the frame.
std::optional<std::pair<int32_t, int32_t>> project(const api::Camera& cam, const api::Vec3& p) {
    const double q[3] = {p[0] - cam.position[0], p[1] - cam.position[1], p[2] - cam.position[2]};
    const double* R = cam.rotation;  // camera-to-world: world-to-camera is its transpose
    const double x = R[0] * q[0] + R[3] * q[1] + R[6] * q[2];
    const double y = R[1] * q[0] + R[4] * q[1] + R[7] * q[2];
    const double z = R[2] * q[0] + R[5] * q[1] + R[8] * q[2];
    if (z <= 1e-6) return std::nullopt;
    const double u = cam.fx * x / z + cam.cx, v = cam.fy * y / z + cam.cy;
    if (u < 0 || v < 0 || u >= cam.width || v >= cam.height) return std::nullopt;
    return std::make_pair(int32_t(u), int32_t(v));
}

struct Settings {
    std::string scene;
    std::string text;
    int frames = 8;
    int32_t width = 160, height = 120;
    std::string out = ".";
    int iterations = 300;
    std::string save;
};

/// The host application: one scene, one framebuffer, an orbiting camera.
class Engine {
public:
    explicit Engine(const Settings& s) : m_settings(s), m_context(api::Context::create()) {
        std::cout << "langsvr " << api::version_string() << ", backend: " << m_context.backend_name() << "\n";
        if (!api::library_matches_headers())
            std::cerr << "warning: langsvr.hpp is " LANGSVR_VERSION_STRING ", the library " << api::version_string()
                      << "\n";
        const std::string& spec = s.scene;
        if (spec.size() > 5 && spec.compare(spec.size() - 5, 5, ".lsvr") == 0) {
            m_scene = m_context.load(spec);
        } else {
            api::TrainOptions t;
            t.iterations = s.iterations;
            t.synth_views = 12;
            t.synth_width = t.synth_height = 64;
            t.progress_every = std::max(1, s.iterations / 5);
            t.on_progress = [](const langsvr_progress& p) {
                if (std::strcmp(p.stage, "training") == 0)
                    std::printf("  train %d/%d  psnr %.2f  voxels %llu%s%s\n", p.iteration, p.total, p.psnr,
                                static_cast<unsigned long long>(p.voxels), *p.event ? "  " : "", p.event);
                return true;  // false would cancel
            };
            std::cout << "training " << spec << " for " << s.iterations << " iterations\n";
            m_scene = m_context.train(spec, t);
        }
        if (!s.save.empty()) {
            m_scene.save(s.save);
            std::cout << "saved " << s.save << "\n";
        }
        const langsvr_scene_info info = m_scene.info();
        std::printf("scene: %llu voxels, bounds [%.2f %.2f %.2f] .. [%.2f %.2f %.2f], %d cameras\n",
                    static_cast<unsigned long long>(info.num_voxels), info.bounds_min[0], info.bounds_min[1],
                    info.bounds_min[2], info.bounds_max[0], info.bounds_max[1], info.bounds_max[2], info.num_cameras);
        plan_orbit(info);
        m_framebuffer.resize(s.width, s.height);
    }

    /// Answers the query once; the frames then mark where the object is.
    void ask(const std::string& text) {
        // The query is made for the first frame's camera, so it also yields a 2D answer there.
        const api::Camera first = orbit_camera(0);
        const api::QueryResult answer = m_scene.query(text, &first);
        m_target = answer.best_box();
        std::printf("query \"%s\": %d instance(s)\n", text.c_str(), answer.num_instances());
        if (m_target) {
            const api::Box& b = *m_target;
            std::printf("  the object is at (%.3f, %.3f, %.3f), box [%.3f %.3f %.3f] .. [%.3f %.3f %.3f]\n",
                        b.center[0], b.center[1], b.center[2], b.min[0], b.min[1], b.min[2], b.max[0], b.max[1],
                        b.max[2]);
        } else {
            std::printf("  not found in 3D (no voxel passed the relevancy threshold)\n");
        }
        if (const auto px = answer.best_pixel())
            std::printf("  best pixel in frame 0: (%d, %d)\n", px->first, px->second);
    }

    /// The engine loop: update the camera, render into the framebuffer, draw the overlay, present.
    void run() {
        double total_ms = 0;
        for (int frame = 0; frame < m_settings.frames; ++frame) {
            const api::Camera cam = orbit_camera(frame);
            const auto t0 = std::chrono::steady_clock::now();
            langsvr_render_buffers buffers{};
            buffers.struct_size = sizeof buffers;
            buffers.channels = LANGSVR_CHANNEL_RGB;
            buffers.rgb = m_framebuffer.rgb.data();
            m_scene.render_into(cam, buffers);
            const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
            total_ms += ms;
            std::string overlay;
            if (m_target) {
                if (const auto px = project(cam, m_target->center)) {
                    draw_marker(px->first, px->second);
                    overlay = "  object at pixel (" + std::to_string(px->first) + ", " +
                              std::to_string(px->second) + ")";
                } else {
                    overlay = "  object out of view";
                }
            }
            char name[64];
            std::snprintf(name, sizeof name, "/frame_%03d.ppm", frame);
            const std::string path = m_settings.out + name;
            if (!m_framebuffer.write_ppm(path)) throw std::runtime_error("cannot write " + path);
            std::printf("frame %d: %.1f ms -> %s%s\n", frame, ms, path.c_str(), overlay.c_str());
        }
        if (m_settings.frames > 0) std::printf("%.1f ms per frame on average\n", total_ms / m_settings.frames);
    }

private:
    /// An orbit around the bounds' centre, about world +z; at the first stored camera's distance and
    /// height when the scene has cameras (a room is seen from inside), else from outside the bounds.
    void plan_orbit(const langsvr_scene_info& info) {
        for (int i = 0; i < 3; ++i) m_center[i] = 0.5 * (info.bounds_min[i] + info.bounds_max[i]);
        const double extent = std::max({info.bounds_max[0] - info.bounds_min[0],
                                        info.bounds_max[1] - info.bounds_min[1],
                                        info.bounds_max[2] - info.bounds_min[2]});
        m_radius = 1.2 * extent;
        m_height = 0.5 * extent;
        m_phase = 0;
        if (info.num_cameras > 0) {
            const api::Camera c = m_scene.camera(0);
            const double dx = c.position[0] - m_center[0], dy = c.position[1] - m_center[1];
            m_radius = std::max(1e-3, std::sqrt(dx * dx + dy * dy));
            m_height = c.position[2] - m_center[2];
            m_phase = std::atan2(dy, dx);
        }
    }
    api::Camera orbit_camera(int frame) const {
        const double a = m_phase + 2.0 * kPi * frame / std::max(1, m_settings.frames);
        const api::Vec3 eye = {m_center[0] + m_radius * std::cos(a), m_center[1] + m_radius * std::sin(a),
                               m_center[2] + m_height};
        return api::Camera::look_at(eye, m_center, {0, 0, 1}, m_settings.width, m_settings.height, 70.0);
    }
    void draw_marker(int32_t x, int32_t y) {
        for (int d = -4; d <= 4; ++d) {
            m_framebuffer.put(x + d, y, 0.0f, 1.0f, 0.0f);
            m_framebuffer.put(x, y + d, 0.0f, 1.0f, 0.0f);
        }
    }

    Settings m_settings;
    api::Context m_context;
    api::Scene m_scene;
    Framebuffer m_framebuffer;
    api::Vec3 m_center{};
    double m_radius = 1, m_height = 0, m_phase = 0;
    std::optional<api::Box> m_target;
};

int usage(const char* argv0) {
    std::fprintf(stderr,
                 "usage: %s <scene.lsvr | synth[:SEED]> \"<text>\" [--frames N] [--size WxH] [--out DIR] "
                 "[--iterations N] [--save FILE.lsvr]\n",
                 argv0);
    return 2;
}

}  // namespace

int main(int argc, char** argv) {
    Settings s;
    std::vector<std::string> positional;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        const bool has_value = i + 1 < argc;
        if (a == "--frames" && has_value) {
            s.frames = std::atoi(argv[++i]);
        } else if (a == "--size" && has_value) {
            if (std::sscanf(argv[++i], "%dx%d", &s.width, &s.height) != 2) return usage(argv[0]);
        } else if (a == "--out" && has_value) {
            s.out = argv[++i];
        } else if (a == "--iterations" && has_value) {
            s.iterations = std::atoi(argv[++i]);
        } else if (a == "--save" && has_value) {
            s.save = argv[++i];
        } else if (!a.empty() && a[0] == '-') {
            return usage(argv[0]);
        } else {
            positional.push_back(a);
        }
    }
    if (positional.size() != 2 || s.frames < 0 || s.width <= 0 || s.height <= 0) return usage(argv[0]);
    s.scene = positional[0];
    s.text = positional[1];
    try {
        Engine engine(s);
        engine.ask(s.text);
        engine.run();
        return 0;
    } catch (const api::Error& e) {
        std::fprintf(stderr, "cpp_embed: %s: %s\n", e.status_name(), e.what());
    } catch (const std::exception& e) {
        std::fprintf(stderr, "cpp_embed: %s\n", e.what());
    }
    return 1;
}
