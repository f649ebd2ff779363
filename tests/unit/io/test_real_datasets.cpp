// SPDX-License-Identifier: Apache-2.0
// The real datasets in ../shared/datasets, when present.
#include <nlohmann/json.hpp>

#include <cmath>

#include "io_fixtures.h"
#include "langsvr/dataset.h"
#include "langsvr/util/files.h"

using namespace langsvr;
using namespace langsvr::test;

namespace {

std::filesystem::path dataset_dir(const char* name) {
    const auto shared = shared_dir();
    if (shared.empty()) return {};
    const auto p = shared / "datasets" / name;
    return std::filesystem::exists(p) ? p : std::filesystem::path{};
}

}  // namespace

TEST_CASE("lego (NeRF-synthetic): 100 views of 400x400, white background, bounded") {
    const auto dir = dataset_dir("lego");
    if (dir.empty()) {
        MESSAGE("skipped: shared/datasets/lego not found");
        return;
    }
    const Dataset ds = load_dataset(dir.string());
    CHECK(ds.train.size() + ds.test.size() == 100);
    CHECK(ds.test.size() == 13);  // 0, 8, ..., 96
    CHECK(ds.test[0].name == "r_0");
    CHECK(ds.test[1].name == "r_8");
    CHECK(ds.train[0].name == "r_1");
    CHECK(!ds.unbounded);
    CHECK(ds.background == 1.0f);
    CHECK(ds.bounds.radius == 1.5);
    const auto doc = nlohmann::json::parse(read_file_text((dir / "transforms_train.json").string()));
    const double fx = 200.0 / std::tan(0.5 * doc["camera_angle_x"].get<double>());
    for (const auto* list : {&ds.train, &ds.test})
        for (const View& v : *list) {
            CHECK(v.image.width == 400);
            CHECK(v.image.height == 400);
            CHECK(v.image.channels == 3);
            CHECK(v.camera.fx == doctest::Approx(fx));
            CHECK(v.camera.cx == 200.0);
            // Every camera looks at the object at the origin.
            const auto p = project(v.camera, {0, 0, 0});
            CHECK(p[2] > 0);
            CHECK(std::abs(p[0] - 200) < 40);
            CHECK(std::abs(p[1] - 200) < 40);
        }
    // Corners are background: composited to white.
    CHECK(ds.train[0].image.at(0, 0, 0) == 255);
}

TEST_CASE("fox (instant-ngp): 67 views of 540x960, every 8th held out, unbounded") {
    const auto dir = dataset_dir("fox");
    if (dir.empty()) {
        MESSAGE("skipped: shared/datasets/fox not found");
        return;
    }
    const Dataset ds = load_dataset(dir.string());
    CHECK(ds.train.size() + ds.test.size() == 67);
    CHECK(ds.test.size() == 9);  // 0, 8, ..., 64
    CHECK(ds.test[0].name == "0001");
    CHECK(ds.test[1].name == "0009");
    CHECK(ds.unbounded);
    CHECK(ds.background < 0);
    for (const auto* list : {&ds.train, &ds.test})
        for (const View& v : *list) {
            CHECK(v.image.width == 540);
            CHECK(v.image.height == 960);
            CHECK(v.camera.fx == doctest::Approx(687.76));
            CHECK(v.camera.fy == doctest::Approx(687.245));
            CHECK(v.camera.cx == doctest::Approx(277.279));
        }
    // The fox is what the cameras look at: the bounds' centre is in front of every camera.
    int in_view = 0;
    for (const View& v : ds.train) {
        const auto p = project(v.camera, ds.bounds.center);
        if (p[2] > 0 && p[0] > 0 && p[0] < 540 && p[1] > 0 && p[1] < 960) ++in_view;
    }
    CHECK(in_view == int(ds.train.size()));
    CHECK(ds.bounds.radius > 0.5);
    CHECK(ds.bounds.radius < 20);
    MESSAGE("fox bounds: centre (" << ds.bounds.center.x << ", " << ds.bounds.center.y << ", " << ds.bounds.center.z
                                   << "), radius " << ds.bounds.radius);

    DatasetOptions half;
    half.downscale = 2;
    const Dataset small = load_dataset(dir.string(), half);
    CHECK(small.train[0].image.width == 270);
    CHECK(small.train[0].image.height == 480);
    CHECK(small.train[0].camera.fx == doctest::Approx(687.76 / 2));
}
