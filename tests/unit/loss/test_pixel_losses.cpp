// SPDX-License-Identifier: Apache-2.0
// MSE and L1: forward values, finite-difference gradients, masks, accumulation contract.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "langsvr/loss/image_losses.h"
#include "test_support.h"

namespace {

using namespace langsvr;

std::vector<double> random_image(std::mt19937_64& rng, size_t n, double lo = 0.0, double hi = 1.0) {
    std::uniform_real_distribution<double> u(lo, hi);
    std::vector<double> v(n);
    for (auto& x : v) x = u(rng);
    return v;
}

// Target that differs from pred by at least 0.01 everywhere, so L1 never sits at its kink.
std::vector<double> offset_target(std::mt19937_64& rng, const std::vector<double>& pred) {
    std::uniform_real_distribution<double> u(0.01, 0.3);
    std::bernoulli_distribution sign(0.5);
    std::vector<double> t(pred.size());
    for (size_t i = 0; i < t.size(); ++i) t[i] = pred[i] + (sign(rng) ? u(rng) : -u(rng));
    return t;
}

using LossFn = double (*)(const double*, const double*, int, int, int, double*, double, const double*);

struct Shape {
    int w, h, c;
};
const Shape kShapes[] = {{1, 1, 1}, {7, 5, 1}, {16, 16, 3}, {33, 9, 4}, {64, 48, 3}};

// Central differences at `count` random coordinates plus a random-direction derivative (which
// checks the whole gradient at once). Exact up to rounding for these piecewise-quadratic losses.
void check_gradient(LossFn fn, const Shape& s, std::mt19937_64& rng, const double* mask) {
    const size_t n = size_t(s.w) * s.h * s.c;
    std::vector<double> pred = random_image(rng, n);
    const std::vector<double> target = offset_target(rng, pred);
    std::vector<double> grad(n, 0.0);
    fn(pred.data(), target.data(), s.w, s.h, s.c, grad.data(), 1.0, mask);
    const double eps = 1e-5;
    const double gmax = std::max(1e-300, std::abs(*std::max_element(
        grad.begin(), grad.end(), [](double a, double b) { return std::abs(a) < std::abs(b); })));
    std::uniform_int_distribution<size_t> pick(0, n - 1);
    const size_t count = std::min<size_t>(n, 64);
    for (size_t k = 0; k < count; ++k) {
        const size_t i = n <= 64 ? k : pick(rng);
        const double p0 = pred[i];
        pred[i] = p0 + eps;
        const double lp = fn(pred.data(), target.data(), s.w, s.h, s.c, nullptr, 1.0, mask);
        pred[i] = p0 - eps;
        const double lm = fn(pred.data(), target.data(), s.w, s.h, s.c, nullptr, 1.0, mask);
        pred[i] = p0;
        const double fd = (lp - lm) / (2 * eps);
        const double denom = std::max({std::abs(fd), std::abs(grad[i]), 1e-4 * gmax});
        INFO("shape " << s.w << "x" << s.h << "x" << s.c << " index " << i);
        CHECK(std::abs(fd - grad[i]) / denom <= 1e-3);
    }
    // Directional derivative along a random direction (small enough to cross no kink).
    std::vector<double> v = random_image(rng, n, -1.0, 1.0);
    std::vector<double> pp(n), pm(n);
    const double h = 1e-4;
    for (size_t i = 0; i < n; ++i) pp[i] = pred[i] + h * v[i], pm[i] = pred[i] - h * v[i];
    const double fd = (fn(pp.data(), target.data(), s.w, s.h, s.c, nullptr, 1.0, mask) -
                       fn(pm.data(), target.data(), s.w, s.h, s.c, nullptr, 1.0, mask)) / (2 * h);
    double dot = 0.0;
    for (size_t i = 0; i < n; ++i) dot += grad[i] * v[i];
    CHECK(std::abs(fd - dot) <= 1e-3 * std::max(std::abs(fd), 1e-12));
}

LossFn mse_d = &loss::mse<double>;
LossFn l1_d = &loss::l1<double>;

}  // namespace

TEST_CASE("mse and l1 forward values match a direct mean") {
    std::mt19937_64 rng(1234);
    for (const Shape& s : kShapes) {
        const size_t n = size_t(s.w) * s.h * s.c;
        const auto a = random_image(rng, n), b = random_image(rng, n);
        double se = 0.0, ae = 0.0;
        for (size_t i = 0; i < n; ++i) se += (a[i] - b[i]) * (a[i] - b[i]), ae += std::abs(a[i] - b[i]);
        CHECK(loss::mse<double>(a.data(), b.data(), s.w, s.h, s.c, nullptr) == doctest::Approx(se / n).epsilon(1e-12));
        CHECK(loss::l1<double>(a.data(), b.data(), s.w, s.h, s.c, nullptr) == doctest::Approx(ae / n).epsilon(1e-12));
    }
}

TEST_CASE("mse and l1 known values") {
    const int w = 20, h = 10, c = 3;
    std::mt19937_64 rng(7);
    const auto a = random_image(rng, size_t(w) * h * c, 0.0, 0.8);
    for (double d : {0.0, 0.05, 0.2}) {
        std::vector<double> b(a);
        for (auto& x : b) x += d;
        CHECK(loss::mse<double>(b.data(), a.data(), w, h, c, nullptr) == doctest::Approx(d * d).epsilon(1e-10));
        CHECK(loss::l1<double>(b.data(), a.data(), w, h, c, nullptr) == doctest::Approx(d).epsilon(1e-10));
    }
    // Equality gives the zero subgradient for L1 and a zero gradient for MSE.
    std::vector<double> grad(a.size(), 0.0);
    loss::l1<double>(a.data(), a.data(), w, h, c, grad.data());
    loss::mse<double>(a.data(), a.data(), w, h, c, grad.data());
    CHECK(std::all_of(grad.begin(), grad.end(), [](double g) { return g == 0.0; }));
}

TEST_CASE("mse and l1 gradients match finite differences") {
    std::mt19937_64 rng(42);
    for (const Shape& s : kShapes) {
        check_gradient(mse_d, s, rng, nullptr);
        check_gradient(l1_d, s, rng, nullptr);
    }
}

TEST_CASE("masked mse and l1: weighted mean and gradient") {
    std::mt19937_64 rng(99);
    const Shape s{24, 17, 3};
    const size_t np = size_t(s.w) * s.h, n = np * s.c;
    std::vector<double> mask = random_image(rng, np);
    for (size_t p = 0; p < np; p += 3) mask[p] = 0.0;  // some pixels switched off
    const auto a = random_image(rng, n), b = random_image(rng, n);
    double se = 0.0, ae = 0.0, msum = 0.0;
    for (size_t p = 0; p < np; ++p) {
        msum += mask[p];
        for (int c = 0; c < s.c; ++c) {
            const double d = a[p * s.c + c] - b[p * s.c + c];
            se += mask[p] * d * d, ae += mask[p] * std::abs(d);
        }
    }
    CHECK(loss::mse<double>(a.data(), b.data(), s.w, s.h, s.c, nullptr, 1.0, mask.data()) ==
          doctest::Approx(se / (s.c * msum)).epsilon(1e-12));
    CHECK(loss::l1<double>(a.data(), b.data(), s.w, s.h, s.c, nullptr, 1.0, mask.data()) ==
          doctest::Approx(ae / (s.c * msum)).epsilon(1e-12));
    check_gradient(mse_d, s, rng, mask.data());
    check_gradient(l1_d, s, rng, mask.data());

    // Binary mask == the loss on the selected pixels only; zero mask == 0 and no gradient.
    std::vector<double> zero(np, 0.0), grad(n, 0.5);
    CHECK(loss::mse<double>(a.data(), b.data(), s.w, s.h, s.c, grad.data(), 1.0, zero.data()) == 0.0);
    CHECK(loss::l1<double>(a.data(), b.data(), s.w, s.h, s.c, grad.data(), 1.0, zero.data()) == 0.0);
    CHECK(std::all_of(grad.begin(), grad.end(), [](double g) { return g == 0.5; }));
    std::vector<double> ones(np, 1.0);
    CHECK(loss::mse<double>(a.data(), b.data(), s.w, s.h, s.c, nullptr, 1.0, ones.data()) ==
          doctest::Approx(loss::mse<double>(a.data(), b.data(), s.w, s.h, s.c, nullptr)).epsilon(1e-12));
}

TEST_CASE("mse and l1 accumulate weight * gradient") {
    std::mt19937_64 rng(5);
    const Shape s{19, 11, 2};
    const size_t n = size_t(s.w) * s.h * s.c;
    const auto a = random_image(rng, n), b = offset_target(rng, a);
    for (LossFn fn : {mse_d, l1_d}) {
        std::vector<double> g1(n, 0.0), base = random_image(rng, n), acc = base, w25 = base;
        const double v1 = fn(a.data(), b.data(), s.w, s.h, s.c, g1.data(), 1.0, nullptr);
        const double v2 = fn(a.data(), b.data(), s.w, s.h, s.c, acc.data(), 1.0, nullptr);
        fn(a.data(), b.data(), s.w, s.h, s.c, acc.data(), 1.0, nullptr);
        const double v3 = fn(a.data(), b.data(), s.w, s.h, s.c, w25.data(), 2.5, nullptr);
        CHECK(v1 == v2);
        CHECK(v1 == v3);  // the returned value is unweighted
        for (size_t i = 0; i < n; ++i) {
            // base is O(1), so differences of sums carry ~1e-16 absolute rounding.
            CHECK(std::abs((acc[i] - base[i]) - 2.0 * g1[i]) <= 1e-12);
            CHECK(std::abs((w25[i] - base[i]) - 2.5 * g1[i]) <= 1e-12);
        }
    }
}

TEST_CASE("mse and l1: float and double agree") {
    std::mt19937_64 rng(11);
    const Shape s{37, 21, 3};
    const size_t n = size_t(s.w) * s.h * s.c;
    const auto ad = random_image(rng, n), bd = offset_target(rng, ad);
    std::vector<float> af(ad.begin(), ad.end()), bf(bd.begin(), bd.end());
    const std::vector<double> a2(af.begin(), af.end()), b2(bf.begin(), bf.end());  // same inputs
    std::vector<float> gf(n, 0.f);
    std::vector<double> gd(n, 0.0);
    CHECK(loss::mse<float>(af.data(), bf.data(), s.w, s.h, s.c, gf.data()) ==
          doctest::Approx(loss::mse<double>(a2.data(), b2.data(), s.w, s.h, s.c, gd.data())).epsilon(1e-5));
    for (size_t i = 0; i < n; ++i) CHECK(std::abs(double(gf[i]) - gd[i]) <= 1e-5 * std::abs(gd[i]));
    std::fill(gf.begin(), gf.end(), 0.f), std::fill(gd.begin(), gd.end(), 0.0);
    CHECK(loss::l1<float>(af.data(), bf.data(), s.w, s.h, s.c, gf.data()) ==
          doctest::Approx(loss::l1<double>(a2.data(), b2.data(), s.w, s.h, s.c, gd.data())).epsilon(1e-5));
    for (size_t i = 0; i < n; ++i) CHECK(std::abs(double(gf[i]) - gd[i]) <= 1e-5 * std::abs(gd[i]));
}

TEST_CASE("mse and l1 reject bad arguments") {
    std::vector<double> a(12, 0.0);
    LANGSVR_CHECK_ERROR_CONTAINS(loss::mse<double>(nullptr, a.data(), 2, 2, 3, nullptr), "non-null");
    LANGSVR_CHECK_ERROR_CONTAINS(loss::l1<double>(a.data(), a.data(), 0, 2, 3, nullptr), "0x2x3");
    try {
        loss::mse<double>(a.data(), a.data(), 2, -1, 3, nullptr);
        FAIL("expected an error");
    } catch (const Error& e) {
        CHECK(e.status() == Status::invalid_argument);
    }
}
