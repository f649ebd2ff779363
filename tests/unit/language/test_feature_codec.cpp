// SPDX-License-Identifier: Apache-2.0
// The feature codec. PCA: recovers a low-rank subspace, encode/decode round trips inside it,
// deterministic signs. Both kinds: batch encode/decode equal the single-row calls bit for bit,
// and inconsistent codecs (PCA or autoencoder) give clear errors.
#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <random>
#include <vector>

#include "langsvr/common.h"
#include "langsvr/language/feature_codec.h"
#include "test_support.h"

using namespace langsvr;

namespace {

// count rows of dim floats: mean + sum of `rank` random directions with random weights.
std::vector<float> low_rank_rows(std::mt19937_64& rng, size_t count, int dim, int rank, std::vector<float>* mean_out) {
    std::normal_distribution<double> g(0, 1);
    std::vector<double> mean(dim), dirs(size_t(rank) * dim);
    for (double& m : mean) m = g(rng);
    for (double& d : dirs) d = g(rng);
    std::vector<float> rows(count * dim);
    for (size_t i = 0; i < count; ++i)
        for (int r = 0; r < rank; ++r) {
            const double w = g(rng);
            for (int d = 0; d < dim; ++d) rows[i * dim + d] += float((r == 0 ? mean[d] : 0.0) + w * dirs[size_t(r) * dim + d]);
        }
    if (mean_out) mean_out->assign(mean.begin(), mean.end());
    return rows;
}

}  // namespace

TEST_CASE("feature codec: PCA of rank-r data reconstructs every row exactly with k >= r") {
    std::mt19937_64 rng(5);
    const int dim = 64, rank = 6;
    const std::vector<float> rows = low_rank_rows(rng, 300, dim, rank, nullptr);
    const FeatureCodec c = fit_pca_codec(rows.data(), 300, dim, 8);
    CHECK_NOTHROW(c.check());
    CHECK(c.latent_dim == 8);
    // Orthonormal basis rows.
    for (int a = 0; a < c.latent_dim; ++a)
        for (int b = 0; b < c.latent_dim; ++b) {
            double dot = 0;
            for (int d = 0; d < dim; ++d) dot += double(c.basis[size_t(a) * dim + d]) * c.basis[size_t(b) * dim + d];
            CHECK(std::abs(dot - (a == b ? 1.0 : 0.0)) < 1e-5);
        }
    std::vector<float> z(8), x(dim);
    for (size_t i = 0; i < 300; i += 37) {
        const float* row = rows.data() + i * dim;
        c.encode(row, z.data());
        c.decode(z.data(), x.data());  // unit length
        double n2 = 0, dot = 0;
        for (int d = 0; d < dim; ++d) {
            n2 += double(row[d]) * row[d];
            dot += double(row[d]) * x[d];
        }
        CHECK(dot / std::sqrt(n2) == doctest::Approx(1.0).epsilon(1e-5));
    }
}

TEST_CASE("feature codec: too small a latent loses information; the fit is reproducible") {
    std::mt19937_64 rng(6);
    const int dim = 32;
    const std::vector<float> rows = low_rank_rows(rng, 200, dim, 10, nullptr);
    const FeatureCodec small = fit_pca_codec(rows.data(), 200, dim, 3);
    const FeatureCodec again = fit_pca_codec(rows.data(), 200, dim, 3);
    CHECK(small.basis == again.basis);
    CHECK(small.mean == again.mean);
    std::vector<float> z(3), x(dim);
    double worst = 1;
    for (size_t i = 0; i < 200; ++i) {
        const float* row = rows.data() + i * dim;
        small.encode(row, z.data());
        small.decode(z.data(), x.data());
        double n2 = 0, dot = 0;
        for (int d = 0; d < dim; ++d) {
            n2 += double(row[d]) * row[d];
            dot += double(row[d]) * x[d];
        }
        worst = std::min(worst, dot / std::sqrt(n2));
    }
    CHECK(worst < 0.99);
}

TEST_CASE("feature codec: check() names what is inconsistent") {
    std::mt19937_64 rng(7);
    const std::vector<float> rows = low_rank_rows(rng, 50, 16, 3, nullptr);
    FeatureCodec c = fit_pca_codec(rows.data(), 50, 16, 4);
    FeatureCodec bad = c;
    bad.mean.pop_back();
    CHECK_THROWS_WITH_AS(bad.check(), doctest::Contains("mean has 15 values"), Error);
    bad = c;
    bad.basis[3] = NAN;
    CHECK_THROWS_WITH_AS(bad.check(), doctest::Contains("not finite"), Error);
    bad = c;
    bad.kind = "mystery";
    CHECK_THROWS_WITH_AS(bad.check(), doctest::Contains("unknown kind"), Error);
    CHECK_THROWS_AS(fit_pca_codec(rows.data(), 0, 16, 4), Error);
}

namespace {

Mlp mlp_of(std::mt19937_64& rng, const std::vector<int>& widths, bool biases) {
    std::normal_distribution<double> g(0, 1);
    Mlp m;
    for (size_t l = 0; l + 1 < widths.size(); ++l) {
        DenseLayer L;
        L.in = widths[l];
        L.out = widths[l + 1];
        L.weight.resize(size_t(L.in) * L.out);
        L.bias.assign(size_t(L.out), 0.0f);
        for (float& w : L.weight) w = float(g(rng) * std::sqrt(2.0 / L.in));
        if (biases)
            for (float& b : L.bias) b = float(0.1 * g(rng));
        m.layers.push_back(std::move(L));
    }
    return m;
}

}  // namespace

TEST_CASE("feature codec: decode_batch and encode_batch equal decode and encode row by row, for both kinds") {
    std::mt19937_64 rng(8);
    const int dim = 40, k = 6;
    const std::vector<float> rows = low_rank_rows(rng, 120, dim, 5, nullptr);
    const FeatureCodec pca = fit_pca_codec(rows.data(), 120, dim, k);
    const FeatureCodec ae = autoencoder_codec(mlp_of(rng, {dim, 24, 12, k}, true), mlp_of(rng, {k, 12, 24, dim}, true));
    CHECK(ae.kind == "autoencoder");
    CHECK(ae.input_dim == dim);
    CHECK(ae.latent_dim == k);
    for (const FeatureCodec* c : {&pca, &ae}) {
        CAPTURE(c->kind);
        const size_t count = 300, stride = k + 2;  // decode_batch spans several blocks
        std::normal_distribution<double> g(0, 1);
        std::vector<float> z(count * stride);
        for (float& v : z) v = float(g(rng));
        std::vector<float> batch(count * dim), one(dim);
        c->decode_batch(z.data(), count, stride, batch.data());
        for (size_t i = 0; i < count; ++i) {
            c->decode(z.data() + i * stride, one.data());
            REQUIRE(std::memcmp(one.data(), batch.data() + i * dim, dim * sizeof(float)) == 0);
            double n2 = 0;
            for (float v : one) n2 += double(v) * v;
            CHECK(n2 == doctest::Approx(1.0).epsilon(1e-5));
        }
        std::vector<float> zb(size_t(120) * k), zo(k);
        c->encode_batch(rows.data(), 120, dim, zb.data());
        for (size_t i = 0; i < 120; ++i) {
            c->encode(rows.data() + i * dim, zo.data());
            REQUIRE(std::memcmp(zo.data(), zb.data() + i * k, k * sizeof(float)) == 0);
        }
        LANGSVR_CHECK_ERROR_CONTAINS(c->decode_batch(z.data(), 2, k - 1, batch.data()), "latent stride 5 is less");
        LANGSVR_CHECK_ERROR_CONTAINS(c->encode_batch(rows.data(), 2, dim - 1, zb.data()), "row stride 39 is less");
    }
}

TEST_CASE("feature codec: a bias-free autoencoder decodes a zero latent to zero and a scaled latent to the same feature") {
    std::mt19937_64 rng(9);
    const int dim = 32, k = 4;
    const FeatureCodec ae = autoencoder_codec(mlp_of(rng, {dim, 16, k}, false), mlp_of(rng, {k, 16, 16, dim}, false));
    std::vector<float> z = {0.3f, -1.2f, 0.8f, 0.5f}, half(k), x(dim), y(dim);
    for (int j = 0; j < k; ++j) half[j] = 0.5f * z[j];
    ae.decode(z.data(), x.data());
    ae.decode(half.data(), y.data());
    double dot = 0;
    for (int i = 0; i < dim; ++i) dot += double(x[i]) * y[i];
    CHECK(dot == doctest::Approx(1.0).epsilon(1e-6));
    const std::vector<float> zero(k, 0.0f);
    ae.decode(zero.data(), x.data());
    for (float v : x) CHECK(v == 0.0f);
}

TEST_CASE("feature codec: autoencoder shapes and values are checked, PCA and autoencoder fields do not mix") {
    std::mt19937_64 rng(10);
    const int dim = 16, k = 4;
    const Mlp enc = mlp_of(rng, {dim, 8, k}, true), dec = mlp_of(rng, {k, 8, dim}, true);
    const FeatureCodec ae = autoencoder_codec(enc, dec);
    CHECK_NOTHROW(ae.check());
    LANGSVR_CHECK_ERROR_CONTAINS(autoencoder_codec(enc, mlp_of(rng, {k, 8, dim - 1}, true)),
                                 "the decoder maps 4 -> 15, the codec 4 -> 16");
    LANGSVR_CHECK_ERROR_CONTAINS(autoencoder_codec(enc, mlp_of(rng, {k + 1, 8, dim}, true)), "the decoder maps 5 -> 16");
    LANGSVR_CHECK_ERROR_CONTAINS(autoencoder_codec(mlp_of(rng, {dim, 8, dim + 1}, true), dec), "dimensions 16 -> 17");
    std::vector<float> z(k, 0.5f), x(dim);
    FeatureCodec bad = ae;
    bad.decoder.layers.pop_back();  // now 4 -> 8
    LANGSVR_CHECK_ERROR_CONTAINS(bad.check(), "the decoder maps 4 -> 8");
    LANGSVR_CHECK_ERROR_CONTAINS(bad.decode(z.data(), x.data()), "the decoder maps 4 -> 8");
    bad = ae;
    bad.encoder.layers.clear();
    LANGSVR_CHECK_ERROR_CONTAINS(bad.check(), "encoder: the MLP has no layers");
    LANGSVR_CHECK_ERROR_CONTAINS(bad.encode(x.data(), z.data()), "the encoder maps 0 -> 0");
    bad = ae;
    bad.decoder.layers[1].weight[7] = NAN;
    LANGSVR_CHECK_ERROR_CONTAINS(bad.check(), "feature codec: decoder: layer 1 has a weight that is not finite");
    bad = ae;
    bad.decoder.layers[0].bias.push_back(1.0f);
    LANGSVR_CHECK_ERROR_CONTAINS(bad.check(), "layer 0 (4 -> 8) has 32 weights and 9 biases");
    bad = ae;
    bad.mean.assign(dim, 0.0f);
    LANGSVR_CHECK_ERROR_CONTAINS(bad.check(), "an autoencoder codec has no mean or basis");
    const std::vector<float> rows = low_rank_rows(rng, 50, dim, 3, nullptr);
    FeatureCodec pca = fit_pca_codec(rows.data(), 50, dim, k);
    pca.decoder = dec;
    LANGSVR_CHECK_ERROR_CONTAINS(pca.check(), "a pca codec has no encoder or decoder layers");
}
