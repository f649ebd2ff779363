// SPDX-License-Identifier: Apache-2.0
// LangSVR's feature modulation module: forward against a naive reference written here, every
// gradient against central finite differences in double, the identity at initialization, zero
// padding on hand-computed cases, independence of the thread count, and clear errors.
#include <doctest/doctest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "langsvr/language/feature_modulation.h"
#include "langsvr/util/parallel.h"
#include "test_support.h"

using namespace langsvr;

namespace {

// Portable uniform values from raw 64-bit words.
double uniform(std::mt19937_64& rng, double lo, double hi) { return lo + (hi - lo) * double(rng() >> 11) * 0x1p-53; }

template <class T>
std::vector<T> random_vector(std::mt19937_64& rng, size_t n, double lo, double hi) {
    std::vector<T> v(n);
    for (T& x : v) x = T(uniform(rng, lo, hi));
    return v;
}

// A module with every parameter random (the last layer too, so that gradients reach every
// group), in double.
FeatureModulationT<double> random_module(std::mt19937_64& rng, int k, int slots, int hidden) {
    FeatureModulationT<double> fm;
    fm.init(k, slots, hidden, rng());
    for (double& v : fm.e1) v = uniform(rng, -1.5, 1.5);
    for (double& v : fm.e2) v = uniform(rng, -1, 1);
    for (int l = 0; l < 3; ++l) {
        const double s = 1.2 / std::sqrt(9.0 * fm.in_channels(l));
        for (double& v : fm.conv_weight[l]) v = uniform(rng, -s, s) * 1.7;
        for (double& v : fm.conv_bias[l]) v = uniform(rng, -0.3, 0.3);
    }
    return fm;
}

template <class To, class From>
FeatureModulationT<To> cast_module(const FeatureModulationT<From>& a) {
    FeatureModulationT<To> b;
    b.k = a.k;
    b.slots = a.slots;
    b.hidden = a.hidden;
    auto dst = b.groups();
    const auto src = a.groups();
    for (int g = 0; g < FeatureModulationT<To>::kNumGroups; ++g) dst[g]->assign(src[g]->begin(), src[g]->end());
    return b;
}

// ---- the naive reference: direct loops, double ----------------------------------------------

struct Reference {
    std::vector<double> m_f, m_m, h1;
};

std::vector<double> reference_conv(const std::vector<double>& img, int W, int H, int cin, const std::vector<double>& weight,
                                   const std::vector<double>& bias, int cout, bool relu) {
    std::vector<double> out(size_t(W) * H * cout);
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x)
            for (int o = 0; o < cout; ++o) {
                double s = bias[o];
                for (int c = 0; c < cin; ++c)
                    for (int ky = 0; ky < 3; ++ky)
                        for (int kx = 0; kx < 3; ++kx) {
                            const int sx = x + kx - 1, sy = y + ky - 1;
                            const double v = (sx >= 0 && sx < W && sy >= 0 && sy < H) ? img[(size_t(sy) * W + sx) * cin + c] : 0.0;
                            s += weight[((size_t(ky) * 3 + kx) * cin + c) * cout + o] * v;
                        }
                out[(size_t(y) * W + x) * cout + o] = relu ? std::max(s, 0.0) : s;
            }
    return out;
}

Reference reference_forward(const FeatureModulationT<double>& fm, const std::vector<double>& m_r, const std::vector<double>& m_i,
                            int W, int H) {
    const int k = fm.k, M = fm.slots, hid = fm.hidden;
    const size_t P = size_t(W) * H;
    Reference ref;
    ref.m_f.assign(P * k, 0.0);
    std::vector<double> x0(P * (k + 3));
    for (size_t p = 0; p < P; ++p) {
        std::vector<double> logit(M, 0.0);
        for (int a = 0; a < M; ++a)
            for (int j = 0; j < k; ++j) logit[a] += m_r[p * k + j] * fm.e1[size_t(j) * M + a];
        const double top = *std::max_element(logit.begin(), logit.end());
        double z = 0;
        for (double& l : logit) z += (l = std::exp(l - top));
        for (int j = 0; j < k; ++j) {
            double s = 0;
            for (int a = 0; a < M; ++a) s += logit[a] / z * fm.e2[size_t(a) * k + j];
            ref.m_f[p * k + j] = s;
            x0[p * (k + 3) + j] = s;
        }
        for (int c = 0; c < 3; ++c) x0[p * (k + 3) + k + c] = m_i[p * 3 + c];
    }
    ref.h1 = reference_conv(x0, W, H, k + 3, fm.conv_weight[0], fm.conv_bias[0], hid, true);
    const auto h2 = reference_conv(ref.h1, W, H, hid, fm.conv_weight[1], fm.conv_bias[1], hid, true);
    const auto o = reference_conv(h2, W, H, hid, fm.conv_weight[2], fm.conv_bias[2], 6, false);
    ref.m_m.resize(P * 3);
    for (size_t p = 0; p < P; ++p)
        for (int c = 0; c < 3; ++c) ref.m_m[p * 3 + c] = (1.0 + o[p * 6 + c]) * m_i[p * 3 + c] + o[p * 6 + 3 + c];
    return ref;
}

// L = sum wm * m_m + sum wf * m_f (wf empty: no m_f term), on the reference.
double reference_loss(const FeatureModulationT<double>& fm, const std::vector<double>& m_r, const std::vector<double>& m_i, int W,
                      int H, const std::vector<double>& wm, const std::vector<double>& wf) {
    const Reference r = reference_forward(fm, m_r, m_i, W, H);
    double L = 0;
    for (size_t i = 0; i < wm.size(); ++i) L += wm[i] * r.m_m[i];
    for (size_t i = 0; i < wf.size(); ++i) L += wf[i] * r.m_f[i];
    return L;
}

// max |a - b| / max |b| over a group; also returns max |b| (the gradient's scale).
std::pair<double, double> max_rel_error(const std::vector<double>& a, const std::vector<double>& b) {
    double diff = 0, scale = 0;
    for (size_t i = 0; i < a.size(); ++i) {
        diff = std::max(diff, std::abs(a[i] - b[i]));
        scale = std::max(scale, std::abs(b[i]));
    }
    return {scale > 0 ? diff / scale : diff, scale};
}

struct Problem {
    int W, H, k, M, hidden;
    FeatureModulationT<double> fm;
    std::vector<double> m_r, m_i, wm, wf;
};

Problem make_problem(uint64_t seed, int W, int H, int k, int M, int hidden) {
    std::mt19937_64 rng(seed);
    Problem pr{W, H, k, M, hidden, random_module(rng, k, M, hidden), {}, {}, {}, {}};
    const size_t P = size_t(W) * H;
    pr.m_r = random_vector<double>(rng, P * k, -1, 1);
    pr.m_i = random_vector<double>(rng, P * 3, 0, 1);
    pr.wm = random_vector<double>(rng, P * 3, -1, 1);
    pr.wf = random_vector<double>(rng, P * k, -1, 1);
    return pr;
}

template <class T, class U>
std::vector<T> to(const std::vector<U>& v) {
    return std::vector<T>(v.begin(), v.end());
}

}  // namespace

TEST_CASE("feature modulation: forward matches a naive reference (double and float)") {
    for (uint64_t seed : {1u, 2u}) {
        Problem pr = make_problem(seed, 9, 6, 5, 7, 6);
        const size_t P = size_t(pr.W) * pr.H;
        const Reference ref = reference_forward(pr.fm, pr.m_r, pr.m_i, pr.W, pr.H);
        // Both ReLU regimes occur, so the reference is a real test of the activations.
        const size_t zeros = size_t(std::count(ref.h1.begin(), ref.h1.end(), 0.0));
        CHECK(zeros > 0);
        CHECK(zeros < ref.h1.size());

        FeatureModulationT<double>::Workspace ws;
        std::vector<double> m_f(P * pr.k), m_m(P * 3);
        pr.fm.forward(pr.m_r.data(), pr.m_i.data(), pr.W, pr.H, ws, m_f.data(), m_m.data());
        CHECK(max_rel_error(m_f, ref.m_f).first < 1e-12);
        CHECK(max_rel_error(m_m, ref.m_m).first < 1e-12);

        const FeatureModulation fmf = cast_module<float>(pr.fm);
        FeatureModulation::Workspace wsf;
        const auto m_rf = to<float>(pr.m_r), m_if = to<float>(pr.m_i);
        std::vector<float> m_ff(P * pr.k), m_mf(P * 3);
        fmf.forward(m_rf.data(), m_if.data(), pr.W, pr.H, wsf, m_ff.data(), m_mf.data());
        CHECK(max_rel_error(to<double>(m_ff), ref.m_f).first < 1e-5);
        CHECK(max_rel_error(to<double>(m_mf), ref.m_m).first < 1e-5);

        // Null outputs are allowed; the workspace is still filled.
        FeatureModulationT<double>::Workspace ws2;
        pr.fm.forward(pr.m_r.data(), pr.m_i.data(), pr.W, pr.H, ws2, nullptr, nullptr);
        CHECK(ws2.out == ws.out);
    }
}

TEST_CASE("feature modulation: every gradient matches central finite differences in double") {
    // 7x5 image, k = 4, M = 6, hidden 5: every pixel is within two of a border, so zero padding
    // enters every layer's gradients. Bound per group: max |analytic - FD| / max |FD| <= 1e-3.
    for (bool with_mf : {true, false}) {
        CAPTURE(with_mf);
        Problem pr = make_problem(with_mf ? 11 : 12, 7, 5, 4, 6, 5);
        if (!with_mf) pr.wf.clear();
        const size_t P = size_t(pr.W) * pr.H;
        FeatureModulationT<double>::Workspace ws;
        std::vector<double> m_f(P * pr.k), m_m(P * 3);
        pr.fm.forward(pr.m_r.data(), pr.m_i.data(), pr.W, pr.H, ws, m_f.data(), m_m.data());
        std::vector<double> dm_r(P * pr.k, 0.0), dm_i(P * 3, 0.0);
        FeatureModulationT<double> grads;
        pr.fm.backward(ws, pr.wm.data(), with_mf ? pr.wf.data() : nullptr, dm_r.data(), dm_i.data(), grads);

        const double h = 1e-6;
        auto fd = [&](std::vector<double>& v) {
            std::vector<double> g(v.size());
            for (size_t i = 0; i < v.size(); ++i) {
                const double keep = v[i];
                v[i] = keep + h;
                const double lp = reference_loss(pr.fm, pr.m_r, pr.m_i, pr.W, pr.H, pr.wm, pr.wf);
                v[i] = keep - h;
                const double lm = reference_loss(pr.fm, pr.m_r, pr.m_i, pr.W, pr.H, pr.wm, pr.wf);
                v[i] = keep;
                g[i] = (lp - lm) / (2 * h);
            }
            return g;
        };
        auto expect = [&](const std::string& name, const std::vector<double>& analytic, std::vector<double>& values) {
            const auto numeric = fd(values);
            const auto [err, scale] = max_rel_error(analytic, numeric);
            MESSAGE(name << (with_mf ? " (with dL/dm_f)" : " (dL/dm_f null)") << ": max rel error " << err << ", scale " << scale);
            CHECK_MESSAGE(err <= 1e-3, name);
            CHECK_MESSAGE(scale > 1e-6, name);  // a real, non-zero gradient was checked
        };
        const auto pg = pr.fm.groups();
        const auto gg = grads.groups();
        for (int g = 0; g < FeatureModulationT<double>::kNumGroups; ++g)
            expect(FeatureModulationT<double>::group_name(g), *gg[g], *pg[g]);
        expect("m_r", dm_r, pr.m_r);
        expect("m_i", dm_i, pr.m_i);
    }
}

TEST_CASE("feature modulation: the float instantiation's gradients agree with double's") {
    Problem pr = make_problem(21, 10, 8, 6, 9, 7);
    const size_t P = size_t(pr.W) * pr.H;
    FeatureModulationT<double>::Workspace ws;
    pr.fm.forward(pr.m_r.data(), pr.m_i.data(), pr.W, pr.H, ws, nullptr, nullptr);
    std::vector<double> dm_r(P * pr.k, 0.0), dm_i(P * 3, 0.0);
    FeatureModulationT<double> grads;
    pr.fm.backward(ws, pr.wm.data(), pr.wf.data(), dm_r.data(), dm_i.data(), grads);

    const FeatureModulation fmf = cast_module<float>(pr.fm);
    FeatureModulation::Workspace wsf;
    const auto m_rf = to<float>(pr.m_r), m_if = to<float>(pr.m_i), wmf = to<float>(pr.wm), wff = to<float>(pr.wf);
    fmf.forward(m_rf.data(), m_if.data(), pr.W, pr.H, wsf, nullptr, nullptr);
    std::vector<float> dm_rf(P * pr.k, 0.f), dm_if(P * 3, 0.f);
    FeatureModulation gradsf;
    fmf.backward(wsf, wmf.data(), wff.data(), dm_rf.data(), dm_if.data(), gradsf);
    const auto gd = grads.groups();
    const auto gf = gradsf.groups();
    for (int g = 0; g < FeatureModulation::kNumGroups; ++g) {
        const std::string name = FeatureModulation::group_name(g);
        CAPTURE(name);
        CHECK(max_rel_error(to<double>(*gf[g]), *gd[g]).first < 1e-4);
    }
    CHECK(max_rel_error(to<double>(dm_rf), dm_r).first < 1e-4);
    CHECK(max_rel_error(to<double>(dm_if), dm_i).first < 1e-4);
}

TEST_CASE("feature modulation: backward adds to its outputs") {
    Problem pr = make_problem(31, 6, 4, 3, 5, 4);
    const size_t P = size_t(pr.W) * pr.H;
    FeatureModulationT<double>::Workspace ws;
    pr.fm.forward(pr.m_r.data(), pr.m_i.data(), pr.W, pr.H, ws, nullptr, nullptr);
    std::vector<double> dm_r(P * pr.k, 0.0), dm_i(P * 3, 0.0);
    FeatureModulationT<double> once, twice;
    pr.fm.backward(ws, pr.wm.data(), pr.wf.data(), dm_r.data(), dm_i.data(), once);
    std::vector<double> dm_r2(P * pr.k, 1.0), dm_i2(P * 3, -2.0);
    pr.fm.backward(ws, pr.wm.data(), pr.wf.data(), dm_r2.data(), dm_i2.data(), twice);
    pr.fm.backward(ws, pr.wm.data(), pr.wf.data(), nullptr, nullptr, twice);  // null outputs: skipped
    for (size_t i = 0; i < dm_r.size(); ++i) CHECK(dm_r2[i] == doctest::Approx(dm_r[i] + 1.0).epsilon(1e-12));
    for (size_t i = 0; i < dm_i.size(); ++i) CHECK(dm_i2[i] == doctest::Approx(dm_i[i] - 2.0).epsilon(1e-12));
    const auto a = once.groups();
    const auto b = twice.groups();
    for (int g = 0; g < FeatureModulationT<double>::kNumGroups; ++g)
        for (size_t i = 0; i < a[g]->size(); ++i) CHECK((*b[g])[i] == doctest::Approx(2 * (*a[g])[i]).epsilon(1e-12));
}

TEST_CASE("feature modulation: at initialization m_m == m_i exactly, and init is seeded") {
    std::mt19937_64 rng(41);
    const int W = 13, H = 11, k = 32;
    const size_t P = size_t(W) * H;
    FeatureModulation fm;
    fm.init(k, kModulationSlots, kModulationHidden, 7);
    CHECK_NOTHROW(fm.check());
    CHECK(fm.slots == 64);
    CHECK(fm.hidden == 16);
    const auto m_r = random_vector<float>(rng, P * k, -2, 2);
    const auto m_i = random_vector<float>(rng, P * 3, 0, 1);
    FeatureModulation::Workspace ws;
    std::vector<float> m_f(P * k), m_m(P * 3, -1.f);
    fm.forward(m_r.data(), m_i.data(), W, H, ws, m_f.data(), m_m.data());
    CHECK(std::memcmp(m_m.data(), m_i.data(), m_m.size() * sizeof(float)) == 0);
    // The embedding is not trivial: m_f varies with m_r.
    double spread = 0;
    for (int j = 0; j < k; ++j) spread = std::max(spread, std::abs(double(m_f[j]) - double(m_f[(P - 1) * k + j])));
    CHECK(spread > 1e-4);

    // Backward at init: the conv branch is cut by the zero last layer, so dL/dm_i = dL/dm_m exactly
    // and only the last layer (and the embedding, through dL/dm_f) gets parameter gradients.
    const auto g_m = random_vector<float>(rng, P * 3, -1, 1);
    const auto g_f = random_vector<float>(rng, P * k, -1, 1);
    std::vector<float> dm_r(P * k, 0.f), dm_i(P * 3, 0.f);
    FeatureModulation grads;
    fm.backward(ws, g_m.data(), g_f.data(), dm_r.data(), dm_i.data(), grads);
    CHECK(std::memcmp(dm_i.data(), g_m.data(), dm_i.size() * sizeof(float)) == 0);
    auto max_abs = [](const std::vector<float>& v) {
        float m = 0;
        for (float x : v) m = std::max(m, std::abs(x));
        return m;
    };
    CHECK(max_abs(grads.conv_weight[0]) == 0.f);
    CHECK(max_abs(grads.conv_weight[1]) == 0.f);
    CHECK(max_abs(grads.conv_weight[2]) > 0.f);
    CHECK(max_abs(grads.conv_bias[2]) > 0.f);
    CHECK(max_abs(grads.e1) > 0.f);
    CHECK(max_abs(grads.e2) > 0.f);
    CHECK(max_abs(dm_r) > 0.f);

    // Seeded and small: E1 within 1/sqrt(k), E2 within 1/sqrt(M), last layer zero.
    FeatureModulation same, other;
    same.init(k, 64, 16, 7);
    other.init(k, 64, 16, 8);
    CHECK(same.e1 == fm.e1);
    CHECK(same.e2 == fm.e2);
    CHECK(same.conv_weight[0] == fm.conv_weight[0]);
    CHECK(same.conv_weight[1] == fm.conv_weight[1]);
    CHECK(other.e1 != fm.e1);
    CHECK(other.conv_weight[1] != fm.conv_weight[1]);
    CHECK(max_abs(fm.e1) <= float(1 / std::sqrt(32.0)));
    CHECK(max_abs(fm.e2) <= float(1 / std::sqrt(64.0)));
    CHECK(max_abs(fm.e1) > 0.5f / std::sqrt(32.0f));
    CHECK(max_abs(fm.conv_weight[0]) <= float(std::sqrt(6.0 / (9 * 35))));
    CHECK(max_abs(fm.conv_weight[2]) == 0.f);
    CHECK(max_abs(fm.conv_bias[2]) == 0.f);
}

TEST_CASE("modulation_conv3x3: zero padding on hand-computed 1-channel cases") {
    // 3x3 image 1..9, row-major:  1 2 3 / 4 5 6 / 7 8 9.
    const std::vector<double> img3 = {1, 2, 3, 4, 5, 6, 7, 8, 9};
    std::vector<double> out(9);
    const std::vector<double> ones(9, 1.0);
    modulation_conv3x3(img3.data(), 3, 3, 1, ones.data(), static_cast<const double*>(nullptr), 1, out.data());
    CHECK(out == std::vector<double>{12, 21, 16, 27, 45, 33, 24, 39, 28});

    // A single tap (ky = 0, kx = 0) reads the upper-left neighbour: out(x, y) = in(x-1, y-1), 0 outside.
    std::vector<double> w(9, 0.0);
    w[0] = 1;
    const double bias = 0.5;
    modulation_conv3x3(img3.data(), 3, 3, 1, w.data(), &bias, 1, out.data());
    CHECK(out == std::vector<double>{0.5, 0.5, 0.5, 0.5, 1.5, 2.5, 0.5, 4.5, 5.5});
    // Tap (ky = 2, kx = 1) reads the pixel below.
    w.assign(9, 0.0);
    w[2 * 3 + 1] = 1;
    modulation_conv3x3(img3.data(), 3, 3, 1, w.data(), static_cast<const double*>(nullptr), 1, out.data());
    CHECK(out == std::vector<double>{4, 5, 6, 7, 8, 9, 0, 0, 0});

    // Non-square 4x2 image 1..8: width and height are not swapped.
    const std::vector<double> img42 = {1, 2, 3, 4, 5, 6, 7, 8};
    out.assign(8, 0.0);
    modulation_conv3x3(img42.data(), 4, 2, 1, ones.data(), static_cast<const double*>(nullptr), 1, out.data());
    CHECK(out == std::vector<double>{14, 24, 30, 22, 14, 24, 30, 22});
    w.assign(9, 0.0);
    w[1 * 3 + 2] = 1;  // tap (ky = 1, kx = 2): the pixel to the right
    modulation_conv3x3(img42.data(), 4, 2, 1, w.data(), static_cast<const double*>(nullptr), 1, out.data());
    CHECK(out == std::vector<double>{2, 3, 4, 0, 6, 7, 8, 0});

    // A 1x1 image sees only the centre tap.
    const double one = 3;
    double o1 = 0;
    std::vector<double> wc(9, 100.0);
    wc[4] = 2;
    modulation_conv3x3(&one, 1, 1, 1, wc.data(), static_cast<const double*>(nullptr), 1, &o1);
    CHECK(o1 == 6);

    // Channel layout [3, 3, cin, cout]: out channel 0 = 2 * in channel 1, out 1 = in channel 0
    // (centre tap), float.
    const std::vector<float> img2 = {1, 10, 2, 20};  // 2x1 image, 2 channels
    std::vector<float> w2(9 * 2 * 2, 0.f), out2(4);
    w2[(4 * 2 + 1) * 2 + 0] = 2;  // c = 1 -> o = 0
    w2[(4 * 2 + 0) * 2 + 1] = 1;  // c = 0 -> o = 1
    modulation_conv3x3(img2.data(), 2, 1, 2, w2.data(), static_cast<const float*>(nullptr), 2, out2.data(), 2);
    CHECK(out2 == std::vector<float>{20, 1, 40, 2});
}

namespace {

// Forward + backward on one random problem with an explicit thread count (0 = parallel_for).
template <class T>
struct ThreadRun {
    std::vector<T> m_f, m_m, dm_r, dm_i;
    FeatureModulationT<T> grads;
};

template <class T>
ThreadRun<T> run_with_threads(int threads) {
    std::mt19937_64 rng(51);
    const int W = 37, H = 29, k = 8;
    const size_t P = size_t(W) * H;
    const FeatureModulationT<T> fm = cast_module<T>(random_module(rng, k, 12, 6));
    const auto m_r = random_vector<T>(rng, P * k, -1, 1);
    const auto m_i = random_vector<T>(rng, P * 3, 0, 1);
    const auto g_m = random_vector<T>(rng, P * 3, -1, 1);
    const auto g_f = random_vector<T>(rng, P * k, -1, 1);
    ThreadRun<T> r;
    typename FeatureModulationT<T>::Workspace ws;
    ws.threads = threads;
    r.m_f.resize(P * k);
    r.m_m.resize(P * 3);
    fm.forward(m_r.data(), m_i.data(), W, H, ws, r.m_f.data(), r.m_m.data());
    r.dm_r.assign(P * k, T(0));
    r.dm_i.assign(P * 3, T(0));
    fm.backward(ws, g_m.data(), g_f.data(), r.dm_r.data(), r.dm_i.data(), r.grads);
    return r;
}

template <class T>
void check_thread_independence() {
    const ThreadRun<T> base = run_with_threads<T>(1);
    for (int threads : {2, 3, 5, 0}) {
        CAPTURE(threads);
        const ThreadRun<T> r = run_with_threads<T>(threads);
        CHECK(r.m_f == base.m_f);
        CHECK(r.m_m == base.m_m);
        CHECK(r.dm_r == base.dm_r);
        CHECK(r.dm_i == base.dm_i);
        const auto a = r.grads.groups();
        const auto b = base.grads.groups();
        for (int g = 0; g < FeatureModulationT<T>::kNumGroups; ++g) {
            const std::string name = FeatureModulationT<T>::group_name(g);
            CAPTURE(name);
            CHECK(*a[g] == *b[g]);
        }
    }
}

}  // namespace

TEST_CASE("feature modulation: results do not depend on the thread count") {
    // 37 x 29 image: four row blocks of partial gradients. Bit-for-bit equality for explicit
    // thread counts 1, 2, 3, 5 and the default parallel_for (num_threads()). The double
    // instantiation is the sensitive one: the float gradients are summed in double and rounded
    // once, which hides most changes of summation order.
    check_thread_independence<double>();
    check_thread_independence<float>();
    MESSAGE("num_threads() = " << num_threads());
}

TEST_CASE("feature modulation: embed and embed_batch agree with forward's m_f; the softmax is stable") {
    std::mt19937_64 rng(61);
    const int k = 6, M = 10;
    FeatureModulation fm = cast_module<float>(random_module(rng, k, M, 4));
    const int W = 5, H = 4;
    const size_t P = size_t(W) * H;
    const auto m_r = random_vector<float>(rng, P * k, -1, 1);
    const auto m_i = random_vector<float>(rng, P * 3, 0, 1);
    FeatureModulation::Workspace ws;
    std::vector<float> m_f(P * k);
    fm.forward(m_r.data(), m_i.data(), W, H, ws, m_f.data(), nullptr);
    // embed works pixel by pixel, forward and embed_batch by matrix products: equal up to rounding.
    auto close = [](const float* a, const float* b, int n) {
        for (int j = 0; j < n; ++j)
            if (std::abs(double(a[j]) - double(b[j])) > 1e-6 * (1 + std::abs(double(b[j])))) return false;
        return true;
    };
    std::vector<float> one(k);
    for (size_t p = 0; p < P; ++p) {
        fm.embed(m_r.data() + p * k, one.data());
        CHECK(close(one.data(), m_f.data() + p * k, k));
    }
    // Strided latents (a voxel feature array with 2 level blocks and one extra channel): block 1.
    const size_t count = 1000, stride = 2 * k + 1;
    auto z = random_vector<float>(rng, count * stride, -1, 1);
    std::vector<float> batch(count * k);
    fm.embed_batch(z.data() + k, count, stride, batch.data());
    for (size_t i = 0; i < count; i += 97) {
        fm.embed(z.data() + i * stride + k, one.data());
        CHECK(close(one.data(), batch.data() + i * k, k));
    }

    // Huge logits: no overflow; the softmax picks the top slot, so m_f is that slot's E2 row.
    std::vector<float> big(k);
    for (int j = 0; j < k; ++j) big[j] = 1e4f * m_r[j];
    fm.embed(big.data(), one.data());
    std::vector<double> logit(M, 0.0);
    for (int a = 0; a < M; ++a)
        for (int j = 0; j < k; ++j) logit[a] += double(big[j]) * fm.e1[size_t(j) * M + a];
    const int top = int(std::max_element(logit.begin(), logit.end()) - logit.begin());
    for (int j = 0; j < k; ++j) {
        CHECK(std::isfinite(one[j]));
        CHECK(one[j] == doctest::Approx(fm.e2[size_t(top) * k + j]).epsilon(1e-4));
    }
}

TEST_CASE("feature modulation: bad sizes and states throw Error with a clear message") {
    FeatureModulationT<double> fm;
    LANGSVR_CHECK_ERROR_CONTAINS(fm.init(0, 6, 5), "feature modulation: k = 0");
    LANGSVR_CHECK_ERROR_CONTAINS(fm.init(2000, 6, 5), "k = 2000");
    LANGSVR_CHECK_ERROR_CONTAINS(fm.init(4, 0, 5), "M (embedding slots) = 0");
    LANGSVR_CHECK_ERROR_CONTAINS(fm.init(4, 6, 0), "hidden width = 0");
    LANGSVR_CHECK_ERROR_CONTAINS(fm.init(4, 6, 300), "hidden width = 300");
    LANGSVR_CHECK_ERROR_CONTAINS(fm.check(), "k = 0");

    std::vector<double> m_r(4 * 35, 0.1), m_i(3 * 35, 0.5), g(4 * 35, 1.0), m_f(4 * 35), m_m(3 * 35);
    FeatureModulationT<double>::Workspace ws;
    FeatureModulationT<double> grads;
    LANGSVR_CHECK_ERROR_CONTAINS(fm.forward(m_r.data(), m_i.data(), 7, 5, ws, nullptr, nullptr), "not initialized");
    LANGSVR_CHECK_ERROR_CONTAINS(fm.embed(m_r.data(), m_f.data()), "not initialized");

    fm.init(4, 6, 5, 1);
    LANGSVR_CHECK_ERROR_CONTAINS(fm.forward(m_r.data(), m_i.data(), 0, 5, ws, nullptr, nullptr), "image is 0x5");
    LANGSVR_CHECK_ERROR_CONTAINS(fm.forward(m_r.data(), m_i.data(), 7, -1, ws, nullptr, nullptr), "image is 7x-1");
    LANGSVR_CHECK_ERROR_CONTAINS(fm.forward(nullptr, m_i.data(), 7, 5, ws, nullptr, nullptr), "m_r and m_i must be non-null");
    LANGSVR_CHECK_ERROR_CONTAINS(fm.backward(ws, g.data(), nullptr, nullptr, nullptr, grads), "backward before forward");
    LANGSVR_CHECK_ERROR_CONTAINS(fm.embed_batch(m_r.data(), 3, 3, m_f.data()), "stride 3 is smaller than k = 4");
    LANGSVR_CHECK_ERROR_CONTAINS(fm.embed_batch(nullptr, 3, 4, m_f.data()), "must be non-null");

    fm.forward(m_r.data(), m_i.data(), 7, 5, ws, m_f.data(), m_m.data());
    LANGSVR_CHECK_ERROR_CONTAINS(fm.backward(ws, nullptr, nullptr, nullptr, nullptr, grads), "dL_dm_m must be non-null");
    FeatureModulationT<double> wrong;
    wrong.init(4, 7, 5, 1);
    LANGSVR_CHECK_ERROR_CONTAINS(fm.backward(ws, g.data(), nullptr, nullptr, nullptr, wrong), "param_grads is shaped for k 4, M 7");
    FeatureModulationT<double> partial_grads;
    partial_grads.zeros_like(fm);
    partial_grads.conv_bias[1].clear();
    LANGSVR_CHECK_ERROR_CONTAINS(fm.backward(ws, g.data(), nullptr, nullptr, nullptr, partial_grads), "param_grads is shaped");
    LANGSVR_CHECK_ERROR_CONTAINS(wrong.backward(ws, g.data(), nullptr, nullptr, nullptr, grads),
                                 "workspace is from a module of other sizes (k 4, M 6, hidden 5; this one: k 4, M 7");
    ws.h1.pop_back();
    LANGSVR_CHECK_ERROR_CONTAINS(fm.backward(ws, g.data(), nullptr, nullptr, nullptr, grads), "do not match its image size");

    fm.forward(m_r.data(), m_i.data(), 7, 5, ws, nullptr, nullptr);  // a valid workspace again
    FeatureModulationT<double> bad = fm;
    bad.e1.pop_back();
    LANGSVR_CHECK_ERROR_CONTAINS(bad.check(), "e1 has 23 values, expected 24");
    LANGSVR_CHECK_ERROR_CONTAINS(bad.forward(m_r.data(), m_i.data(), 7, 5, ws, nullptr, nullptr), "e1 has 23 values");
    LANGSVR_CHECK_ERROR_CONTAINS(bad.embed(m_r.data(), m_f.data()), "e1 has 23 values");
    LANGSVR_CHECK_ERROR_CONTAINS(bad.embed_batch(m_r.data(), 3, 4, m_f.data()), "e1 has 23 values");
    LANGSVR_CHECK_ERROR_CONTAINS(bad.backward(ws, g.data(), nullptr, nullptr, nullptr, grads), "e1 has 23 values");
    bad = fm;
    bad.conv_weight[0].push_back(0);
    LANGSVR_CHECK_ERROR_CONTAINS(bad.forward(m_r.data(), m_i.data(), 7, 5, ws, nullptr, nullptr), "conv0.weight has 316 values, expected 315");
    bad = fm;
    bad.conv_bias[1][2] = std::numeric_limits<double>::quiet_NaN();
    LANGSVR_CHECK_ERROR_CONTAINS(bad.check(), "conv1.bias[2] is not finite");
    CHECK_NOTHROW(fm.check());

    std::vector<double> out(35);
    LANGSVR_CHECK_ERROR_CONTAINS(modulation_conv3x3(m_i.data(), 7, 5, 0, m_i.data(), static_cast<const double*>(nullptr), 1, out.data()),
                                 "convolution input has 0 channels");
    LANGSVR_CHECK_ERROR_CONTAINS(modulation_conv3x3(m_i.data(), 7, 5, 1, m_i.data(), static_cast<const double*>(nullptr), 0, out.data()),
                                 "convolution output has 0 channels");
    LANGSVR_CHECK_ERROR_CONTAINS(modulation_conv3x3(m_i.data(), 0, 5, 1, m_i.data(), static_cast<const double*>(nullptr), 1, out.data()),
                                 "image is 0x5");
    LANGSVR_CHECK_ERROR_CONTAINS(modulation_conv3x3(static_cast<const double*>(nullptr), 7, 5, 1, m_i.data(),
                                                    static_cast<const double*>(nullptr), 1, out.data()),
                                 "must be non-null");
}

// Not run by default (timings are machine-dependent): test_language -tc="*modulation timing*" --no-skip.
// k = 32, M = 64, hidden 16, float; best of several runs, wall time.
TEST_CASE("feature modulation timing" * doctest::skip()) {
    std::mt19937_64 rng(71);
    FeatureModulation fm;
    fm.init(32, kModulationSlots, kModulationHidden, 3);
    for (float& v : fm.conv_weight[2]) v = float(uniform(rng, -0.05, 0.05));  // not the identity
    for (int side : {128, 200}) {
        const size_t P = size_t(side) * side;
        const auto m_r = random_vector<float>(rng, P * 32, -0.5, 0.5);
        const auto m_i = random_vector<float>(rng, P * 3, 0, 1);
        const auto g_m = random_vector<float>(rng, P * 3, -1, 1);
        const auto g_f = random_vector<float>(rng, P * 32, -1, 1);
        std::vector<float> m_f(P * 32), m_m(P * 3), dm_r(P * 32), dm_i(P * 3);
        FeatureModulation::Workspace ws;
        FeatureModulation grads;
        double best_fwd = 1e30, best_bwd = 1e30;
        for (int r = 0; r <= 5; ++r) {  // run 0 warms up
            const auto t0 = std::chrono::steady_clock::now();
            fm.forward(m_r.data(), m_i.data(), side, side, ws, m_f.data(), m_m.data());
            const auto t1 = std::chrono::steady_clock::now();
            fm.backward(ws, g_m.data(), g_f.data(), dm_r.data(), dm_i.data(), grads);
            const auto t2 = std::chrono::steady_clock::now();
            if (r > 0) {
                best_fwd = std::min(best_fwd, std::chrono::duration<double, std::milli>(t1 - t0).count());
                best_bwd = std::min(best_bwd, std::chrono::duration<double, std::milli>(t2 - t1).count());
            }
        }
        for (float v : m_m) REQUIRE(std::isfinite(v));
        for (float v : dm_r) REQUIRE(std::isfinite(v));
        MESSAGE(side << "x" << side << " (k 32, M 64, hidden 16, " << num_threads() << " threads): forward " << best_fwd
                     << " ms, backward " << best_bwd << " ms, total " << best_fwd + best_bwd << " ms");
    }
}

TEST_CASE("feature modulation: prototype init makes m_f a soft nearest-target lookup") {
    std::mt19937_64 rng(91);
    std::normal_distribution<double> normal;
    const int k = 8, distinct = 5, slots = 16;
    std::vector<std::vector<float>> prototypes(distinct, std::vector<float>(k));
    for (auto& p : prototypes) {
        double n2 = 0;
        for (float& v : p) {
            v = float(normal(rng));
            n2 += double(v) * double(v);
        }
        for (float& v : p) v = float(v / std::sqrt(n2));  // unit length, as the codecs' latents
    }
    // 60 targets, each one of the 5 prototypes: duplicates must not take two slots.
    std::vector<float> targets;
    for (int i = 0; i < 60; ++i) {
        const auto& p = prototypes[size_t(rng() % distinct)];
        targets.insert(targets.end(), p.begin(), p.end());
    }
    for (const auto& p : prototypes) targets.insert(targets.end(), p.begin(), p.end());  // all five present
    FeatureModulation m;
    m.init(k, slots, 4, 3);
    const std::vector<float> random_e2 = m.e2;
    m.init_embedding_prototypes(targets.data(), targets.size() / k);
    // The first five rows of E2 are the five prototypes (in some order); the rest are untouched.
    std::vector<int> found(distinct, 0);
    for (int a = 0; a < distinct; ++a)
        for (int d = 0; d < distinct; ++d)
            found[size_t(d)] += std::equal(prototypes[size_t(d)].begin(), prototypes[size_t(d)].end(), m.e2.begin() + a * k);
    CHECK(found == std::vector<int>(distinct, 1));
    CHECK(std::equal(m.e2.begin() + distinct * k, m.e2.end(), random_e2.begin() + distinct * k));
    // Embedding a prototype returns it (within 10%), and the embedding now depends on
    // m_r: the random init maps every input to nearly the same m_f.
    FeatureModulation random;
    random.init(k, slots, 4, 3);
    std::vector<float> m_f(k), r0(k), r1(k);
    for (const auto& p : prototypes) {
        m.embed(p.data(), m_f.data());
        double err2 = 0;
        for (int j = 0; j < k; ++j) err2 += double(m_f[size_t(j)] - p[size_t(j)]) * (m_f[size_t(j)] - p[size_t(j)]);
        CHECK(std::sqrt(err2) < 0.1);  // neighbours at cosine ~0.7 still get a few percent
    }
    random.embed(prototypes[0].data(), r0.data());
    random.embed(prototypes[1].data(), r1.data());
    double spread_random = 0;
    for (int j = 0; j < k; ++j) spread_random += std::abs(double(r0[size_t(j)]) - r1[size_t(j)]);
    CHECK(spread_random < 0.2);  // what the prototype init fixes
    LANGSVR_CHECK_ERROR_CONTAINS(m.init_embedding_prototypes(targets.data(), 1, 0.0), "sharpness");
    FeatureModulation uninitialized;
    LANGSVR_CHECK_ERROR_CONTAINS(uninitialized.init_embedding_prototypes(targets.data(), 1), "uninitialized");
}
