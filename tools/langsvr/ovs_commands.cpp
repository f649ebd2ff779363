// SPDX-License-Identifier: Apache-2.0
// `langsvr synth` (the procedural room written to disk) and `langsvr eval-ovs` (the LERF-OVS
// evaluation of trained scenes against label folders).
#include <fmt/format.h>

#include <chrono>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "cli_args.h"
#include "commands.h"
#include "langsvr/io/lsvr_file.h"
#include "langsvr/query/ovs_evaluation.h"
#include "langsvr/synth/procedural_scene.h"
#include "langsvr/util/files.h"

namespace fs = std::filesystem;

namespace langsvr::cli {

int cmd_synth(int argc, char** argv) {
    const Args args(argc, argv, 2, {.values = {"out", "seed", "views", "width", "height", "eval-views", "eval-size", "threads"}});
    const std::string out = args.require("out");
    synth::SynthOptions so;
    so.seed = uint64_t(args.get_int("seed", 1, 0, 9223372036854775807LL));
    so.num_views = int(args.get_int("views", 128, 2));
    so.width = int(args.get_int("width", 72, 16, 4096));
    so.height = int(args.get_int("height", 72, 16, 4096));
    so.num_eval_views = int(args.get_int("eval-views", so.num_eval_views, 0, 1000));
    so.eval_width = so.eval_height = int(args.get_int("eval-size", 1024, 16, 4096));
    const auto start = std::chrono::steady_clock::now();
    fmt::print("building the procedural room (seed {}, {} views at {}x{}, {} labelled views at {}x{}) ...\n", so.seed, so.num_views,
               so.width, so.height, so.num_eval_views, so.eval_width, so.eval_height);
    std::fflush(stdout);
    const synth::SynthScene scene = synth::make_synth_scene(so);
    fmt::print("writing {} ...\n", out);
    std::fflush(stdout);
    synth::write_synth_dataset(scene, out);
    fmt::print("wrote {} training, {} held-out and {} labelled views in {:.1f} s:\n"
               "  train:    langsvr train --data {} --out DIR\n"
               "  evaluate: langsvr eval-ovs --scene DIR/scene.lsvr --labels {}/labels --cameras {}/transforms_eval.json\n",
               scene.dataset.train.size(), scene.dataset.test.size(), scene.eval_views.size(),
               std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), out, out, out);
    return 0;
}

namespace {

/// The cameras of a transforms file or dataset (names and poses; images are loaded and dropped).
std::vector<SceneCamera> cameras_of(const std::string& path) {
    DatasetOptions o;
    o.test_every = 0;
    o.language_features = "none";
    const Dataset d = load_dataset(path, o);
    std::vector<SceneCamera> out;
    for (const View& v : d.train) out.push_back({v.name, "train", v.camera});
    for (const View& v : d.test) out.push_back({v.name, "test", v.camera});
    return out;
}

}  // namespace

int cmd_eval_ovs(int argc, char** argv) {
    const Args args(argc, argv, 2, {.values = {"clip-model", "json", "threads"}, .flags = {"verbose"}, .repeated = {"scene", "labels", "cameras"}});
    const std::vector<std::string> scenes = args.get_all("scene"), labels = args.get_all("labels"), cameras = args.get_all("cameras");
    if (scenes.empty()) throw UsageError("--scene FILE.lsvr is required (repeat --scene/--labels for several scenes)");
    if (labels.size() != scenes.size()) throw UsageError(fmt::format("{} --scene but {} --labels: give one label folder per scene", scenes.size(), labels.size()));
    if (!cameras.empty() && cameras.size() != scenes.size())
        throw UsageError(fmt::format("{} --cameras for {} scenes: give none or one per scene", cameras.size(), scenes.size()));
    const std::string json_path = args.get("json");
    TextEncoderSettings text_settings;
    text_settings.clip_model_path = args.get("clip-model");

    nlohmann::json per_scene = nlohmann::json::array();
    double miou_sum = 0, accuracy_sum = 0;
    for (size_t si = 0; si < scenes.size(); ++si) {
        const Scene scene = read_scene_file(scenes[si]);
        if (!scene.language) throw Error(Status::invalid_argument, scenes[si] + ": the scene has no language features (trained RGB-only)");
        std::vector<SceneCamera> cams = scene.cameras;
        if (!cameras.empty()) {
            std::vector<SceneCamera> more = cameras_of(cameras[si]);
            cams.insert(cams.begin(), more.begin(), more.end());  // the camera file wins on a shared name
        }
        const std::vector<query::OvsView> views = query::read_ovs_views(labels[si], cams);
        const auto encoder = make_text_encoder(scene.language->text_encoder, text_settings);
        fmt::print("{}: {} labelled views from {} (text encoder: {})\n", scenes[si], views.size(), labels[si], encoder->name());
        std::fflush(stdout);
        const query::OvsReport r = query::evaluate_ovs(scene, *encoder, views, [](size_t done, size_t total) {
            fmt::print("  view {}/{}\n", done, total);
            std::fflush(stdout);
        });
        if (args.flag("verbose"))
            for (const query::OvsPair& p : r.pairs)
                fmt::print("    {:<16} {:<24} IoU {:5.1f}%  {}  level s/m/l {}/{}  predicted {} px, true {} px\n", p.view, p.category,
                           100 * p.iou, p.hit ? "hit " : "miss", "?sml"[p.segmentation_level], "?sml"[p.localization_level],
                           p.predicted_pixels, p.true_pixels);
        nlohmann::json categories = nlohmann::json::object();
        for (const auto& [name, c] : r.per_category) {
            fmt::print("  {:<24} views {:3d}  IoU {:5.1f}%  localized {}/{}\n", name, c.pairs, 100 * c.miou, c.hits, c.pairs);
            categories[name] = {{"views", c.pairs}, {"miou", c.miou}, {"hits", c.hits}};
        }
        fmt::print("  {} (view, category) pairs: mIoU {:.1f}%, localization accuracy {:.1f}%\n", r.pairs.size(), 100 * r.miou,
                   100 * r.accuracy);
        nlohmann::json pairs = nlohmann::json::array();
        for (const query::OvsPair& p : r.pairs)
            pairs.push_back({{"view", p.view}, {"category", p.category}, {"iou", p.iou}, {"hit", p.hit},
                             {"segmentation_level", p.segmentation_level}, {"localization_level", p.localization_level}});
        per_scene.push_back({{"scene", scenes[si]}, {"labels", labels[si]}, {"pairs", r.pairs.size()}, {"miou", r.miou},
                             {"localization_accuracy", r.accuracy}, {"per_category", categories}, {"per_pair", pairs}});
        miou_sum += r.miou;
        accuracy_sum += r.accuracy;
    }
    const double n = double(scenes.size());
    if (scenes.size() > 1)
        fmt::print("mean over {} scenes: mIoU {:.1f}%, localization accuracy {:.1f}%\n", scenes.size(), 100 * miou_sum / n,
                   100 * accuracy_sum / n);
    if (!json_path.empty()) {
        const nlohmann::json j = {{"program", "langsvr eval-ovs"}, {"scenes", per_scene}, {"mean_miou", miou_sum / n},
                                  {"mean_localization_accuracy", accuracy_sum / n}};
        const std::string text = j.dump(2) + "\n";
        write_file_atomically(json_path, text.data(), text.size());
        fmt::print("wrote {}\n", json_path);
    }
    return 0;
}

}  // namespace langsvr::cli
