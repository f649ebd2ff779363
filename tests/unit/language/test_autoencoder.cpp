// SPDX-License-Identifier: Apache-2.0
// The feature autoencoder: its matrix products (SIMD and portable give the same bits), the MLP
// backward pass against finite differences, training on low-rank rows, determinism, and the
// relevancy of autoencoder latents (query::latent_relevancy) against decoding then relevancy.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>
#include <vector>

#include "langsvr/common.h"
#include "langsvr/language/autoencoder.h"
#include "langsvr/util/system_info.h"
#include "langsvr/language/feature_codec.h"
#include "langsvr/query/relevancy.h"
#include "langsvr/query/scene_query.h"
#include "language/dense_kernels.h"
#include "test_support.h"

using namespace langsvr;

namespace {

template <class T>
std::vector<T> gaussian(std::mt19937_64& rng, size_t n, double sigma = 1.0) {
    std::normal_distribution<double> g(0, sigma);
    std::vector<T> v(n);
    for (T& x : v) x = T(g(rng));
    return v;
}

size_t param_count(const std::vector<int>& w) {
    size_t n = 0;
    for (size_t l = 0; l + 1 < w.size(); ++l) n += size_t(w[l]) * w[l + 1] + w[l + 1];
    return n;
}

/// A random MLP of the given widths: He-scaled weights, small random biases.
Mlp random_mlp(std::mt19937_64& rng, const std::vector<int>& widths, bool biases = true) {
    std::vector<float> p;
    for (size_t l = 0; l + 1 < widths.size(); ++l) {
        const std::vector<float> w = gaussian<float>(rng, size_t(widths[l]) * widths[l + 1], std::sqrt(2.0 / widths[l]));
        const std::vector<float> b = biases ? gaussian<float>(rng, size_t(widths[l + 1]), 0.1)
                                            : std::vector<float>(size_t(widths[l + 1]), 0.0f);
        p.insert(p.end(), w.begin(), w.end());
        p.insert(p.end(), b.begin(), b.end());
    }
    return Mlp::from_flat(widths, p.data());
}

/// Unit rows: nonnegative mixtures of `rank` random directions plus per-component noise.
std::vector<float> low_rank_unit_rows(std::mt19937_64& rng, size_t count, int dim, int rank, double noise) {
    std::normal_distribution<double> g(0, 1);
    std::vector<double> dirs(size_t(rank) * dim);
    for (double& d : dirs) d = g(rng) / std::sqrt(double(dim));
    std::vector<float> rows(count * dim);
    std::vector<double> x(dim);
    for (size_t i = 0; i < count; ++i) {
        std::fill(x.begin(), x.end(), 0.0);
        for (int r = 0; r < rank; ++r) {
            const double w = std::abs(g(rng));
            for (int d = 0; d < dim; ++d) x[d] += w * dirs[size_t(r) * dim + d];
        }
        double n2 = 0;
        for (int d = 0; d < dim; ++d) {
            x[d] += noise * g(rng);
            n2 += x[d] * x[d];
        }
        for (int d = 0; d < dim; ++d) rows[i * dim + d] = float(x[d] / std::sqrt(n2));
    }
    return rows;
}

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
    return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
}

/// Restores the CPU's best kernels when a test that forced the portable ones ends.
struct SimdGuard {
    ~SimdGuard() { dense::set_simd(true); }
};

}  // namespace

TEST_CASE("dense kernels: the SIMD and portable products give the same bits, and the right values") {
    SimdGuard guard;
    const bool simd = dense::set_simd(true);
    if (!simd) MESSAGE("no AVX2 + FMA on this CPU: only the portable kernels are checked");
    std::mt19937_64 rng(11);
    const size_t shapes[][3] = {{1, 1, 1},  {1, 8, 3},   {5, 7, 4},    {7, 17, 19}, {6, 9, 16},
                                {13, 33, 37}, {12, 24, 25}, {64, 256, 70}, {3, 512, 2}};
    for (const auto& s : shapes) {
        const size_t m = s[0], k = s[1], n = s[2];
        CAPTURE(m);
        CAPTURE(k);
        CAPTURE(n);
        const size_t lda = k + 3, ldw = k + 1, ldb = n + 2, ldc = n + 5;
        const std::vector<float> A = gaussian<float>(rng, m * lda), W = gaussian<float>(rng, n * ldw),
                                 Bm = gaussian<float>(rng, k * ldb);
        for (int variant = 0; variant < 2; ++variant) {
            std::vector<float> fast(m * ldc, 7.0f), portable(m * ldc, 7.0f);
            dense::set_simd(true);
            if (variant == 0) dense::gemm_nt(A.data(), lda, W.data(), ldw, fast.data(), ldc, m, k, n);
            else dense::gemm_nn(A.data(), lda, Bm.data(), ldb, fast.data(), ldc, m, k, n);
            dense::set_simd(false);
            if (variant == 0) dense::gemm_nt(A.data(), lda, W.data(), ldw, portable.data(), ldc, m, k, n);
            else dense::gemm_nn(A.data(), lda, Bm.data(), ldb, portable.data(), ldc, m, k, n);
            CHECK(same_bits(fast, portable));
            double worst = 0;
            for (size_t r = 0; r < m; ++r)
                for (size_t o = 0; o < ldc; ++o) {
                    if (o >= n) {  // the padding between rows is left alone
                        CHECK(portable[r * ldc + o] == 7.0f);
                        continue;
                    }
                    double ref = 0, mag = 0;
                    for (size_t i = 0; i < k; ++i) {
                        const double p = variant == 0 ? double(A[r * lda + i]) * W[o * ldw + i]
                                                      : double(A[r * lda + i]) * Bm[i * ldb + o];
                        ref += p;
                        mag += std::abs(p);
                    }
                    // float rounding: at most ~k ulps of the magnitude sum
                    worst = std::max(worst, std::abs(portable[r * ldc + o] - ref) / (mag * k * 1.2e-7 + 1e-30));
                }
            CHECK(worst <= 1.0);
        }
    }
}

TEST_CASE("MLP backward: matches central finite differences in double") {
    std::mt19937_64 rng(21);
    const std::vector<int> widths = {7, 9, 6, 5};
    const size_t rows = 3, stride = 8, P = param_count(widths);
    std::vector<double> params = gaussian<double>(rng, P, 0.6);
    std::vector<double> x = gaussian<double>(rng, rows * stride);
    const std::vector<double> c = gaussian<double>(rng, rows * 5);  // L = sum c . y
    auto loss = [&](const std::vector<double>& p, const std::vector<double>& in) {
        MlpTape<double> t;
        mlp_forward(widths, p.data(), in.data(), rows, stride, t);
        double L = 0;
        for (size_t j = 0; j < c.size(); ++j) L += c[j] * t.output()[j];
        return L;
    };
    MlpTape<double> tape;
    mlp_forward(widths, params.data(), x.data(), rows, stride, tape);
    std::vector<double> grad(P, 0.5), dx(rows * 7);  // grad starts nonzero: backward adds
    mlp_backward(widths, params.data(), tape, c.data(), grad.data(), dx.data());
    for (double& g : grad) g -= 0.5;
    std::vector<double> overwritten(P, 9.0);  // accumulate = false overwrites every entry
    mlp_backward(widths, params.data(), tape, c.data(), overwritten.data(), static_cast<double*>(nullptr), false);
    double diff = 0;
    for (size_t j = 0; j < P; ++j) diff = std::max(diff, std::abs(overwritten[j] - grad[j]));
    CHECK(diff < 1e-12);
    const double h = 1e-6;
    double worst = 0, largest = 0;
    for (size_t j = 0; j < P; ++j) {
        std::vector<double> p = params;
        p[j] = params[j] + h;
        const double up = loss(p, x);
        p[j] = params[j] - h;
        const double fd = (up - loss(p, x)) / (2 * h);
        worst = std::max(worst, std::abs(fd - grad[j]) / std::max(1.0, std::abs(fd)));
        largest = std::max(largest, std::abs(grad[j]));
    }
    for (size_t r = 0; r < rows; ++r)
        for (size_t i = 0; i < 7; ++i) {
            std::vector<double> in = x;
            in[r * stride + i] = x[r * stride + i] + h;
            const double up = loss(params, in);
            in[r * stride + i] = x[r * stride + i] - h;
            const double fd = (up - loss(params, in)) / (2 * h);
            worst = std::max(worst, std::abs(fd - dx[r * 7 + i]) / std::max(1.0, std::abs(fd)));
        }
    CHECK(largest > 0.1);  // the check is not vacuous
    CHECK(worst < 1e-7);
}

TEST_CASE("MLP backward: the float path on the default widths agrees with the double path") {
    std::mt19937_64 rng(22);
    const std::vector<int> widths = {512, 256, 256, 128, 128, 64, 32};
    const Mlp net = random_mlp(rng, widths);
    const std::vector<float> pf = net.flat_parameters();
    const std::vector<double> pd(pf.begin(), pf.end());
    const size_t rows = 5;
    const std::vector<float> xf = gaussian<float>(rng, rows * 512, 1.0 / std::sqrt(512.0));
    const std::vector<double> xd(xf.begin(), xf.end());
    const std::vector<float> cf = gaussian<float>(rng, rows * 32);
    const std::vector<double> cd(cf.begin(), cf.end());
    MlpTape<float> tf;
    MlpTape<double> td;
    mlp_forward(widths, pf.data(), xf.data(), rows, 512, tf);
    mlp_forward(widths, pd.data(), xd.data(), rows, 512, td);
    std::vector<float> gf(pf.size(), 0.0f), dxf(rows * 512);
    std::vector<double> gd(pd.size(), 0.0), dxd(rows * 512);
    mlp_backward(widths, pf.data(), tf, cf.data(), gf.data(), dxf.data());
    mlp_backward(widths, pd.data(), td, cd.data(), gd.data(), dxd.data());
    // Float rounding (2^-24 per operation) over sums of at most 512 terms and six layers stays
    // far below 1e-4 of the largest gradient; a wrong index or a missed ReLU mask does not.
    auto worst = [](const auto& a, const auto& b) {
        double big = 0, diff = 0;
        for (size_t i = 0; i < a.size(); ++i) {
            big = std::max(big, std::abs(double(b[i])));
            diff = std::max(diff, std::abs(double(a[i]) - double(b[i])));
        }
        return diff / big;
    };
    CHECK(worst(gf, gd) < 1e-4);
    CHECK(worst(dxf, dxd) < 1e-4);
    CHECK(worst(tf.output(), td.output()) < 1e-4);
}

TEST_CASE("MLP: layers and flat parameters, forward equals the tape, rows do not depend on their batch") {
    std::mt19937_64 rng(23);
    const std::vector<int> widths = {20, 13, 9, 17};
    const Mlp net = random_mlp(rng, widths);
    CHECK(net.widths() == widths);
    CHECK(net.parameter_count() == param_count(widths));
    const std::vector<float> p = net.flat_parameters();
    CHECK(same_bits(Mlp::from_flat(widths, p.data()).flat_parameters(), p));
    CHECK_NOTHROW(net.check("net"));

    const size_t rows = 300, stride = 23;  // more than one forward block of 128 rows
    const std::vector<float> x = gaussian<float>(rng, rows * stride);
    std::vector<float> y(rows * 17);
    net.forward(x.data(), rows, stride, y.data());
    MlpTape<float> tape;
    mlp_forward(widths, p.data(), x.data(), rows, stride, tape);
    CHECK(same_bits(y, tape.output()));
    for (size_t r : {size_t(0), size_t(127), size_t(128), size_t(299)}) {
        std::vector<float> one(17);
        net.forward(x.data() + r * stride, 1, stride, one.data());
        CHECK(std::memcmp(one.data(), y.data() + r * 17, 17 * sizeof(float)) == 0);
    }

    Mlp bad = net;
    bad.layers[1].in = 12;
    bad.layers[1].weight.resize(size_t(12) * 9);
    LANGSVR_CHECK_ERROR_CONTAINS(bad.check("net"), "net: layer 1 takes 12 inputs but layer 0 gives 13");
    LANGSVR_CHECK_ERROR_CONTAINS(bad.forward(x.data(), 1, stride, y.data()), "layer 1 takes 12 inputs");
    bad = net;
    bad.layers[2].bias.pop_back();
    LANGSVR_CHECK_ERROR_CONTAINS(bad.check("net"), "layer 2 (9 -> 17) has 153 weights and 16 biases");
    bad = net;
    bad.layers[0].weight[5] = INFINITY;
    LANGSVR_CHECK_ERROR_CONTAINS(bad.check("net"), "net: layer 0 has a weight that is not finite");
    LANGSVR_CHECK_ERROR_CONTAINS(Mlp().check("net"), "no layers");
    LANGSVR_CHECK_ERROR_CONTAINS(net.forward(x.data(), 1, 19, y.data()), "stride 19 is less than the input width 20");
}

TEST_CASE("autoencoder: rows built from 8 directions reach a held-out cosine above 0.95") {
    if (!build_info().sanitizers.empty()) {
        // 2000 steps of the full-size networks: ~15 s optimised, over 3 minutes instrumented. The
        // same code runs in the other cases here; CI's Release tree runs this one (docs/testing.md).
        MESSAGE("skipped in a sanitized build: the default-size training is a Release-tree test");
        return;
    }
    std::mt19937_64 rng(31);
    const int dim = 512, k = 32;
    const size_t count = 6000;
    const std::vector<float> rows = low_rank_unit_rows(rng, count, dim, 8, 0.01);
    AutoencoderOptions o;
    int reports = 0;
    bool done = false;
    const AutoencoderResult r = train_autoencoder(rows.data(), count, dim, k, o, [&](const AutoencoderProgress& p) {
        ++reports;
        CHECK(!done);
        done = p.done;
        CHECK(std::isfinite(p.loss));
    });
    MESSAGE("train cosine " << r.train_cosine << ", held-out cosine " << r.heldout_cosine << ", " << r.steps
                            << " steps in " << r.seconds << " s");
    CHECK(done);
    CHECK(reports == o.max_steps / o.log_every);  // every 100 steps; the last one is the final report
    CHECK(r.heldout_rows == count / 10);
    CHECK(r.train_rows == count - count / 10);
    CHECK(r.steps == o.max_steps);  // capped: 100 epochs would be 2110 steps
    CHECK(r.heldout_cosine > 0.95);
    CHECK(r.train_cosine > 0.95);
    CHECK(r.encoder.widths() == std::vector<int>{512, 256, 256, 128, 128, 64, 32});
    CHECK(r.decoder.widths() == std::vector<int>{32, 64, 128, 128, 256, 256, 512});
    // Bias-free by default, and the latents are rescaled to a mean length of 1.
    for (const Mlp* net : {&r.encoder, &r.decoder})
        for (const DenseLayer& L : net->layers)
            for (float b : L.bias) CHECK(b == 0.0f);
    std::vector<float> z(size_t(1000) * k);
    r.encoder.forward(rows.data(), 1000, dim, z.data());
    double mean = 0;
    for (size_t i = 0; i < 1000; ++i) {
        double n2 = 0;
        for (int j = 0; j < k; ++j) n2 += double(z[i * k + j]) * z[i * k + j];
        mean += std::sqrt(n2) / 1000;
    }
    CHECK(mean == doctest::Approx(1.0).epsilon(0.05));
    // The reported cosine is what the networks do.
    CHECK(reconstruction_cosine(r.encoder, r.decoder, rows.data() + 9 * dim, 1, dim) > 0.9);
}

TEST_CASE("autoencoder: the same seed gives the same networks, another seed others") {
    std::mt19937_64 rng(32);
    const int dim = 64, k = 8;
    const size_t count = 700;
    const std::vector<float> rows = low_rank_unit_rows(rng, count, dim, 5, 0.02);
    AutoencoderOptions o;
    o.encoder_hidden = {48, 24};
    o.decoder_hidden = {24, 48};
    o.max_steps = 40;
    o.batch_size = 200;  // four gradient chunks, the last one partial
    o.bias = true;
    const AutoencoderResult a = train_autoencoder(rows.data(), count, dim, k, o);
    const AutoencoderResult b = train_autoencoder(rows.data(), count, dim, k, o);
    CHECK(same_bits(a.encoder.flat_parameters(), b.encoder.flat_parameters()));
    CHECK(same_bits(a.decoder.flat_parameters(), b.decoder.flat_parameters()));
    CHECK(a.heldout_cosine == b.heldout_cosine);
    CHECK(a.train_cosine == b.train_cosine);
    o.seed = 2;
    const AutoencoderResult c = train_autoencoder(rows.data(), count, dim, k, o);
    CHECK(!same_bits(a.encoder.flat_parameters(), c.encoder.flat_parameters()));
    // With bias on, the biases are trained.
    bool any_bias = false;
    for (float v : a.decoder.layers.back().bias) any_bias |= v != 0.0f;
    CHECK(any_bias);
    // Nothing held out: the held-out cosine is NaN.
    o.heldout_fraction = 0;
    const AutoencoderResult d = train_autoencoder(rows.data(), count, dim, k, o);
    CHECK(d.heldout_rows == 0);
    CHECK(d.train_rows == count);
    CHECK(std::isnan(d.heldout_cosine));
}

TEST_CASE("autoencoder: bad sizes and options are refused by name") {
    const std::vector<float> rows(size_t(10) * 16, 0.25f);
    AutoencoderOptions o;
    LANGSVR_CHECK_ERROR_CONTAINS(train_autoencoder(rows.data(), 10, 16, 17, o), "dimensions 16 -> 17 are invalid");
    LANGSVR_CHECK_ERROR_CONTAINS(train_autoencoder(rows.data(), 0, 16, 4, o), "no feature rows");
    o.heldout_fraction = 0.6;
    LANGSVR_CHECK_ERROR_CONTAINS(train_autoencoder(rows.data(), 10, 16, 4, o), "heldout_fraction");
    o = {};
    o.batch_size = 0;
    LANGSVR_CHECK_ERROR_CONTAINS(train_autoencoder(rows.data(), 10, 16, 4, o), "batch_size");
    o = {};
    o.encoder_hidden = {8, 0};
    LANGSVR_CHECK_ERROR_CONTAINS(train_autoencoder(rows.data(), 10, 16, 4, o), "hidden width 0");
    o = {};
    o.learning_rate = NAN;
    LANGSVR_CHECK_ERROR_CONTAINS(train_autoencoder(rows.data(), 10, 16, 4, o), "learning_rate");
}

TEST_CASE("latent_relevancy: an autoencoder codec gives exactly decoding then relevancy") {
    std::mt19937_64 rng(41);
    const int dim = 96, k = 8;
    const FeatureCodec codec =
        autoencoder_codec(random_mlp(rng, {dim, 40, 20, k}), random_mlp(rng, {k, 20, 40, dim}, /*biases=*/false));
    query::QueryEmbeddings e;
    e.dim = dim;
    auto unit = [&] {
        std::vector<float> v = gaussian<float>(rng, size_t(dim));
        double n2 = 0;
        for (float x : v) n2 += double(x) * x;
        for (float& x : v) x = float(x / std::sqrt(n2));
        return v;
    };
    e.query = unit();
    for (int i = 0; i < 4; ++i) {
        const std::vector<float> n = unit();
        e.negatives.insert(e.negatives.end(), n.begin(), n.end());
    }
    const size_t count = 1000, stride = k + 3;  // four decode blocks, the last one partial
    std::vector<float> z = gaussian<float>(rng, count * stride);
    std::fill_n(z.begin() + 5 * stride, k, 0.0f);  // a zero latent: decodes to zero, r = 0.5
    std::vector<float> fast(count), decoded(count * dim), slow(count);
    query::latent_relevancy(codec, e, z.data(), count, stride, fast.data());
    codec.decode_batch(z.data(), count, stride, decoded.data());
    query::relevancy(decoded.data(), count, dim, e.query.data(), e.negatives.data(), 4, slow.data());
    CHECK(same_bits(fast, slow));
    CHECK(fast[5] == 0.5f);
    const auto [lo, hi] = std::minmax_element(fast.begin(), fast.end());
    CHECK(*hi - *lo > 0.5f);  // the relevancies are not all alike

    // Without negatives: sigmoid(10 cos(phi, q)).
    query::QueryEmbeddings only = e;
    only.negatives.clear();
    query::latent_relevancy(codec, only, z.data(), count, stride, fast.data());
    double worst = 0;
    for (size_t i = 0; i < count; ++i) {
        double s = 0;
        for (int d = 0; d < dim; ++d) s += double(decoded[i * dim + d]) * e.query[d];
        worst = std::max(worst, std::abs(fast[i] - 1.0 / (1.0 + std::exp(-10.0 * s))));
    }
    CHECK(worst < 1e-6);
    only.query.pop_back();
    LANGSVR_CHECK_ERROR_CONTAINS(query::latent_relevancy(codec, only, z.data(), count, stride, fast.data()),
                                 "query embedding is 95-d");
}
