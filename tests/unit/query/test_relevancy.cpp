// SPDX-License-Identifier: Apache-2.0
// Relevancy, reflect-101 box filter and majority filter against independent references.
#include <doctest/doctest.h>

#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "langsvr/query/relevancy.h"
#include "test_support.h"

using namespace langsvr;
using namespace langsvr::query;

namespace {

// Uniform double in [0, 1) from raw 64-bit words (std distributions are implementation-defined).
struct Rng {
    std::mt19937_64 gen;
    explicit Rng(uint64_t seed) : gen(seed) {}
    double uniform() { return double(gen() >> 11) * 0x1.0p-53; }
    double symmetric() { return 2.0 * uniform() - 1.0; }
};

std::vector<float> random_unit(Rng& rng, int dim) {
    std::vector<float> v(static_cast<size_t>(dim));
    double n2 = 0;
    for (float& x : v) {
        x = float(rng.symmetric());
        n2 += double(x) * x;
    }
    for (float& x : v) x = float(x / std::sqrt(n2));
    return v;
}

// The definition (§3.2) in double: r = min_i exp(10 s_q) / (exp(10 s_q) + exp(10 s_i)).
double reference_relevancy(const float* phi, int dim, const float* q, const float* neg, int num_neg) {
    double n2 = 0;
    for (int k = 0; k < dim; ++k) n2 += double(phi[k]) * phi[k];
    const double inv = n2 > 0 ? 1.0 / std::sqrt(n2) : 0.0;
    auto cosine = [&](const float* u) {
        double s = 0;
        for (int k = 0; k < dim; ++k) s += double(phi[k]) * u[k];
        return s * inv;
    };
    const double sq = cosine(q);
    double r = 1.0;
    for (int i = 0; i < num_neg; ++i) {
        const double si = cosine(neg + size_t(i) * dim);
        r = std::min(r, std::exp(10 * sq) / (std::exp(10 * sq) + std::exp(10 * si)));
    }
    return r;
}

// Mirror index by repeated folding, written independently of the library's modular form.
int mirror(long long p, int n) {
    if (n == 1) return 0;
    while (p < 0 || p >= n) {
        if (p < 0) p = -p;
        if (p >= n) p = 2LL * (n - 1) - p;
    }
    return int(p);
}

// Brute-force cv2.filter2D(normalized box, anchor centre, BORDER_REFLECT_101) in double.
std::vector<double> brute_box(const ImageF& img, int size) {
    const int a = size / 2;
    std::vector<double> out(img.num_pixels());
    for (int y = 0; y < img.height; ++y)
        for (int x = 0; x < img.width; ++x) {
            double s = 0;
            for (int dy = -a; dy <= size - 1 - a; ++dy)
                for (int dx = -a; dx <= size - 1 - a; ++dx)
                    s += img.at(mirror(x + dx, img.width), mirror(y + dy, img.height), 0);
            out[size_t(y) * img.width + x] = s / (double(size) * size);
        }
    return out;
}

ImageF random_image(Rng& rng, int w, int h) {
    ImageF img(w, h, 1);
    for (float& v : img.data) v = float(rng.uniform());
    return img;
}

// Direct majority count over the v1 window, ties -> 0.
ImageT<uint8_t> brute_majority(const ImageT<uint8_t>& m) {
    ImageT<uint8_t> out(m.width, m.height, 1);
    for (int y = 0; y < m.height; ++y)
        for (int x = 0; x < m.width; ++x) {
            int count[2] = {0, 0};
            for (int yy = std::max(0, y - 3); yy < std::min(y + 4, m.height - 1); ++yy)
                for (int xx = std::max(0, x - 3); xx < std::min(x + 4, m.width - 1); ++xx)
                    ++count[m.at(xx, yy, 0) ? 1 : 0];
            out.at(x, y, 0) = count[1] > count[0] ? 1 : 0;
        }
    return out;
}

// Mask from rows of '#' (1) and '.' (0).
ImageT<uint8_t> mask_from(const std::vector<std::string>& rows) {
    ImageT<uint8_t> m(int(rows[0].size()), int(rows.size()), 1);
    for (int y = 0; y < m.height; ++y)
        for (int x = 0; x < m.width; ++x) m.at(x, y, 0) = rows[size_t(y)][size_t(x)] == '#' ? 1 : 0;
    return m;
}

ImageT<uint8_t> rows_set(int w, int h, std::initializer_list<int> rows) {
    ImageT<uint8_t> m(w, h, 1);
    for (int y : rows)
        for (int x = 0; x < w; ++x) m.at(x, y, 0) = 1;
    return m;
}

std::vector<int> column_profile(const ImageT<uint8_t>& m, int x) {
    std::vector<int> v;
    for (int y = 0; y < m.height; ++y) v.push_back(m.at(x, y, 0));
    return v;
}

}  // namespace

TEST_CASE("query: relevancy matches the pairwise-softmax minimum on random vectors") {
    Rng rng(0x5eed1234ULL);
    for (int dim : {3, 16, 512}) {
        const int num_neg = 4;
        const size_t count = 200;
        const std::vector<float> q = random_unit(rng, dim);
        std::vector<float> neg;
        for (int i = 0; i < num_neg; ++i) {
            const std::vector<float> n = random_unit(rng, dim);
            neg.insert(neg.end(), n.begin(), n.end());
        }
        std::vector<float> feats(count * size_t(dim));
        for (size_t i = 0; i < count; ++i) {
            // Random norms over four decades: the library must normalize phi itself.
            const double scale = std::pow(10.0, 4 * rng.uniform() - 2);
            // Every 10th row leans towards the query or a negative, so r spans (0, 1), not just ~0.5.
            const float* lean = (i % 10 == 0) ? q.data() : (i % 10 == 1) ? neg.data() + size_t(dim) * (i % 4) : nullptr;
            for (int k = 0; k < dim; ++k)
                feats[i * dim + k] = float(scale * (rng.symmetric() + (lean ? 3.0 * std::sqrt(dim) * lean[k] : 0.0)));
        }
        for (int k = 0; k < dim; ++k) feats[size_t(7) * dim + k] = 0.0f;  // a zero feature
        std::vector<float> out(count, -1.0f);
        relevancy(feats.data(), count, dim, q.data(), neg.data(), num_neg, out.data());
        double lo = 1, hi = 0;
        for (size_t i = 0; i < count; ++i) {
            const double ref = reference_relevancy(&feats[i * dim], dim, q.data(), neg.data(), num_neg);
            INFO("dim " << dim << " row " << i);
            CHECK(out[i] == doctest::Approx(ref).epsilon(1e-6));
            lo = std::min(lo, ref);
            hi = std::max(hi, ref);
        }
        CHECK(out[7] == 0.5f);
        CHECK(lo < 0.1);  // the sample covers both tails
        CHECK(hi > 0.9);
    }
}

TEST_CASE("query: relevancy on hand-made 2-d vectors and argument errors") {
    const float q[2] = {1, 0};
    const float neg[4] = {0, 1, -1, 0};
    const float feats[6] = {2, 0, 0, 5, 1, 1};
    float out[3];
    relevancy(feats, 3, 2, q, neg, 2, out);
    CHECK(out[0] == doctest::Approx(1.0 / (1.0 + std::exp(-10.0))));  // s_q = 1, max s_i = 0
    CHECK(out[1] == doctest::Approx(1.0 / (1.0 + std::exp(10.0))));   // s_q = 0, max s_i = 1
    CHECK(out[2] == doctest::Approx(0.5));                            // s_q = s_1 = 1/sqrt(2)
    LANGSVR_CHECK_ERROR_CONTAINS(relevancy(feats, 3, 2, q, neg, 0, out), "negative");
    LANGSVR_CHECK_ERROR_CONTAINS(relevancy(feats, 3, 0, q, neg, 2, out), "dim");
    LANGSVR_CHECK_ERROR_CONTAINS(relevancy(nullptr, 3, 2, q, neg, 2, out), "null");
    relevancy(nullptr, 0, 2, nullptr, nullptr, 4, nullptr);  // nothing to do is fine
    CHECK(std::string(kCanonicalNegatives[0]) == "object");
    CHECK(std::string(kCanonicalNegatives[3]) == "texture");
}

TEST_CASE("query: reflect101 folds like BORDER_REFLECT_101, also far outside") {
    // n = 4, period 6: ... 1 0 1 2 3 2 1 | 0 1 2 3 | 2 1 0 1 2 3 2 1 ...
    const int expect4[] = {1, 0, 1, 2, 3, 2, 1, 0, 1, 2, 3, 2, 1, 0, 1};
    for (int p = -7; p <= 7; ++p) CHECK(reflect101(p, 4) == expect4[p + 7]);
    CHECK(reflect101(-1, 2) == 1);
    CHECK(reflect101(2, 2) == 0);
    CHECK(reflect101(-1000001, 2) == 1);
    for (int p = -40; p <= 40; ++p) CHECK(reflect101(p, 1) == 0);
    for (int n = 2; n <= 9; ++n)
        for (int p = -50; p <= 50; ++p) CHECK(reflect101(p, n) == mirror(p, n));
}

TEST_CASE("query: box filter matches a brute-force reflect-101 reference, tiny images included") {
    Rng rng(42);
    struct Case {
        int w, h, size;
    };
    const Case cases[] = {{1, 1, 30}, {1, 7, 30}, {5, 1, 30}, {3, 4, 30}, {7, 5, 30}, {13, 31, 30}, {41, 33, 30},
                          {31, 29, 29}, {9, 11, 3}, {6, 5, 2}, {5, 3, 1}, {17, 3, 31}};
    for (const Case& c : cases) {
        const ImageF img = random_image(rng, c.w, c.h);
        const ImageF out = box_filter_reflect101(img, c.size);
        const std::vector<double> ref = brute_box(img, c.size);
        REQUIRE(out.width == c.w);
        REQUIRE(out.height == c.h);
        REQUIRE(out.channels == 1);
        int bad = 0;
        for (size_t i = 0; i < ref.size(); ++i)
            if (std::abs(out.data[i] - ref[i]) > 1e-6) ++bad;
        INFO(c.w << "x" << c.h << " size " << c.size);
        CHECK(bad == 0);
    }
    // Width 1: every horizontal window sees the single column, so the result is the vertical
    // 1-d filter of that column; a 1x1 image is its own box mean.
    const ImageF px = random_image(rng, 1, 1);
    CHECK(box_filter_reflect101(px).at(0, 0, 0) == doctest::Approx(px.data[0]).epsilon(1e-7));
}

TEST_CASE("query: the even 30x30 window is [x-15, x+14] (the v1 asymmetry)") {
    ImageF img(64, 64, 1, 0.0f);
    img.at(32, 40, 0) = 1.0f;
    const ImageF out = box_filter_reflect101(img, 30);
    // Pixel x sees the impulse iff x - 15 <= 32 <= x + 14, i.e. x in [18, 47]; same for y in [26, 55].
    CHECK(out.at(17, 40, 0) == 0.0f);
    CHECK(out.at(18, 40, 0) == doctest::Approx(1.0 / 900));
    CHECK(out.at(47, 40, 0) == doctest::Approx(1.0 / 900));
    CHECK(out.at(48, 40, 0) == 0.0f);
    CHECK(out.at(32, 25, 0) == 0.0f);
    CHECK(out.at(32, 26, 0) == doctest::Approx(1.0 / 900));
    CHECK(out.at(32, 55, 0) == doctest::Approx(1.0 / 900));
    CHECK(out.at(32, 56, 0) == 0.0f);
    // Near the border reflect-101 counts a pixel next to the edge twice: impulse at x = 1, pixel
    // x = 0 sees indices -15..14, which reflect onto 1 twice (indices 1 and -1).
    ImageF edge(40, 40, 1, 0.0f);
    edge.at(1, 20, 0) = 1.0f;
    CHECK(box_filter_reflect101(edge, 30).at(0, 20, 0) == doctest::Approx(2.0 / 900));
    LANGSVR_CHECK_ERROR_CONTAINS(box_filter_reflect101(img, 0), "size");
    LANGSVR_CHECK_ERROR_CONTAINS(box_filter_reflect101(img, kMaxBoxSize + 1), "size");
    LANGSVR_CHECK_ERROR_CONTAINS(box_filter_reflect101(ImageF(4, 4, 3)), "channel");
    LANGSVR_CHECK_ERROR_CONTAINS(box_filter_reflect101(ImageF()), "empty");
}

TEST_CASE("query: majority filter window with the border off-by-one") {
    // Rows 7..9 set (10x10). Row 9 is never inside a window (bound H-1 = 9 is exclusive):
    //   y = 9: rows 6..8 -> 2 of 3 set -> 1;  y = 8: rows 5..8 -> 2 of 4, tie -> 0;  y = 7: 2 of 5 -> 0.
    // A window bounded by H instead would give y = 8: rows 5..9 -> 3 of 5 -> 1.
    const auto bottom = majority_filter(rows_set(10, 10, {7, 8, 9}));
    CHECK(column_profile(bottom, 4) == std::vector<int>{0, 0, 0, 0, 0, 0, 0, 0, 0, 1});
    // Only the last row set: it is invisible to every window.
    CHECK(column_profile(majority_filter(rows_set(10, 10, {9})), 0) == std::vector<int>(10, 0));
    // Top border: rows 0..2 set. y = 0: rows 0..3 -> 3/4 -> 1; y = 1: 0..4 -> 3/5 -> 1;
    // y = 2: 0..5 -> 3/6 tie -> 0.
    CHECK(column_profile(majority_filter(rows_set(10, 10, {0, 1, 2})), 9) ==
          std::vector<int>{1, 1, 0, 0, 0, 0, 0, 0, 0, 0});
    // Rows 0..1: y = 0 is a 2/4 tie -> 0.
    CHECK(column_profile(majority_filter(rows_set(10, 10, {0, 1})), 5) == std::vector<int>(10, 0));
    // An isolated pixel disappears, an isolated hole is filled; nonzero values count as 1.
    ImageT<uint8_t> speck(12, 12, 1, 0);
    speck.at(6, 6, 0) = 255;
    CHECK(majority_filter(speck).data == std::vector<uint8_t>(144, 0));
    ImageT<uint8_t> hole(12, 12, 1, 7);
    hole.at(6, 6, 0) = 0;
    const auto filled = majority_filter(hole);
    CHECK(filled.at(6, 6, 0) == 1);
    CHECK(filled.at(11, 11, 0) == 1);
    // An axis of length 1 leaves every window empty: all zero.
    CHECK(majority_filter(ImageT<uint8_t>(5, 1, 1, 1)).data == std::vector<uint8_t>(5, 0));
    CHECK(majority_filter(ImageT<uint8_t>(1, 5, 1, 1)).data == std::vector<uint8_t>(5, 0));
    // 2x2: every window is the single pixel (0, 0).
    CHECK(majority_filter(mask_from({"#.", ".."})).data == std::vector<uint8_t>{1, 1, 1, 1});
    CHECK(majority_filter(mask_from({".#", "##"})).data == std::vector<uint8_t>{0, 0, 0, 0});
}

TEST_CASE("query: majority filter matches a direct count on random masks") {
    Rng rng(7);
    for (const auto& size : {std::pair{1, 1}, {2, 3}, {3, 2}, {8, 8}, {13, 9}, {30, 17}}) {
        const int w = size.first, h = size.second;  // not a structured binding: INFO captures them
        for (double density : {0.3, 0.5, 0.7}) {
            ImageT<uint8_t> m(w, h, 1);
            for (auto& v : m.data) v = rng.uniform() < density ? 1 : 0;
            INFO(w << "x" << h << " density " << density);
            CHECK(majority_filter(m).data == brute_majority(m).data);
        }
    }
    LANGSVR_CHECK_ERROR_CONTAINS(majority_filter(ImageT<uint8_t>(3, 3, 2)), "channel");
}
