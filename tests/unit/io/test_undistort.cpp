// SPDX-License-Identifier: Apache-2.0
#include <fmt/format.h>

#include <cmath>

#include "io_fixtures.h"
#include "langsvr/io/colmap.h"
#include "langsvr/io/loading.h"
#include "langsvr/io/transforms_json.h"

using namespace langsvr;
using namespace langsvr::test;
using nlohmann::json;

namespace {

constexpr int kW = 96, kH = 64;
constexpr double kF = 70, kCx = 48, kCy = 32;

// The scene as an ideal pinhole sees it, as a function of normalized coordinates.
double scene(double x, double y) { return 128 + 90 * std::sin(8 * x + 1) * std::cos(10 * y); }

Camera pinhole() {
    Camera c;
    c.width = kW;
    c.height = kH;
    c.fx = c.fy = kF;
    c.cx = kCx;
    c.cy = kCy;
    return c;
}

// What the lens records: photo pixel (u, v) shows the scene point whose ideal coordinates
// distort onto it, found by inverting the forward model with a fixed-point iteration.
Image8 distorted_photo(const Distortion& d) {
    Image8 img(kW, kH, 3);
    for (int v = 0; v < kH; ++v)
        for (int u = 0; u < kW; ++u) {
            const double xd = (u + 0.5 - kCx) / kF, yd = (v + 0.5 - kCy) / kF;
            double x = xd, y = yd;
            for (int it = 0; it < 100; ++it) {
                double fx = 0, fy = 0;
                d.apply(x, y, fx, fy);
                x += xd - fx;
                y += yd - fy;
            }
            const auto val = uint8_t(std::lround(scene(x, y)));
            for (int c = 0; c < 3; ++c) img.at(u, v, c) = val;
        }
    return img;
}

Image8 ideal_image() {
    Image8 img(kW, kH, 3);
    for (int v = 0; v < kH; ++v)
        for (int u = 0; u < kW; ++u)
            for (int c = 0; c < 3; ++c) img.at(u, v, c) = uint8_t(std::lround(scene((u + 0.5 - kCx) / kF, (v + 0.5 - kCy) / kF)));
    return img;
}

// Mean and max absolute difference over all values.
std::pair<double, int> difference(const Image8& a, const Image8& b) {
    REQUIRE(a.data.size() == b.data.size());
    double sum = 0;
    int worst = 0;
    for (size_t i = 0; i < a.data.size(); ++i) {
        const int e = std::abs(int(a.data[i]) - int(b.data[i]));
        sum += e;
        worst = std::max(worst, e);
    }
    return {sum / double(a.data.size()), worst};
}

const Distortion kLens{-0.15, 0.03, 0.01, 0.003, -0.002};

}  // namespace

TEST_CASE("undistort_image recovers the ideal pinhole image") {
    const Image8 photo = distorted_photo(kLens), ideal = ideal_image();
    const auto [raw_mean, raw_max] = difference(photo, ideal);
    CHECK(raw_mean > 5.0);  // the distortion is large enough to matter
    const auto [mean, worst] = difference(undistort_image(photo, pinhole(), kLens), ideal);
    CHECK(mean < 0.6);
    CHECK(worst <= 3);
    // Zero distortion is the identity.
    CHECK(undistort_image(photo, pinhole(), Distortion{}).data == photo.data);
}

TEST_CASE("transforms.json with k1 k2 k3 p1 p2: undistorted at load unless disabled") {
    TempDir dir;
    const Image8 photo = distorted_photo(kLens);
    write_png(dir.file("p.png"), photo);
    const Camera c = ring_camera(0, 4, kW, kH);
    json doc = {{"fl_x", kF}, {"fl_y", kF}, {"cx", kCx}, {"cy", kCy}, {"w", kW}, {"h", kH},
                {"k1", kLens.k1}, {"k2", kLens.k2}, {"k3", kLens.k3}, {"p1", kLens.p1}, {"p2", kLens.p2}};
    doc["frames"] = {{{"file_path", "p.png"}, {"transform_matrix", gl_matrix(c)}}};
    write_file(dir.file("transforms.json"), doc.dump());
    DatasetOptions opt;
    opt.test_every = 0;
    const Dataset ds = load_transforms_dataset(dir.path().string(), opt);
    REQUIRE(ds.train.size() == 1);
    CHECK(ds.train[0].camera.fx == kF);  // same K
    CHECK(ds.train[0].camera.cx == kCx);
    const auto [mean, worst] = difference(ds.train[0].image, ideal_image());
    CHECK(mean < 0.6);
    CHECK(worst <= 3);
    opt.undistort = false;
    CHECK(load_transforms_dataset(dir.path().string(), opt).train[0].image.data == photo.data);
}

TEST_CASE("COLMAP OPENCV, RADIAL and SIMPLE_RADIAL cameras are undistorted at load") {
    struct Case {
        const char* model;
        int id;
        std::vector<double> params;
        Distortion lens;
    };
    const std::vector<Case> cases{
        {"OPENCV", 4, {kF, kF, kCx, kCy, kLens.k1, kLens.k2, kLens.p1, kLens.p2}, {kLens.k1, kLens.k2, 0, kLens.p1, kLens.p2}},
        {"RADIAL", 3, {kF, kCx, kCy, -0.12, 0.02}, {-0.12, 0.02, 0, 0, 0}},
        {"SIMPLE_RADIAL", 2, {kF, kCx, kCy, -0.08}, {-0.08, 0, 0, 0, 0}},
    };
    for (const Case& cs : cases) {
        const std::string model = cs.model;
        CAPTURE(model);
        for (bool binary : {false, true}) {
            TempDir dir;
            std::filesystem::create_directories(dir.path() / "images");
            write_png(dir.file("images/p.png"), distorted_photo(cs.lens));
            const TestColmapImage im = colmap_pose(ring_camera(1, 4, kW, kH), 1, 1, "p.png");
            const std::vector<TestColmapCamera> cams{{1, cs.id, cs.model, kW, kH, cs.params}};
            if (binary) write_colmap_binary(dir.path() / "sparse" / "0", cams, {im});
            else write_colmap_text(dir.path() / "sparse" / "0", cams, {im});
            DatasetOptions opt;
            opt.test_every = 0;
            const Dataset ds = load_colmap_dataset(dir.path().string(), opt);
            REQUIRE(ds.train.size() == 1);
            const auto [mean, worst] = difference(ds.train[0].image, ideal_image());
            CHECK(mean < 0.6);
            CHECK(worst <= 3);
            CHECK(ds.train[0].camera.fx == kF);
        }
    }
}
