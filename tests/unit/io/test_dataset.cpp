// SPDX-License-Identifier: Apache-2.0
#include <fmt/format.h>

#include "io_fixtures.h"
#include "langsvr/dataset.h"
#include "langsvr/io/loading.h"

using namespace langsvr;
using namespace langsvr::test;
using nlohmann::json;

namespace {

std::vector<View> named_views(int n) {
    std::vector<View> v{size_t(n)};
    for (int i = 0; i < n; ++i) v[size_t(i)].name = std::to_string(i);
    return v;
}

std::vector<std::string> names(const std::vector<View>& v) {
    std::vector<std::string> out;
    for (const auto& x : v) out.push_back(x.name);
    return out;
}

}  // namespace

TEST_CASE("split_train_test holds out views 0, n, 2n, ...") {
    Dataset ds;
    split_train_test(named_views(10), 4, ds);
    CHECK(names(ds.test) == std::vector<std::string>{"0", "4", "8"});
    CHECK(names(ds.train) == std::vector<std::string>{"1", "2", "3", "5", "6", "7", "9"});
    split_train_test(named_views(5), 0, ds);
    CHECK(ds.test.empty());
    CHECK(ds.train.size() == 5);
    split_train_test(named_views(3), 1, ds);
    CHECK(ds.test.size() == 3);
    CHECK(ds.train.empty());
    CHECK_THROWS_AS(split_train_test(named_views(3), -1, ds), Error);
}

TEST_CASE("natural_less orders digit runs by value") {
    CHECK(natural_less("r_2", "r_10"));
    CHECK(!natural_less("r_10", "r_2"));
    CHECK(natural_less("a", "b"));
    CHECK(natural_less("img9.png", "img10.png"));
    CHECK(natural_less("0001.jpg", "0002.jpg"));
    CHECK(natural_less("x", "x1"));
    CHECK(!natural_less("x1", "x1"));
    CHECK(natural_less("01", "1") != natural_less("1", "01"));  // strict order even for equal values
}

TEST_CASE("bounds_from_cameras") {
    // Cameras on a ring looking at (1, 2, 3).
    std::vector<Camera> cams;
    for (int i = 0; i < 8; ++i) {
        const double a = i * 0.7;
        cams.push_back(Camera::look_at({1 + 5 * std::cos(a), 2 + 5 * std::sin(a), 3.0 + (i % 3)}, {1, 2, 3}, {0, 0, 1}, 8, 8, 1.0));
    }
    SceneBounds b = bounds_from_cameras(cams);
    CHECK(b.center.x == doctest::Approx(1));
    CHECK(b.center.y == doctest::Approx(2));
    CHECK(b.center.z == doctest::Approx(3));
    CHECK(b.radius == doctest::Approx(std::sqrt(26.0)));
    // Parallel axes: no intersection, the centroid is used; one camera: radius falls back to 1.
    std::vector<Camera> parallel;
    for (int i = 0; i < 3; ++i) parallel.push_back(Camera::look_at({double(i), 0, 0}, {double(i), 0, 5}, {0, -1, 0}, 8, 8, 1.0));
    b = bounds_from_cameras(parallel);
    CHECK(b.center.x == doctest::Approx(1));
    CHECK(b.radius == doctest::Approx(1));
    b = bounds_from_cameras({parallel[0]});
    CHECK(b.radius == 1.0);
}

TEST_CASE("load_dataset detects the kind from the path") {
    TempDir dir;
    write_png(dir.file("a.png"), pattern_image(8, 6, 3));
    json doc = {{"camera_angle_x", 1.0}};
    doc["frames"] = {{{"file_path", "a.png"}, {"transform_matrix", gl_matrix(ring_camera(0, 4, 8, 6))}}};
    write_file(dir.file("transforms.json"), doc.dump());
    write_file(dir.file("other.json"), doc.dump());
    DatasetOptions opt;
    opt.test_every = 0;
    CHECK(load_dataset(dir.path().string(), opt).train.size() == 1);
    CHECK(load_dataset(dir.file("other.json"), opt).train.size() == 1);
    CHECK(load_dataset(dir.file("other.json"), opt).source == dir.file("other.json"));
    size_t calls = 0;
    (void)load_dataset(dir.path().string(), opt, [&](size_t, size_t) { ++calls; });
    CHECK(calls == 1);

    // COLMAP text model directly in a folder; a model file given directly.
    const auto colmap = dir.path() / "scene";
    std::filesystem::create_directories(colmap / "images");
    write_png((colmap / "images" / "a.png").string(), pattern_image(8, 6, 3));
    write_colmap_text(colmap, {{1, 1, "PINHOLE", 8, 6, {8, 8, 4, 3}}}, {colmap_pose(ring_camera(0, 4, 8, 6), 1, 1, "a.png")});
    CHECK(load_dataset(colmap.string(), opt).train.size() == 1);
    CHECK(load_dataset((colmap / "cameras.txt").string(), opt).train.size() == 1);

    LANGSVR_CHECK_ERROR_CONTAINS(load_dataset(dir.file("nowhere")), "nowhere");
    std::filesystem::create_directories(dir.path() / "empty");
    LANGSVR_CHECK_ERROR_CONTAINS(load_dataset(dir.file("empty")), "empty");
    LANGSVR_CHECK_ERROR_CONTAINS(load_dataset(dir.file("empty")), "sparse/0");
    LANGSVR_CHECK_ERROR_CONTAINS(load_dataset(dir.file("a.png")), "a.png");
    opt.downscale = -2;
    LANGSVR_CHECK_ERROR_CONTAINS(load_dataset(dir.path().string(), opt), "downscale");
}

TEST_CASE("a dataset load that would exceed memory_budget_bytes stops early, naming the dataset and the fix") {
    TempDir dir;
    json doc = {{"camera_angle_x", 1.0}};
    doc["frames"] = json::array();
    const int n = 12;
    for (int i = 0; i < n; ++i) {
        const std::string name = fmt::format("v{}.png", i);
        write_png(dir.file(name), pattern_image(32, 16, 3, i));
        doc["frames"].push_back({{"file_path", name}, {"transform_matrix", gl_matrix(ring_camera(i, n, 32, 16))}});
    }
    write_file(dir.file("transforms.json"), doc.dump());
    DatasetOptions opt;
    opt.test_every = 0;
    const uint64_t per_view = 32 * 16 * 3;

    opt.memory_budget_bytes = per_view * n;  // exactly enough
    CHECK(dataset_bytes(load_dataset(dir.path().string(), opt)) == per_view * n);

    opt.memory_budget_bytes = per_view * n - 1;
    size_t loaded = 0;
    try {
        (void)load_dataset(dir.path().string(), opt, [&](size_t done, size_t) { loaded = done; });
        FAIL("expected Error(out_of_memory)");
    } catch (const Error& e) {
        INFO(e.what());
        CHECK(e.status() == Status::out_of_memory);
        CHECK(std::string(e.what()).find(dir.path().string()) != std::string::npos);
        CHECK(std::string(e.what()).find("--downscale") != std::string::npos);
    }
    // The projection from the first images stops the load before the rest are decoded.
    CHECK(loaded < size_t(n));

    // Downscaling, as the message suggests, makes it fit.
    opt.downscale = 2;
    CHECK(load_dataset(dir.path().string(), opt).train.size() == size_t(n));
}

TEST_CASE("view_bytes counts every per-pixel buffer of a view") {
    View v;
    v.image = Image8(4, 2, 3);
    v.depth_prior = ImageF(4, 2, 1);
    v.geometry_features = ImageF(4, 2, 5);
    LanguageFeatures f;
    f.dim = 3;
    f.num_rows = 2;
    f.rows.assign(6, 0.0f);
    f.levels.assign(4, ImageT<int32_t>(4, 2, 1));
    v.language = f;
    CHECK(view_bytes(v) == 4 * 2 * 3 + 4 * 2 * 4 + 4 * 2 * 5 * 4 + 6 * 4 + 4 * 4 * 2 * 4);
}
