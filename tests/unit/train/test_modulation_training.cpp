// SPDX-License-Identifier: Apache-2.0
// Training with LangSVR's feature modulation: the losses fall, the module is stored in the
// .lsvr and in checkpoints (a resumed run is bit-identical), queries go through its embedding,
// and unsupported set-ups are refused.
#include <doctest/doctest.h>

#include <cmath>

#include <filesystem>

#include "langsvr/io/lsvr_file.h"
#include "langsvr/language/text_encoder.h"
#include "langsvr/query/scene_query.h"
#include "langsvr/synth/procedural_scene.h"
#include "train_fixtures.h"

using namespace langsvr;
using namespace langsvr::test;

namespace {

const synth::SynthScene& tiny_scene() { return tiny_language_scene(); }

TrainOptions modulation_options(int iterations) {
    TrainOptions o = tiny_language_options(iterations);
    o.modulation = true;
    o.lr_modulation = 0.01;
    return o;
}

}  // namespace

TEST_CASE("modulation training: the loss falls, the module is stored and queries embed through it") {
    const synth::SynthScene& s = tiny_scene();
    Trainer t(s.dataset, modulation_options(120));
    REQUIRE(t.language().has_value());
    const FeatureModulation initial = t.language()->modulation;
    REQUIRE_FALSE(initial.empty());
    CHECK(initial.k == 8);
    std::vector<double> losses;
    t.run([&](const TrainProgress& p) {
        losses.push_back(p.loss);
        return true;
    });
    double first = 0, last = 0;
    const size_t tenth = losses.size() / 10;
    for (size_t i = 0; i < tenth; ++i) first += losses[i], last += losses[losses.size() - 1 - i];
    MESSAGE("loss first tenth " << first / tenth << ", last tenth " << last / tenth);
    CHECK(last < 0.7 * first);
    // Every parameter group moved (the module is trained, not carried along).
    const auto before = initial.groups();
    const auto after = t.language()->modulation.groups();
    for (int g = 0; g < FeatureModulation::kNumGroups; ++g) CHECK_MESSAGE(*before[size_t(g)] != *after[size_t(g)], FeatureModulation::group_name(g));

    const Scene scene = t.export_scene();
    CHECK_NOTHROW(scene.check_invariants());
    const std::string path = (std::filesystem::temp_directory_path() / "langsvr_modulation_export.lsvr").string();
    write_scene_file(path, scene);
    const Scene back = read_scene_file(path);
    std::filesystem::remove(path);
    REQUIRE(back.language.has_value());
    REQUIRE_FALSE(back.language->modulation.empty());
    const auto stored = scene.language->modulation.groups();
    const auto loaded = back.language->modulation.groups();
    for (int g = 0; g < FeatureModulation::kNumGroups; ++g) CHECK(same_bits(*stored[size_t(g)], *loaded[size_t(g)]));

    // Queries embed first: the relevancy of the stored latents equals embedding them by hand and
    // then the codec path.
    const auto encoder = make_text_encoder(back.language->text_encoder, {});
    const query::QueryEmbeddings e = query::embed_text(*encoder, "red ball");
    const size_t n = back.voxels.num_voxels();
    std::vector<float> through(n), by_hand(n), m_f(n * 8);
    query::language_relevancy(*back.language, e, back.voxels.fields.feature.data(), n, 8, through.data());
    for (size_t v = 0; v < n; ++v) back.language->modulation.embed(back.voxels.fields.feature.data() + v * 8, m_f.data() + v * 8);
    query::latent_relevancy(back.language->codec, e, m_f.data(), n, 8, by_hand.data());
    double worst = 0;
    for (size_t v = 0; v < n; ++v) worst = std::max(worst, double(std::abs(through[v] - by_hand[v])));
    CHECK(worst < 1e-4);  // embed_batch and embed agree up to float rounding
    std::vector<float> plain(n);
    query::latent_relevancy(back.language->codec, e, back.voxels.fields.feature.data(), n, 8, plain.data());
    CHECK(plain != through);  // the embedding is not skipped
}

TEST_CASE("modulation training: a resumed run equals an uninterrupted one bit for bit") {
    const synth::SynthScene& s = tiny_scene();
    const std::string path = (std::filesystem::temp_directory_path() / "langsvr_modulation_resume.ckpt").string();
    const TrainOptions o = modulation_options(40);
    const auto [full, resumed] = full_and_resumed(s.dataset, o, 23, path);
    CHECK(same_bits(full->scene().fields.feature, resumed->scene().fields.feature));
    CHECK(same_bits(full->scene().fields.density, resumed->scene().fields.density));
    const auto a = full->language()->modulation.groups();
    const auto b = resumed->language()->modulation.groups();
    for (int g = 0; g < FeatureModulation::kNumGroups; ++g) CHECK(same_bits(*a[size_t(g)], *b[size_t(g)]));
    // A checkpoint without the module does not load into a run with it.
    TrainOptions plain = o;
    plain.modulation = false;
    Trainer without(s.dataset, plain);
    without.step();
    without.save_checkpoint(path);
    Trainer with(s.dataset, o);
    CHECK_THROWS_AS(with.load_checkpoint(path), Error);
    std::filesystem::remove(path);
}

TEST_CASE("modulation training: several language levels are refused with a clear message") {
    TrainOptions o = modulation_options(10);
    o.language_levels = "s,m";
    CHECK_THROWS_WITH_AS(Trainer(tiny_scene().dataset, o), doctest::Contains("feature modulation works on one language level"), Error);
}

TEST_CASE("geometric distillation in training: L_p and the patch-wise L_d add to the loss and move the fields") {
    synth::SynthOptions so = tiny_synth_options(1, 48, 48);
    so.geometry_feature_dim = 6;
    const synth::SynthScene s = synth::make_synth_scene(so);
    REQUIRE(s.dataset.train[0].geometry_features.channels == 6);
    TrainOptions plain = modulation_options(20);
    plain.modulation = false;
    TrainOptions distilled = plain;
    distilled.lambda_pattern = 1.0;
    distilled.lambda_depth_prior = 0.01;
    distilled.depth_patch = 8;
    Trainer a(s.dataset, plain), b(s.dataset, distilled);
    TrainProgress pa, pb;
    REQUIRE(a.step(&pa));
    REQUIRE(b.step(&pb));
    // Same first view and parameters: the difference is exactly the two extra terms, both >= 0.
    CHECK(std::isfinite(pb.loss));
    CHECK(pb.loss > pa.loss);
    a.run();
    b.run();
    CHECK(a.scene().fields.feature != b.scene().fields.feature);
    CHECK(a.scene().fields.density != b.scene().fields.density);  // L_d reaches the geometry
    for (float v : b.scene().fields.feature) REQUIRE(std::isfinite(v));
    TrainOptions bad = distilled;
    bad.depth_patch = 1;
    CHECK_THROWS_WITH_AS(Trainer(s.dataset, bad), doctest::Contains("depth_patch"), Error);
}

TEST_CASE("modulation training: lambda_raw_rgb adds the raw render's MSE and keeps m_i close to the photos") {
    const Dataset& data = tiny_scene().dataset;
    TrainOptions with = modulation_options(60), without = with;
    with.lambda_raw_rgb = 1.0;
    without.lambda_raw_rgb = 0.0;
    Trainer a(data, with), b(data, without);
    TrainProgress pa, pb;
    REQUIRE(a.step(&pa));
    REQUIRE(b.step(&pb));
    // At the start the module is the identity (m_m = m_i), so the extra term equals the image MSE.
    const double mse = std::pow(10.0, -pb.psnr / 10.0);
    CHECK(pa.loss - pb.loss == doctest::Approx(mse).epsilon(1e-4));
    a.run();
    b.run();
    const double raw_with = evaluate_views(a.scene(), data.train, a.render_settings()).psnr;
    const double raw_without = evaluate_views(b.scene(), data.train, b.render_settings()).psnr;
    MESSAGE("training-view PSNR of the raw render m_i: " << raw_with << " dB with, " << raw_without << " dB without");
    CHECK(raw_with > raw_without);
    TrainOptions bad = with;
    bad.lambda_raw_rgb = -1;
    CHECK_THROWS_WITH_AS(Trainer(data, bad), doctest::Contains("lambda_raw_rgb"), Error);
}

TEST_CASE("supersampled training with every loss on (modulation, L_f, L_c, L_p, L_d, depth-normal): finite, learning, not the plain run") {
    synth::SynthOptions so = tiny_synth_options(1, 48, 48);
    so.geometry_feature_dim = 6;
    const synth::SynthScene s = synth::make_synth_scene(so);
    TrainOptions o = modulation_options(30);
    o.lambda_pattern = 1.0;
    o.lambda_depth_prior = 0.01;
    o.depth_patch = 8;
    o.lambda_depth_normal = 0.05;
    o.depth_normal_from = 0.0;
    TrainOptions plain = o;
    plain.supersample_max = 1.0;
    o.supersample_max = 1.5;
    o.supersample_from = 0.0;  // every iteration
    Trainer a(s.dataset, o), b(s.dataset, plain);
    CHECK(a.options().supersample_max == 1.5);
    std::vector<double> losses;
    TrainProgress p;
    while (a.step(&p)) {
        REQUIRE(std::isfinite(p.loss));
        losses.push_back(p.loss);
    }
    b.run();
    REQUIRE(losses.size() == 30);
    CHECK(losses.back() < losses.front());
    for (float v : a.scene().fields.feature) REQUIRE(std::isfinite(v));
    for (float v : a.scene().fields.density) REQUIRE(std::isfinite(v));
    CHECK(a.scene().fields.density != b.scene().fields.density);
}
