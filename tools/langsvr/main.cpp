// SPDX-License-Identifier: Apache-2.0
// The langsvr command-line tool: train, render, eval and info over the library.
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <string>
#include <utility>

#include "cli_args.h"
#include "commands.h"
#include "langsvr/image.h"
#include "langsvr/io/lsvr_file.h"
#include "langsvr/io/mesh_io.h"
#include "langsvr/language/text_encoder.h"
#include "langsvr/mesh/scene_mesh.h"
#include "langsvr/query/scene_query.h"
#include "langsvr/render/rasterizer.h"
#include "langsvr/train/data_source.h"
#include "langsvr/train/train_options_io.h"
#include "langsvr/train/trainer.h"
#include "langsvr/train/training_report.h"
#include "langsvr/util/files.h"
#include "langsvr/viewer/scene_viewer.h"
#include "serve.h"

namespace fs = std::filesystem;
using namespace langsvr;

Scene cli::load_scene(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    char magic[8] = {};
    in.read(magic, 8);
    if (in.gcount() == 8 && std::memcmp(magic, "LSVRCKPT", 8) == 0) {
        Scene s;
        s.voxels = read_checkpoint_scene(path);
        return s;
    }
    return read_scene_file(path);
}

namespace {

constexpr const char* kUsage = R"(langsvr: language-grounded sparse-voxel scenes

usage: langsvr <command> [options]

commands:
  demo    [--out DIR] [--iterations N] [--seed S] [--views N] [--width W] [--height H]
          [--eval-size S] [--query TEXT]... [--set NAME=VALUE]... [--scene FILE] [--verbose]
          The main job on the built-in procedural room: trains RGB + language jointly, saves
          DIR/scene.lsvr (default DIR: langsvr-demo), reloads it, renders held-out and novel
          views, answers text queries (default "glass of water", "red ball") as relevancy PNGs
          and PLYs of the matching voxels, and prints PSNR, mIoU and localization accuracy
          over the labelled views (S x S, default 1024). --scene re-scores a scene trained
          earlier on the same room instead of training; --verbose prints every (view, query).
  train   --data SPEC --out DIR [--iterations N] [--resume] [--checkpoint-every N]
          [--init-level L] [--max-voxels N] [--seed S] [--log-every N] [--set NAME=VALUE]...
          [--snapshot-every N] [--serve [--port P] [--host A]]
          Trains a scene and writes DIR/scene.lsvr (the scene file), DIR/scene.ckpt (a
          resumable checkpoint), DIR/test_*.png
          renders of held-out views and prints held-out PSNR/SSIM. While it trains it keeps
          DIR/training.svg (loss and PSNR over iterations), DIR/training_log.csv and
          DIR/snapshots/iter_*.png (a fixed view every N iterations, default iterations/10);
          --serve shows them live in the browser (default port 8080), then the trained scene. --set overrides one
          training option of the dataset's preset (names: include/langsvr/train/train_options_io.h).
  render  --scene FILE (.lsvr or .ckpt) --data SPEC --out DIR [--split test|train] [--view I]
          [--channels rgb,depth,median-depth,normal,feature,alpha]
          Renders views of the dataset: PNG for RGB and alpha, EXR for depth, median depth,
          normal and the latent feature map (one EXR channel per feature).
  eval    --scene FILE --data SPEC [--split test|train]
          PSNR and SSIM on the held-out views (every 8th in file-name order).
  query   --scene FILE.lsvr --text TEXT [--camera I] [--out DIR] [--threshold R]
          [--relative-threshold F] [--min-opacity A] [--clip-model FILE]
          Answers a text query: matching voxels, instances with world boxes and centroids, and
          for a stored camera (default 0) the 2D relevancy and mask; --out writes
          query_voxels.ply (points), query_voxels.glb (boxes, one node per instance),
          query_relevancy.png/.exr and query_mask.png. Scenes trained on
          CLIP features need --clip-model (a file from scripts/convert_clip_weights.py).
  mesh    --scene FILE (.lsvr or .ckpt) --out FILE (.glb, .gltf or .ply) [--data SPEC]
          [--query TEXT] [--clip-model FILE] [--band B] [--all-voxels]
          Extracts the surface: the median depth of every stored camera (or of --data's
          training views) fused into a TSDF at the grid points, then marching cubes in each
          voxel; vertex colours from the voxels. With --query, vertices carry the query's
          relevancy and object label, and the mesh is split into one part per matching
          object ("instance_0" is the best) plus "rest" (glTF nodes; PLY keeps the labels).
          --band is the TSDF truncation in world units (default: 3 x the largest voxel at each grid point);
          --all-voxels also meshes the background shells of unbounded scenes.
  eval-ovs --scene FILE.lsvr --labels DIR [--cameras FILE] [--clip-model FILE] [--json FILE]
          [--verbose]   (repeat --scene/--labels[/--cameras] for several scenes)
          The LERF-OVS protocol (LangSplat's): every category of every label file in DIR is
          queried in its view; prints per-category IoU and localization, mIoU and accuracy per
          scene and averaged over scenes. Label frames are matched by name to the scene's
          stored cameras or to those of --cameras (a transforms*.json or dataset), resized to
          the label size.
  synth   --out DIR [--seed S] [--views N] [--width W] [--height H] [--eval-views N]
          [--eval-size S]
          Writes the procedural room as files: images, transforms_{train,test,eval}.json,
          LangSplat features (language_features/) and LERF-OVS labels (labels/), so that
          train and eval-ovs run on it as on a real capture.
  serve   SCENE.lsvr [--port N] [--host A] [--backend auto|cpu|cuda] [--clip-model FILE]
          A web viewer on http://127.0.0.1:8080/: orbit, pan and zoom; RGB, depth, normal,
          confidence and relevancy views; text queries with the best match's 3D box; the matched
          voxels as glTF or PLY (docs/viewer.md).
  info    --scene FILE
          Voxel count, levels, bounds and fields of a scene.
  doctor  [--require-gpu]
          What this build and machine offer: compiler, backends, CPU and SIMD, threads,
          memory, NVIDIA driver and GPU; each problem with the fix. --require-gpu exits 1
          when no GPU is usable.

data SPEC: "synth" or "synth:SEED" (the built-in procedural room), a NeRF/instant-ngp
           transforms*.json file or folder, or a COLMAP model folder.
data options (all commands with --data):
  --downscale N     integer image downscale        --max-width W   cap image width
  --black-background  composite RGBA on black (default white)
  --no-undistort    ignore lens distortion
  --synth-views N / --synth-width W / --synth-height H   size of the procedural scene
  --threads N       CPU threads (also LANGSVR_NUM_THREADS)
)";

const std::set<std::string> kDataValues = {"data", "downscale", "max-width", "synth-views", "synth-width", "synth-height", "threads"};
const std::set<std::string> kDataFlags = {"black-background", "no-undistort"};

std::set<std::string> with(std::set<std::string> a, const std::set<std::string>& b) {
    a.insert(b.begin(), b.end());
    return a;
}

Dataset load_data(const cli::Args& args) {
    DataSourceOptions o;
    o.files.downscale = int(args.get_int("downscale", 1, 1));
    o.files.max_width = int(args.get_int("max-width", 0, 0));
    o.files.white_background = !args.flag("black-background");
    o.files.undistort = !args.flag("no-undistort");
    o.synth_views = int(args.get_int("synth-views", 24, 1));
    o.synth_width = int(args.get_int("synth-width", 128, 8));
    o.synth_height = int(args.get_int("synth-height", 128, 8));
    const std::string spec = args.require("data");
    fmt::print("loading {} ...\n", spec);
    std::fflush(stdout);
    Dataset d = open_dataset(spec, o, [](size_t done, size_t total) {
        if (done == total || done % 16 == 0) {
            fmt::print("\r  images {}/{}", done, total);
            std::fflush(stdout);
        }
    });
    fmt::print("\r  {} training views, {} held-out views, {}x{}{}\n", d.train.size(), d.test.size(),
               d.train.empty() ? 0 : d.train[0].camera.width, d.train.empty() ? 0 : d.train[0].camera.height,
               d.unbounded ? ", unbounded" : "");
    return d;
}

using cli::load_scene;

void print_eval(const EvalResult& e, const char* split) {
    fmt::print("{} views: {}  PSNR {:.2f} dB  SSIM {:.4f}  ({:.1f} ms per view)\n", split, e.views, e.psnr, e.ssim,
               1000 * e.seconds_per_view);
}

/// The training pictures of `langsvr train`: the history as DIR/training_log.csv and
/// DIR/training.svg after every progress report, and a render of one fixed view as
/// DIR/snapshots/iter_NNNNNN.png every `snapshot_every` iterations; shared with the viewer
/// server when --serve is given.
class TrainingPictures {
public:
    TrainingPictures(const fs::path& out, const Camera& snapshot_camera, int snapshot_every, int total,
                     std::shared_ptr<cli::TrainingStatus> status)
        : m_out(out), m_camera(snapshot_camera), m_every(snapshot_every), m_status(std::move(status)) {
        fs::create_directories(out / "snapshots");
        {
            std::lock_guard<std::mutex> lock(m_status->mutex);  // the server may be reading
            m_status->output_folder = out.string();
            m_status->total = total;
        }
        // Views wider than this are snapshotted at a reduced size: a snapshot must stay cheap.
        constexpr int kMaxSnapshotWidth = 480;
        if (m_camera.width > kMaxSnapshotWidth)
            m_camera = m_camera.resized(kMaxSnapshotWidth, std::max(1, int(std::lround(double(m_camera.height) * kMaxSnapshotWidth / m_camera.width))));
        remove_stale_temp_files(log_path());
        remove_stale_temp_files(plot_path());
        // A run killed while writing a snapshot left its temporary file; this run owns the folder.
        for (const auto& e : fs::directory_iterator(out / "snapshots"))
            if (e.path().filename().string().find(".png.tmp-") != std::string::npos) fs::remove(e.path());
    }
    /// A resumed run keeps the history up to the iteration it resumes from.
    void resume_from(int iteration) {
        if (!fs::exists(log_path())) return;
        std::vector<TrainingRecord> kept;
        for (const TrainingRecord& r : read_training_log(log_path()))
            if (r.iteration <= iteration) kept.push_back(r);
        std::lock_guard<std::mutex> lock(m_status->mutex);
        m_status->records = std::move(kept);
        m_next_snapshot = (iteration / m_every + 1) * m_every;
    }
    void report(const TrainProgress& p, const VoxelScene& scene, const raster::RenderSettings& settings) {
        std::vector<TrainingRecord> records;
        {
            std::lock_guard<std::mutex> lock(m_status->mutex);
            std::vector<TrainingRecord>& r = m_status->records;
            if (!r.empty() && r.back().iteration == p.iteration) r.pop_back();
            r.push_back({p.iteration, p.loss, p.psnr, p.voxels, p.elapsed_seconds});
            records = r;
        }
        write_training_log(log_path(), records);
        write_training_plot(plot_path(), records, "langsvr train " + m_out.filename().string());
        if (p.iteration >= m_next_snapshot || p.iteration == p.total) snapshot(p.iteration, scene, settings);
    }
    void snapshot(int iteration, const VoxelScene& scene, const raster::RenderSettings& settings) {
        const std::string name = fmt::format("iter_{:06d}.png", iteration);
        const fs::path path = m_out / "snapshots" / name;
        remove_stale_temp_files(path.string());
        write_png(path.string(), to_image8(render_rgb(scene, m_camera, settings)));
        m_next_snapshot = (iteration / m_every + 1) * m_every;
        std::lock_guard<std::mutex> lock(m_status->mutex);
        m_status->latest_snapshot = name;
    }

private:
    std::string log_path() const { return (m_out / "training_log.csv").string(); }
    std::string plot_path() const { return (m_out / "training.svg").string(); }
    fs::path m_out;
    Camera m_camera;
    int m_every;
    int m_next_snapshot = 0;
    std::shared_ptr<cli::TrainingStatus> m_status;
};

int cmd_train(int argc, char** argv) {
    const cli::Args args(argc, argv, 2,
                         {.values = with(kDataValues, {"out", "iterations", "checkpoint-every", "init-level", "max-voxels", "seed", "log-every",
                                                       "snapshot-every", "port", "host"}),
                          .flags = with(kDataFlags, {"resume", "serve"}),
                          .repeated = {"set"}});
    const int iterations = int(args.get_int("iterations", 20000, 1));
    const int snapshot_every = int(args.get_int("snapshot-every", std::max(1, iterations / 10), 1));
    // The server starts before the data loads, so that a port in use fails at once.
    std::unique_ptr<cli::ViewerServer> server;
    auto status = std::make_shared<cli::TrainingStatus>();
    if (args.flag("serve")) {
        server = std::make_unique<cli::ViewerServer>(args.get("host", "127.0.0.1"), int(args.get_int("port", 8080, 0, 65535)));
        server->set_training(status);
        server->start();
        fmt::print("serving the training pictures at {}\n", server->url());
        std::fflush(stdout);
    }
    const Dataset data = load_data(args);
    TrainOptions o = default_train_options(data, iterations);
    o.seed = uint64_t(args.get_int("seed", 1, 0, 9223372036854775807LL));
    o.init_level = int(args.get_int("init-level", o.init_level));
    o.max_voxels = size_t(args.get_int("max-voxels", (long long)o.max_voxels, 1, 1LL << 29));
    o.log_every = int(args.get_int("log-every", std::max(1, iterations / 50), 1));
    for (const std::string& assignment : args.get_all("set")) set_train_option(o, assignment);
    const fs::path out = args.require("out");
    fs::create_directories(out);
    o.checkpoint_path = (out / "scene.ckpt").string();
    o.checkpoint_every = int(args.get_int("checkpoint-every", std::max(1, iterations / 10), 0));
    const std::string scene_path = (out / "scene.lsvr").string();
    auto test_png = [&](size_t i) { return (out / fmt::format("test_{:03d}.png", i)).string(); };
    // A run killed while writing one of its files (SIGKILL) left a temporary file beside it;
    // nothing reads those, and a resumed run removes them.
    remove_stale_temp_files(o.checkpoint_path);
    remove_stale_temp_files(scene_path);
    for (size_t i = 0; i < data.test.size(); ++i) remove_stale_temp_files(test_png(i));
    Trainer trainer(data, o);
    if (trainer.codec_fit()) fmt::print("  {}\n", describe(*trainer.codec_fit()));
    const Camera& snapshot_camera = data.test.empty() ? data.train.front().camera : data.test.front().camera;
    TrainingPictures pictures(out, snapshot_camera, snapshot_every, iterations, status);
    if (args.flag("resume") && fs::exists(o.checkpoint_path)) {
        trainer.load_checkpoint(o.checkpoint_path);
        pictures.resume_from(trainer.state().iteration);
        fmt::print("resumed from {} at iteration {}\n", o.checkpoint_path, trainer.state().iteration);
    }
    fmt::print("training {} iterations from {} voxels on {}\n", iterations, std::as_const(trainer).scene().num_voxels(), trainer.backend_description());
    // Render settings follow the training (the SH degree grows): taken afresh at every use.
    if (trainer.state().iteration == 0) pictures.snapshot(0, std::as_const(trainer).scene(), trainer.render_settings());
    trainer.run([&](const TrainProgress& p) {
        fmt::print("iter {:6d}/{}  loss {:.5f}  psnr {:5.2f}  voxels {:8d}  elapsed {:6.1f}s  eta {:6.1f}s{}\n", p.iteration,
                   p.total, p.loss, p.psnr, p.voxels, p.elapsed_seconds, p.eta_seconds, p.event.empty() ? "" : "  " + p.event);
        std::fflush(stdout);
        pictures.report(p, std::as_const(trainer).scene(), trainer.render_settings());
        return true;
    });
    const raster::RenderSettings s = trainer.render_settings();
    for (size_t i = 0; i < data.test.size(); ++i)
        write_png(test_png(i), to_image8(render_rgb(std::as_const(trainer).scene(), data.test[i].camera, s)));
    if (!data.test.empty()) print_eval(evaluate_views(std::as_const(trainer).scene(), data.test, s), "held-out");
    Scene scene = trainer.export_scene();
    write_scene_file(scene_path, scene);
    fmt::print("scene written to {} (checkpoint {}); training pictures: {}, {}\n", scene_path, o.checkpoint_path,
               (out / "training.svg").string(), (out / "snapshots").string());
    if (server) {
        viewer::ViewerOptions vo;
        vo.text.clip_model_path = o.clip_model_path;  // scenes trained on CLIP features answer queries with it
        server->set_viewer(std::make_shared<viewer::SceneViewer>(std::move(scene), vo), "scene.lsvr");
        {
            std::lock_guard<std::mutex> lock(status->mutex);
            status->running = false;
            status->message = "scene written to " + scene_path;
        }
        fmt::print("training done; the viewer shows the scene at {} (Ctrl-C to stop)\n", server->url());
        std::fflush(stdout);
        server->wait();
    }
    return 0;
}

int cmd_render(int argc, char** argv) {
    const cli::Args args(argc, argv, 2, {.values = with(kDataValues, {"scene", "out", "split", "view", "channels"}), .flags = kDataFlags});
    const Scene loaded = load_scene(args.require("scene"));
    const VoxelScene& scene = loaded.voxels;
    const Dataset data = load_data(args);
    const std::string split = args.get("split", "test");
    if (split != "test" && split != "train") throw Error(Status::invalid_argument, "--split must be test or train");
    const std::vector<View>& views = split == "test" ? data.test : data.train;
    const std::string channels = args.get("channels", "rgb");
    uint32_t mask = 0;
    bool alpha = false;
    size_t pos = 0;
    while (pos <= channels.size()) {
        const size_t comma = channels.find(',', pos);
        const std::string c = channels.substr(pos, comma == std::string::npos ? std::string::npos : comma - pos);
        if (c == "rgb") mask |= raster::channel_rgb;
        else if (c == "depth") mask |= raster::channel_depth;
        else if (c == "median-depth") mask |= raster::channel_median_depth;
        else if (c == "normal") mask |= raster::channel_normal;
        else if (c == "feature") mask |= raster::channel_feature;
        else if (c == "alpha") alpha = true;
        else throw Error(Status::invalid_argument, "unknown channel '" + c + "' (use rgb, depth, median-depth, normal, feature, alpha)");
        if (comma == std::string::npos) break;
        pos = comma + 1;
    }
    if ((mask & raster::channel_feature) && scene.fields.feature_dim == 0)
        throw Error(Status::invalid_argument, args.require("scene") + ": the feature channel is asked for but the scene has no language features");
    const fs::path out = args.require("out");
    fs::create_directories(out);
    const int only = int(args.get_int("view", -1, -1));
    if (only >= int(views.size())) throw Error(Status::invalid_argument, fmt::format("--view {} out of range (the {} split has {} views)", only, split, views.size()));
    const raster::RenderSettings s = render_settings_for(scene);
    const raster::SceneParams<float> params = params_of(scene);
    for (size_t i = 0; i < views.size(); ++i) {
        if (only >= 0 && int(i) != only) continue;
        const Camera& cam = views[i].camera;
        raster::RenderResult<float> r;
        raster::render_forward(scene.grid, params, cam, s, mask, r);
        const std::string stem = (out / fmt::format("{}_{:03d}", split, i)).string();
        auto image_of = [&](const std::vector<float>& v, int c) {
            ImageF img(cam.width, cam.height, c);
            img.data = v;
            return img;
        };
        if (mask & raster::channel_rgb) write_png(stem + "_rgb.png", to_image8(image_of(r.rgb, 3)));
        if (mask & raster::channel_depth) write_exr(stem + "_depth.exr", image_of(r.depth, 1));
        if (mask & raster::channel_median_depth) write_exr(stem + "_median_depth.exr", image_of(r.median_depth, 1));
        if (mask & raster::channel_normal) write_exr(stem + "_normal.exr", image_of(r.normal, 3));
        if (mask & raster::channel_feature) write_exr(stem + "_feature.exr", image_of(r.feature, r.feature_dim));
        if (alpha) {
            ImageF a(cam.width, cam.height, 1);
            for (size_t p = 0; p < a.data.size(); ++p) a.data[p] = 1.0f - r.transmittance[p];
            write_png(stem + "_alpha.png", to_image8(a));
        }
        fmt::print("wrote {}_*\n", stem);
    }
    return 0;
}

int cmd_eval(int argc, char** argv) {
    const cli::Args args(argc, argv, 2, {.values = with(kDataValues, {"scene", "split"}), .flags = kDataFlags});
    const VoxelScene scene = load_scene(args.require("scene")).voxels;
    const Dataset data = load_data(args);
    const std::string split = args.get("split", "test");
    const std::vector<View>& views = split == "train" ? data.train : data.test;
    if (views.empty()) throw Error(Status::invalid_argument, "the " + split + " split has no views");
    print_eval(evaluate_views(scene, views, render_settings_for(scene)), split == "train" ? "training" : "held-out");
    return 0;
}

int cmd_query(int argc, char** argv) {
    const cli::Args args(argc, argv, 2,
                         {.values = {"scene", "text", "camera", "out", "threshold", "relative-threshold", "min-opacity", "threads", "clip-model"}});
    const std::string path = args.require("scene");
    const Scene scene = load_scene(path);
    if (!scene.language) throw Error(Status::invalid_argument, path + ": the scene has no language features (trained RGB-only)");
    const std::string text = args.require("text");
    query::SceneQueryOptions o;
    o.voxel_threshold = float(args.get_double("threshold", o.voxel_threshold));
    o.relative_threshold = float(args.get_double("relative-threshold", o.relative_threshold));
    o.min_opacity = float(args.get_double("min-opacity", o.min_opacity));
    const int cam_index = int(args.get_int("camera", scene.cameras.empty() ? -1 : 0, -1));
    if (cam_index >= int(scene.cameras.size()))
        throw Error(Status::invalid_argument, fmt::format("--camera {}: the scene stores {} cameras", cam_index, scene.cameras.size()));
    if (cam_index >= 0) o.camera = scene.cameras[size_t(cam_index)].camera;
    TextEncoderSettings text_settings;
    text_settings.clip_model_path = args.get("clip-model", "");
    const auto encoder = make_text_encoder(scene.language->text_encoder, text_settings);
    const query::SceneQueryResult r = query::query_scene(scene, query::embed_text(*encoder, text), o);
    size_t masked = 0;
    for (uint8_t m : r.voxel_mask) masked += m;
    fmt::print("\"{}\": {} of {} voxels match, {} instance(s)\n", text, masked, r.voxel_mask.size(), r.instances.size());
    for (size_t i = 0; i < r.instances.size() && i < 5; ++i) {
        const query::QueryInstance& q = r.instances[i];
        fmt::print("  #{}: peak relevancy {:.3f}, {} voxels, centre ({:.3f}, {:.3f}, {:.3f}), box ({:.3f}, {:.3f}, {:.3f})-({:.3f}, {:.3f}, {:.3f})\n",
                   i, q.peak_relevancy, q.voxels, q.center.x, q.center.y, q.center.z, q.box_min.x, q.box_min.y, q.box_min.z, q.box_max.x,
                   q.box_max.y, q.box_max.z);
    }
    if (r.has_map) fmt::print("  2D (camera {}): best pixel ({}, {}), level {}\n", cam_index, r.best_x, r.best_y, "?sml"[r.level]);
    if (args.has("out")) {
        const fs::path out = args.get("out");
        fs::create_directories(out);
        query::write_query_ply((out / "query_voxels.ply").string(), scene, r);
        query::write_query_voxels((out / "query_voxels.glb").string(), scene, r);
        if (r.has_map) {
            const Image8 rgb = to_image8(render_rgb(scene.voxels, *o.camera, render_settings_for(scene.voxels)));
            ImageF heat = r.relevancy;
            for (float& h : heat.data) h = std::clamp(2.0f * h - 1.0f, 0.0f, 1.0f);
            write_png((out / "query_relevancy.png").string(), overlay_heat(rgb, heat));
            ImageF mask(r.mask.width, r.mask.height, 1);
            for (size_t p = 0; p < mask.data.size(); ++p) mask.data[p] = r.mask.data[p] ? 1.0f : 0.0f;
            write_png((out / "query_mask.png").string(), to_image8(mask));
            write_exr((out / "query_relevancy.exr").string(), r.relevancy);
        }
        fmt::print("  wrote {}/query_*\n", out.string());
    }
    return 0;
}

int cmd_mesh(int argc, char** argv) {
    const cli::Args args(argc, argv, 2,
                         {.values = with(kDataValues, {"scene", "out", "query", "clip-model", "band"}),
                          .flags = with(kDataFlags, {"all-voxels"})});
    const std::string scene_path = args.require("scene"), out_path = args.require("out");
    const std::string ext = lower_extension(out_path);
    if (ext != ".glb" && ext != ".gltf" && ext != ".ply")
        throw Error(Status::invalid_argument, fmt::format("--out {}: the extension must be .glb, .gltf or .ply", out_path));
    const Scene scene = load_scene(scene_path);
    if (args.has("query") && !scene.language)
        throw Error(Status::invalid_argument, scene_path + ": --query needs a scene with language features (this one is RGB-only)");
    std::vector<Camera> cameras;
    if (args.has("data")) {
        for (const View& v : load_data(args).train) cameras.push_back(v.camera);
    } else {
        for (const SceneCamera& c : scene.cameras) cameras.push_back(c.camera);
        if (cameras.empty())
            throw Error(Status::invalid_argument, scene_path + ": the scene stores no cameras to fuse; give --data with its training views");
    }
    SceneMeshOptions o;
    o.tsdf.band = args.get_double("band", 0.0);
    o.inside_only = !args.flag("all-voxels");
    const auto start = std::chrono::steady_clock::now();
    const SceneMesh mesh = extract_scene_mesh(scene.voxels, cameras, o, [](size_t done, size_t total, const char* stage) {
        if (std::string(stage) == "render" && done != total && done % 8 != 0) return;
        fmt::print("\r  {} {}/{}", std::string(stage) == "render" ? "median depth of view" : "fused and meshed", done, total);
        std::fflush(stdout);
    });
    fmt::print("\n  {} vertices, {} triangles from {} views in {:.1f} s\n", mesh.mesh.num_vertices(), mesh.mesh.num_triangles(),
               cameras.size(), std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    std::vector<MeshPart> parts;
    if (args.has("query")) {
        TextEncoderSettings text_settings;
        text_settings.clip_model_path = args.get("clip-model", "");
        const auto encoder = make_text_encoder(scene.language->text_encoder, text_settings);
        const std::string text = args.get("query");
        const query::SceneQueryResult r = query::query_scene(scene, query::embed_text(*encoder, text), {});
        parts = query_mesh_parts(mesh, r, true);
        for (const MeshPart& part : parts)
            fmt::print("  \"{}\" {}: {} triangles\n", text, part.name, part.mesh.num_triangles());
    } else {
        parts.push_back({"scene", -1, mesh.mesh});
    }
    write_mesh(out_path, parts);
    fmt::print("wrote {}\n", out_path);
    return 0;
}

int cmd_info(int argc, char** argv) {
    const cli::Args args(argc, argv, 2, {.values = {"scene"}});
    const std::string path = args.require("scene");
    const Scene loaded = load_scene(path);
    const VoxelScene& scene = loaded.voxels;
    size_t per_level[kMaxLevel + 1] = {};
    for (uint8_t l : scene.grid.levels) per_level[l] += 1;
    fmt::print("{}\n  voxels {}  grid points {}\n", path, scene.num_voxels(), scene.grid.num_points());
    fmt::print("  scene cube centre ({:.3f}, {:.3f}, {:.3f}) side {:.3f}{}\n", scene.grid.center.x, scene.grid.center.y,
               scene.grid.center.z, scene.grid.extent, scene.unbounded ? " (with background shells)" : "");
    fmt::print("  SH degree {}  feature dim {}  background {}\n", scene.active_sh_degree, scene.fields.feature_dim,
               scene.background < 0 ? std::string("none") : fmt::format("{:.2f}", scene.background));
    for (int l = 1; l <= kMaxLevel; ++l)
        if (per_level[l]) fmt::print("  level {:2d}: {:9d} voxels (size {:.4g})\n", l, per_level[l], scene.grid.level_size(l));
    if (loaded.language) {
        const SceneLanguage& lang = *loaded.language;
        std::string levels;
        for (int l : lang.levels) levels += std::string(levels.empty() ? "" : ",") + "?sml"[l];
        fmt::print("  language: {} codec {} -> {}, levels {}, text encoder {}{}\n", lang.codec.kind, lang.codec.input_dim,
                   lang.codec.latent_dim, levels, lang.text_encoder.kind.empty() ? "none" : lang.text_encoder.kind,
                   lang.text_encoder.model.empty() ? "" : " " + lang.text_encoder.model);
    }
    if (!loaded.cameras.empty()) fmt::print("  cameras: {}\n", loaded.cameras.size());
    if (loaded.metadata.contains("source")) fmt::print("  trained from: {}\n", loaded.metadata["source"].dump());
    return 0;
}

}  // namespace

int main(int argc, char** argv) {
    if (argc < 2 || std::string(argv[1]) == "--help" || std::string(argv[1]) == "-h" || std::string(argv[1]) == "help") {
        std::fputs(kUsage, argc < 2 ? stderr : stdout);
        return argc < 2 ? 2 : 0;
    }
    const std::string cmd = argv[1];
    try {
        cli::apply_threads_option(argc, argv);
        if (cmd == "demo") return cli::cmd_demo(argc, argv);
        if (cmd == "train") return cmd_train(argc, argv);
        if (cmd == "render") return cmd_render(argc, argv);
        if (cmd == "mesh") return cmd_mesh(argc, argv);
        if (cmd == "eval") return cmd_eval(argc, argv);
        if (cmd == "info") return cmd_info(argc, argv);
        if (cmd == "query") return cmd_query(argc, argv);
        if (cmd == "synth") return cli::cmd_synth(argc, argv);
        if (cmd == "eval-ovs") return cli::cmd_eval_ovs(argc, argv);
        if (cmd == "doctor") return cli::cmd_doctor(argc, argv);
        if (cmd == "serve") return cli::cmd_serve(argc, argv);
        fmt::print(stderr, "langsvr: unknown command '{}'\n\n{}", cmd, kUsage);
        return 2;
    } catch (const cli::UsageError& e) {
        fmt::print(stderr, "langsvr {}: {} (see langsvr --help)\n", cmd, e.what());
        return 2;
    } catch (const Error& e) {
        fmt::print(stderr, "langsvr {}: error: {}\n", cmd, e.what());
        return e.status() == Status::invalid_argument ? 2 : 1;
    } catch (const std::exception& e) {
        fmt::print(stderr, "langsvr {}: error: {}\n", cmd, e.what());
        return 1;
    }
}
