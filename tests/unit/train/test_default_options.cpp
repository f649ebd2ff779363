// SPDX-License-Identifier: Apache-2.0
// default_train_options: presets per kind of dataset, learning rates per run length.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>

#include "langsvr/train/data_source.h"
#include "train_fixtures.h"

using namespace langsvr;

namespace {

Dataset kind(bool unbounded, float background) {
    Dataset d;
    d.unbounded = unbounded;
    d.background = background;
    return d;
}

}  // namespace

TEST_CASE("bounded scenes with a background concentrate transmittance and start SH at degree 0") {
    for (float bg : {0.0f, 1.0f}) {
        CAPTURE(bg);
        const TrainOptions o = default_train_options(kind(false, bg), 2000);
        CHECK(o.iterations == 2000);
        CHECK(o.lambda_t_concentrate > 0);
        CHECK(o.lambda_t_inside == 0);
        CHECK(o.sh_degree_start == 0);
        CHECK(o.sh_degree_max >= o.sh_degree_start);
        CHECK(o.subdivide_all_first);
    }
}

TEST_CASE("unbounded captures keep pixels opaque") {
    const TrainOptions o = default_train_options(kind(true, -1.0f), 2000);
    CHECK(o.lambda_t_inside > 0);
    CHECK(o.lambda_t_concentrate == 0);
    CHECK(o.background_levels == -1);  // the trainer picks background shells for unbounded data
}

TEST_CASE("enclosed scenes without background (the procedural room): SH capped, no distortion") {
    const TrainOptions o = default_train_options(langsvr::test::tiny_dataset(), 500);
    CHECK(o.lambda_distortion == 0);
    CHECK(o.lambda_t_concentrate == 0);
    CHECK(o.sh_degree_start == 0);
    CHECK(o.sh_degree_max <= 1);
    CHECK(o.sh_degree_max >= o.sh_degree_start);
}

TEST_CASE("learning rates grow for short runs and equal the base rates at 20000 iterations") {
    const TrainOptions base;
    for (const Dataset& d : {kind(false, 1.0f), kind(true, -1.0f), kind(false, -1.0f)}) {
        const TrainOptions full = default_train_options(d, 20000);
        CHECK(full.lr_density == base.lr_density);
        CHECK(full.lr_sh0 == base.lr_sh0);
        CHECK(full.lr_shs == base.lr_shs);
        // Longer runs never go below the base rates.
        const TrainOptions longer = default_train_options(d, 40000);
        CHECK(longer.lr_density == base.lr_density);
        CHECK(longer.lr_sh0 == base.lr_sh0);

        double previous = base.lr_density;
        for (int iterations : {10000, 2000, 500, 100, 1}) {
            CAPTURE(iterations);
            const TrainOptions o = default_train_options(d, iterations);
            CHECK(o.lr_density >= previous);
            CHECK(o.lr_density <= 2 * base.lr_density);  // capped at 2x
            previous = o.lr_density;
            if (iterations < 20000) {
                CHECK(o.lr_sh0 > base.lr_sh0);
                CHECK(o.lr_shs > base.lr_shs);
            }
            // All groups scale together.
            CHECK(o.lr_sh0 / base.lr_sh0 == doctest::Approx(o.lr_density / base.lr_density));
            CHECK(o.lr_shs / base.lr_shs == doctest::Approx(o.lr_density / base.lr_density));
            CHECK(std::isfinite(o.lr_density));
        }
    }
}

TEST_CASE("the defaults pass the trainer's own validation") {
    for (int iterations : {1, 30, 20000}) {
        TrainOptions o = default_train_options(langsvr::test::tiny_dataset(), iterations);
        o.init_level = 2;
        CHECK_NOTHROW(Trainer(langsvr::test::tiny_dataset(), o));
    }
}

TEST_CASE("the voxel budget is one voxel per 5 observed training pixels") {
    const Dataset& d = langsvr::test::tiny_dataset();
    double pixels = 0;
    for (const View& v : d.train) pixels += double(v.camera.width) * v.camera.height;
    const TrainOptions o = default_train_options(d, 1000);
    CHECK(o.max_voxels == size_t(std::max(1000.0, pixels / 5.0)));
    CHECK(o.max_voxels <= 10'000'000);
}
