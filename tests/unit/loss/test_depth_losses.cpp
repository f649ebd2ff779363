// SPDX-License-Identifier: Apache-2.0
#include <cmath>
#include <random>
#include <vector>

#include "langsvr/loss/depth_losses.h"
#include "test_support.h"

using namespace langsvr::loss;

namespace {
/// 1 - Pearson correlation written directly from the definition with explicit z-scores.
double reference(const std::vector<double>& r, const std::vector<double>& d, const std::vector<unsigned char>& valid) {
    std::vector<double> a, b;
    for (size_t i = 0; i < r.size(); ++i)
        if (valid[i]) {
            a.push_back(r[i]);
            b.push_back(d[i]);
        }
    auto zscore = [](std::vector<double>& v) {
        double m = 0, s = 0;
        for (double x : v) m += x;
        m /= double(v.size());
        for (double x : v) s += (x - m) * (x - m);
        s = std::sqrt(s / double(v.size()));
        for (double& x : v) x = (x - m) / s;
    };
    zscore(a);
    zscore(b);
    double total = 0;
    for (size_t i = 0; i < a.size(); ++i) total += 1 - a[i] * b[i];
    return total / double(a.size());
}
}  // namespace

TEST_CASE("depth correlation loss: value equals mean(1 - z(Dr) z(Dd)) and gradient matches finite differences") {
    std::mt19937_64 rng(3);
    std::uniform_real_distribution<double> u(0.5, 4.0);
    std::bernoulli_distribution keep(0.8);
    for (int trial = 0; trial < 5; ++trial) {
        const size_t n = 50 + size_t(trial) * 37;
        std::vector<double> r(n), d(n);
        std::vector<unsigned char> valid(n);
        for (size_t i = 0; i < n; ++i) {
            r[i] = u(rng);
            d[i] = 0.7 * r[i] + 0.3 * u(rng);
            valid[i] = keep(rng);
        }
        std::vector<double> grad(n, 0.0);
        const double value = depth_correlation_loss(r.data(), d.data(), valid.data(), n, grad.data(), 1.0);
        CHECK(value == doctest::Approx(reference(r, d, valid)).epsilon(1e-12));
        for (size_t i = 0; i < n; i += 7) {
            const double h = 1e-6, saved = r[i];
            r[i] = saved + h;
            const double lp = depth_correlation_loss(r.data(), d.data(), valid.data(), n, (double*)nullptr, 1.0);
            r[i] = saved - h;
            const double lm = depth_correlation_loss(r.data(), d.data(), valid.data(), n, (double*)nullptr, 1.0);
            r[i] = saved;
            const double fd = (lp - lm) / (2 * h);
            CHECK(std::abs(fd - grad[i]) <= 1e-3 * std::max(std::abs(fd), 1e-6) + 1e-9);
            if (!valid[i]) CHECK(grad[i] == 0.0);
        }
    }
}

TEST_CASE("depth correlation loss is invariant to scale and shift of either map, and 0 for a perfect affine match") {
    std::vector<double> r{1, 2, 3, 4, 5.5}, d(5);
    for (size_t i = 0; i < 5; ++i) d[i] = 3.0 * r[i] - 2.0;
    CHECK(depth_correlation_loss(r.data(), d.data(), nullptr, 5, (double*)nullptr) == doctest::Approx(0.0).epsilon(1e-12));
    std::vector<double> flipped(5);
    for (size_t i = 0; i < 5; ++i) flipped[i] = -d[i];
    CHECK(depth_correlation_loss(r.data(), flipped.data(), nullptr, 5, (double*)nullptr) == doctest::Approx(2.0));
    std::vector<double> constant(5, 1.0), grad(5, 0.0);
    CHECK(depth_correlation_loss(r.data(), constant.data(), nullptr, 5, grad.data()) == 0.0);
    CHECK(grad == std::vector<double>(5, 0.0));
}
