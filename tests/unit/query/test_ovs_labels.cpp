// SPDX-License-Identifier: Apache-2.0
// LERF-OVS label reader, polygon fill and per-category ground truth.
#include <doctest/doctest.h>
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "langsvr/query/ovs_labels.h"
#include "langsvr/util/files.h"
#include "test_support.h"

using namespace langsvr;
using namespace langsvr::query;
using nlohmann::json;

namespace {

const std::string kFixture = std::string(LANGSVR_TEST_DATA_DIR) + "/ovs/frame_00001.json";

using Polygon = std::vector<std::pair<float, float>>;

std::vector<std::string> ascii(const ImageT<uint8_t>& m) {
    std::vector<std::string> rows;
    for (int y = 0; y < m.height; ++y) {
        std::string r;
        for (int x = 0; x < m.width; ++x) r += m.at(x, y, 0) ? '#' : '.';
        rows.push_back(r);
    }
    return rows;
}

size_t count(const ImageT<uint8_t>& m) {
    return size_t(std::count_if(m.data.begin(), m.data.end(), [](uint8_t v) { return v != 0; }));
}

// Expects read_ovs_label(path) to throw format_error with the path and `fragment` in the message.
void check_format_error(const std::string& path, const std::string& fragment) {
    bool threw = false;
    try {
        (void)read_ovs_label(path);
    } catch (const Error& e) {
        threw = true;
        const std::string msg = e.what();
        INFO("message: " << msg);
        CHECK(e.status() == Status::format_error);
        CHECK(msg.find(path) != std::string::npos);
        CHECK(msg.find(fragment) != std::string::npos);
    }
    CHECK_MESSAGE(threw, "expected a format_error for " << fragment);
}

}  // namespace

TEST_CASE("query: fill_polygon of a rectangle fills interior and boundary") {
    const Polygon rect = {{2, 3}, {10, 3}, {10, 8}, {2, 8}};
    const ImageT<uint8_t> m = fill_polygon(rect, 16, 12);
    CHECK(count(m) == 9 * 6);  // (x1 - x0 + 1)(y1 - y0 + 1)
    for (int y = 0; y < 12; ++y)
        for (int x = 0; x < 16; ++x) CHECK(m.at(x, y, 0) == ((x >= 2 && x <= 10 && y >= 3 && y <= 8) ? 1 : 0));
    // Orientation and starting vertex do not matter; fractions are truncated.
    CHECK(fill_polygon({{2.9f, 8.99f}, {10.5f, 8.2f}, {10.01f, 3.7f}, {2.3f, 3.0f}}, 16, 12).data == m.data);
    // Clipped to the image.
    CHECK(count(fill_polygon({{-5, -5}, {3, -5}, {3, 2}, {-5, 2}}, 16, 12)) == 4 * 3);
    CHECK(count(fill_polygon({{20, 20}, {30, 20}, {30, 30}}, 16, 12)) == 0);
}

TEST_CASE("query: fill_polygon of triangles and a concave polygon against counted pixels") {
    // Right triangle on lattice edges: x, y >= 0, x + y <= 8 -> 9 + 8 + ... + 1 = 45 pixels.
    const ImageT<uint8_t> right = fill_polygon({{0, 0}, {8, 0}, {0, 8}}, 10, 10);
    CHECK(count(right) == 45);
    for (int y = 0; y < 10; ++y)
        for (int x = 0; x < 10; ++x) CHECK(right.at(x, y, 0) == (x + y <= 8 ? 1 : 0));
    // Slanted hypotenuse (9, 0)-(0, 4): 26 lattice points satisfy 4x + 9y <= 36, and the edge's
    // 8-connected line adds (1, 4), (3, 3), (5, 2), (7, 1): 30 pixels (cv2.fillPoly 4.6 gives the same).
    const std::vector<std::string> expect = {
        "##########..",
        "########....",
        "######......",
        "####........",
        "##..........",
        "............",
    };
    CHECK(ascii(fill_polygon({{0, 0}, {9, 0}, {0, 4}}, 12, 6)) == expect);
    CHECK(ascii(fill_polygon({{0, 4}, {9, 0}, {0, 0}}, 12, 6)) == expect);
    // Edges with exact half-pixel crossings: shallow edges round towards the endpoint with the
    // smaller x, steep ones towards the smaller x (both masks as cv2.fillPoly 4.6 draws them).
    CHECK(ascii(fill_polygon({{1, 1}, {13, 3}, {9, 11}, {2, 8}}, 16, 13)) == std::vector<std::string>{
              "................",
              ".####...........",
              ".##########.....",
              ".#############..",
              ".############...",
              "..###########...",
              "..##########....",
              "..##########....",
              "..#########.....",
              "....#######.....",
              "......####......",
              "........##......",
              "................",
          });
    const std::vector<std::string> steep = {
        "...#....", "...#....", "..##....", "..##....", "..###...", ".####...", ".####...",
        ".####...", "#####...", "#####...", ".#####..", "...###..", ".....#..", "........",
    };
    CHECK(ascii(fill_polygon({{3, 0}, {5, 12}, {0, 9}}, 8, 14)) == steep);
    CHECK(ascii(fill_polygon({{0, 9}, {5, 12}, {3, 0}}, 8, 14)) == steep);
    // L shape: rows 0..2 span x 0..6 (21), rows 3..6 span x 0..2 (12).
    const ImageT<uint8_t> ell = fill_polygon({{0, 0}, {6, 0}, {6, 2}, {2, 2}, {2, 6}, {0, 6}}, 8, 8);
    CHECK(count(ell) == 33);
    CHECK(ell.at(4, 4, 0) == 0);
    CHECK(ell.at(6, 2, 0) == 1);
    CHECK(ell.at(2, 6, 0) == 1);
}

TEST_CASE("query: fill_polygon degenerate polygons, truncation toward zero and errors") {
    CHECK(count(fill_polygon({}, 6, 5)) == 0);
    const ImageT<uint8_t> dot = fill_polygon({{3.7f, 2.2f}}, 6, 5);
    CHECK(count(dot) == 1);
    CHECK(dot.at(3, 2, 0) == 1);
    // -0.7 truncates to 0 (floor would give -1, outside the image).
    CHECK(fill_polygon({{-0.7f, 1.2f}}, 6, 5).at(0, 1, 0) == 1);
    CHECK(ascii(fill_polygon({{0, 0}, {5, 2}}, 7, 4)) ==
          std::vector<std::string>{"##.....", "..##...", "....##.", "......."});
    LANGSVR_CHECK_ERROR_CONTAINS(fill_polygon({{std::numeric_limits<float>::quiet_NaN(), 1}}, 6, 5), "point 0");
    LANGSVR_CHECK_ERROR_CONTAINS(fill_polygon({{1, 1}, {1e9f, 1}}, 6, 5), "point 1");
    LANGSVR_CHECK_ERROR_CONTAINS(fill_polygon({{1, 1}}, 0, 5), "image size");
}

TEST_CASE("query: read_ovs_label and frame_categories on the fixture") {
    const OvsFrame f = read_ovs_label(kFixture);
    CHECK(f.name == "frame_00001.jpg");
    CHECK(f.width == 40);
    CHECK(f.height == 30);
    REQUIRE(f.objects.size() == 3);
    const OvsObject& apple = f.objects[0];
    CHECK(apple.category == "red apple");
    // bbox [12, 20, 4, 8] is reordered to min/max.
    CHECK(apple.box.x0 == 4);
    CHECK(apple.box.y0 == 8);
    CHECK(apple.box.x1 == 12);
    CHECK(apple.box.y1 == 20);
    REQUIRE(apple.polygon.size() == 4);
    CHECK(apple.polygon[2] == std::pair{12.0f, 20.0f});
    // Fractional bbox [30.5, 1.2, 38.7, 9.9] holds the integer pixels 31..38 x 2..9.
    const Box2i& sb = f.objects[1].box;
    CHECK(sb.x0 == 31);
    CHECK(sb.x1 == 38);
    CHECK(sb.y0 == 2);
    CHECK(sb.y1 == 9);
    CHECK(f.objects[1].polygon[0].first == doctest::Approx(30.9));
    // 38.999999999 is 39.0f as a float; it is stored so that it still truncates to 38.
    CHECK(f.objects[1].polygon[2].first == doctest::Approx(39.0));
    CHECK(int(f.objects[1].polygon[2].first) == 38);

    const std::vector<OvsCategory> cats = frame_categories(f);
    REQUIRE(cats.size() == 2);
    CHECK(cats[0].category == "red apple");  // order of first appearance
    CHECK(cats[1].category == "spatula");
    CHECK(cats[0].boxes.size() == 2);
    CHECK(cats[0].boxes[1].x0 == 20);
    CHECK(cats[0].mask.width == 40);
    CHECK(cats[0].mask.height == 30);
    // Rectangle 9 x 13 = 117 plus the disjoint right triangle with legs 8 (45).
    CHECK(count(cats[0].mask) == 117 + 45);
    CHECK(cats[0].mask.at(4, 8, 0) == 1);
    CHECK(cats[0].mask.at(28, 2, 0) == 1);
    CHECK(cats[0].mask.at(13, 8, 0) == 0);
    // Truncated corners (30, 1)-(38, 9): 9 x 9.
    CHECK(count(cats[1].mask) == 81);
    CHECK(cats[1].mask.at(30, 1, 0) == 1);
    CHECK(cats[1].boxes.size() == 1);
}

TEST_CASE("query: read_ovs_label refuses malformed files with the file and field in the message") {
    test::TempDir dir;
    const json good = json::parse(read_file_text(kFixture));
    int n = 0;
    auto write = [&](const json& doc) {
        const std::string path = dir.file(fmt::format("bad_{}.json", n++));
        test::write_file(path, doc.dump());
        return path;
    };
    auto mutate = [&](auto&& edit) {
        json doc = good;
        edit(doc);
        return write(doc);
    };

    const std::string text = read_file_text(kFixture);
    const std::string truncated = dir.file("truncated.json");
    test::write_file(truncated, text.substr(0, text.size() / 2));
    check_format_error(truncated, "invalid JSON");
    const std::string empty = dir.file("empty.json");
    test::write_file(empty, "");
    check_format_error(empty, "invalid JSON");
    const std::string overflow = dir.file("overflow.json");
    test::write_file(overflow, R"({"info": {"name": "a", "width": 1e999, "height": 2}, "objects": []})");
    check_format_error(overflow, "overflow.json");

    check_format_error(write(json::array({1, 2})), "top level");
    check_format_error(mutate([](json& d) { d.erase("info"); }), "missing 'info'");
    check_format_error(mutate([](json& d) { d["info"] = "frame"; }), "info: expected an object");
    check_format_error(mutate([](json& d) { d["info"].erase("name"); }), "info: missing 'name'");
    check_format_error(mutate([](json& d) { d["info"]["name"] = 5; }), "info.name");
    check_format_error(mutate([](json& d) { d["info"]["width"] = "40"; }), "info.width");
    check_format_error(mutate([](json& d) { d["info"]["width"] = 0; }), "info.width");
    check_format_error(mutate([](json& d) { d["info"]["height"] = 12.5; }), "info.height");
    check_format_error(mutate([](json& d) { d["info"]["height"] = 1e12; }), "info.height");
    check_format_error(mutate([](json& d) { d["info"]["width"] = d["info"]["height"] = 60000; }), "pixels");
    check_format_error(mutate([](json& d) { d.erase("objects"); }), "missing 'objects'");
    check_format_error(mutate([](json& d) { d["objects"] = json::object(); }), "objects: expected an array");
    check_format_error(mutate([](json& d) { d["objects"][2] = 7; }), "objects[2]: expected an object");
    check_format_error(mutate([](json& d) { d["objects"][1].erase("bbox"); }), "objects[1]: missing 'bbox'");
    check_format_error(mutate([](json& d) { d["objects"][0]["bbox"] = {1, 2, 3}; }), "objects[0].bbox");
    check_format_error(mutate([](json& d) { d["objects"][0]["bbox"][2] = "x"; }), "objects[0].bbox[2]");
    check_format_error(mutate([](json& d) { d["objects"][0]["bbox"][3] = -1e300; }), "objects[0].bbox[3]");
    check_format_error(mutate([](json& d) { d["objects"][0]["category"] = 3; }), "objects[0].category");
    check_format_error(mutate([](json& d) { d["objects"][0]["category"] = ""; }), "objects[0].category");
    check_format_error(mutate([](json& d) { d["objects"][2].erase("segmentation"); }),
                       "objects[2]: missing 'segmentation'");
    check_format_error(mutate([](json& d) { d["objects"][0]["segmentation"] = 1; }), "objects[0].segmentation");
    check_format_error(mutate([](json& d) { d["objects"][0]["segmentation"][1] = {1, 2, 3}; }),
                       "objects[0].segmentation[1]");
    check_format_error(mutate([](json& d) { d["objects"][0]["segmentation"][0][0] = 1e30; }),
                       "objects[0].segmentation[0][0]");
    check_format_error(mutate([](json& d) { d["objects"][1]["segmentation"][3][1] = nullptr; }),
                       "objects[1].segmentation[3][1]");

    // Every truncation (in memory, same parser) either parses or gives a format_error naming the
    // source, never a crash; so does a byte flipped to a quote or a brace anywhere.
    int refused = 0, parsed = 0;
    auto attempt = [&](const std::string& doc) {
        try {
            (void)parse_ovs_label(doc, "prefix.json");
            ++parsed;
        } catch (const Error& e) {
            ++refused;
            if (e.status() != Status::format_error || std::string(e.what()).rfind("prefix.json: ", 0) != 0)
                FAIL("unexpected error: " << e.what());
        }
    };
    for (size_t len = 0; len < text.size(); ++len) attempt(text.substr(0, len));
    CHECK(refused >= int(text.size()) - 2);  // at most the trailing newline/whitespace can go
    for (size_t i = 0; i < text.size(); ++i)
        for (char c : {'"', '}', '[', '-', 'e'}) {
            std::string corrupt = text;
            corrupt[i] = c;
            attempt(corrupt);
        }
    CHECK(parsed >= 1);

    // A missing file is an io_error naming it.
    LANGSVR_CHECK_ERROR_CONTAINS(read_ovs_label(dir.file("absent.json")), "absent.json");
}
