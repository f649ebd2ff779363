// SPDX-License-Identifier: Apache-2.0
// Bad datasets, bad options and bad data specs are errors that name the problem.
#include <doctest/doctest.h>

#include <string>

#include "langsvr/train/data_source.h"
#include "test_support.h"
#include "train_fixtures.h"

using namespace langsvr;
using namespace langsvr::test;

namespace {

void check_invalid(const Dataset& data, const TrainOptions& o, const std::string& fragment) {
    bool threw = false;
    try {
        Trainer t(data, o);
    } catch (const Error& e) {
        threw = true;
        INFO("message: " << e.what());
        CHECK(e.status() == Status::invalid_argument);
        CHECK(std::string(e.what()).find(fragment) != std::string::npos);
    }
    CHECK_MESSAGE(threw, "expected Error containing '" << fragment << "'");
}

}  // namespace

TEST_CASE("a dataset without training views is rejected, naming its source") {
    Dataset empty = tiny_dataset();
    empty.train.clear();
    empty.source = "my-empty-dataset";
    check_invalid(empty, tiny_train_options(), "no training views");
    check_invalid(empty, tiny_train_options(), "my-empty-dataset");
}

TEST_CASE("a view whose image size differs from its camera is rejected, naming the view") {
    Dataset d = tiny_dataset();
    REQUIRE(d.train.size() > 3);
    SUBCASE("camera larger than the image") {
        d.train[3].camera.width += 1;
        check_invalid(d, tiny_train_options(), d.train[3].name);
        check_invalid(d, tiny_train_options(), "camera expects 33x32");
    }
    SUBCASE("image smaller than the camera") {
        d.train[2].image = Image8(16, 32, 3);
        check_invalid(d, tiny_train_options(), d.train[2].name);
        check_invalid(d, tiny_train_options(), "16x32x3");
    }
    SUBCASE("wrong channel count") {
        d.train[0].image = Image8(32, 32, 4);
        check_invalid(d, tiny_train_options(), d.train[0].name);
    }
}

TEST_CASE("invalid training options are rejected, naming the option") {
    const Dataset& d = tiny_dataset();
    TrainOptions o = tiny_train_options();
    SUBCASE("iterations 0") {
        o.iterations = 0;
        check_invalid(d, o, "iterations");
    }
    SUBCASE("negative iterations") {
        o.iterations = -5;
        check_invalid(d, o, "iterations");
    }
    SUBCASE("init_level 0") {
        o.init_level = 0;
        check_invalid(d, o, "init_level");
    }
    SUBCASE("init_level 10") {
        o.init_level = 10;
        check_invalid(d, o, "init_level");
    }
    SUBCASE("sh_degree_max < sh_degree_start") {
        o.sh_degree_start = 2;
        o.sh_degree_max = 1;
        check_invalid(d, o, "sh_degree_max");
    }
    SUBCASE("sh_degree_start 4") {
        o.sh_degree_start = 4;
        o.sh_degree_max = 4;
        check_invalid(d, o, "sh_degree_start");
    }
    SUBCASE("adapt_every 0") {
        o.adapt_every = 0;
        check_invalid(d, o, "adapt_every");
    }
    SUBCASE("negative learning rate") {
        o.lr_sh0 = -1;
        check_invalid(d, o, "learning rates");
    }
    SUBCASE("NaN learning rate") {
        o.lr_density = std::nan("");
        check_invalid(d, o, "learning rates");
    }
    SUBCASE("subdivide_fraction above 1") {
        o.subdivide_fraction = 1.5;
        check_invalid(d, o, "subdivide_fraction");
    }
    SUBCASE("max_voxels 0") {
        o.max_voxels = 0;
        check_invalid(d, o, "max_voxels");
    }
}

TEST_CASE("the smallest valid options are accepted") {
    const Dataset& d = tiny_dataset();
    TrainOptions o = tiny_train_options();
    o.iterations = 1;
    o.init_level = 1;
    o.sh_degree_start = o.sh_degree_max = 3;
    Trainer t(d, o);
    CHECK(t.scene().num_voxels() >= 1);
    CHECK(t.scene().num_voxels() <= 8);
    CHECK(t.step());
    CHECK_FALSE(t.step());
}

TEST_CASE("open_dataset names a bad spec or path") {
    LANGSVR_CHECK_ERROR_CONTAINS(open_dataset("synth:abc"), "synth:abc");
    LANGSVR_CHECK_ERROR_CONTAINS(open_dataset("synth:12x"), "synth:12x");
    LANGSVR_CHECK_ERROR_CONTAINS(open_dataset("/nonexistent/path"), "/nonexistent/path");
    TempDir dir;  // an empty folder is not a dataset either
    LANGSVR_CHECK_ERROR_CONTAINS(open_dataset(dir.path().string()), dir.path().string());
    DataSourceOptions tiny;
    tiny.synth_views = 4;
    tiny.synth_width = 4;  // below the procedural scene's minimum size
    LANGSVR_CHECK_ERROR_CONTAINS(open_dataset("synth", tiny), "4x");
}

// data_source.cpp checks for an empty seed, but only when the spec is longer than "synth:",
// so "synth:" silently means the default seed. See the report.
TEST_CASE("open_dataset rejects an empty seed in \"synth:\"") {
    DataSourceOptions tiny;
    tiny.synth_views = 2;
    tiny.synth_width = tiny.synth_height = 8;
    LANGSVR_CHECK_ERROR_CONTAINS(open_dataset("synth:", tiny), "synth:");
}

TEST_CASE("open_dataset builds the procedural room from synth and synth:SEED") {
    DataSourceOptions o;
    o.synth_views = 9;
    o.synth_width = 24;
    o.synth_height = 16;
    const Dataset a = open_dataset("synth", o);
    CHECK(a.source == "synth");
    CHECK(a.train.size() + a.test.size() == 9);
    CHECK(a.test.size() == 2);  // views 0 and 8 (every 8th)
    CHECK(a.train[0].camera.width == 24);
    CHECK(a.train[0].camera.height == 16);
    CHECK(a.train[0].image.width == 24);
    const Dataset b = open_dataset("synth:1", o);
    CHECK(b.source == "synth:1");
    CHECK(b.train[0].image.data == a.train[0].image.data);  // the default seed is 1
    const Dataset c = open_dataset("synth:2", o);
    CHECK(c.train[0].image.data != a.train[0].image.data);
    o.files.test_every = 0;
    CHECK(open_dataset("synth:3", o).test.empty());
}
