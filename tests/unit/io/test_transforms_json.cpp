// SPDX-License-Identifier: Apache-2.0
#include <fmt/format.h>

#include <cmath>

#include "io_fixtures.h"
#include "langsvr/dataset.h"
#include "langsvr/io/transforms_json.h"

using namespace langsvr;
using namespace langsvr::test;
using nlohmann::json;

namespace {

constexpr int kW = 24, kH = 16;

// A NeRF-synthetic style scene: RGBA PNGs under train/ referenced without extension.
std::vector<Camera> write_nerf_scene(const TempDir& dir, int n, const char* json_name = "transforms_train.json",
                                     const char* sub = "train", int first = 0) {
    std::filesystem::create_directories(dir.path() / sub);
    const double angle = 0.9;
    json doc;
    doc["camera_angle_x"] = angle;
    doc["frames"] = json::array();
    std::vector<Camera> cams;
    for (int i = first; i < first + n; ++i) {
        Camera c = ring_camera(i, 24, kW, kH);
        c.fx = c.fy = 0.5 * kW / std::tan(0.5 * angle);
        cams.push_back(c);
        Image8 img = pattern_image(kW, kH, 4, i);
        for (int y = 0; y < kH; ++y)
            for (int x = 0; x < kW; ++x) img.at(x, y, 3) = x < kW / 2 ? 0 : 255;  // left half transparent
        write_png((dir.path() / sub / fmt::format("r_{}.png", i)).string(), img);
        doc["frames"].push_back({{"file_path", fmt::format("./{}/r_{}", sub, i)}, {"rotation", 0.01}, {"transform_matrix", gl_matrix(c)}});
    }
    write_file(dir.file(json_name), doc.dump(2));
    return cams;
}

// An instant-ngp style scene: fl_x/fl_y/cx/cy/w/h at the top, JPEG-free RGB PNGs with extension.
json ngp_doc(const TempDir& dir, int n, std::vector<Camera>& cams) {
    std::filesystem::create_directories(dir.path() / "images");
    json doc = {{"fl_x", 30.5}, {"fl_y", 31.5}, {"cx", 11.25}, {"cy", 8.5}, {"w", kW}, {"h", kH}, {"aabb_scale", 4}};
    doc["frames"] = json::array();
    for (int i = 0; i < n; ++i) {
        Camera c = ring_camera(i, n, kW, kH);
        c.fx = 30.5;
        c.fy = 31.5;
        c.cx = 11.25;
        c.cy = 8.5;
        cams.push_back(c);
        write_png((dir.path() / "images" / fmt::format("{:04d}.png", i + 1)).string(), pattern_image(kW, kH, 3, i));
        doc["frames"].push_back({{"file_path", fmt::format("images/{:04d}.png", i + 1)}, {"transform_matrix", gl_matrix(c)}});
    }
    return doc;
}

}  // namespace

TEST_CASE("transforms.json: OpenGL poses convert to OpenCV axes") {
    // Independent of the fixtures: an identity OpenGL camera looks down world -z with +y up.
    TempDir dir;
    write_png(dir.file("a.png"), pattern_image(20, 10, 3));
    json doc = {{"camera_angle_x", 1.0},
                {"frames", {{{"file_path", "a.png"}, {"transform_matrix", {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}, {0, 0, 0, 1}}}}}}};
    write_file(dir.file("transforms.json"), doc.dump());
    DatasetOptions opt;
    opt.test_every = 0;
    const Dataset ds = load_transforms_dataset(dir.file("transforms.json"), opt);
    REQUIRE(ds.train.size() == 1);
    const Camera& c = ds.train[0].camera;
    const auto centre = project(c, {0, 0, -5});
    CHECK(centre[0] == doctest::Approx(10.0));
    CHECK(centre[1] == doctest::Approx(5.0));
    CHECK(centre[2] == doctest::Approx(5.0));  // in front
    CHECK(project(c, {1, 0, -5})[0] > 10.0);   // world +x is image right
    CHECK(project(c, {0, 1, -5})[1] < 5.0);    // world +y is image up (smaller v)
    CHECK(c.fx == doctest::Approx(10.0 / std::tan(0.5)));
    CHECK(c.fy == doctest::Approx(c.fx));
    CHECK(ds.background < 0);  // RGB images: no background
}

TEST_CASE("NeRF-synthetic layout: intrinsics, poses, split, compositing, bounds") {
    TempDir dir;
    const auto cams = write_nerf_scene(dir, 10);
    DatasetOptions opt;
    opt.test_every = 4;
    const Dataset ds = load_transforms_dataset(dir.path().string(), opt);
    REQUIRE(ds.train.size() == 7);
    REQUIRE(ds.test.size() == 3);
    // Natural order r_0..r_9; test views are 0, 4, 8.
    CHECK(ds.test[0].name == "r_0");
    CHECK(ds.test[1].name == "r_4");
    CHECK(ds.test[2].name == "r_8");
    CHECK(ds.train[0].name == "r_1");
    check_same_camera(ds.test[1].camera, cams[4]);
    check_same_camera(ds.train[6].camera, cams[9]);
    // A world point projects to the same pixel as through the camera that was written.
    const Vec3d p{0.3, -0.2, 0.4};
    for (const View* v : {&ds.test[1], &ds.train[2]}) {
        const int i = std::stoi(v->name.substr(2));
        const auto a = project(v->camera, p), b = project(cams[size_t(i)], p);
        CHECK(a[0] == doctest::Approx(b[0]));
        CHECK(a[1] == doctest::Approx(b[1]));
        CHECK(a[2] > 0);
    }
    CHECK(!ds.unbounded);
    CHECK(ds.bounds.radius == 1.5);
    CHECK(ds.background == 1.0f);
    // Transparent left half became white; the opaque right half kept its colour.
    const View& v = ds.test[1];
    CHECK(v.image.channels == 3);
    const Image8 src = pattern_image(kW, kH, 4, 4);
    CHECK(v.image.at(1, 3, 0) == 255);
    CHECK(v.image.at(1, 3, 2) == 255);
    CHECK(v.image.at(kW - 2, 3, 1) == src.at(kW - 2, 3, 1));

    opt.white_background = false;
    const Dataset black = load_transforms_dataset(dir.file("transforms_train.json"), opt);
    CHECK(black.background == 0.0f);
    CHECK(black.test[1].image.at(1, 3, 0) == 0);
}

TEST_CASE("train/test file pair is used as the split") {
    TempDir dir;
    write_nerf_scene(dir, 5, "transforms_train.json", "train", 0);
    write_nerf_scene(dir, 3, "transforms_test.json", "test", 5);
    DatasetOptions opt;
    opt.test_every = 2;  // ignored: the test file decides
    for (const std::string& path : {dir.path().string(), dir.file("transforms_train.json")}) {
        const Dataset ds = load_transforms_dataset(path, opt);
        CHECK(ds.train.size() == 5);
        REQUIRE(ds.test.size() == 3);
        CHECK(ds.test[0].name == "r_5");
    }
    // A transforms.json given directly is split on its own.
    const Dataset only = load_transforms_dataset(dir.file("transforms_test.json"), opt);
    CHECK(only.test.size() == 2);
    CHECK(only.train.size() == 1);
}

TEST_CASE("instant-ngp layout: fl/cx/cy, per-frame overrides, unbounded camera bounds") {
    TempDir dir;
    std::vector<Camera> cams;
    json doc = ngp_doc(dir, 9, cams);
    doc["frames"][2]["fl_x"] = 40.0;  // per-frame override
    doc["frames"][2]["cx"] = 12.0;
    cams[2].fx = 40.0;
    cams[2].cx = 12.0;
    write_file(dir.file("transforms.json"), doc.dump());
    DatasetOptions opt;  // test_every 8
    const Dataset ds = load_transforms_dataset(dir.path().string(), opt);
    REQUIRE(ds.test.size() == 2);
    REQUIRE(ds.train.size() == 7);
    CHECK(ds.test[0].name == "0001");
    CHECK(ds.test[1].name == "0009");
    check_same_camera(ds.test[0].camera, cams[0]);
    check_same_camera(ds.train[1].camera, cams[2]);
    CHECK(ds.unbounded);
    // Ring cameras all look at the origin: that is where the axes meet.
    CHECK(norm(ds.bounds.center) < 1e-6);
    CHECK(ds.bounds.radius == doctest::Approx(std::sqrt(17.0)));
    CHECK(ds.background < 0);
}

TEST_CASE("downscale and max_width resize images and intrinsics") {
    TempDir dir;
    std::vector<Camera> cams;
    write_file(dir.file("transforms.json"), ngp_doc(dir, 2, cams).dump());
    DatasetOptions opt;
    opt.test_every = 0;
    opt.downscale = 2;
    const Dataset ds = load_transforms_dataset(dir.path().string(), opt);
    REQUIRE(ds.train.size() == 2);
    const View& v = ds.train[0];
    CHECK(v.image.width == kW / 2);
    CHECK(v.image.height == kH / 2);
    CHECK(v.camera.width == kW / 2);
    CHECK(v.camera.fx == doctest::Approx(30.5 / 2));
    CHECK(v.camera.cy == doctest::Approx(8.5 / 2));
    CHECK(v.image.data == resize_area(pattern_image(kW, kH, 3, 0), kW / 2, kH / 2).data);
    // Projections agree up to the scale.
    const auto a = project(v.camera, {0.1, 0.2, 0.3}), b = project(cams[0], {0.1, 0.2, 0.3});
    CHECK(a[0] == doctest::Approx(b[0] / 2));
    CHECK(a[1] == doctest::Approx(b[1] / 2));

    opt.downscale = 1;
    opt.max_width = 6;
    const Dataset m = load_transforms_dataset(dir.path().string(), opt);
    CHECK(m.train[0].image.width == 6);
    CHECK(m.train[0].image.height == 4);
    CHECK(m.train[0].camera.fx == doctest::Approx(30.5 / 4));
    opt.downscale = 0;
    CHECK_THROWS_AS(load_transforms_dataset(dir.path().string(), opt), Error);
}

TEST_CASE("w/h absent: size from the image; camera_angle_y; progress callback") {
    TempDir dir;
    write_png(dir.file("x.png"), pattern_image(30, 20, 3));
    write_png(dir.file("y.jpg.png"), pattern_image(30, 20, 3));
    json doc = {{"camera_angle_x", 1.2}, {"camera_angle_y", 0.9}};
    Camera c = ring_camera(0, 4, 30, 20);
    doc["frames"] = {{{"file_path", "x"}, {"transform_matrix", gl_matrix(c)}},
                     {{"file_path", "y.jpg"}, {"transform_matrix", gl_matrix(c)}, {"camera_angle_x", 1.0}}};
    write_file(dir.file("transforms.json"), doc.dump());
    DatasetOptions opt;
    opt.test_every = 0;
    size_t calls = 0, last_done = 0;
    const Dataset ds = load_transforms_dataset(dir.file("transforms.json"), opt, [&](size_t done, size_t total) {
        ++calls;
        last_done = std::max(last_done, done);
        CHECK(total == 2);
    });
    CHECK(calls == 2);
    CHECK(last_done == 2);
    REQUIRE(ds.train.size() == 2);
    CHECK(ds.train[0].camera.width == 30);
    CHECK(ds.train[0].camera.fx == doctest::Approx(15.0 / std::tan(0.6)));
    CHECK(ds.train[0].camera.fy == doctest::Approx(10.0 / std::tan(0.45)));
    CHECK(ds.train[1].camera.fx == doctest::Approx(15.0 / std::tan(0.5)));
}

TEST_CASE("malformed transforms files throw Error naming the file") {
    TempDir dir;
    std::vector<Camera> cams;
    const json good = ngp_doc(dir, 3, cams);
    const std::string path = dir.file("transforms.json");
    auto expect_error = [&](const json& doc, const std::string& fragment) {
        write_file(path, doc.dump());
        LANGSVR_CHECK_ERROR_CONTAINS(load_transforms_dataset(path), "transforms.json");
        LANGSVR_CHECK_ERROR_CONTAINS(load_transforms_dataset(path), fragment);
    };
    SUBCASE("missing image file") {
        json d = good;
        d["frames"][1]["file_path"] = "images/nope.png";
        expect_error(d, "nope.png");
    }
    SUBCASE("image of the wrong size") {
        json d = good;
        d["w"] = kW + 2;
        expect_error(d, "0001.png");
    }
    SUBCASE("NaN / infinite pose") {
        json d = good;
        d["frames"][1]["transform_matrix"][0][3] = std::numeric_limits<double>::infinity();  // dumps as null
        expect_error(d, "frame 1");
        // Python's json writes NaN literally; strict JSON parsers (ours) reject it.
        d = good;
        d["frames"][1]["transform_matrix"][0][3] = 12345.678;
        std::string text = d.dump();
        text.replace(text.find("12345.678"), 9, "NaN");
        write_file(path, text);
        LANGSVR_CHECK_ERROR_CONTAINS(load_transforms_dataset(path), "transforms.json");
    }
    SUBCASE("singular pose") {
        json d = good;
        d["frames"][2]["transform_matrix"] = {{0, 0, 0, 0}, {0, 0, 0, 0}, {0, 0, 0, 0}, {0, 0, 0, 1}};
        expect_error(d, "frame 2");
    }
    SUBCASE("missing frames") {
        json d = good;
        d.erase("frames");
        expect_error(d, "frames");
        d["frames"] = json::array();
        expect_error(d, "frames");
        d["frames"] = 3;
        expect_error(d, "frames");
    }
    SUBCASE("no focal length") {
        json d = good;
        d.erase("fl_x");
        d.erase("fl_y");
        expect_error(d, "focal");
    }
    SUBCASE("bad values") {
        json d = good;
        d["fl_x"] = "thirty";
        expect_error(d, "fl_x");
        d = good;
        d["frames"][0].erase("transform_matrix");
        expect_error(d, "transform_matrix");
        d = good;
        d["frames"][0]["transform_matrix"] = {{1, 0, 0}, {0, 1, 0}};
        expect_error(d, "transform_matrix");
        d = good;
        d["frames"][0].erase("file_path");
        expect_error(d, "file_path");
        d = good;
        d["fl_x"] = -3.0;
        expect_error(d, "frame 0");
        d = good;
        d["w"] = 12.5;
        expect_error(d, "'w'");
        d = good;
        d["is_fisheye"] = true;
        expect_error(d, "fisheye");
    }
    SUBCASE("invalid JSON and non-objects") {
        write_file(path, "{\"frames\": [ {\"file_path\": ");
        LANGSVR_CHECK_ERROR_CONTAINS(load_transforms_dataset(path), "transforms.json");
        write_file(path, "");
        LANGSVR_CHECK_ERROR_CONTAINS(load_transforms_dataset(path), "transforms.json");
        write_file(path, "[1, 2, 3]");
        LANGSVR_CHECK_ERROR_CONTAINS(load_transforms_dataset(path), "transforms.json");
        write_file(path, "{\"frames\": [1, 2]}");
        LANGSVR_CHECK_ERROR_CONTAINS(load_transforms_dataset(path), "transforms.json");
    }
    SUBCASE("corrupt image") {
        write_file(dir.file("images/0002.png"), "not a png");
        write_file(path, good.dump());
        LANGSVR_CHECK_ERROR_CONTAINS(load_transforms_dataset(path), "0002.png");
    }
    SUBCASE("missing json") {
        LANGSVR_CHECK_ERROR_CONTAINS(load_transforms_dataset(dir.file("absent.json")), "absent.json");
        std::filesystem::create_directories(dir.path() / "emptydir");
        LANGSVR_CHECK_ERROR_CONTAINS(load_transforms_dataset(dir.file("emptydir")), "emptydir");
    }
}

TEST_CASE("parse_transforms_json: the frames as written, no image read") {
    const std::string text = R"({"camera_angle_x": 0.5, "w": 40, "k1": 0.01,
        "frames": [{"file_path": "b/r_10", "fl_x": 30, "transform_matrix": [[1, 0, 0, 1], [0, 1, 0, 2], [0, 0, 1, 3]]},
                   {"file_path": "b/r_2", "h": 20, "transform_matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}]})";
    const TransformsFile f = parse_transforms_json(text, "memory/transforms.json");
    CHECK(f.nerf_synthetic);
    CHECK(!f.bounds);
    REQUIRE(f.frames.size() == 2);
    // Natural order of file_path; index keeps the position in the file.
    CHECK(f.frames[0].file_path == "b/r_2");
    CHECK(f.frames[0].index == 1);
    CHECK(f.frames[0].height == 20);
    CHECK(f.frames[0].width == 40);
    CHECK(f.frames[0].camera_angle_x == 0.5);
    CHECK(!f.frames[0].fl_x);
    CHECK(f.frames[1].file_path == "b/r_10");
    CHECK(f.frames[1].fl_x == 30.0);
    CHECK(f.frames[1].camera_angle_x == 0.5);  // the file's, but the loader uses fl_x when both are set
    CHECK(f.frames[1].distortion.k1 == 0.01);
    // OpenGL -> OpenCV: the camera's y and z axes flip, the position stays.
    CHECK(f.frames[1].pose.rotation == std::array<double, 9>{1, 0, 0, 0, -1, 0, 0, 0, -1});
    CHECK(f.frames[1].pose.position.z == 3.0);
    LANGSVR_CHECK_ERROR_CONTAINS(parse_transforms_json("{\"frames\": []}", "memory/t.json"), "memory/t.json");
    LANGSVR_CHECK_ERROR_CONTAINS(parse_transforms_json("{", "memory/t.json"), "invalid JSON");
}

TEST_CASE("a pose or intrinsics the file gets wrong are format errors, not invalid arguments") {
    // Found by fuzz_transforms_json (tests/fuzz/corpus/transforms_json/regress-singular-pose.json):
    // validate_camera's invalid_argument escaped from the parser for a non-orthonormal matrix.
    const std::string frame0 = R"({"file_path": "a", "transform_matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 4], [0, 0, 0, 1]]})";
    const std::string skewed = R"({"file_path": "b", "transform_matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 1, 1, 4], [0, 0, 0, 1]]})";
    const std::string text = "{\"camera_angle_x\": 0.7, \"frames\": [" + frame0 + ", " + skewed + "]}";
    LANGSVR_CHECK_ERROR_STATUS(parse_transforms_json(text, "t.json"), Status::format_error);
    LANGSVR_CHECK_ERROR_CONTAINS(parse_transforms_json(text, "t.json"), "t.json: frame 1 (b): camera rotation");

    // The same through the loader, and for a focal length made from the image size.
    TempDir dir;
    write_png(dir.file("a.png"), pattern_image(4, 3, 3));
    write_file(dir.file("transforms.json"), "{\"camera_angle_x\": 0.7, \"frames\": [" + skewed + "]}");
    write_png(dir.file("b.png"), pattern_image(4, 3, 3));
    LANGSVR_CHECK_ERROR_STATUS(load_transforms_dataset(dir.file("transforms.json")), Status::format_error);
    write_file(dir.file("transforms.json"), "{\"camera_angle_x\": 1e-320, \"frames\": [" + frame0 + "]}");  // fx = inf
    LANGSVR_CHECK_ERROR_STATUS(load_transforms_dataset(dir.file("transforms.json")), Status::format_error);
}
