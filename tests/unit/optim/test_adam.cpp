// SPDX-License-Identifier: Apache-2.0
#include <cmath>
#include <random>

#include "langsvr/optim/adam.h"
#include "test_support.h"

using namespace langsvr::optim;

namespace {
/// Textbook Adam in double precision, written independently of the implementation.
struct ReferenceAdam {
    double m = 0, v = 0;
    int t = 0;
    double step(double p, double g, const AdamSettings& s) {
        ++t;
        m = s.beta1 * m + (1 - s.beta1) * g;
        v = s.beta2 * v + (1 - s.beta2) * g * g;
        const double mh = m / (1 - std::pow(s.beta1, t)), vh = v / (1 - std::pow(s.beta2, t));
        return p - s.lr * mh / (std::sqrt(vh) + s.eps);
    }
};
}  // namespace

TEST_CASE("adam matches a reference implementation on random gradients") {
    std::mt19937_64 rng(17);
    std::normal_distribution<double> g(0, 1);
    AdamSettings s;
    s.lr = 0.01;
    s.eps = 1e-8;
    const size_t n = 50;
    std::vector<float> p(n), grad(n);
    std::vector<double> ref_p(n);
    std::vector<ReferenceAdam> ref(n);
    for (size_t i = 0; i < n; ++i) ref_p[i] = p[i] = float(g(rng));
    AdamState state;
    for (int it = 0; it < 20; ++it) {
        for (size_t i = 0; i < n; ++i) {
            grad[i] = float(g(rng));
            ref_p[i] = ref[i].step(ref_p[i], grad[i], s);
        }
        adam_step(p, grad, state, s);
    }
    CHECK(state.step == 20);
    for (size_t i = 0; i < n; ++i) CHECK(p[i] == doctest::Approx(ref_p[i]).epsilon(1e-5));
}

TEST_CASE("adam's first step moves each parameter by lr against the gradient sign") {
    AdamSettings s;
    s.lr = 0.5;
    std::vector<float> p{1.0f, -2.0f, 3.0f}, grad{4.0f, -0.001f, 0.0f};
    AdamState state;
    adam_step(p, grad, state, s);
    CHECK(p[0] == doctest::Approx(0.5));
    CHECK(p[1] == doctest::Approx(-1.5));
    CHECK(p[2] == doctest::Approx(3.0));  // zero gradient: no move
}

TEST_CASE("adam on a column block leaves other columns alone and minimizes a quadratic") {
    AdamSettings s;
    s.lr = 0.05;
    s.eps = 1e-8;
    const size_t rows = 10, stride = 4;
    std::vector<float> p(rows * stride, 1.0f), grad(rows * stride);
    AdamState state;
    for (int it = 0; it < 400; ++it) {
        for (size_t i = 0; i < p.size(); ++i) grad[i] = 2.0f * (p[i] - 3.0f);  // minimum at 3
        adam_step(p.data(), grad.data(), rows, stride, 1, 3, state, s);
    }
    for (size_t r = 0; r < rows; ++r) {
        CHECK(p[r * stride + 0] == 1.0f);
        CHECK(p[r * stride + 3] == 1.0f);
        CHECK(p[r * stride + 1] == doctest::Approx(3.0).epsilon(0.02));
        CHECK(p[r * stride + 2] == doctest::Approx(3.0).epsilon(0.02));
    }
    CHECK(state.m.size() == rows * 2);
}
