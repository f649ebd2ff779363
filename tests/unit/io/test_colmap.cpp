// SPDX-License-Identifier: Apache-2.0
#include <fmt/format.h>

#include <cmath>
#include <limits>

#include "io_fixtures.h"
#include "langsvr/dataset.h"
#include "langsvr/io/colmap.h"

using namespace langsvr;
using namespace langsvr::test;

namespace {

constexpr int kW = 20, kH = 12;

struct Scene {
    std::vector<TestColmapCamera> cams;
    std::vector<TestColmapImage> images;
    std::vector<Camera> truth;  // by image index (file order)
};

// Two cameras (PINHOLE and SIMPLE_PINHOLE) and `n` images written in reverse name order.
Scene make_scene(const std::filesystem::path& root, int n) {
    Scene s;
    s.cams.push_back({1, 1, "PINHOLE", kW, kH, {25.0, 26.0, 10.5, 6.25}});
    s.cams.push_back({7, 0, "SIMPLE_PINHOLE", kW, kH, {22.0, 9.5, 5.5}});
    std::filesystem::create_directories(root / "images");
    for (int i = n - 1; i >= 0; --i) {
        Camera c = ring_camera(i, n, kW, kH, 3.0, 0.5);
        const int cam_id = i % 2 ? 7 : 1;
        if (cam_id == 1) {
            c.fx = 25;
            c.fy = 26;
            c.cx = 10.5;
            c.cy = 6.25;
        } else {
            c.fx = c.fy = 22;
            c.cx = 9.5;
            c.cy = 5.5;
        }
        const std::string name = fmt::format("img{}.png", i);
        TestColmapImage im = colmap_pose(c, 100 + i, cam_id, name);
        im.num_points = i % 3;
        s.images.push_back(im);
        s.truth.push_back(c);
        write_png((root / "images" / name).string(), pattern_image(kW, kH, 3, i));
    }
    return s;
}

void check_loaded(const Dataset& ds, const Scene& s, size_t n) {
    REQUIRE(ds.train.size() + ds.test.size() == n);
    CHECK(ds.unbounded);
    // Natural order img0, img1, ..., img9, img10: test views are 0 and 8 with test_every 8.
    REQUIRE(!ds.test.empty());
    CHECK(ds.test[0].name == "img0");
    if (n > 8) CHECK(ds.test[1].name == "img8");
    CHECK(ds.train[0].name == "img1");
    for (const auto* list : {&ds.train, &ds.test})
        for (const View& v : *list) {
            const int i = std::stoi(v.name.substr(3));
            const Camera& truth = s.truth[n - 1 - size_t(i)];
            check_same_camera(v.camera, truth, 1e-9);
            const auto a = project(v.camera, {0.2, -0.1, 0.3}), b = project(truth, {0.2, -0.1, 0.3});
            CHECK(a[0] == doctest::Approx(b[0]));
            CHECK(a[1] == doctest::Approx(b[1]));
            CHECK(a[2] > 0);
            CHECK(v.image.data == pattern_image(kW, kH, 3, i).data);
        }
    CHECK(norm(ds.bounds.center) < 1e-6);  // ring cameras look at the origin
    CHECK(ds.bounds.radius == doctest::Approx(std::sqrt(9.25)));
}

}  // namespace

TEST_CASE("COLMAP text model: cameras, poses, natural order, split, points count") {
    TempDir dir;
    const Scene s = make_scene(dir.path(), 11);
    write_colmap_text(dir.path() / "sparse" / "0", s.cams, s.images, 5);
    const ColmapModel m = read_colmap_model((dir.path() / "sparse" / "0").string());
    CHECK(!m.binary);
    CHECK(m.cameras.size() == 2);
    CHECK(m.images.size() == 11);
    CHECK(m.num_points3D == 5);
    CHECK(m.cameras.at(7).model == "SIMPLE_PINHOLE");
    check_loaded(load_colmap_dataset(dir.path().string()), s, 11);
}

TEST_CASE("COLMAP binary model, in each detected layout") {
    for (const char* sub : {"sparse/0", "colmap/sparse/0", "sparse", ""}) {
        CAPTURE(sub);
        TempDir dir;
        const Scene s = make_scene(dir.path(), 9);
        write_colmap_binary(dir.path() / sub, s.cams, s.images);
        CHECK(std::filesystem::equivalent(find_colmap_model(dir.path().string()), dir.path() / sub));
        const ColmapModel m = read_colmap_model(find_colmap_model(dir.path().string()));
        CHECK(m.binary);
        CHECK(m.num_points3D == -1);
        check_loaded(load_colmap_dataset(dir.path().string()), s, 9);
        check_loaded(load_dataset(dir.path().string()), s, 9);
    }
    // The model folder itself given as root: images found beside its parents.
    TempDir dir;
    const Scene s = make_scene(dir.path(), 9);
    write_colmap_binary(dir.path() / "sparse" / "0", s.cams, s.images);
    check_loaded(load_colmap_dataset((dir.path() / "sparse" / "0").string()), s, 9);
}

TEST_CASE("COLMAP identity pose and axis convention") {
    TempDir dir;
    std::filesystem::create_directories(dir.path() / "images");
    write_png(dir.file("images/a.png"), pattern_image(kW, kH, 3));
    TestColmapImage im;
    im.t = {0, 0, 5};  // world origin 5 units in front of the camera
    im.name = "a.png";
    write_colmap_text(dir.path(), {{1, 1, "PINHOLE", kW, kH, {20, 20, 10, 6}}}, {im});
    DatasetOptions opt;
    opt.test_every = 0;
    const Dataset ds = load_colmap_dataset(dir.path().string(), opt);
    REQUIRE(ds.train.size() == 1);
    const Camera& c = ds.train[0].camera;
    const auto p = project(c, {0, 0, 0});
    CHECK(p[0] == doctest::Approx(10));
    CHECK(p[1] == doctest::Approx(6));
    CHECK(p[2] == doctest::Approx(5));
    CHECK(project(c, {1, 0, 0})[0] > 10);  // +x right
    CHECK(project(c, {0, 1, 0})[1] > 6);   // +y down
    CHECK(c.position.z == doctest::Approx(-5));
}

TEST_CASE("COLMAP: images_<N> folder with pre-downscaled images, and the images option") {
    TempDir dir;
    const Scene s = make_scene(dir.path(), 3);
    write_colmap_text(dir.path() / "sparse" / "0", s.cams, s.images);
    std::filesystem::create_directories(dir.path() / "images_2");
    for (int i = 0; i < 3; ++i) write_png(dir.file(fmt::format("images_2/img{}.png", i)), pattern_image(kW / 2, kH / 2, 3, i));
    DatasetOptions opt;
    opt.test_every = 0;
    const Dataset ds = load_colmap_dataset(dir.path().string(), opt, "images_2");
    REQUIRE(ds.train.size() == 3);
    CHECK(ds.train[0].camera.width == kW / 2);
    CHECK(ds.train[0].camera.fx == doctest::Approx(12.5));
    // The same half-size images in a folder not named images_<N> are the wrong size.
    std::filesystem::rename(dir.path() / "images_2", dir.path() / "small");
    LANGSVR_CHECK_ERROR_CONTAINS(load_colmap_dataset(dir.path().string(), opt, "small"), "img0.png");
    LANGSVR_CHECK_ERROR_CONTAINS(load_colmap_dataset(dir.path().string(), opt, "nothere"), "nothere");
}

TEST_CASE("malformed COLMAP models throw Error naming the file") {
    TempDir dir;
    const Scene s = make_scene(dir.path(), 4);
    const auto model = dir.path() / "sparse" / "0";
    auto load = [&] { return load_colmap_dataset(dir.path().string()); };

    SUBCASE("unknown camera model (text and binary)") {
        auto cams = s.cams;
        cams[0] = {1, 6, "FULL_OPENCV", kW, kH, std::vector<double>(12, 0.0)};
        cams[0].params[0] = cams[0].params[1] = 20;
        write_colmap_text(model, cams, s.images);
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "cameras.txt");
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "FULL_OPENCV");
        cams[0].model = "MY_LENS";
        write_colmap_text(model, cams, s.images);
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "MY_LENS");
        std::filesystem::remove_all(model);
        cams[0].model_id = 6;
        write_colmap_binary(model, cams, s.images);
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "cameras.bin");
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "FULL_OPENCV");
        cams[0].model_id = 99;
        write_colmap_binary(model, cams, s.images);
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "cameras.bin");
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "99");
    }
    SUBCASE("truncated files") {
        write_colmap_text(model, s.cams, s.images);
        const std::string images_txt = read_all((model / "images.txt").string());
        // Cut inside the numbers of the first image line (line 3, after the two comment lines).
        const size_t line3 = images_txt.find('\n', images_txt.find("NAME")) + 1;
        write_file((model / "images.txt").string(), images_txt.substr(0, line3 + 12));
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "images.txt: line 3");
        std::filesystem::remove_all(model);
        write_colmap_binary(model, s.cams, s.images);
        const std::string cams_bin = read_all((model / "cameras.bin").string());
        write_file((model / "cameras.bin").string(), cams_bin.substr(0, cams_bin.size() - 5));
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "cameras.bin");
        write_file((model / "cameras.bin").string(), cams_bin);
        const std::string images_bin = read_all((model / "images.bin").string());
        write_file((model / "images.bin").string(), images_bin.substr(0, images_bin.size() - 30));
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "images.bin");
        // A count far larger than the file.
        std::string huge = images_bin;
        huge[7] = '\x7f';
        write_file((model / "images.bin").string(), huge);
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "images.bin");
    }
    SUBCASE("text syntax errors carry the line number") {
        write_colmap_text(model, s.cams, s.images);
        write_file((model / "cameras.txt").string(), "# c\n1 PINHOLE 20 12 25 26 10.5\n");
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "cameras.txt: line 2");
        write_file((model / "cameras.txt").string(), "1 PINHOLE 20 twelve 25 26 10.5 6\n");
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "cameras.txt: line 1");
        write_file((model / "cameras.txt").string(), "1 PINHOLE 20 12 25 26 10.5 6\n1 PINHOLE 20 12 25 26 10.5 6\n");
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "appears twice");
    }
    SUBCASE("NaN pose and singular pose") {
        auto images = s.images;
        images[1].q[2] = std::numeric_limits<double>::quiet_NaN();
        write_colmap_binary(model, s.cams, images);
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "images.bin");
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "NaN");
        std::filesystem::remove_all(model);
        write_colmap_text(model, s.cams, s.images);
        write_file((model / "images.txt").string(), "# x\n100 1 0 0 0 nan 0 0 1 img0.png\n\n");
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "images.txt");
        images = s.images;
        images[2].q = {0, 0, 0, 0};
        std::filesystem::remove_all(model);
        write_colmap_binary(model, s.cams, images);
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "singular");
    }
    SUBCASE("a camera that fails validate_camera is a format error") {
        // Like the transforms.json case fuzz_transforms_json found: file values are not arguments.
        auto cams = s.cams;
        cams[0].params[0] = -25.0;  // fx
        write_colmap_text(model, cams, s.images);
        LANGSVR_CHECK_ERROR_STATUS(load(), Status::format_error);
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "focal length must be positive");
    }
    SUBCASE("missing image, wrong size, missing camera") {
        write_colmap_binary(model, s.cams, s.images);
        std::filesystem::remove(dir.path() / "images" / "img2.png");
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "img2.png");
        write_png(dir.file("images/img2.png"), pattern_image(kW + 1, kH, 3));
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "img2.png");
        auto images = s.images;
        images[0].camera_id = 42;
        write_colmap_binary(model, s.cams, images);
        LANGSVR_CHECK_ERROR_CONTAINS(load(), "camera 42");
    }
    SUBCASE("no model at all") {
        LANGSVR_CHECK_ERROR_CONTAINS(load(), dir.path().string());
        LANGSVR_CHECK_ERROR_CONTAINS(load_dataset(dir.path().string()), "transforms.json");
    }
}

TEST_CASE("truncating cameras.bin / images.bin at every byte never crashes") {
    TempDir dir;
    const Scene s = make_scene(dir.path(), 3);
    const auto model = dir.path() / "sparse" / "0";
    write_colmap_binary(model, s.cams, s.images);
    const std::string cams = read_all((model / "cameras.bin").string());
    const std::string images = read_all((model / "images.bin").string());
    DatasetOptions opt;
    opt.test_every = 0;
    size_t failures = 0, loads = 0;
    for (const auto& [file, bytes] : {std::pair{"cameras.bin", cams}, std::pair{"images.bin", images}}) {
        for (size_t n = 0; n <= bytes.size(); ++n) {
            write_file((model / file).string(), bytes.substr(0, n));
            ++loads;
            try {
                const Dataset ds = load_colmap_dataset(dir.path().string(), opt);
                CHECK(n == bytes.size());  // only the whole file loads
                CHECK(ds.train.size() == 3);
            } catch (const Error& e) {
                ++failures;
                CHECK(std::string(e.what()).find(file) != std::string::npos);
            }
        }
        write_file((model / file).string(), bytes);
    }
    CHECK(failures == loads - 2);
    // Same for the text files, cut at every line boundary and mid-line: Error or success, no crash.
    write_colmap_text(model, s.cams, s.images);
    std::filesystem::remove(model / "cameras.bin");
    std::filesystem::remove(model / "images.bin");
    const std::string txt = read_all((model / "images.txt").string());
    for (size_t n = 0; n <= txt.size(); n += 3) {
        write_file((model / "images.txt").string(), txt.substr(0, n));
        try {
            (void)load_colmap_dataset(dir.path().string(), opt);
        } catch (const Error& e) {
            CHECK(std::string(e.what()).find("images.txt") != std::string::npos);
        }
    }
}

TEST_CASE("randomly corrupted cameras.bin / images.bin give success or Error") {
    TempDir dir;
    const Scene s = make_scene(dir.path(), 3);
    const auto model = dir.path() / "sparse" / "0";
    write_colmap_binary(model, s.cams, s.images);
    DatasetOptions opt;
    opt.test_every = 0;
    uint32_t rng = 12345;
    auto next = [&] { return rng = rng * 1664525u + 1013904223u; };
    for (const char* file : {"cameras.bin", "images.bin"}) {
        const std::string bytes = read_all((model / file).string());
        for (int trial = 0; trial < 150; ++trial) {
            std::string bad = bytes;
            const int flips = 1 + int(next() % 4);
            for (int k = 0; k < flips; ++k) bad[next() % bad.size()] = char(next() >> 24);
            write_file((model / file).string(), bad);
            try {
                (void)load_colmap_dataset(dir.path().string(), opt);
            } catch (const Error& e) {
                CHECK(std::string(e.what()).find(dir.path().string()) != std::string::npos);
            }
        }
        write_file((model / file).string(), bytes);
    }
}

TEST_CASE("COLMAP in-memory parsers: each file kind from a buffer, errors naming the source") {
    const std::vector<TestColmapCamera> cams = {{3, 1, "PINHOLE", 40, 30, {25.0, 26.0, 20.0, 15.0}},
                                                {5, 0, "SIMPLE_PINHOLE", 20, 10, {9.0, 10.0, 5.0}}};
    std::vector<TestColmapImage> images(2);
    images[0] = {7, {1, 0, 0, 0}, {0.5, 0, 2}, 3, "a b.png", 2};
    images[1] = {8, {0, 1, 0, 0}, {0, 0, 1}, 5, "sub/c.jpg", 0};

    const std::string cb = colmap_cameras_bin(cams), ib = colmap_images_bin(images);
    const auto* cp = reinterpret_cast<const uint8_t*>(cb.data());
    const auto* ip = reinterpret_cast<const uint8_t*>(ib.data());
    const auto cameras = parse_colmap_cameras_bin(cp, cb.size(), "mem/cameras.bin");
    REQUIRE(cameras.size() == 2);
    CHECK(cameras.at(3).model == "PINHOLE");
    CHECK(cameras.at(5).params == std::vector<double>{9.0, 10.0, 5.0});
    const auto parsed = parse_colmap_images_bin(ip, ib.size(), "mem/images.bin");
    REQUIRE(parsed.size() == 2);
    CHECK(parsed[0].name == "a b.png");
    CHECK(parsed[1].camera_id == 5);
    LANGSVR_CHECK_ERROR_CONTAINS(parse_colmap_cameras_bin(cp, cb.size() - 1, "mem/cameras.bin"), "mem/cameras.bin: truncated");
    LANGSVR_CHECK_ERROR_CONTAINS(parse_colmap_images_bin(ip, 3, "mem/images.bin"), "mem/images.bin");

    TempDir dir;
    write_colmap_text(dir.path(), cams, images, 4);
    const auto text_cameras = parse_colmap_cameras_txt(read_all(dir.file("cameras.txt")), "mem/cameras.txt");
    CHECK(text_cameras.at(3).params == cams[0].params);
    const auto text_images = parse_colmap_images_txt(read_all(dir.file("images.txt")), "mem/images.txt");
    REQUIRE(text_images.size() == 2);
    CHECK(text_images[0].name == "a b.png");
    CHECK(text_images[0].tvec[2] == 2.0);
    CHECK(parse_colmap_points3d_txt(read_all(dir.file("points3D.txt")), "mem/points3D.txt") == 4);
    LANGSVR_CHECK_ERROR_CONTAINS(parse_colmap_cameras_txt("1 PINHOLE 40 30 1 2 3\n", "mem/cameras.txt"), "mem/cameras.txt: line 1");
}

TEST_CASE("points3D.bin: a point count the file cannot hold is refused") {
    // A count of 2^64 - 1 in 8 bytes used to be returned as -1, the value that means "no points3D".
    std::string bin;
    append_le<uint64_t>(bin, ~uint64_t(0));
    const auto* p = reinterpret_cast<const uint8_t*>(bin.data());
    LANGSVR_CHECK_ERROR_STATUS(parse_colmap_points3d_bin(p, bin.size(), "mem/points3D.bin"), Status::format_error);
    LANGSVR_CHECK_ERROR_CONTAINS(parse_colmap_points3d_bin(p, bin.size(), "mem/points3D.bin"),
                                 "mem/points3D.bin: point count 18446744073709551615 does not fit");
    std::string two;
    append_le<uint64_t>(two, 2);
    two.append(2 * 51, '\0');
    CHECK(parse_colmap_points3d_bin(reinterpret_cast<const uint8_t*>(two.data()), two.size(), "mem/points3D.bin") == 2);
}
