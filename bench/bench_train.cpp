// SPDX-License-Identifier: Apache-2.0
// bench_train: trains one dataset with the library defaults, evaluates the held-out views and
// times rendering; prints a Markdown table and writes the numbers as JSON.
#include <fmt/format.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "bench_common.h"
#include "langsvr/image.h"
#include "langsvr/render/rasterizer.h"
#include "langsvr/train/data_source.h"
#include "langsvr/train/train_options_io.h"
#include "langsvr/train/trainer.h"
#include "langsvr/util/parallel.h"

namespace fs = std::filesystem;
using namespace langsvr;
using namespace langsvr::bench;

namespace {

constexpr const char* kUsage = R"(bench_train: train one dataset, evaluate held-out views, time rendering

usage: bench_train --data SPEC [options]

  --data SPEC        synth, synth:SEED, or a dataset path (transforms*.json file or folder, COLMAP)
  --iterations N     training iterations (default: the dataset preset, 2000)
  --max-width W      downscale images so that width <= W
  --downscale N      integer image downscale
  --no-undistort     ignore lens distortion instead of undistorting at load
  --seed S           training seed (default 1)
  --set NAME=VALUE   override one training option of the preset (repeatable; names as in
                     the JSON's "options", e.g. --set lr_density=0.05)
  --eval-every N     also evaluate the held-out views every N iterations (not counted in the
                     training time; the curve goes to the JSON)
  --threads N        CPU threads (sets LANGSVR_NUM_THREADS)
  --render-views N   frames timed per channel set, over held-out views (default 10)
  --out DIR          also write held-out renders DIR/test_NNN.png next to DIR/test_NNN_gt.png
  --json PATH        result file (default bench_train.json), written atomically
)";

/// Iterations of a run of record when --iterations is not given. One length for every dataset
/// for now (the CPU runs of record are 2000 iterations: 10x shorter than SVRaster's schedule).
int preset_iterations(const Dataset&) { return 2000; }

std::string fmt_ms(double ms) { return fmt::format("{:.1f}", ms); }

int run(int argc, char** argv) {
    const cli::Args args(argc, argv, 1,
                         {.values = {"data", "iterations", "max-width", "downscale", "json", "threads", "seed", "render-views", "out",
                                     "eval-every"},
                          .flags = {"no-undistort"},
                          .repeated = {"set"}});
    if (args.help()) {
        std::fputs(kUsage, stdout);
        return 0;
    }
    const std::string spec = args.require("data");
    DataSourceOptions dso;
    dso.files.downscale = int(args.get_int("downscale", 1, 1));
    dso.files.max_width = int(args.get_int("max-width", 0, 0));
    dso.files.undistort = !args.flag("no-undistort");
    const int render_views = int(args.get_int("render-views", 10, 1));
    const uint64_t seed = uint64_t(args.get_int("seed", 1, 0, 9223372036854775807LL));
    const std::string json_path = args.get("json", "bench_train.json");
    const std::string out_dir = args.get("out");
    args.get_int("threads", 0, 1);  // validated; applied before parsing
    const int threads = num_threads();
    const long long iterations_arg = args.get_int("iterations", 0, 1);  // validated before the (slow) load
    require_output_folder(json_path);

    fmt::print("loading {} ...\n", spec);
    std::fflush(stdout);
    const auto load_start = Clock::now();
    const Dataset data = open_dataset(spec, dso, [](size_t done, size_t total) {
        if (done == total || done % 16 == 0) {
            fmt::print("  images {}/{}\n", done, total);
            std::fflush(stdout);
        }
    });
    const double load_seconds = std::chrono::duration<double>(Clock::now() - load_start).count();
    if (data.train.empty()) throw Error(Status::invalid_argument, fmt::format("{}: no training views", spec));
    const Camera& first = data.train[0].camera;
    fmt::print("  {} training views, {} held-out views, {}x{}{}\n", data.train.size(), data.test.size(), first.width,
               first.height, data.unbounded ? ", unbounded" : "");

    const int iterations = args.has("iterations") ? int(iterations_arg) : preset_iterations(data);
    TrainOptions o = default_train_options(data, iterations);
    o.seed = seed;
    o.log_every = std::max(1, iterations / 50);
    for (const std::string& assignment : args.get_all("set")) set_train_option(o, assignment);
    const int eval_every = int(args.get_int("eval-every", 0, 0));

    const auto init_start = Clock::now();
    Trainer trainer(data, o);
    const double init_seconds = std::chrono::duration<double>(Clock::now() - init_start).count();
    const size_t initial_voxels = std::as_const(trainer).scene().num_voxels();
    fmt::print("training {} iterations from {} voxels on {}\n", iterations, initial_voxels, trainer.backend_description());
    std::fflush(stdout);

    const auto train_start = Clock::now();
    double curve_seconds = 0;  // held-out evaluation during the run, not training time
    nlohmann::json curve = nlohmann::json::array();
    TrainProgress p;
    while (trainer.step(&p)) {
        if (!p.event.empty() || p.iteration % o.log_every == 0 || p.iteration == iterations) {
            fmt::print("iter {:6d}/{}  loss {:.5f}  psnr {:5.2f}  voxels {:8d}  elapsed {:6.1f}s  eta {:6.1f}s{}\n", p.iteration,
                       p.total, p.loss, p.psnr, p.voxels, p.elapsed_seconds, p.eta_seconds, p.event.empty() ? "" : "  " + p.event);
            std::fflush(stdout);
        }
        if (eval_every > 0 && p.iteration % eval_every == 0 && p.iteration < iterations && !data.test.empty()) {
            const auto eval_start = Clock::now();
            const EvalResult mid = evaluate_views(std::as_const(trainer).scene(), data.test, trainer.render_settings());
            curve_seconds += std::chrono::duration<double>(Clock::now() - eval_start).count();
            curve.push_back({{"iteration", p.iteration}, {"psnr", mid.psnr}, {"ssim", mid.ssim}, {"voxels", p.voxels},
                             {"train_seconds", p.elapsed_seconds}});
            fmt::print("  held-out at {}: PSNR {:.2f} dB  SSIM {:.4f}\n", p.iteration, mid.psnr, mid.ssim);
            std::fflush(stdout);
        }
    }
    const double train_seconds = std::chrono::duration<double>(Clock::now() - train_start).count() - curve_seconds;

    const VoxelScene& scene = std::as_const(trainer).scene();
    const raster::RenderSettings settings = trainer.render_settings();

    nlohmann::json eval = nullptr;
    EvalResult e;
    if (!data.test.empty()) {
        fmt::print("evaluating {} held-out views ...\n", data.test.size());
        std::fflush(stdout);
        e = evaluate_views(scene, data.test, settings);
        eval = {{"views", e.views}, {"psnr", e.psnr}, {"ssim", e.ssim}, {"seconds_per_view", e.seconds_per_view}};
    }

    // Rendering speed over held-out views (training views if the dataset holds none out).
    const std::vector<View>& render_src = data.test.empty() ? data.train : data.test;
    std::vector<Camera> cams;
    for (const View& v : render_src) cams.push_back(v.camera);
    fmt::print("timing {} frames per channel set ...\n", render_views);
    std::fflush(stdout);
    const RenderTiming t_rgb = time_render(scene, cams, settings, raster::channel_rgb, false, render_views);
    const RenderTiming t_all = time_render(scene, cams, settings, raster::channel_rgb | raster::channel_depth | raster::channel_normal,
                                           false, render_views);

    if (!out_dir.empty()) {
        fs::create_directories(out_dir);
        for (size_t i = 0; i < data.test.size(); ++i) {
            const fs::path stem = fs::path(out_dir) / fmt::format("test_{:03d}", i);
            write_png(stem.string() + ".png", to_image8(render_rgb(scene, data.test[i].camera, settings)));
            write_png(stem.string() + "_gt.png", data.test[i].image);
        }
        fmt::print("wrote {} held-out renders and ground truth to {}\n", data.test.size(), out_dir);
    }

    const double peak_mb = peak_rss_mb();
    nlohmann::json j = {
        {"program", "bench_train"},
        {"backend", trainer.backend_description()},
        {"dataset", spec},
        {"dataset_source", data.source},
        {"image_width", first.width},
        {"image_height", first.height},
        {"downscale", dso.files.downscale},
        {"max_width", dso.files.max_width},
        {"undistort", dso.files.undistort},
        {"unbounded", data.unbounded},
        {"background", data.background},
        {"train_views", data.train.size()},
        {"test_views", data.test.size()},
        {"iterations", iterations},
        {"seed", seed},
        {"load_seconds", load_seconds},
        {"init_seconds", init_seconds},
        {"train_seconds", train_seconds},
        {"seconds_per_iteration", train_seconds / iterations},
        {"eval", eval},
        {"eval_curve", curve},
        {"options", train_options_to_json(o)},
        {"psnr", data.test.empty() ? nlohmann::json(nullptr) : nlohmann::json(e.psnr)},
        {"ssim", data.test.empty() ? nlohmann::json(nullptr) : nlohmann::json(e.ssim)},
        {"initial_voxels", initial_voxels},
        {"voxels", scene.num_voxels()},
        {"sh_degree", scene.active_sh_degree},
        {"peak_rss_mb", peak_mb >= 0 ? nlohmann::json(peak_mb) : nlohmann::json(nullptr)},
        {"render",
         {{"split", data.test.empty() ? "train" : "test"},
          {"rgb", t_rgb.to_json()},
          {"rgb_depth_normal", t_all.to_json()}}},
    };
    j.update(provenance(argc, argv, threads));

    fmt::print("\n");
    std::vector<std::pair<std::string, std::string>> rows = {
        {"dataset", spec},
        {"image size", fmt::format("{}x{}", first.width, first.height)},
        {"train / test views", fmt::format("{} / {}", data.train.size(), data.test.size())},
        {"undistort", dso.files.undistort ? "yes" : "no"},
        {"iterations", fmt::format("{}", iterations)},
        {"training time", fmt::format("{:.1f} s ({:.1f} ms/iter)", train_seconds, 1000 * train_seconds / iterations)},
        {"held-out PSNR", data.test.empty() ? "n/a" : fmt::format("{:.2f} dB", e.psnr)},
        {"held-out SSIM", data.test.empty() ? "n/a" : fmt::format("{:.4f}", e.ssim)},
        {"voxels", fmt::format("{} (from {})", scene.num_voxels(), initial_voxels)},
        {"peak memory", peak_mb >= 0 ? fmt::format("{:.0f} MB", peak_mb) : "n/a"},
        {"render RGB", fmt::format("{} ms/frame, {:.1f} FPS", fmt_ms(t_rgb.ms_per_frame), t_rgb.fps)},
        {"render RGB+depth+normal", fmt::format("{} ms/frame, {:.1f} FPS", fmt_ms(t_all.ms_per_frame), t_all.fps)},
        {"threads", fmt::format("{}", threads)},
        {"machine", fmt::format("{} (nproc {})", cpu_model(), available_cpus())},
        {"git commit", LANGSVR_GIT_COMMIT},
        {"date (UTC)", j["date_utc"].get<std::string>()},
    };
    print_table(rows);
    write_json_atomic(json_path, j);
    fmt::print("\nresults written to {}\n", json_path);
    return 0;
}

}  // namespace

int main(int argc, char** argv) { return run_bench_main("bench_train", kUsage, argc, argv, run); }
