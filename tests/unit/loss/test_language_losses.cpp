// SPDX-License-Identifier: Apache-2.0
// LangSVR's language terms: values against a direct double computation, finite differences for
// the feature and confidence gradients, masks and the accumulation contract.
#include <doctest/doctest.h>

#include <cmath>
#include <random>
#include <vector>

#include "langsvr/loss/language_losses.h"

using namespace langsvr;

namespace {

struct Case {
    size_t pixels;
    int k;
    std::vector<double> feature, confidence, target;
    std::vector<uint8_t> valid;
};

Case random_case(std::mt19937_64& rng, size_t pixels, int k) {
    std::uniform_real_distribution<double> u(-1, 1), c(-4, 4), gap(0.02, 0.5);
    std::bernoulli_distribution sign(0.5), keep(0.7);
    Case t{pixels, k, {}, {}, {}, {}};
    for (size_t i = 0; i < pixels * k; ++i) {
        t.feature.push_back(u(rng));
        // Away from the |.| kink so central differences see one side only.
        t.target.push_back(t.feature.back() + (sign(rng) ? gap(rng) : -gap(rng)));
    }
    for (size_t p = 0; p < pixels; ++p) {
        t.confidence.push_back(c(rng));
        t.valid.push_back(keep(rng));
    }
    t.valid[0] = 1;
    return t;
}

// L_f and L_c written out from their definitions (ARCHITECTURE.md), in double.
std::pair<double, double> direct(const Case& t) {
    double lf = 0, lc = 0;
    size_t n = 0;
    for (size_t p = 0; p < t.pixels; ++p) {
        if (!t.valid[p]) continue;
        ++n;
        const double s = 1.0 / (1.0 + std::exp(-t.confidence[p]));
        for (int j = 0; j < t.k; ++j) lf += std::fabs(s * t.feature[p * t.k + j] - s * t.target[p * t.k + j]);
        lc += -std::log(s);
    }
    return {lf / (double(n) * t.k), lc / double(n)};
}

double weighted(const Case& t, double wf, double wc) {
    const auto v = loss::language_distillation_loss(t.feature.data(), t.confidence.data(), t.target.data(), t.valid.data(), t.pixels,
                                                    t.k, wf, wc, (double*)nullptr, (double*)nullptr);
    return wf * v.feature + wc * v.confidence;
}

}  // namespace

TEST_CASE("language loss: values equal the definition, masked pixels do not count") {
    std::mt19937_64 rng(11);
    for (auto [pixels, k] : {std::pair<size_t, int>{1, 1}, {17, 3}, {64, 32}}) {
        const Case t = random_case(rng, pixels, k);
        const auto v = loss::language_distillation_loss(t.feature.data(), t.confidence.data(), t.target.data(), t.valid.data(), pixels,
                                                        k, 0.1, 1.0, (double*)nullptr, (double*)nullptr);
        const auto [lf, lc] = direct(t);
        CHECK(v.feature == doctest::Approx(lf).epsilon(1e-12));
        CHECK(v.confidence == doctest::Approx(lc).epsilon(1e-12));
        size_t valid = 0;
        for (uint8_t m : t.valid) valid += m;
        CHECK(v.valid_pixels == valid);
    }
}

TEST_CASE("language loss: finite differences of feature and confidence gradients (double)") {
    std::mt19937_64 rng(12);
    for (int trial = 0; trial < 4; ++trial) {
        Case t = random_case(rng, 23, 5);
        const double wf = 0.1, wc = 1.0;
        std::vector<double> gf(t.feature.size(), 0.0), gc(t.pixels, 0.0);
        loss::language_distillation_loss(t.feature.data(), t.confidence.data(), t.target.data(), t.valid.data(), t.pixels, t.k, wf,
                                         wc, gf.data(), gc.data());
        const double eps = 1e-6;
        for (size_t i = 0; i < t.feature.size(); ++i) {
            const double x = t.feature[i];
            t.feature[i] = x + eps;
            const double lp = weighted(t, wf, wc);
            t.feature[i] = x - eps;
            const double lm = weighted(t, wf, wc);
            t.feature[i] = x;
            const double fd = (lp - lm) / (2 * eps);
            CHECK(gf[i] == doctest::Approx(fd).epsilon(1e-3).scale(1e-9));
        }
        for (size_t p = 0; p < t.pixels; ++p) {
            const double x = t.confidence[p];
            t.confidence[p] = x + eps;
            const double lp = weighted(t, wf, wc);
            t.confidence[p] = x - eps;
            const double lm = weighted(t, wf, wc);
            t.confidence[p] = x;
            const double fd = (lp - lm) / (2 * eps);
            CHECK(gc[p] == doctest::Approx(fd).epsilon(1e-3).scale(1e-9));
            if (!t.valid[p]) CHECK(gc[p] == 0.0);
        }
    }
}

TEST_CASE("language loss: gradients are added, not overwritten; no valid pixel gives zeros") {
    std::mt19937_64 rng(13);
    Case t = random_case(rng, 9, 4);
    std::vector<double> g1(t.feature.size(), 0.0), c1(t.pixels, 0.0), g2(t.feature.size(), 0.25), c2(t.pixels, -0.5);
    loss::language_distillation_loss(t.feature.data(), t.confidence.data(), t.target.data(), t.valid.data(), t.pixels, t.k, 0.1, 1.0,
                                     g1.data(), c1.data());
    loss::language_distillation_loss(t.feature.data(), t.confidence.data(), t.target.data(), t.valid.data(), t.pixels, t.k, 0.1, 1.0,
                                     g2.data(), c2.data());
    for (size_t i = 0; i < g1.size(); ++i) CHECK(g2[i] == doctest::Approx(g1[i] + 0.25));
    for (size_t p = 0; p < t.pixels; ++p) CHECK(c2[p] == doctest::Approx(c1[p] - 0.5));

    std::vector<uint8_t> none(t.pixels, 0);
    std::vector<double> g3(t.feature.size(), 0.0);
    const auto v = loss::language_distillation_loss(t.feature.data(), t.confidence.data(), t.target.data(), none.data(), t.pixels, t.k,
                                                     0.1, 1.0, g3.data(), (double*)nullptr);
    CHECK(v.valid_pixels == 0);
    CHECK(v.feature == 0.0);
    for (double g : g3) CHECK(g == 0.0);
}

TEST_CASE("language loss: -log sigmoid is stable for large confidences") {
    CHECK(loss::neg_log_sigmoid(800.0) == doctest::Approx(0.0));
    CHECK(loss::neg_log_sigmoid(-800.0) == doctest::Approx(800.0));
    CHECK(loss::neg_log_sigmoid(0.0) == doctest::Approx(std::log(2.0)));
    CHECK(std::isfinite(loss::sigmoid(-1000.0)));
}
