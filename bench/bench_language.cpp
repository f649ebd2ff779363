// SPDX-License-Identifier: Apache-2.0
// bench_language: the LangSVR ablation on the procedural room (noisy features, 15% inconsistent
// masks). Trains the room once per configuration and scores open-vocabulary segmentation (mIoU)
// and localization accuracy on the labelled novel views by the LangSplat protocol, plus PSNR.
#include <fmt/format.h>

#include <map>
#include <string>
#include <vector>

#include "bench_common.h"
#include "langsvr/language/text_encoder.h"
#include "langsvr/query/ovs_evaluation.h"
#include "langsvr/synth/procedural_scene.h"
#include "langsvr/train/data_source.h"
#include "langsvr/train/train_options_io.h"
#include "langsvr/train/trainer.h"
#include "langsvr/util/parallel.h"

using namespace langsvr;
using namespace langsvr::bench;

namespace {

constexpr const char* kUsage = R"(usage: bench_language [options]

Trains the procedural room (the demo's: 128 views at 72x72, labelled novel views at 1024x1024)
once per configuration and scores it by the LangSplat protocol on the labelled views:
  full           LangSVR: one-stage joint training, confidence-weighted L_f + L_c, feature
                 modulation (modulation=true)
  no-confidence  the same with the confidence frozen at its start (lr_confidence=0): L_f is a
                 plain L1 and L_c a constant
  no-modulation  the same without the feature modulation module (modulation=false)
  lifted-after   two stages: RGB only for the first half, then the language fields alone on the
                 frozen reconstruction (language_stage_from=0.5)
  lifted-after-no-modulation   the same two stages without the modulation module

options:
  --iterations N   training iterations per run (default 1500, the demo's)
  --views N        training views of the room (default 128)
  --size S         training image size S x S (default 72)
  --eval-size S    labelled view size (default 1024)
  --seed S         room and training seed (default 1)
  --runs LIST      comma-separated subset of the runs above (default: all)
  --set NAME=VALUE override one training option in every run (repeatable)
  --threads N      CPU threads (sets LANGSVR_NUM_THREADS)
  --json PATH      result file (default bench_language.json), written atomically
)";

struct RunResult {
    std::string name;
    double miou = 0, accuracy = 0, psnr = 0, train_seconds = 0;
    size_t voxels = 0, pairs = 0;
    std::map<std::string, query::OvsReport::Category> per_category;
};

RunResult run_one(const RunConfig& config, const synth::SynthScene& room, int iterations, uint64_t seed,
                  const std::vector<std::string>& common_settings) {
    const Dataset& data = room.dataset;
    const TrainOptions o = run_options(config, data, iterations, seed, common_settings);
    Trainer trainer(data, o);
    train_with_progress(trainer, o.log_every);
    RunResult res;
    res.name = config.name;
    res.train_seconds = trainer.state().elapsed_seconds;
    const Scene scene = trainer.export_scene();
    res.voxels = scene.voxels.num_voxels();
    res.psnr = evaluate_views(scene.voxels, data.test, trainer.render_settings()).psnr;
    const std::unique_ptr<TextEncoder> encoder = make_text_encoder(scene.language->text_encoder, {});
    const query::OvsReport ovs = query::evaluate_ovs(scene, *encoder, query::synth_ovs_views(room));
    res.miou = ovs.miou;
    res.accuracy = ovs.accuracy;
    res.pairs = ovs.pairs.size();
    res.per_category = ovs.per_category;
    fmt::print("  mIoU {:.1f}%  localization {:.1f}%  held-out PSNR {:.2f} dB\n", 100 * res.miou, 100 * res.accuracy, res.psnr);
    std::fflush(stdout);
    return res;
}

int run(int argc, char** argv) {
    const cli::Args args(argc, argv, 1,
                         {.values = {"iterations", "views", "size", "eval-size", "seed", "runs", "threads", "json"},
                          .repeated = {"set"}});
    if (args.help()) {
        std::fputs(kUsage, stdout);
        return 0;
    }
    const int iterations = int(args.get_int("iterations", 1500, 1));
    synth::SynthOptions so;
    so.seed = uint64_t(args.get_int("seed", 1, 0, 9223372036854775807LL));
    so.num_views = int(args.get_int("views", 128, 2));
    so.width = so.height = int(args.get_int("size", 72, 16, 4096));
    so.eval_width = so.eval_height = int(args.get_int("eval-size", 1024, 16, 4096));
    const std::string json_path = args.get("json", "bench_language.json");
    args.get_int("threads", 0, 1);  // validated; applied before parsing
    require_output_folder(json_path);

    const std::vector<RunConfig> known = {{"full", {"modulation=true"}},
                                          {"no-confidence", {"modulation=true", "lr_confidence=0"}},
                                          {"no-modulation", {"modulation=false"}},
                                          {"lifted-after", {"modulation=true", "language_stage_from=0.5"}},
                                          {"lifted-after-no-modulation", {"modulation=false", "language_stage_from=0.5"}}};
    const std::vector<RunConfig> runs = select_runs(args.get("runs", run_names(known)), known);

    fmt::print("building the procedural room: {} views at {}x{}, {} labelled views at {}x{} ...\n", so.num_views, so.width,
               so.height, so.num_eval_views, so.eval_width, so.eval_height);
    std::fflush(stdout);
    const synth::SynthScene room = synth::make_synth_scene(so);
    std::vector<RunResult> results;
    for (const RunConfig& config : runs) results.push_back(run_one(config, room, iterations, so.seed, args.get_all("set")));

    std::vector<std::string> names;
    for (const RunResult& r : results) names.push_back(r.name);
    auto cells = [&](auto value) {
        std::vector<std::string> out;
        for (const RunResult& r : results) out.push_back(value(r));
        return out;
    };
    print_run_table(names, {{"mIoU", cells([](const RunResult& r) { return fmt::format("{:.1f}%", 100 * r.miou); })},
                            {"localization", cells([](const RunResult& r) { return fmt::format("{:.1f}%", 100 * r.accuracy); })},
                            {"held-out PSNR (dB)", cells([](const RunResult& r) { return fmt::format("{:.2f}", r.psnr); })},
                            {"(view, category) pairs", cells([](const RunResult& r) { return fmt::format("{}", r.pairs); })},
                            {"train (s)", cells([](const RunResult& r) { return fmt::format("{:.0f}", r.train_seconds); })}});

    nlohmann::json j = provenance(argc, argv, num_threads());
    j["room"] = {{"views", so.num_views}, {"size", so.width}, {"eval_size", so.eval_width}, {"seed", so.seed},
                 {"inconsistent_mask_fraction", so.inconsistent_mask_fraction}, {"feature_noise", so.feature_noise}};
    j["iterations"] = iterations;
    nlohmann::json rows = nlohmann::json::array();
    for (size_t i = 0; i < results.size(); ++i) {
        const RunResult& r = results[i];
        nlohmann::json categories = nlohmann::json::object();
        for (const auto& [name, c] : r.per_category) categories[name] = {{"pairs", c.pairs}, {"hits", c.hits}, {"miou", c.miou}};
        rows.push_back({{"run", r.name},
                        {"settings", runs[i].settings},
                        {"miou", r.miou},
                        {"localization_accuracy", r.accuracy},
                        {"psnr", r.psnr},
                        {"pairs", r.pairs},
                        {"voxels", r.voxels},
                        {"train_seconds", r.train_seconds},
                        {"per_category", categories}});
    }
    j["runs"] = rows;
    write_json_atomic(json_path, j);
    fmt::print("wrote {}\n", json_path);
    return 0;
}

}  // namespace

int main(int argc, char** argv) { return run_bench_main("bench_language", kUsage, argc, argv, run); }
