// SPDX-License-Identifier: Apache-2.0
// bench_viewer: the viewer's frame times (viewer/scene_viewer.h, what `langsvr serve` sends) on
// a trained scene along an orbit around its default view: RGB and relevancy frames (after one
// untimed query), render alone and the whole frame (render + colouring + box), plus the JPEG
// encoding the server adds; prints a table, writes JSON.
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "bench_common.h"
#include "langsvr/io/lsvr_file.h"
#include "langsvr/util/parallel.h"
#include "langsvr/viewer/scene_viewer.h"

using namespace langsvr;
using namespace langsvr::bench;

namespace {

constexpr const char* kUsage = R"(bench_viewer: time the viewer's frames of a trained scene

usage: bench_viewer --scene FILE.lsvr [options]

  --scene FILE       a scene file (scene.lsvr written by `langsvr train`)
  --width W          frame width (default 640)
  --height H         frame height (default 360)
  --frames N         frames timed per view kind, along an orbit (default 24)
  --query TEXT       the relevancy view's query (default "red ball")
  --backend B        auto, cpu or cuda (default auto)
  --threads N        CPU threads (sets LANGSVR_NUM_THREADS)
  --json PATH        result file (default bench_viewer.json), written atomically
)";

constexpr double kPi = 3.14159265358979323846;

struct Stats {
    double mean = 0, median = 0, p95 = 0;
    nlohmann::json to_json() const { return {{"mean_ms", mean}, {"median_ms", median}, {"p95_ms", p95}}; }
};

Stats stats_of(std::vector<double> ms) {
    std::sort(ms.begin(), ms.end());
    Stats s;
    for (double v : ms) s.mean += v / double(ms.size());
    s.median = ms[ms.size() / 2];
    s.p95 = ms[std::min(ms.size() - 1, size_t(std::ceil(0.95 * double(ms.size()))) - 1)];
    return s;
}

/// The default camera turned about the scene's up axis (through the target) by `angle`.
Camera orbit_camera(const viewer::SceneViewer& v, int width, int height, double angle) {
    const nlohmann::json dv = v.info()["default_view"];
    const Vec3d target{dv["target"][0], dv["target"][1], dv["target"][2]};
    const Vec3d eye{dv["eye"][0], dv["eye"][1], dv["eye"][2]};
    const Vec3d up = normalized(Vec3d{dv["up"][0], dv["up"][1], dv["up"][2]});
    // Rodrigues' rotation of (eye - target) about up.
    const Vec3d d = eye - target;
    const Vec3d rotated = d * std::cos(angle) + cross(up, d) * std::sin(angle) + up * (dot(up, d) * (1 - std::cos(angle)));
    return Camera::look_at(target + rotated, target, up, width, height, double(dv["fov_x_degrees"]) * kPi / 180.0);
}

int run(int argc, char** argv) {
    const cli::Args args(argc, argv, 1, {.values = {"scene", "width", "height", "frames", "query", "backend", "threads", "json"}});
    if (args.help()) {
        std::fputs(kUsage, stdout);
        return 0;
    }
    const std::string scene_path = args.require("scene");
    const int width = int(args.get_int("width", 640, 8, 8192));
    const int height = int(args.get_int("height", 360, 8, 8192));
    const int frames = int(args.get_int("frames", 24, 1, 100000));
    const std::string text = args.get("query", "red ball");
    const std::string json_path = args.get("json", "bench_viewer.json");
    args.get_int("threads", 0, 1);  // validated; applied before parsing
    const int threads = num_threads();
    require_output_folder(json_path);

    viewer::ViewerOptions o;
    o.backend = args.get("backend", "auto");
    viewer::SceneViewer v(read_scene_file(scene_path), o);
    fmt::print("scene {}: {} voxels; renderer {}\n", scene_path, v.scene().voxels.num_voxels(), v.backend_name());
    std::fflush(stdout);

    nlohmann::json results = nlohmann::json::object();
    std::vector<std::pair<std::string, std::string>> rows;
    double query_ms = 0;
    if (v.has_language()) query_ms = v.query(text)->milliseconds;  // untimed by the frames: the server caches it too
    std::vector<double> encode_ms;
    for (viewer::Channel channel : {viewer::Channel::rgb, viewer::Channel::relevancy}) {
        if (channel == viewer::Channel::relevancy && !v.has_language()) continue;
        const std::string name = viewer::channel_name(channel);
        viewer::FrameRequest request{orbit_camera(v, width, height, 0), channel, channel == viewer::Channel::relevancy ? text : "", true};
        v.render(request);  // warm-up: page in the scene, grow the buffers
        std::vector<double> render_ms, frame_ms;
        for (int i = 0; i < frames; ++i) {
            request.camera = orbit_camera(v, width, height, 2 * kPi * i / frames);
            const viewer::Frame f = v.render(request);
            render_ms.push_back(f.render_ms);
            frame_ms.push_back(f.total_ms);
            const auto t0 = std::chrono::steady_clock::now();
            (void)encode_jpeg(f.image, 88);
            encode_ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
        }
        const Stats r = stats_of(render_ms), f = stats_of(frame_ms);
        results[name] = {{"render", r.to_json()}, {"frame", f.to_json()}, {"fps", 1000.0 / f.mean}};
        rows.emplace_back(name + " frame", fmt::format("{:.1f} ms mean, {:.1f} median, {:.1f} p95 ({:.1f} FPS)", f.mean, f.median, f.p95, 1000.0 / f.mean));
        rows.emplace_back(name + " render alone", fmt::format("{:.1f} ms mean", r.mean));
        fmt::print("  {}: {:.1f} ms per frame ({:.1f} ms render)\n", name, f.mean, r.mean);
        std::fflush(stdout);
    }
    const Stats enc = stats_of(encode_ms);
    rows.emplace_back("JPEG encoding (server)", fmt::format("{:.1f} ms mean", enc.mean));
    if (v.has_language()) rows.emplace_back("query \"" + text + "\" (once)", fmt::format("{:.1f} ms", query_ms));

    nlohmann::json j = {
        {"program", "bench_viewer"},
        {"scene", scene_path},
        {"voxels", v.scene().voxels.num_voxels()},
        {"renderer", v.backend_name()},
        {"width", width},
        {"height", height},
        {"frames", frames},
        {"query", text},
        {"query_ms", query_ms},
        {"jpeg_encode", enc.to_json()},
        {"results", results},
    };
    j.update(provenance(argc, argv, threads));
    std::vector<std::pair<std::string, std::string>> head = {
        {"scene", fmt::format("{} ({} voxels)", scene_path, v.scene().voxels.num_voxels())},
        {"renderer", v.backend_name()},
        {"frame size", fmt::format("{}x{}, {} frames per view along an orbit", width, height, frames)},
    };
    head.insert(head.end(), rows.begin(), rows.end());
    finish_report(std::move(head), j, json_path, threads);
    return 0;
}

}  // namespace

int main(int argc, char** argv) { return run_bench_main("bench_viewer", kUsage, argc, argv, run); }
