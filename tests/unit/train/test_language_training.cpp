// SPDX-License-Identifier: Apache-2.0
// Joint RGB + language training on the procedural room: the language terms fall, the exported
// scene carries its language model, text queries find the object they name, and a resumed run
// is bit-identical with the language fields too.
#include <doctest/doctest.h>

#include <filesystem>

#include "langsvr/io/lsvr_file.h"
#include "langsvr/language/text_encoder.h"
#include "langsvr/query/relevancy.h"
#include "langsvr/query/scene_query.h"
#include "langsvr/synth/procedural_scene.h"
#include "train_fixtures.h"

using namespace langsvr;
using namespace langsvr::test;

namespace {

const synth::SynthScene& tiny_scene() { return tiny_language_scene(); }
TrainOptions language_options(int iterations) { return tiny_language_options(iterations); }

}  // namespace

TEST_CASE("language training: L_f falls, the scene exports its codec, levels and text encoder") {
    const synth::SynthScene& s = tiny_scene();
    Trainer t(s.dataset, language_options(120));
    REQUIRE(t.language().has_value());
    CHECK(t.language()->codec.latent_dim == 8);
    CHECK(t.language()->levels == std::vector<int>{2});
    CHECK(t.scene().fields.feature_dim == 8);
    std::vector<double> losses;
    t.run([&](const TrainProgress& p) {
        losses.push_back(p.loss);
        return true;
    });
    // The total loss includes the image terms; compare the first and last tenth.
    double first = 0, last = 0;
    const size_t tenth = losses.size() / 10;
    for (size_t i = 0; i < tenth; ++i) {
        first += losses[i];
        last += losses[losses.size() - 1 - i];
    }
    CHECK(last < 0.6 * first);
    const Scene scene = t.export_scene();
    REQUIRE(scene.language.has_value());
    CHECK(scene.language->text_encoder.kind == "lexicon");
    CHECK(scene.cameras.size() == s.dataset.train.size() + s.dataset.test.size());
    CHECK(scene.metadata.at("source") == s.dataset.source);
    CHECK(scene.language->negatives.size() == size_t(4) * 512);
    CHECK_NOTHROW(scene.check_invariants());
    // Through a .lsvr file and back: the language model survives bit for bit.
    const std::string path = (std::filesystem::temp_directory_path() / "langsvr_language_export.lsvr").string();
    write_scene_file(path, scene);
    const Scene back = read_scene_file(path);
    std::filesystem::remove(path);
    REQUIRE(back.language.has_value());
    CHECK(same_bits(back.language->negatives, scene.language->negatives));
    CHECK(same_bits(back.language->codec.basis, scene.language->codec.basis));
    CHECK(same_bits(back.voxels.fields.feature, scene.voxels.fields.feature));
    CHECK(back.language->levels == scene.language->levels);
}

TEST_CASE("language training: a text query lights up the named object in a training view") {
    const synth::SynthScene& s = tiny_scene();
    Trainer t(s.dataset, language_options(200));
    t.run();
    const Scene scene = t.export_scene();
    const auto encoder = make_text_encoder(scene.language->text_encoder, {});
    // The object covering most pixels of view 0, and its label.
    const synth::SynthGroundTruth& truth = s.train_truth[0];
    std::vector<int> count(s.objects.size(), 0);
    for (int32_t id : truth.instance.data)
        if (id >= 0 && !s.objects[id].room_surface) count[id]++;
    const int target = int(std::max_element(count.begin(), count.end()) - count.begin());
    REQUIRE(count[target] > 30);
    query::SceneQueryOptions qo;
    qo.camera = s.dataset.train[0].camera;
    const query::SceneQueryResult r = query::query_scene(scene, query::embed_text(*encoder, s.objects[target].label), qo);
    REQUIRE(r.has_map);
    double inside = 0, outside = 0;
    int n_in = 0, n_out = 0;
    for (size_t p = 0; p < truth.instance.data.size(); ++p) {
        if (truth.instance.data[p] == target) inside += r.relevancy.data[p], ++n_in;
        else outside += r.relevancy.data[p], ++n_out;
    }
    MESSAGE("'" << s.objects[target].label << "': mean relevancy inside " << inside / n_in << ", outside " << outside / n_out);
    CHECK(inside / n_in > outside / n_out + 0.1);
    // The 3D answer: the best instance's box overlaps the object's true box.
    REQUIRE(!r.instances.empty());
    const query::QueryInstance& best = r.instances[0];
    const synth::SynthObject& obj = s.objects[target];
    for (size_t i = 0; i < std::min<size_t>(r.instances.size(), 5); ++i) {
        const query::QueryInstance& q = r.instances[i];
        MESSAGE("instance " << i << ": " << q.voxels << " voxels, peak " << q.peak_relevancy << ", box (" << q.box_min.x << ", "
                            << q.box_min.y << ", " << q.box_min.z << ") - (" << q.box_max.x << ", " << q.box_max.y << ", "
                            << q.box_max.z << ")");
    }
    MESSAGE("object box (" << obj.bbox_min.x << ", " << obj.bbox_min.y << ", " << obj.bbox_min.z << ") - (" << obj.bbox_max.x << ", "
                           << obj.bbox_max.y << ", " << obj.bbox_max.z << ")");
    const bool overlap = best.box_min.x <= obj.bbox_max.x && best.box_max.x >= obj.bbox_min.x && best.box_min.y <= obj.bbox_max.y &&
                         best.box_max.y >= obj.bbox_min.y && best.box_min.z <= obj.bbox_max.z && best.box_max.z >= obj.bbox_min.z;
    CHECK(overlap);
}

TEST_CASE("language training: a resumed run equals an uninterrupted one bit for bit") {
    const synth::SynthScene& s = tiny_scene();
    const std::string path = (std::filesystem::temp_directory_path() / "langsvr_language_resume.ckpt").string();
    const auto [full, resumed] = full_and_resumed(s.dataset, language_options(40), 23, path);
    CHECK(same_bits(full->scene().fields.feature, resumed->scene().fields.feature));
    CHECK(same_bits(full->scene().fields.confidence, resumed->scene().fields.confidence));
    CHECK(same_bits(full->scene().fields.density, resumed->scene().fields.density));
}

TEST_CASE("language training: bad levels and dimensions are refused with a clear message") {
    const synth::SynthScene& s = tiny_scene();
    TrainOptions o = language_options(10);
    o.language_levels = "m,x";
    CHECK_THROWS_WITH_AS(Trainer(s.dataset, o), doctest::Contains("language_levels"), Error);
    o.language_levels = "m,m";
    CHECK_THROWS_AS(Trainer(s.dataset, o), Error);
    o.language_levels = "s,m,l";
    Trainer three(s.dataset, o);
    CHECK(three.scene().fields.feature_dim == 24);
    o = language_options(10);  // (assigning a 1-character literal trips GCC 12's -Wrestrict false positive)
    o.feature_dim = 600;
    CHECK_THROWS_AS(Trainer(s.dataset, o), Error);
}

TEST_CASE("language training in two stages: RGB only first, then the language fields alone on frozen geometry") {
    const Dataset& data = tiny_language_scene().dataset;
    TrainOptions o = tiny_language_options(40);
    o.language_stage_from = 0.5;  // iterations 1..20 RGB only, 21..40 language only
    Trainer t(data, o);
    for (int it = 1; it <= 20; ++it) REQUIRE(t.step());
    for (float f : t.scene().fields.feature) REQUIRE(f == 0.0f);  // not trained yet
    const VoxelScene reconstructed = t.scene();
    t.run();
    const VoxelScene& lifted = t.scene();
    // Geometry and colour are frozen: same grid, densities and SH bit for bit.
    CHECK(lifted.grid.paths == reconstructed.grid.paths);
    CHECK(same_bits(lifted.fields.density, reconstructed.fields.density));
    CHECK(same_bits(lifted.fields.sh, reconstructed.fields.sh));
    CHECK(lifted.active_sh_degree == reconstructed.active_sh_degree);
    // The language fields did train.
    CHECK(lifted.fields.feature != reconstructed.fields.feature);
    CHECK(lifted.fields.confidence != reconstructed.fields.confidence);

    TrainOptions bad = o;
    bad.language_stage_from = 1.0;
    CHECK_THROWS_WITH_AS(Trainer(data, bad), doctest::Contains("language_stage_from"), Error);
    // On RGB-only data the second stage would train nothing: refused.
    TrainOptions rgb_only = tiny_train_options(40);
    rgb_only.language_stage_from = 0.5;
    CHECK_THROWS_WITH_AS(Trainer(tiny_dataset(), rgb_only), doctest::Contains("no language features"), Error);
}
