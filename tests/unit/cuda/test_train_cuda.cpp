// SPDX-License-Identifier: Apache-2.0
// The Trainer's CUDA backend (TrainOptions::backend = "cuda") against the CPU backend on the
// tiny procedural room: the same schedule (views, structure changes, SH growth) gives the same
// voxel counts, losses within a few percent at every iteration (fp32 sums in another order move
// Adam's first steps a little: an exact match is not expected), and held-out PSNR within
// 0.3 dB; checkpoints save and resume; options the GPU does not train are refused. Without a GPU
// each case logs "SKIPPED" with the reason.
#include <doctest/doctest.h>

#include <cmath>

#include "../train/train_fixtures.h"
#include "cuda_test_util.h"
#include "langsvr/train/trainer.h"

using namespace langsvr;
using namespace langsvr::test::cuda;

namespace {

struct Run {
    std::vector<double> loss;
    std::vector<size_t> voxels;
    double psnr = 0;
};

Run train(const TrainOptions& o) {
    Trainer t(test::tiny_dataset(), o);
    Run r;
    TrainProgress p;
    while (t.step(&p)) {
        r.loss.push_back(p.loss);
        r.voxels.push_back(p.voxels);
    }
    r.psnr = evaluate_views(t.scene(), test::tiny_dataset().test, t.render_settings()).psnr;
    return r;
}

}  // namespace

TEST_CASE("CUDA trainer: the same run as the CPU trainer, within fp32 noise") {
    if (!gpu_or_skip()) return;
    TrainOptions o = test::tiny_train_options(40);
    o.feature_dim = 0;
    o.lambda_ssim = 0.05;
    SUBCASE("at the photos' size") { o.supersample_max = 1.0; }
    SUBCASE("supersampled") {
        o.supersample_max = 1.5;
        o.supersample_from = 0.1;
        o.lambda_t_concentrate = 0.1;  // the transmittance term's averaged path too
    }
    const Run cpu = train(o);
    o.backend = "cuda";
    const Run gpu = train(o);
    REQUIRE(gpu.loss.size() == cpu.loss.size());
    // Prune and subdivide decisions near their thresholds may differ by a voxel or two.
    for (size_t i = 0; i < cpu.voxels.size(); ++i) {
        INFO("iteration " << i + 1);
        CHECK(std::abs(double(gpu.voxels[i]) - double(cpu.voxels[i])) <= 0.01 * double(cpu.voxels[i]));
    }
    double worst = 0;
    for (size_t i = 0; i < cpu.loss.size(); ++i) worst = std::max(worst, std::abs(gpu.loss[i] - cpu.loss[i]) / cpu.loss[i]);
    MESSAGE("CUDA trainer vs CPU: worst relative loss difference " << worst << ", held-out PSNR " << gpu.psnr << " vs " << cpu.psnr);
    CHECK(worst < 0.05);
    CHECK(std::abs(gpu.psnr - cpu.psnr) < 0.3);
    CHECK(gpu.loss.back() < 0.8 * gpu.loss.front());
}

TEST_CASE("CUDA trainer: checkpoints save the GPU's state and resume it") {
    if (!gpu_or_skip()) return;
    const test::TempDir dir;
    TrainOptions o = test::tiny_train_options(40);
    o.feature_dim = 0;
    o.backend = "cuda";
    o.checkpoint_path = dir.file("run.ckpt");
    Trainer first(test::tiny_dataset(), o);
    // Iteration 25 is a structure change (one every 5): the checkpoint must hold the restarted
    // moments of the new grid, not the GPU's old ones.
    for (int i = 0; i < 25; ++i) first.step();
    first.save_checkpoint(o.checkpoint_path);
    CHECK(first.state().density.step == 0);
    // The checkpoint holds the GPU's parameters: its scene renders like the live one.
    const VoxelScene saved = read_checkpoint_scene(o.checkpoint_path);
    CHECK(saved.fields.sh == first.scene().fields.sh);
    Trainer resumed(test::tiny_dataset(), o);
    resumed.load_checkpoint(o.checkpoint_path);
    CHECK(resumed.state().iteration == 25);
    // Loading then saving again keeps what was loaded.
    const std::string again = dir.file("again.ckpt");
    resumed.save_checkpoint(again);
    CHECK(read_checkpoint_scene(again).fields.sh == saved.fields.sh);
    TrainProgress a, b;
    while (first.step(&a)) {
        REQUIRE(resumed.step(&b));
        CHECK(b.voxels == a.voxels);
        CHECK(b.loss == doctest::Approx(a.loss).epsilon(0.05));
    }
    CHECK_FALSE(resumed.step());
}

TEST_CASE("CUDA trainer: options it does not train are refused with their names") {
    if (!gpu_or_skip()) return;
    TrainOptions o = test::tiny_train_options(10);
    o.backend = "cuda";
    o.feature_dim = 8;
    LANGSVR_CHECK_ERROR_CONTAINS(Trainer(test::tiny_dataset(), o), "language features");
    o.feature_dim = 0;
    o.lambda_depth_normal = 0.1;
    LANGSVR_CHECK_ERROR_CONTAINS(Trainer(test::tiny_dataset(), o), "lambda_depth_normal");
}

TEST_CASE("CUDA trainer: without a GPU the backend is refused, and unknown backends always") {
    TrainOptions o = test::tiny_train_options(10);
    o.backend = "gpu";
    LANGSVR_CHECK_ERROR_CONTAINS(Trainer(test::tiny_dataset(), o), "backend 'gpu' is not cpu or cuda");
    if (raster::cuda_device_available()) return;
    o.backend = "cuda";
    o.feature_dim = 0;
    LANGSVR_CHECK_ERROR_STATUS(Trainer(test::tiny_dataset(), o), Status::unsupported);
}
