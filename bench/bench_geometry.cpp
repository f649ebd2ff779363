// SPDX-License-Identifier: Apache-2.0
// bench_geometry: what geometric distillation buys on the procedural room, whose geometry is
// known exactly. Trains the same room with and without the distillation terms and measures, on
// the held-out views and on the extracted mesh: depth AbsRel, mean normal angle error, Chamfer
// distance and F-score against the analytic surfaces the cameras see, plus PSNR. Writes each
// run's mesh (.glb) and a PNG of the mesh rendered next to the scene render.
#include <fmt/format.h>

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "bench_common.h"
#include "langsvr/io/lsvr_file.h"
#include "langsvr/io/mesh_io.h"
#include "langsvr/mesh/geometry_metrics.h"
#include "langsvr/mesh/mesh_render.h"
#include "langsvr/mesh/scene_mesh.h"
#include "langsvr/synth/procedural_scene.h"
#include "langsvr/train/data_source.h"
#include "langsvr/train/train_options_io.h"
#include "langsvr/train/trainer.h"
#include "langsvr/util/parallel.h"

using namespace langsvr;
using namespace langsvr::bench;
namespace fs = std::filesystem;

namespace {

constexpr const char* kUsage = R"(usage: bench_geometry [options]

Trains the procedural room once per configuration and compares its geometry with the exact one:
  baseline     the preset (photometric + language losses)
  distilled    + LangSVR's geometric distillation: L_d (lambda_depth_prior 0.01) and L_p
               (lambda_pattern 1) against the room's depth priors and geometry features
  distilled+dn + the depth-normal consistency regularizer (lambda_depth_normal)
Metrics (held-out views unless noted): depth AbsRel of the opacity-normalized depth, mean normal
angle error (degrees), PSNR; mesh (extract_scene_mesh over the training views) Chamfer distance
and F-score at 1% of the room's size against samples of the analytic surfaces every camera sees.
Each run writes DIR/<run>/scene.lsvr, mesh.glb and mesh_vs_render.png (mesh | render | photo).

options:
  --iterations N      training iterations per run (default 2000)
  --views N           views of the room, every 8th held out (default 24)
  --size S            image size S x S (default 128)
  --seed S            room and training seed (default 1)
  --runs LIST         comma-separated subset of baseline,distilled,distilled+dn (default all)
  --lambda-depth-normal W   weight of the depth-normal term in distilled+dn (default 0.01)
  --set NAME=VALUE    override one training option in every run (repeatable)
  --threads N         CPU threads (sets LANGSVR_NUM_THREADS)
  --out DIR           meshes and images (default bench_geometry_out)
  --json PATH         result file (default bench_geometry.json), written atomically
)";

struct RunResult {
    std::string name;
    double psnr = 0, abs_rel = 0, normal_degrees = 0, chamfer = 0, accuracy = 0, completeness = 0, fscore = 0,
           precision = 0, recall = 0, train_seconds = 0, mesh_seconds = 0;
    size_t voxels = 0, mesh_vertices = 0, mesh_triangles = 0;
};

/// Rendered depth / opacity (the expected depth along the ray) where the opacity is above 0.5.
ImageF normalized_depth(const raster::RenderResult<float>& r, int width, int height) {
    ImageF depth(width, height, 1);
    for (size_t p = 0; p < depth.data.size(); ++p) {
        const float alpha = 1.0f - r.transmittance[p];
        depth.data[p] = alpha > 0.5f ? r.depth[p] / alpha : 0.0f;
    }
    return depth;
}

Image8 to_png_image(const std::vector<float>& rgb, int width, int height) {
    ImageF img(width, height, 3);
    img.data = rgb;
    return to_image8(img);
}

RunResult run_one(const RunConfig& config, const synth::SynthScene& room, const std::vector<Vec3f>& truth_points, double threshold, int iterations, uint64_t seed,
                  const std::vector<std::string>& common_settings, const fs::path& out_dir) {
    const Dataset& data = room.dataset;
    const TrainOptions o = run_options(config, data, iterations, seed, common_settings);

    RunResult res;
    res.name = config.name;
    Trainer trainer(data, o);
    const auto train_start = Clock::now();
    train_with_progress(trainer, o.log_every);
    res.train_seconds = std::chrono::duration<double>(Clock::now() - train_start).count();
    const VoxelScene& scene = trainer.scene();
    const raster::RenderSettings settings = trainer.render_settings();
    res.voxels = scene.num_voxels();
    res.psnr = evaluate_views(scene, data.test, settings).psnr;

    // Depth and normals on the held-out views, against the exact maps.
    double abs_rel = 0, normal_degrees = 0;
    for (size_t i = 0; i < data.test.size(); ++i) {
        const Camera& cam = data.test[i].camera;
        raster::RenderResult<float> r;
        raster::render_forward(scene.grid, params_of(scene), cam, settings,
                               raster::channel_rgb | raster::channel_depth | raster::channel_normal, r);
        abs_rel += depth_abs_rel(normalized_depth(r, cam.width, cam.height), room.test_truth[i].depth);
        ImageF normal(cam.width, cam.height, 3);
        normal.data = r.normal;
        normal_degrees += normal_angle_error_degrees(normal, room.test_truth[i].normal);
    }
    res.abs_rel = abs_rel / double(data.test.size());
    res.normal_degrees = normal_degrees / double(data.test.size());

    // The mesh over the training views, against the analytic surfaces.
    const auto mesh_start = Clock::now();
    std::vector<Camera> train_cameras;
    for (const View& v : data.train) train_cameras.push_back(v.camera);
    const SceneMesh mesh = extract_scene_mesh(scene, train_cameras);
    res.mesh_seconds = std::chrono::duration<double>(Clock::now() - mesh_start).count();
    res.mesh_vertices = mesh.mesh.num_vertices();
    res.mesh_triangles = mesh.mesh.num_triangles();
    res.chamfer = res.accuracy = res.completeness = res.precision = res.recall = res.fscore = std::nan("");  // no mesh
    if (mesh.mesh.num_triangles() > 0) {
        const SurfaceDistance d = surface_distance(sample_mesh_surface(mesh.mesh, truth_points.size(), seed), truth_points, threshold);
        res.chamfer = d.chamfer;
        res.accuracy = d.accuracy;
        res.completeness = d.completeness;
        res.precision = d.precision;
        res.recall = d.recall;
        res.fscore = d.fscore;
    }

    // Files a user can open: the mesh, and the mesh next to the scene render and the truth.
    const fs::path dir = out_dir / config.name;
    fs::create_directories(dir);
    write_scene_file((dir / "scene.lsvr").string(), trainer.export_scene());
    write_mesh_gltf((dir / "mesh.glb").string(), {MeshPart{"scene", -1, mesh.mesh}});
    const Camera& view = data.test[0].camera;
    raster::RenderResult<float> r;
    raster::render_forward(scene.grid, params_of(scene), view, settings, raster::channel_rgb, r);
    const Image8 render = to_png_image(r.rgb, view.width, view.height);
    write_png((dir / "mesh_vs_render.png").string(),
              side_by_side(side_by_side(render_mesh(mesh.mesh, view), render, 4, 255), data.test[0].image, 4, 255));
    fmt::print("  wrote {}/scene.lsvr, mesh.glb and mesh_vs_render.png (mesh | render | photo)\n", dir.string());
    return res;
}

int run(int argc, char** argv) {
    const cli::Args args(argc, argv, 1,
                         {.values = {"iterations", "views", "size", "seed", "runs", "lambda-depth-normal", "threads", "out", "json"},
                          .repeated = {"set"}});
    if (args.help()) {
        std::fputs(kUsage, stdout);
        return 0;
    }
    const int iterations = int(args.get_int("iterations", 2000, 1));
    const int views = int(args.get_int("views", 24, 2));
    const int size = int(args.get_int("size", 128, 16));
    const uint64_t seed = uint64_t(args.get_int("seed", 1, 0, 9223372036854775807LL));
    const double lambda_dn = args.get_double("lambda-depth-normal", 0.01);
    const std::string json_path = args.get("json", "bench_geometry.json");
    const fs::path out_dir = args.get("out", "bench_geometry_out");
    args.get_int("threads", 0, 1);  // validated; applied before parsing
    require_output_folder(json_path);

    const std::vector<RunConfig> known = {
        {"baseline", {}},
        {"distilled", {"lambda_depth_prior=0.01", "lambda_pattern=1"}},
        {"distilled+dn", {"lambda_depth_prior=0.01", "lambda_pattern=1", fmt::format("lambda_depth_normal={}", lambda_dn)}}};
    const std::vector<RunConfig> runs = select_runs(args.get("runs", run_names(known)), known);

    synth::SynthOptions so;
    so.seed = seed;
    so.num_views = views;
    so.width = so.height = size;
    so.num_eval_views = 0;
    fmt::print("building the procedural room: {} views at {}x{} ...\n", views, size, size);
    std::fflush(stdout);
    const synth::SynthScene room = synth::make_synth_scene(so);
    const synth::ProceduralScene geometry(seed, so.jitter_layout);
    if (room.dataset.test.empty()) throw Error(Status::invalid_argument, "the room has no held-out views (--views too small)");

    // The reference surface: what every camera (training and held-out) sees, thinned to a
    // roughly uniform density; the F-score threshold is 1% of the room's largest side (4 m).
    std::vector<Camera> all_cameras;
    for (const View& v : room.dataset.train) all_cameras.push_back(v.camera);
    for (const View& v : room.dataset.test) all_cameras.push_back(v.camera);
    const double threshold = 0.01 * 4.0;
    const std::vector<Vec3f> truth_points = sample_visible_surface(geometry, all_cameras, 1, threshold / 4);
    fmt::print("reference surface: {} points, F-score threshold {} m\n", truth_points.size(), threshold);

    std::vector<RunResult> results;
    for (const RunConfig& config : runs)
        results.push_back(run_one(config, room, truth_points, threshold, iterations, seed, args.get_all("set"), out_dir));

    // The table: one column per run.
    struct Metric {
        const char* name;
        double RunResult::*value;
        const char* format;
    };
    const Metric metrics[] = {{"held-out PSNR (dB)", &RunResult::psnr, "{:.2f}"},
                              {"depth AbsRel", &RunResult::abs_rel, "{:.4f}"},
                              {"normal error (deg)", &RunResult::normal_degrees, "{:.2f}"},
                              {"Chamfer (m)", &RunResult::chamfer, "{:.4f}"},
                              {"accuracy (m)", &RunResult::accuracy, "{:.4f}"},
                              {"completeness (m)", &RunResult::completeness, "{:.4f}"},
                              {"F-score @ 4 cm", &RunResult::fscore, "{:.3f}"},
                              {"train (s)", &RunResult::train_seconds, "{:.0f}"},
                              {"mesh (s)", &RunResult::mesh_seconds, "{:.1f}"}};
    std::vector<std::string> names;
    for (const RunResult& r : results) names.push_back(r.name);
    std::vector<std::pair<std::string, std::vector<std::string>>> rows_md;
    for (const Metric& m : metrics) {
        std::vector<std::string> cells;
        for (const RunResult& r : results) cells.push_back(fmt::format(fmt::runtime(m.format), r.*m.value));
        rows_md.push_back({m.name, cells});
    }
    std::vector<std::string> sizes;
    for (const RunResult& r : results) sizes.push_back(fmt::format("{} / {}", r.voxels, r.mesh_triangles));
    rows_md.push_back({"voxels / mesh triangles", sizes});
    print_run_table(names, rows_md);

    nlohmann::json j = provenance(argc, argv, num_threads());
    j["room"] = {{"views", views}, {"size", size}, {"seed", seed}, {"train_views", room.dataset.train.size()},
                 {"test_views", room.dataset.test.size()}, {"reference_points", truth_points.size()},
                 {"fscore_threshold_m", threshold}};
    j["iterations"] = iterations;
    nlohmann::json rows = nlohmann::json::array();
    for (size_t i = 0; i < results.size(); ++i) {
        const RunResult& r = results[i];
        rows.push_back({{"run", r.name},
                        {"settings", runs[i].settings},
                        {"psnr", r.psnr},
                        {"depth_abs_rel", r.abs_rel},
                        {"normal_error_degrees", r.normal_degrees},
                        {"chamfer_m", r.chamfer},
                        {"accuracy_m", r.accuracy},
                        {"completeness_m", r.completeness},
                        {"precision", r.precision},
                        {"recall", r.recall},
                        {"fscore", r.fscore},
                        {"voxels", r.voxels},
                        {"mesh_vertices", r.mesh_vertices},
                        {"mesh_triangles", r.mesh_triangles},
                        {"train_seconds", r.train_seconds},
                        {"mesh_seconds", r.mesh_seconds}});
    }
    j["runs"] = rows;
    write_json_atomic(json_path, j);
    fmt::print("wrote {}\n", json_path);
    return 0;
}

}  // namespace

int main(int argc, char** argv) { return run_bench_main("bench_geometry", kUsage, argc, argv, run); }
