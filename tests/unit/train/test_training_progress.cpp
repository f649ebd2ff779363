// SPDX-License-Identifier: Apache-2.0
// Training makes measurable progress on the procedural room, and the progress reports say so.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>

#include "langsvr/train/data_source.h"
#include "train_fixtures.h"

using namespace langsvr;
using namespace langsvr::test;

TEST_CASE("a short run with the default schedule improves training and held-out PSNR by more than 3 dB") {
    const Dataset& data = tiny_dataset();
    REQUIRE(data.test.size() == 2);
    TrainOptions o = default_train_options(data, 60);
    o.init_level = 4;
    o.feature_dim = 0;  // the image terms only: the language terms fall more slowly (test_language_training.cpp)
    // The presets cap the short-run learning-rate boost at 2x (right for 1k-20k iterations);
    // a 60-iteration run needs larger steps to show progress.
    o.lr_density *= 8;
    o.lr_sh0 *= 8;
    o.lr_shs *= 8;
    o.log_every = 1;
    Trainer t(data, o);
    const EvalResult train0 = evaluate_views(t.scene(), data.train, t.render_settings());
    const EvalResult test0 = evaluate_views(t.scene(), data.test, t.render_settings());
    CHECK(train0.views == int(data.train.size()));
    CHECK(test0.views == 2);

    double first_loss = -1, last_loss = -1, last_psnr = 0;
    int reports = 0;
    t.run([&](const TrainProgress& p) {
        CHECK(std::isfinite(p.loss));
        CHECK(p.total == 60);
        CHECK(p.voxels == t.scene().num_voxels());
        if (first_loss < 0) first_loss = p.loss;
        last_loss = p.loss;
        last_psnr = p.psnr;
        ++reports;
        return true;
    });
    CHECK(reports == 60);  // log_every 1
    CHECK(t.state().iteration == 60);

    const EvalResult train1 = evaluate_views(t.scene(), data.train, t.render_settings());
    const EvalResult test1 = evaluate_views(t.scene(), data.test, t.render_settings());
    MESSAGE("training PSNR " << train0.psnr << " -> " << train1.psnr << " dB, held-out " << test0.psnr << " -> "
                             << test1.psnr << " dB, loss " << first_loss << " -> " << last_loss << ", "
                             << t.scene().num_voxels() << " voxels");
    CHECK(train1.psnr > train0.psnr + 3.0);
    CHECK(test1.psnr > test0.psnr + 3.0);
    CHECK(train1.ssim > train0.ssim);
    CHECK(last_loss < 0.5 * first_loss);
    CHECK(last_psnr > train0.psnr + 3.0);
    // The scene is still a valid scene after the structure changes.
    CHECK_NOTHROW(t.scene().check_invariants());
}

TEST_CASE("evaluate_views of no views reports nothing") {
    const Dataset& data = tiny_dataset();
    Trainer t(data, tiny_train_options(20));
    const EvalResult r = evaluate_views(t.scene(), {}, t.render_settings());
    CHECK(r.views == 0);
    CHECK(r.psnr == 0);
}

TEST_CASE("render_rgb returns an image of the camera's size with values in [0, 1]") {
    const Dataset& data = tiny_dataset();
    Trainer t(data, tiny_train_options(20));
    t.run();
    const Camera& cam = data.test[0].camera;
    const ImageF img = render_rgb(t.scene(), cam, t.render_settings());
    CHECK(img.width == cam.width);
    CHECK(img.height == cam.height);
    CHECK(img.channels == 3);
    REQUIRE(img.data.size() == size_t(cam.width) * cam.height * 3);
    float lo = 1, hi = 0;
    for (float v : img.data) {
        lo = std::min(lo, v);
        hi = std::max(hi, v);
    }
    CHECK(lo >= 0.0f);
    CHECK(hi <= 1.0f);
    CHECK(hi > lo);  // not a blank image after training
}

TEST_CASE("profiling: stage times count every iteration and structure change, and change nothing") {
    const Dataset& data = tiny_dataset();
    TrainOptions o = tiny_train_options(40);
    o.feature_dim = 0;
    o.adapt_every = 20000 * 10 / 40;  // a structure change every 10 iterations
    o.checkpoint_path.clear();
    Trainer profiled(data, o), plain(data, o);
    CHECK(profiled.stage_times().empty());  // off by default
    profiled.set_profiling(true);
    profiled.run();
    plain.run();
    check_same_scene(profiled.scene(), plain.scene());  // timing does not touch the training
    auto find = [&](const std::string& name) -> StageTime {
        for (const StageTime& t : profiled.stage_times())
            if (t.stage == name) return t;
        FAIL("no stage " << name);
        return {};
    };
    const StageTime iteration = find("host: iteration (render, losses, backward, Adam; uploads included)");
    CHECK(iteration.calls == 40);
    CHECK(iteration.milliseconds > 0);
    const StageTime change = find("host: structure change");
    CHECK(change.calls == 3);  // at iterations 10, 20 and 30 (none within the last half interval)
    // The parts of a structure change add up to at most the whole.
    double parts = 0;
    for (const char* part : {"host: structure change: download from the GPU", "host: structure change: max weights",
                             "host: structure change: prune mask", "host: structure change: subdivide choice",
                             "host: structure change: grid rebuild"}) {
        const StageTime t = find(part);
        CHECK(t.calls == 3);
        parts += t.milliseconds;
    }
    CHECK(parts <= change.milliseconds * 1.001 + 0.01);
    profiled.set_profiling(false);
    CHECK(profiled.stage_times().empty());
}
