// SPDX-License-Identifier: Apache-2.0
// SSIM loss: a naive windowed reference, finite-difference gradients, known values, contracts.
#include <doctest/doctest.h>

#include <algorithm>
#include <chrono>
#include <ctime>
#include <cmath>
#include <random>
#include <string>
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

// A prediction correlated with the target, so SSIM is neither ~0 nor ~1.
std::vector<double> blend(std::mt19937_64& rng, const std::vector<double>& target, double keep) {
    std::vector<double> noise = random_image(rng, target.size());
    for (size_t i = 0; i < noise.size(); ++i) noise[i] = keep * target[i] + (1 - keep) * noise[i];
    return noise;
}

// Straight from the definition: a 2D Gaussian window (not built as an outer product), two-pass
// weighted (co)variances, mean over every valid window position of every channel.
double naive_ssim(const std::vector<double>& x, const std::vector<double>& y, int w, int h, int c) {
    const int K = 11, R = 5;
    const double sigma = 1.5, c1 = 1e-4, c2 = 9e-4;
    double win[11][11], wsum = 0.0;
    for (int a = 0; a < K; ++a)
        for (int b = 0; b < K; ++b) {
            win[a][b] = std::exp(-double((a - R) * (a - R) + (b - R) * (b - R)) / (2 * sigma * sigma));
            wsum += win[a][b];
        }
    auto at = [&](const std::vector<double>& img, int px, int py, int ch) {
        return img[(size_t(py) * w + px) * c + ch];
    };
    double total = 0.0;
    size_t count = 0;
    for (int ch = 0; ch < c; ++ch)
        for (int py = 0; py + K <= h; ++py)
            for (int px = 0; px + K <= w; ++px) {
                double mx = 0, my = 0;
                for (int a = 0; a < K; ++a)
                    for (int b = 0; b < K; ++b) {
                        const double wt = win[a][b] / wsum;
                        mx += wt * at(x, px + b, py + a, ch);
                        my += wt * at(y, px + b, py + a, ch);
                    }
                double sxx = 0, syy = 0, sxy = 0;
                for (int a = 0; a < K; ++a)
                    for (int b = 0; b < K; ++b) {
                        const double wt = win[a][b] / wsum;
                        const double dx = at(x, px + b, py + a, ch) - mx, dy = at(y, px + b, py + a, ch) - my;
                        sxx += wt * dx * dx, syy += wt * dy * dy, sxy += wt * dx * dy;
                    }
                total += (2 * mx * my + c1) * (2 * sxy + c2) / ((mx * mx + my * my + c1) * (sxx + syy + c2));
                ++count;
            }
    return total / double(count);
}

double loss_of(const std::vector<double>& p, const std::vector<double>& t, int w, int h, int c) {
    return loss::ssim_loss<double>(p.data(), t.data(), w, h, c, nullptr);
}

double max_abs(const std::vector<double>& v) {
    double m = 0.0;
    for (double x : v) m = std::max(m, std::abs(x));
    return m;
}

struct Shape {
    int w, h, c;
};
const Shape kShapes[] = {{11, 11, 1}, {11, 14, 2}, {23, 17, 3}, {40, 29, 1}, {32, 32, 4}};

}  // namespace

TEST_CASE("ssim_loss forward matches the naive windowed reference") {
    std::mt19937_64 rng(2024);
    for (const Shape& s : kShapes) {
        const size_t n = size_t(s.w) * s.h * s.c;
        const auto t = random_image(rng, n);
        for (double keep : {0.0, 0.6, 0.95}) {
            const auto p = blend(rng, t, keep);
            INFO("shape " << s.w << "x" << s.h << "x" << s.c << " keep " << keep);
            CHECK(std::abs((1.0 - loss_of(p, t, s.w, s.h, s.c)) - naive_ssim(p, t, s.w, s.h, s.c)) <= 1e-12);
        }
    }
}

TEST_CASE("ssim_loss known values") {
    std::mt19937_64 rng(3);
    const int w = 31, h = 19, c = 3;
    const auto a = random_image(rng, size_t(w) * h * c);
    std::vector<double> grad(a.size(), 0.0);
    // Identical images: SSIM 1, and a maximum, so the gradient vanishes.
    CHECK(std::abs(loss::ssim_loss<double>(a.data(), a.data(), w, h, c, grad.data())) <= 1e-12);
    CHECK(max_abs(grad) <= 1e-14);
    // Constant images have zero variance: SSIM = (2ab + C1) / (a^2 + b^2 + C1).
    const std::vector<double> ca(a.size(), 0.5), cb(a.size(), 0.6);
    const double expected = (2 * 0.5 * 0.6 + 1e-4) / (0.25 + 0.36 + 1e-4);
    CHECK(1.0 - loss_of(ca, cb, w, h, c) == doctest::Approx(expected).epsilon(1e-12));
    // SSIM is symmetric in its two arguments.
    const auto b = blend(rng, a, 0.5);
    CHECK(loss_of(a, b, w, h, c) == doctest::Approx(loss_of(b, a, w, h, c)).epsilon(1e-13));
}

TEST_CASE("ssim_loss gradient matches finite differences at random coordinates") {
    std::mt19937_64 rng(77);
    const double eps = 1e-5;
    for (const Shape& s : kShapes) {
        const size_t n = size_t(s.w) * s.h * s.c;
        const auto t = random_image(rng, n);
        auto p = blend(rng, t, 0.5);
        std::vector<double> grad(n, 0.0);
        loss::ssim_loss<double>(p.data(), t.data(), s.w, s.h, s.c, grad.data());
        const double gmax = max_abs(grad);
        REQUIRE(gmax > 0.0);
        std::uniform_int_distribution<size_t> pick(0, n - 1);
        for (int k = 0; k < 60; ++k) {
            const size_t i = pick(rng);
            const double p0 = p[i];
            p[i] = p0 + eps;
            const double lp = loss_of(p, t, s.w, s.h, s.c);
            p[i] = p0 - eps;
            const double lm = loss_of(p, t, s.w, s.h, s.c);
            p[i] = p0;
            const double fd = (lp - lm) / (2 * eps);
            // Border pixels touch few windows and get tiny gradients; the floor keeps rounding of
            // the loss (~1e-16 / eps) from dominating there.
            const double denom = std::max({std::abs(fd), std::abs(grad[i]), 1e-4 * gmax});
            INFO("shape " << s.w << "x" << s.h << "x" << s.c << " index " << i << " fd " << fd << " an " << grad[i]);
            CHECK(std::abs(fd - grad[i]) / denom <= 1e-3);
        }
        // Whole gradient at once: derivative along a random direction.
        const auto v = random_image(rng, n, -1.0, 1.0);
        std::vector<double> pp(n), pm(n);
        for (size_t i = 0; i < n; ++i) pp[i] = p[i] + eps * v[i], pm[i] = p[i] - eps * v[i];
        const double fd = (loss_of(pp, t, s.w, s.h, s.c) - loss_of(pm, t, s.w, s.h, s.c)) / (2 * eps);
        double dot = 0.0;
        for (size_t i = 0; i < n; ++i) dot += grad[i] * v[i];
        CHECK(std::abs(fd - dot) <= 1e-3 * std::abs(fd));
    }
}

TEST_CASE("ssim_loss full finite-difference gradient: norm and every entry") {
    std::mt19937_64 rng(8);
    const double eps = 1e-5;
    for (const Shape& s : {Shape{14, 12, 2}, Shape{13, 16, 1}}) {
        const size_t n = size_t(s.w) * s.h * s.c;
        const auto t = random_image(rng, n);
        auto p = blend(rng, t, 0.3);
        std::vector<double> grad(n, 0.0), fd(n);
        loss::ssim_loss<double>(p.data(), t.data(), s.w, s.h, s.c, grad.data());
        for (size_t i = 0; i < n; ++i) {
            const double p0 = p[i];
            p[i] = p0 + eps;
            const double lp = loss_of(p, t, s.w, s.h, s.c);
            p[i] = p0 - eps;
            const double lm = loss_of(p, t, s.w, s.h, s.c);
            p[i] = p0;
            fd[i] = (lp - lm) / (2 * eps);
        }
        double nd = 0, nf = 0, na = 0;
        for (size_t i = 0; i < n; ++i) {
            nd += (grad[i] - fd[i]) * (grad[i] - fd[i]), nf += fd[i] * fd[i], na += grad[i] * grad[i];
        }
        nd = std::sqrt(nd), nf = std::sqrt(nf), na = std::sqrt(na);
        INFO("shape " << s.w << "x" << s.h << "x" << s.c << " |g| " << na << " |fd| " << nf);
        CHECK(std::abs(na - nf) <= 1e-3 * nf);
        CHECK(nd <= 1e-3 * nf);
        const double gmax = max_abs(fd);
        for (size_t i = 0; i < n; ++i)
            CHECK(std::abs(grad[i] - fd[i]) / std::max({std::abs(fd[i]), std::abs(grad[i]), 1e-4 * gmax}) <= 1e-3);
    }
}

TEST_CASE("ssim_loss accumulates weight * gradient") {
    std::mt19937_64 rng(12);
    const Shape s{25, 18, 3};
    const size_t n = size_t(s.w) * s.h * s.c;
    const auto t = random_image(rng, n), p = blend(rng, t, 0.4);
    std::vector<double> g1(n, 0.0), base = random_image(rng, n, -1e-3, 1e-3), acc = base, w3 = base;
    const double v1 = loss::ssim_loss<double>(p.data(), t.data(), s.w, s.h, s.c, g1.data());
    loss::ssim_loss<double>(p.data(), t.data(), s.w, s.h, s.c, acc.data());
    loss::ssim_loss<double>(p.data(), t.data(), s.w, s.h, s.c, acc.data());
    const double v3 = loss::ssim_loss<double>(p.data(), t.data(), s.w, s.h, s.c, w3.data(), 3.0);
    CHECK(v1 == v3);  // the returned value is unweighted
    CHECK(v1 == loss_of(p, t, s.w, s.h, s.c));
    const double gmax = max_abs(g1);
    for (size_t i = 0; i < n; ++i) {
        CHECK(std::abs((acc[i] - base[i]) - 2.0 * g1[i]) <= 1e-9 * gmax);
        CHECK(std::abs((w3[i] - base[i]) - 3.0 * g1[i]) <= 1e-9 * gmax);
    }
}

TEST_CASE("ssim_loss: float and double agree") {
    std::mt19937_64 rng(13);
    const Shape s{48, 35, 3};
    const size_t n = size_t(s.w) * s.h * s.c;
    const auto t = random_image(rng, n), p = blend(rng, t, 0.5);
    const std::vector<float> pf(p.begin(), p.end()), tf(t.begin(), t.end());
    const std::vector<double> pd(pf.begin(), pf.end()), td(tf.begin(), tf.end());
    std::vector<float> gf(n, 0.f);
    std::vector<double> gd(n, 0.0);
    const double lf = loss::ssim_loss<float>(pf.data(), tf.data(), s.w, s.h, s.c, gf.data());
    const double ld = loss::ssim_loss<double>(pd.data(), td.data(), s.w, s.h, s.c, gd.data());
    CHECK(std::abs(lf - ld) <= 1e-5);
    const double gmax = max_abs(gd);
    for (size_t i = 0; i < n; ++i) CHECK(std::abs(double(gf[i]) - gd[i]) <= 1e-5 * gmax);
}

TEST_CASE("ssim_loss rejects images smaller than the window") {
    std::vector<double> a(10 * 20 * 3, 0.5);
    LANGSVR_CHECK_ERROR_CONTAINS(loss::ssim_loss<double>(a.data(), a.data(), 10, 20, 3, nullptr), "10x20x3");
    LANGSVR_CHECK_ERROR_CONTAINS(loss::ssim_loss<double>(a.data(), a.data(), 20, 10, 3, nullptr), "smaller");
    LANGSVR_CHECK_ERROR_CONTAINS(loss::ssim_loss<double>(a.data(), nullptr, 20, 10, 3, nullptr), "non-null");
}

// Not run by default (timings are machine-dependent): test_loss -tc="*timing*" --no-skip.
// Set LANGSVR_NUM_THREADS=1 for single-core numbers. Reports the best of several runs, as wall
// time and as process CPU time (the latter is robust to a loaded machine when single-threaded).
TEST_CASE("ssim_loss timing" * doctest::skip()) {
    std::mt19937_64 rng(1);
    for (const Shape& s : {Shape{128, 128, 3}, Shape{400, 400, 3}, Shape{800, 800, 3}}) {
        const size_t n = size_t(s.w) * s.h * s.c;
        const auto td = random_image(rng, n), pd = blend(rng, td, 0.5);
        const std::vector<float> t(td.begin(), td.end()), p(pd.begin(), pd.end());
        std::vector<float> g(n, 0.f);
        const int reps = n < 100000 ? 50 : 10;
        for (bool grad : {false, true}) {
            double best_wall = 1e30, best_cpu = 1e30;
            for (int r = 0; r <= reps; ++r) {  // run 0 warms up
                const auto w0 = std::chrono::steady_clock::now();
                const std::clock_t c0 = std::clock();
                loss::ssim_loss<float>(p.data(), t.data(), s.w, s.h, s.c, grad ? g.data() : nullptr);
                const double cpu = 1e3 * double(std::clock() - c0) / CLOCKS_PER_SEC;
                const double wall = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - w0).count();
                if (r > 0) best_wall = std::min(best_wall, wall), best_cpu = std::min(best_cpu, cpu);
            }
            MESSAGE(s.w << "x" << s.h << "x" << s.c << std::string(grad ? " forward+backward" : " forward") << ": best wall "
                        << best_wall << " ms, best cpu " << best_cpu << " ms");
        }
    }
}
