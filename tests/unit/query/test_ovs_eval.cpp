// SPDX-License-Identifier: Apache-2.0
// Segmentation, localization, IoU and the per-query level choice on synthetic relevancy maps.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "langsvr/query/relevancy.h"
#include "test_support.h"

using namespace langsvr;
using namespace langsvr::query;

namespace {

// Background plus a Gaussian bump of height `amp` at (cx, cy).
ImageF blob_map(int w, int h, float background, float amp, double cx, double cy, double sigma) {
    ImageF m(w, h, 1);
    for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) {
            const double d2 = (x - cx) * (x - cx) + (y - cy) * (y - cy);
            m.at(x, y, 0) = float(background + amp * std::exp(-d2 / (2 * sigma * sigma)));
        }
    return m;
}

ImageT<uint8_t> disk(int w, int h, double cx, double cy, double r) {
    ImageT<uint8_t> m(w, h, 1);
    for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) m.at(x, y, 0) = (x - cx) * (x - cx) + (y - cy) * (y - cy) <= r * r ? 1 : 0;
    return m;
}

size_t count(const ImageT<uint8_t>& m) {
    return size_t(std::count_if(m.data.begin(), m.data.end(), [](uint8_t v) { return v != 0; }));
}

// Brute-force 30x30 reflect-101 box mean at one pixel (window [x-15, x+14]).
double brute_box_at(const ImageF& img, int x, int y) {
    auto mirror = [](int p, int n) {
        while (p < 0 || p >= n) p = p < 0 ? -p : 2 * (n - 1) - p;
        return p;
    };
    double s = 0;
    for (int dy = -15; dy <= 14; ++dy)
        for (int dx = -15; dx <= 14; ++dx) s += img.at(mirror(x + dx, img.width), mirror(y + dy, img.height), 0);
    return s / 900.0;
}

}  // namespace

TEST_CASE("query: segment thresholds the min-max normalized 0.5-mixed map") {
    const ImageF r = blob_map(80, 60, 0.2f, 0.7f, 50, 20, 6);
    const ImageF mixed = smoothed_relevancy(r);
    for (int y = 0; y < r.height; y += 7)
        for (int x = 0; x < r.width; x += 5)
            CHECK(mixed.at(x, y, 0) == doctest::Approx(0.5 * (r.at(x, y, 0) + brute_box_at(r, x, y))).epsilon(1e-6));

    const Segmentation seg = segment(r);
    CHECK(seg.score == *std::max_element(mixed.data.begin(), mixed.data.end()));
    // Reference mask from the formula, in double, then the majority filter.
    const auto [lo, hi] = std::minmax_element(mixed.data.begin(), mixed.data.end());
    ImageT<uint8_t> raw(r.width, r.height, 1);
    for (size_t i = 0; i < raw.data.size(); ++i) {
        const double n = (double(mixed.data[i]) - *lo) / (double(*hi) - *lo + 1e-9);
        raw.data[i] = std::clamp(2 * n - 1, 0.0, 1.0) > 0.4 ? 1 : 0;
    }
    CHECK(seg.mask.data == majority_filter(raw).data);
    REQUIRE(seg.mask.width == 80);
    REQUIRE(seg.mask.height == 60);
    CHECK(seg.mask.at(50, 20, 0) == 1);
    CHECK(count(seg.mask) > 20);
    // Everything kept lies near the blob; the far corner is out.
    for (int y = 0; y < 60; ++y)
        for (int x = 0; x < 80; ++x)
            if (seg.mask.at(x, y, 0)) CHECK((x - 50) * (x - 50) + (y - 20) * (y - 20) < 15 * 15);
    // A stricter threshold keeps strictly fewer pixels of a smooth bump.
    CHECK(count(segment(r, 0.8f).mask) < count(seg.mask));
    // A constant map normalizes to 0 everywhere: nothing passes.
    const Segmentation flat = segment(ImageF(40, 30, 1, 0.375f));
    CHECK(count(flat.mask) == 0);
    CHECK(flat.score == doctest::Approx(0.375));
}

TEST_CASE("query: localize returns every pixel attaining the box-filtered maximum") {
    ImageF r(100, 100, 1, 0.0f);
    r.at(50, 50, 0) = 1.0f;
    const Localization one = localize(r);
    CHECK(one.score == doctest::Approx(1.0 / 900));
    // The impulse is in the window of x in [36, 65] (x - 15 <= 50 <= x + 14), same for y: a 30x30 tie.
    REQUIRE(one.argmax_pixels.size() == 900);
    int xmin = 1000, xmax = -1, ymin = 1000, ymax = -1;
    for (auto [x, y] : one.argmax_pixels) {
        xmin = std::min(xmin, x), xmax = std::max(xmax, x);
        ymin = std::min(ymin, y), ymax = std::max(ymax, y);
    }
    CHECK(xmin == 36);
    CHECK(xmax == 65);
    CHECK(ymin == 36);
    CHECK(ymax == 65);
    CHECK(one.argmax_pixels.front() == std::pair{36, 36});  // row-major order
    CHECK(one.argmax_pixels.back() == std::pair{65, 65});
    // Inclusive bounds on both sides of the tie region.
    CHECK(localization_hit(one, {{60, 60, 70, 70}}));
    CHECK(localization_hit(one, {{20, 20, 36, 36}}));
    CHECK_FALSE(localization_hit(one, {{66, 0, 80, 99}}));
    CHECK_FALSE(localization_hit(one, {{20, 20, 35, 35}}));
    CHECK(localization_hit(one, {{0, 0, 5, 5}, {65, 65, 65, 65}}));  // any box

    // Two equal impulses far apart: two tie regions.
    r.at(50, 50, 0) = 0.0f;
    r.at(30, 30, 0) = 1.0f;
    r.at(70, 75, 0) = 1.0f;
    const Localization two = localize(r);
    CHECK(two.argmax_pixels.size() == 1800);
    CHECK(localization_hit(two, {{84, 89, 90, 95}}));  // corner (85, 90) of the second region
    CHECK_FALSE(localization_hit(two, {{46, 0, 55, 99}}));

    // A constant map: every pixel ties.
    CHECK(localize(ImageF(7, 5, 1, 0.25f)).argmax_pixels.size() == 35);
}

TEST_CASE("query: a blob inside the GT box is a hit, outside a miss") {
    const ImageF r = blob_map(90, 70, 0.3f, 0.5f, 60, 25, 4);
    const Localization loc = localize(r);
    REQUIRE_FALSE(loc.argmax_pixels.empty());
    CHECK(localization_hit(loc, {{50, 15, 70, 35}}));
    CHECK_FALSE(localization_hit(loc, {{0, 40, 30, 69}}));
    CHECK_FALSE(localization_hit(loc, {}));
}

TEST_CASE("query: localization_hit bounds are inclusive and empty boxes contain nothing") {
    Localization loc;
    loc.argmax_pixels = {{5, 7}};
    CHECK(localization_hit(loc, {{5, 7, 5, 7}}));
    CHECK(localization_hit(loc, {{0, 0, 5, 7}}));
    CHECK_FALSE(localization_hit(loc, {{6, 0, 9, 9}}));
    CHECK_FALSE(localization_hit(loc, {{0, 8, 9, 9}}));
    CHECK_FALSE(localization_hit(loc, {{0, 0, 4, 9}}));
    CHECK_FALSE(localization_hit(loc, {{9, 9, 0, 0}}));  // x0 > x1: empty, not reordered
    loc.argmax_pixels.clear();
    CHECK_FALSE(localization_hit(loc, {{0, 0, 100, 100}}));
}

TEST_CASE("query: iou of hand-made masks") {
    ImageT<uint8_t> a(4, 3, 1, 0), b(4, 3, 1, 0);
    a.at(0, 0, 0) = a.at(1, 0, 0) = a.at(2, 0, 0) = a.at(3, 0, 0) = 1;  // 4 pixels
    b.at(2, 0, 0) = b.at(3, 0, 0) = 255;                                 // nonzero counts as inside
    b.at(0, 1, 0) = b.at(1, 1, 0) = b.at(2, 1, 0) = b.at(3, 1, 0) = 9;   // 6 pixels, 2 shared
    CHECK(iou(a, b) == doctest::Approx(2.0 / 8.0));
    CHECK(iou(b, a) == doctest::Approx(2.0 / 8.0));
    CHECK(iou(a, a) == 1.0);
    const ImageT<uint8_t> none(4, 3, 1, 0);
    CHECK(iou(a, none) == 0.0);
    CHECK(iou(none, none) == 0.0);  // documented: both empty -> 0
    LANGSVR_CHECK_ERROR_CONTAINS(iou(a, ImageT<uint8_t>(3, 4, 1)), "differ");
}

TEST_CASE("query: evaluate_query picks the level with the highest score, not the best IoU") {
    const int w = 96, h = 72;
    const ImageT<uint8_t> gt = disk(w, h, 30, 30, 6);
    const std::vector<Box2i> boxes = {{22, 22, 38, 38}};
    const ImageF weak = blob_map(w, h, 0.3f, 0.3f, 30, 30, 6);
    const ImageF strong = blob_map(w, h, 0.3f, 0.6f, 30, 30, 6);
    const ImageF elsewhere = blob_map(w, h, 0.3f, 0.45f, 75, 55, 6);

    const QueryEvaluation good = evaluate_query({weak, strong, elsewhere}, gt, boxes);
    CHECK(good.segmentation_level == 1);
    CHECK(good.localization_level == 1);
    CHECK(good.hit);
    CHECK(good.iou == iou(segment(strong).mask, gt));
    CHECK(good.iou > 0.3);
    size_t strong_pixels = 0;
    for (uint8_t m : segment(strong).mask.data) strong_pixels += m;
    CHECK(strong_pixels > 0);
    CHECK(good.predicted_pixels == strong_pixels);  // the chosen level's mask

    // The brightest level sits on the wrong object: it is chosen anyway (no oracle level).
    const ImageF wrong = blob_map(w, h, 0.3f, 0.9f, 75, 55, 6);
    const QueryEvaluation bad = evaluate_query({weak, strong, wrong}, gt, boxes);
    CHECK(bad.segmentation_level == 2);
    CHECK(bad.localization_level == 2);
    CHECK_FALSE(bad.hit);
    CHECK(bad.iou == 0.0);

    // Ties keep the first level.
    const QueryEvaluation tie = evaluate_query({strong, strong}, gt, boxes);
    CHECK(tie.segmentation_level == 0);
    CHECK(tie.localization_level == 0);
}

TEST_CASE("query: segmentation and localization choose their levels independently") {
    const int w = 80, h = 80;
    // Level 0: one spike. max R' = 0.5 (1 + 1/900), but max Box30 = 1/900.
    ImageF spike(w, h, 1, 0.0f);
    spike.at(20, 20, 0) = 1.0f;
    // Level 1: a 40x40 plateau of 0.4. max R' = 0.4, max Box30 = 0.4.
    ImageF plateau(w, h, 1, 0.0f);
    for (int y = 30; y < 70; ++y)
        for (int x = 30; x < 70; ++x) plateau.at(x, y, 0) = 0.4f;
    const ImageT<uint8_t> gt = disk(w, h, 50, 50, 15);
    const QueryEvaluation ev = evaluate_query({spike, plateau}, gt, {{40, 40, 60, 60}});
    CHECK(ev.segmentation_level == 0);
    CHECK(ev.localization_level == 1);
    CHECK(ev.hit);
    CHECK(ev.iou == iou(segment(spike).mask, gt));
}

TEST_CASE("query: evaluate_query and the map functions reject bad input") {
    const ImageT<uint8_t> gt(8, 8, 1, 0);
    LANGSVR_CHECK_ERROR_CONTAINS(evaluate_query({}, gt, {}), "no relevancy maps");
    LANGSVR_CHECK_ERROR_CONTAINS(evaluate_query({ImageF(8, 8, 1), ImageF(8, 7, 1)}, gt, {}), "level 1");
    ImageF nan_map(8, 8, 1, 0.5f);
    nan_map.at(3, 2, 0) = std::numeric_limits<float>::quiet_NaN();
    LANGSVR_CHECK_ERROR_CONTAINS(evaluate_query({nan_map}, gt, {}), "non-finite");
    LANGSVR_CHECK_ERROR_CONTAINS(segment(nan_map), "(3, 2)");
    LANGSVR_CHECK_ERROR_CONTAINS(localize(nan_map), "non-finite");
    LANGSVR_CHECK_ERROR_CONTAINS(segment(ImageF(8, 8, 2)), "channel");
    ImageF broken(8, 8, 1);
    broken.data.resize(10);
    LANGSVR_CHECK_ERROR_CONTAINS(localize(broken), "data size");
}
