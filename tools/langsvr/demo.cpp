// SPDX-License-Identifier: Apache-2.0
// `langsvr demo`: the README's main job on the built-in procedural room. Trains RGB and language
// jointly, saves scene.lsvr, reloads it, renders held-out and novel views, answers two text
// queries in 2D (relevancy PNG) and 3D (PLY of the matching voxels) and scores the scene:
// held-out PSNR/SSIM, segmentation mIoU and localization accuracy by the LangSplat protocol.
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>

#include "cli_args.h"
#include "commands.h"
#include "langsvr/image.h"
#include "langsvr/io/lsvr_file.h"
#include "langsvr/language/text_encoder.h"
#include "langsvr/query/ovs_evaluation.h"
#include "langsvr/query/ovs_labels.h"
#include "langsvr/query/relevancy.h"
#include "langsvr/query/scene_query.h"
#include "langsvr/synth/procedural_scene.h"
#include "langsvr/train/data_source.h"
#include "langsvr/train/train_options_io.h"
#include "langsvr/train/trainer.h"
#include "langsvr/util/files.h"

namespace fs = std::filesystem;

namespace langsvr::cli {

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

}  // namespace

int cmd_demo(int argc, char** argv) {
    const Args args(argc, argv, 2,
                    {.values = {"out", "iterations", "seed", "views", "width", "height", "eval-size", "threads", "query", "scene"}, .flags = {"verbose"}, .repeated = {"set"}});
    const fs::path out = args.get("out", "langsvr-demo");
    const int iterations = int(args.get_int("iterations", 1500, 1));
    const auto start = Clock::now();
    fs::create_directories(out);

    synth::SynthOptions so;
    so.seed = uint64_t(args.get_int("seed", 1, 0, 9223372036854775807LL));
    // Many small views rather than few large ones: each mask's language row carries per-view
    // noise and 15% of masks are wrong, and every voxel's latent is in effect a robust average
    // over the views that see it. 128 views at 72x72 (663k pixels) scored mIoU 63% against 39%
    // for 24 views at 128x128 (393k pixels), and also trained faster (smaller renders per
    // iteration) with a better held-out PSNR (docs/benchmarks.md).
    so.num_views = int(args.get_int("views", 128, 2));
    so.width = int(args.get_int("width", 72, 16, 4096));
    so.height = int(args.get_int("height", 72, 16, 4096));
    // Labelled views at 1024x1024: the protocol's 30x30 smoothing box is sized for LERF-like
    // ~1000-pixel images (at 512 it blurred small objects into their neighbours: localization 76%).
    so.eval_width = so.eval_height = int(args.get_int("eval-size", 1024, 16, 4096));
    fmt::print("[1/6] building the procedural room (seed {}, {} views at {}x{}, {} labelled novel views at {}x{}) ...\n", so.seed,
               so.num_views, so.width, so.height, so.num_eval_views, so.eval_width, so.eval_height);
    std::fflush(stdout);
    const synth::SynthScene synth = synth::make_synth_scene(so);
    const Dataset& data = synth.dataset;

    TrainOptions o = default_train_options(data, iterations);
    o.seed = so.seed;
    o.log_every = std::max(1, iterations / 15);
    for (const std::string& assignment : args.get_all("set")) set_train_option(o, assignment);
    const fs::path scene_path = out / "scene.lsvr";
    double train_seconds = 0;
    if (args.has("scene")) {
        // Re-score a scene trained earlier on the same procedural room (same seed and sizes).
        fmt::print("[2/6] using the trained scene {} (no training)\n", args.get("scene"));
        if (fs::absolute(args.get("scene")) != fs::absolute(scene_path)) fs::copy_file(args.get("scene"), scene_path, fs::copy_options::overwrite_existing);
    } else {
        fmt::print("[2/6] training RGB + {}-d language jointly, {} iterations on {} views ...\n", o.feature_dim, iterations,
                   data.train.size());
        std::fflush(stdout);
        Trainer trainer(data, o);
        if (trainer.codec_fit()) fmt::print("  {}\n", describe(*trainer.codec_fit()));
        trainer.run([](const TrainProgress& p) {
            fmt::print("  iter {:5d}/{}  loss {:.4f}  psnr {:5.2f}  voxels {:7d}  {:5.0f}s, eta {:4.0f}s{}\n", p.iteration, p.total, p.loss,
                       p.psnr, p.voxels, p.elapsed_seconds, p.eta_seconds, p.event.empty() ? "" : "  " + p.event);
            std::fflush(stdout);
            return true;
        });
        train_seconds = trainer.state().elapsed_seconds;
        write_scene_file(scene_path.string(), trainer.export_scene());
    }
    const Scene scene = read_scene_file(scene_path.string());
    if (!scene.language) throw Error(Status::invalid_argument, scene_path.string() + ": the scene has no language features");
    fmt::print("[3/6] saved and reloaded {} ({:.1f} MB, {} voxels)\n", scene_path.string(), double(fs::file_size(scene_path)) / 1e6,
               scene.voxels.num_voxels());

    const raster::RenderSettings settings = render_settings_for(scene.voxels);
    const EvalResult heldout = evaluate_views(scene.voxels, data.test, settings);
    for (size_t i = 0; i < synth.eval_views.size(); ++i)
        write_png((out / fmt::format("novel_{:02d}.png", i)).string(), to_image8(render_rgb(scene.voxels, synth.eval_views[i].camera, settings)));
    fmt::print("[4/6] held-out views: PSNR {:.2f} dB, SSIM {:.4f}; wrote {} novel views novel_*.png\n", heldout.psnr, heldout.ssim,
               synth.eval_views.size());

    const std::unique_ptr<TextEncoder> encoder = make_text_encoder(scene.language->text_encoder, {});
    std::vector<std::string> texts = args.get_all("query");
    if (texts.empty()) texts = {"glass of water", "red ball"};
    fmt::print("[5/6] text queries (encoder: {}):\n", encoder->name());
    nlohmann::json queries = nlohmann::json::array();
    const Camera& qcam = synth.eval_views.empty() ? data.test.at(0).camera : synth.eval_views[0].camera;
    const Image8 view_rgb = to_image8(render_rgb(scene.voxels, qcam, settings));
    for (size_t qi = 0; qi < texts.size(); ++qi) {
        const std::string& text = texts[qi];
        query::SceneQueryOptions qo;
        qo.camera = qcam;
        const query::SceneQueryResult r = query::query_scene(scene, query::embed_text(*encoder, text), qo);
        const std::string stem = fmt::format("query_{}", qi);
        // Relevancy 0.5 (as close to the query as to a canonical negative) shows the photo,
        // 1 full heat.
        ImageF heat = r.relevancy;
        for (float& h : heat.data) h = std::clamp(2.0f * h - 1.0f, 0.0f, 1.0f);
        write_png((out / (stem + "_relevancy.png")).string(), overlay_heat(view_rgb, heat));
        query::write_query_ply((out / (stem + "_voxels.ply")).string(), scene, r);
        query::write_query_voxels((out / (stem + "_voxels.glb")).string(), scene, r);
        // The protocol's 2D mask, and the true visible pixels where view 0 labels the text.
        auto mask_png = [](const ImageT<uint8_t>& m) {
            Image8 img(m.width, m.height, 1);
            for (size_t p = 0; p < m.data.size(); ++p) img.data[p] = m.data[p] ? 255 : 0;
            return img;
        };
        write_png((out / (stem + "_mask.png")).string(), mask_png(r.mask));
        if (!synth.eval_views.empty())
            for (const query::OvsCategory& c : query::synth_ovs_categories(synth.eval_labels[0], qcam.width, qcam.height))
                if (c.category == text) write_png((out / (stem + "_truth.png")).string(), mask_png(c.mask));
        nlohmann::json j = {{"text", text}, {"best_pixel", {r.best_x, r.best_y}}, {"instances", r.instances.size()}};
        std::string where = "no voxel above the threshold";
        if (!r.instances.empty()) {
            const query::QueryInstance& b = r.instances[0];
            where = fmt::format("box ({:.2f}, {:.2f}, {:.2f})-({:.2f}, {:.2f}, {:.2f}) m, centre ({:.2f}, {:.2f}, {:.2f}), {} voxels",
                                b.box_min.x, b.box_min.y, b.box_min.z, b.box_max.x, b.box_max.y, b.box_max.z, b.center.x, b.center.y,
                                b.center.z, b.voxels);
            j["box_min"] = {b.box_min.x, b.box_min.y, b.box_min.z};
            j["box_max"] = {b.box_max.x, b.box_max.y, b.box_max.z};
            j["center"] = {b.center.x, b.center.y, b.center.z};
        }
        // The truth, where the text names an object of the room.
        for (const synth::SynthObject& obj : synth.objects)
            if (obj.label == text) {
                where += fmt::format("; true box ({:.2f}, {:.2f}, {:.2f})-({:.2f}, {:.2f}, {:.2f})", obj.bbox_min.x, obj.bbox_min.y,
                                     obj.bbox_min.z, obj.bbox_max.x, obj.bbox_max.y, obj.bbox_max.z);
                j["true_box_min"] = {obj.bbox_min.x, obj.bbox_min.y, obj.bbox_min.z};
                j["true_box_max"] = {obj.bbox_max.x, obj.bbox_max.y, obj.bbox_max.z};
            }
        fmt::print("  \"{}\": best pixel ({}, {}); 3D: {}\n    wrote {}_relevancy.png, {}_voxels.ply/.glb\n", text, r.best_x, r.best_y, where, stem,
                   stem);
        queries.push_back(j);
    }

    const query::OvsReport ovs = query::evaluate_ovs(scene, *encoder, query::synth_ovs_views(synth));
    if (args.flag("verbose"))
        for (const query::OvsPair& p : ovs.pairs)
            fmt::print("    {} {:<16} IoU {:5.1f}%  {}  predicted {} px, true {} px\n", p.view, p.category, 100 * p.iou,
                       p.hit ? "hit " : "miss", p.predicted_pixels, p.true_pixels);
    fmt::print("[6/6] open-vocabulary scores over {} (view, category) pairs (LangSplat protocol): mIoU {:.1f}%, localization {:.1f}%\n",
               ovs.pairs.size(), 100 * ovs.miou, 100 * ovs.accuracy);
    nlohmann::json per_category = nlohmann::json::object();
    for (const auto& [name, c] : ovs.per_category) {
        fmt::print("  {:<16} views {}  IoU {:5.1f}%  localized {}/{}\n", name, c.pairs, 100 * c.miou, c.hits, c.pairs);
        per_category[name] = {{"views", c.pairs}, {"miou", c.miou}, {"hits", c.hits}};
    }

    const nlohmann::json result = {{"program", "langsvr demo"},
                                   {"seed", so.seed},
                                   {"views", so.num_views},
                                   {"width", so.width},
                                   {"height", so.height},
                                   {"iterations", iterations},
                                   {"train_seconds", train_seconds},
                                   {"total_seconds", seconds_since(start)},
                                   {"voxels", scene.voxels.num_voxels()},
                                   {"psnr", heldout.psnr},
                                   {"ssim", heldout.ssim},
                                   {"ovs_pairs", ovs.pairs.size()},
                                   {"miou", ovs.miou},
                                   {"localization_accuracy", ovs.accuracy},
                                   {"per_category", per_category},
                                   {"queries", queries},
                                   {"options", train_options_to_json(o)}};
    const std::string text = result.dump(2) + "\n";
    write_file_atomically((out / "demo.json").string(), text.data(), text.size());
    fmt::print("\ndone in {:.0f} s (training {:.0f} s): PSNR {:.2f} dB, mIoU {:.1f}%, localization {:.1f}%; results in {}\n",
               seconds_since(start), train_seconds, heldout.psnr, 100 * ovs.miou, 100 * ovs.accuracy, out.string());
    return 0;
}

}  // namespace langsvr::cli
