// SPDX-License-Identifier: Apache-2.0
// The depth-normal consistency regularizer in training: it enters the loss from its start
// iteration on and makes the rendered normals agree better with the median depth's normals.
#include <cmath>
#include <vector>

#include "langsvr/loss/depth_losses.h"
#include "langsvr/render/scene_render.h"
#include "test_support.h"
#include "train_fixtures.h"

using namespace langsvr;
using namespace langsvr::test;

namespace {

/// Mean over the training views of depth_normal_loss for the trained scene.
double mean_depth_normal_disagreement(const VoxelScene& scene, const Dataset& data) {
    double total = 0;
    for (const View& view : data.train) {
        raster::RenderResult<float> r;
        raster::render_forward(scene.grid, params_of(scene), view.camera, render_settings_for(scene),
                               raster::channel_normal | raster::channel_median_depth, r);
        const std::vector<float> target = loss::normals_from_depth(r.median_depth.data(), view.camera);
        total += loss::depth_normal_loss(r.normal.data(), target.data(), r.transmittance.size(), (float*)nullptr);
    }
    return total / double(data.train.size());
}

}  // namespace

TEST_CASE("depth-normal regularizer: adds to the loss from its start and improves normal agreement") {
    const Dataset& data = tiny_dataset();
    TrainOptions plain = tiny_train_options(60);
    TrainOptions regularized = plain;
    regularized.lambda_depth_normal = 0.05;
    regularized.depth_normal_from = 0.5;  // iterations 31..60
    Trainer a(data, plain), b(data, regularized);
    for (int it = 1; it <= 31; ++it) {
        TrainProgress pa, pb;
        REQUIRE(a.step(&pa));
        REQUIRE(b.step(&pb));
        CAPTURE(it);
        if (it <= 30) CHECK(pa.loss == pb.loss);  // not yet on: the runs are the same
        else CHECK(pb.loss > pa.loss);            // on: a non-negative term joins the same loss
    }
    a.run();
    b.run();
    const double da = mean_depth_normal_disagreement(a.scene(), data), db = mean_depth_normal_disagreement(b.scene(), data);
    MESSAGE("mean 1 - <N_r, N_d> over the training views: " << da << " without, " << db << " with the regularizer");
    CHECK(db < da);

    TrainOptions bad = plain;
    bad.lambda_depth_normal = -1;
    CHECK_THROWS_WITH_AS(Trainer(data, bad), doctest::Contains("lambda_depth_normal"), Error);
    bad = plain;
    bad.depth_normal_from = 2;
    CHECK_THROWS_WITH_AS(Trainer(data, bad), doctest::Contains("depth_normal_from"), Error);
}
