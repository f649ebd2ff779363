// SPDX-License-Identifier: Apache-2.0
// bench_train: trains one dataset with the library defaults, evaluates the held-out views and
// times rendering; prints a Markdown table and writes the numbers as JSON.
#include <fmt/format.h>

#include <chrono>
#include <cstdio>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <random>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "bench_common.h"
#include "langsvr/image.h"
#include "langsvr/render/rasterizer.h"
#include "langsvr/render/rasterizer_cuda.h"
#include "langsvr/render/scene_render.h"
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
  --profile          time the parts of each iteration (host wall time; GPU time per stage with
                     --set backend=cuda) and print where training time went
  --render-views N   frames timed per channel set, over held-out views (default 10; 100 on the GPU)
  --render-scale S   with --set backend=cuda: the GPU timing renders at S x the view size
                     (default 1.5, SVRaster's supersampling); held-out PSNR/SSIM come from GPU
                     renders at the view size
  --eval-supersample S  also report held-out PSNR/SSIM of renders at S x the view size,
                     area-averaged back to it (default 1.5: SVRaster's test protocol; 1: off)
  --out DIR          also write held-out renders DIR/test_NNN.png next to DIR/test_NNN_gt.png
  --json PATH        result file (default bench_train.json), written atomically
)";

/// Iterations of a run of record when --iterations is not given. One length for every dataset
/// for now (the CPU runs of record are 2000 iterations: 10x shorter than SVRaster's schedule).
int preset_iterations(const Dataset&) { return 2000; }

/// The trained scene on the GPU (runs with --set backend=cuda): held-out PSNR and SSIM from GPU
/// renders, and frame times at `scale` times each view's size for RGB and for every channel
/// (RGB, depth, normal, the scene's features, or 32-d random ones for an RGB-only scene, and
/// confidence). A frame is render_forward plus a stream synchronization:
/// the image stays in device memory, as a renderer that displays it would keep it.
struct GpuRenderResults {
    EvalResult eval, eval_supersampled;
    RenderTiming rgb, all;
    int width = 0, height = 0;  ///< of the timed frames (the first view's, scaled)
    int feature_dim = 0;        ///< feature channels of the all-channel timing
};

RenderTiming time_gpu_frames(raster::CudaRasterizer& gpu, const std::vector<Camera>& cams, const raster::RenderSettings& s,
                             uint32_t channels, int frames) {
    for (const Camera& c : cams) gpu.render_forward(c, s, channels);  // warm-up: buffers grow to the largest view
    gpu.synchronize();
    return time_frames(frames, [&](int f) {
        gpu.render_forward(cams[size_t(f) % cams.size()], s, channels);
        gpu.synchronize();
    });
}

GpuRenderResults gpu_render_bench(const VoxelScene& scene, const std::vector<View>& eval_views, const std::vector<Camera>& cams,
                                  const raster::RenderSettings& s, double scale, double eval_supersample, int frames) {
    GpuRenderResults out;
    raster::CudaRasterizer gpu;
    raster::SceneParams<float> p = params_of(scene);
    std::vector<float> feature, confidence;
    if (p.feature_dim == 0) {
        constexpr int k = 32;
        std::mt19937 rng(7);
        std::uniform_real_distribution<float> u(-1.f, 1.f);
        feature.resize(scene.num_voxels() * k);
        confidence.resize(scene.num_voxels());
        for (float& f : feature) f = u(rng);
        for (float& c : confidence) c = u(rng);
        p.feature = feature.data();
        p.feature_dim = k;
        p.confidence = confidence.data();
    }
    gpu.upload(scene.grid, p);
    out.feature_dim = p.feature_dim;
    const auto render = [&](const Camera& camera) {
        gpu.render_forward(camera, s, raster::channel_rgb);
        raster::RenderResult<float> r;
        gpu.download(r);
        return rgb_image(camera.width, camera.height, r.rgb);
    };
    out.eval = evaluate_renders(eval_views, render);
    if (eval_supersample != 1.0) out.eval_supersampled = evaluate_renders(eval_views, render, eval_supersample);
    std::vector<Camera> scaled;
    for (const Camera& c : cams) scaled.push_back(c.resized(int(std::lround(c.width * scale)), int(std::lround(c.height * scale))));
    out.width = scaled.front().width;
    out.height = scaled.front().height;
    out.rgb = time_gpu_frames(gpu, scaled, s, raster::channel_rgb, frames);
    out.all = time_gpu_frames(gpu, scaled, s,
                              raster::channel_rgb | raster::channel_depth | raster::channel_normal | raster::channel_feature |
                                  raster::channel_confidence,
                              frames);
    return out;
}

int run(int argc, char** argv) {
    const cli::Args args(argc, argv, 1,
                         {.values = {"data", "iterations", "max-width", "downscale", "json", "threads", "seed", "render-views", "out",
                                     "eval-every", "render-scale", "eval-supersample"},
                          .flags = {"no-undistort", "profile"},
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
    const long long render_views_arg = args.get_int("render-views", 10, 1);
    const double render_scale = args.get_double("render-scale", 1.5, true);
    const double eval_supersample = args.get_double("eval-supersample", 1.5, true);
    if (!(eval_supersample >= 1.0 && eval_supersample <= 8.0)) throw cli::UsageError("--eval-supersample: expected a value in [1, 8]");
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
    trainer.set_profiling(args.flag("profile"));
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
    nlohmann::json stages = nlohmann::json::array();
    if (args.flag("profile")) {
        fmt::print("\nwhere the training time went ({} iterations, {:.1f} s):\n", iterations, train_seconds);
        std::vector<std::pair<std::string, std::string>> rows;
        for (const StageTime& t : trainer.stage_times()) {
            rows.push_back({t.stage, fmt::format("{:9.1f} ms total, {:7.3f} ms x {} calls, {:5.1f}% of training", t.milliseconds,
                                                 t.milliseconds / double(std::max<size_t>(t.calls, 1)), t.calls,
                                                 100.0 * t.milliseconds / (1000.0 * train_seconds))});
            stages.push_back({{"stage", t.stage}, {"milliseconds", t.milliseconds}, {"calls", t.calls}});
        }
        print_table(rows);
    }

    // The training's device buffers only grow: what is in use now is the run's peak (with the
    // CUDA context and anything else on the device).
    const bool on_gpu = trainer.options().backend == "cuda";
    const double gpu_memory_mb = on_gpu ? raster::cuda_device_memory_in_use_mb() : -1;
    const VoxelScene& scene = std::as_const(trainer).scene();
    const raster::RenderSettings settings = trainer.render_settings();
    const int render_views = args.has("render-views") ? int(render_views_arg) : on_gpu ? 100 : 10;

    // Rendering speed over held-out views (training views if the dataset holds none out).
    const std::vector<View>& render_src = data.test.empty() ? data.train : data.test;
    std::vector<Camera> cams;
    for (const View& v : render_src) cams.push_back(v.camera);
    nlohmann::json eval = nullptr;
    EvalResult e, e_ss;
    RenderTiming t_rgb, t_all;
    GpuRenderResults gpu;
    if (on_gpu) {
        fmt::print("evaluating {} held-out views and timing {} frames per channel set at {}x on the GPU ...\n", data.test.size(),
                   render_views, render_scale);
        std::fflush(stdout);
        gpu = gpu_render_bench(scene, data.test, cams, settings, render_scale, eval_supersample, render_views);
        e = gpu.eval;
        e_ss = gpu.eval_supersampled;
        t_rgb = gpu.rgb;
        t_all = gpu.all;
    } else {
        if (!data.test.empty()) {
            fmt::print("evaluating {} held-out views ...\n", data.test.size());
            std::fflush(stdout);
            e = evaluate_views(scene, data.test, settings);
            if (eval_supersample != 1.0) e_ss = evaluate_views(scene, data.test, settings, eval_supersample);
        }
        fmt::print("timing {} frames per channel set ...\n", render_views);
        std::fflush(stdout);
        t_rgb = time_render(scene, cams, settings, raster::channel_rgb, false, render_views);
        t_all = time_render(scene, cams, settings, raster::channel_rgb | raster::channel_depth | raster::channel_normal, false,
                            render_views);
    }
    nlohmann::json eval_ss = nullptr;
    if (!data.test.empty()) {
        eval = {{"views", e.views}, {"psnr", e.psnr}, {"ssim", e.ssim}, {"seconds_per_view", e.seconds_per_view},
                {"renderer", on_gpu ? "cuda" : "cpu"}};
        if (e_ss.views > 0)
            eval_ss = {{"views", e_ss.views}, {"supersample", eval_supersample}, {"psnr", e_ss.psnr}, {"ssim", e_ss.ssim},
                       {"seconds_per_view", e_ss.seconds_per_view}, {"renderer", on_gpu ? "cuda" : "cpu"}};
    }
    const std::string all_channels =
        on_gpu ? fmt::format("rgb_depth_normal_feature{}_confidence", gpu.feature_dim) : std::string("rgb_depth_normal");
    const int timed_w = on_gpu ? gpu.width : cams.front().width, timed_h = on_gpu ? gpu.height : cams.front().height;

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
        {"eval_supersampled", eval_ss},
        {"eval_curve", curve},
        {"stages", stages},
        {"options", train_options_to_json(trainer.options())},  // as resolved by the Trainer (supersample_max)
        {"psnr", data.test.empty() ? nlohmann::json(nullptr) : nlohmann::json(e.psnr)},
        {"ssim", data.test.empty() ? nlohmann::json(nullptr) : nlohmann::json(e.ssim)},
        {"initial_voxels", initial_voxels},
        {"voxels", scene.num_voxels()},
        {"sh_degree", scene.active_sh_degree},
        {"peak_rss_mb", peak_mb >= 0 ? nlohmann::json(peak_mb) : nlohmann::json(nullptr)},
        {"peak_gpu_memory_mb", gpu_memory_mb >= 0 ? nlohmann::json(gpu_memory_mb) : nlohmann::json(nullptr)},
        {"render",
         {{"split", data.test.empty() ? "train" : "test"},
          {"renderer", on_gpu ? "cuda" : "cpu"},
          {"width", timed_w},
          {"height", timed_h},
          {"rgb", t_rgb.to_json()},
          {all_channels, t_all.to_json()}}},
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
        {fmt::format("held-out PSNR / SSIM, {}x supersampled", eval_supersample),
         e_ss.views == 0 ? "n/a" : fmt::format("{:.2f} dB / {:.4f}", e_ss.psnr, e_ss.ssim)},
        {"voxels", fmt::format("{} (from {})", scene.num_voxels(), initial_voxels)},
        {"peak memory (host)", peak_mb >= 0 ? fmt::format("{:.0f} MB", peak_mb) : "n/a"},
        {"peak GPU memory", gpu_memory_mb >= 0 ? fmt::format("{:.0f} MiB (in use on the device after training)", gpu_memory_mb) : "n/a"},
        {fmt::format("render RGB ({}, {}x{})", on_gpu ? "GPU" : "CPU", timed_w, timed_h),
         fmt::format("{:.2f} ms/frame, {:.1f} FPS", t_rgb.ms_per_frame, t_rgb.fps)},
        {fmt::format("render {} ({}x{})", on_gpu ? fmt::format("RGB+depth+normal+feature{}+confidence", gpu.feature_dim) : "RGB+depth+normal",
                     timed_w, timed_h),
         fmt::format("{:.2f} ms/frame, {:.1f} FPS", t_all.ms_per_frame, t_all.fps)},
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
