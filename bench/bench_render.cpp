// SPDX-License-Identifier: Apache-2.0
// bench_render: times rendering of a trained scene (a training checkpoint) over a dataset's
// held-out views: RGB, RGB+depth+normal, and forward+backward; prints a table, writes JSON.
#include <fmt/format.h>

#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "bench_common.h"
#include "langsvr/render/rasterizer.h"
#include "langsvr/train/data_source.h"
#include "langsvr/train/trainer.h"
#include "langsvr/util/parallel.h"

using namespace langsvr;
using namespace langsvr::bench;

namespace {

constexpr const char* kUsage = R"(bench_render: time rendering of a trained scene over held-out views

usage: bench_render --scene FILE --data SPEC [options]

  --scene FILE       training checkpoint (scene.ckpt written by `langsvr train`)
  --data SPEC        synth, synth:SEED, or a dataset path; its held-out cameras are rendered
  --views N          frames timed per channel set, cycling over held-out views (default 10)
  --scale S          render at S times each view's resolution (default 1)
  --max-width W      downscale dataset images so that width <= W
  --downscale N      integer image downscale
  --no-undistort     ignore lens distortion
  --threads N        CPU threads (sets LANGSVR_NUM_THREADS)
  --json PATH        result file (default bench_render.json), written atomically
)";

int run(int argc, char** argv) {
    const cli::Args args(argc, argv, 1, {.values = {"scene", "data", "views", "scale", "max-width", "downscale", "threads", "json"}, .flags = {"no-undistort"}});
    if (args.help()) {
        std::fputs(kUsage, stdout);
        return 0;
    }
    const std::string scene_path = args.require("scene");
    const std::string spec = args.require("data");
    DataSourceOptions dso;
    dso.files.downscale = int(args.get_int("downscale", 1, 1));
    dso.files.max_width = int(args.get_int("max-width", 0, 0));
    dso.files.undistort = !args.flag("no-undistort");
    const int frames = int(args.get_int("views", 10, 1));
    const double scale = args.get_double("scale", 1.0, true);
    const std::string json_path = args.get("json", "bench_render.json");
    args.get_int("threads", 0, 1);  // validated; applied before parsing
    const int threads = num_threads();
    require_output_folder(json_path);

    const VoxelScene scene = read_checkpoint_scene(scene_path);
    fmt::print("scene {}: {} voxels, SH degree {}\n", scene_path, scene.num_voxels(), scene.active_sh_degree);
    fmt::print("loading {} ...\n", spec);
    std::fflush(stdout);
    const Dataset data = open_dataset(spec, dso);
    const bool held_out = !data.test.empty();
    const std::vector<View>& views = held_out ? data.test : data.train;
    if (views.empty()) throw Error(Status::invalid_argument, fmt::format("{}: no views to render", spec));

    std::vector<Camera> cams;
    for (const View& v : views) {
        const int w = std::max(1, int(std::lround(v.camera.width * scale)));
        const int h = std::max(1, int(std::lround(v.camera.height * scale)));
        cams.push_back(scale == 1.0 ? v.camera : v.camera.resized(w, h));
    }
    fmt::print("  {} {} views at {}x{} (scale {}), {} frames per channel set on {} threads\n", views.size(),
               held_out ? "held-out" : "training", cams[0].width, cams[0].height, scale, frames, threads);
    std::fflush(stdout);

    const raster::RenderSettings settings = render_settings_for(scene);
    struct Case {
        const char* key;
        const char* label;
        uint32_t channels;
        bool backward;
    };
    const Case cases[] = {
        {"rgb", "RGB", raster::channel_rgb, false},
        {"rgb_depth_normal", "RGB+depth+normal", raster::channel_rgb | raster::channel_depth | raster::channel_normal, false},
        {"forward_backward", "forward+backward (RGB)", raster::channel_rgb, true},
    };
    nlohmann::json results = nlohmann::json::object();
    std::vector<std::pair<std::string, std::string>> rows;
    for (const Case& c : cases) {
        const RenderTiming t = time_render(scene, cams, settings, c.channels, c.backward, frames);
        results[c.key] = t.to_json();
        rows.emplace_back(c.label, fmt::format("{:.1f} ms/frame, {:.1f} FPS", t.ms_per_frame, t.fps));
        fmt::print("  {}: {:.1f} ms/frame\n", c.label, t.ms_per_frame);
        std::fflush(stdout);
    }

    const double peak_mb = peak_rss_mb();
    nlohmann::json j = {
        {"program", "bench_render"},
        {"scene", scene_path},
        {"voxels", scene.num_voxels()},
        {"sh_degree", scene.active_sh_degree},
        {"dataset", spec},
        {"split", held_out ? "test" : "train"},
        {"undistort", dso.files.undistort},
        {"scale", scale},
        {"image_width", cams[0].width},
        {"image_height", cams[0].height},
        {"views", views.size()},
        {"frames", frames},
        {"results", results},
        {"peak_rss_mb", peak_mb >= 0 ? nlohmann::json(peak_mb) : nlohmann::json(nullptr)},
    };
    j.update(provenance(argc, argv, threads));

    std::vector<std::pair<std::string, std::string>> head = {
        {"scene", fmt::format("{} ({} voxels)", scene_path, scene.num_voxels())},
        {"dataset", spec},
        {"image size", fmt::format("{}x{} (scale {})", cams[0].width, cams[0].height, scale)},
        {"frames", fmt::format("{} over {} {} views", frames, views.size(), held_out ? "held-out" : "training")},
    };
    head.insert(head.end(), rows.begin(), rows.end());
    head.emplace_back("peak memory", peak_mb >= 0 ? fmt::format("{:.0f} MB", peak_mb) : "n/a");
    finish_report(std::move(head), j, json_path, threads);
    return 0;
}

}  // namespace

int main(int argc, char** argv) { return run_bench_main("bench_render", kUsage, argc, argv, run); }
