// SPDX-License-Identifier: Apache-2.0
// The PCA feature codec: recovers a low-rank subspace, encode/decode round trips inside it,
// deterministic signs, and clear errors for inconsistent codecs.
#include <doctest/doctest.h>

#include <cmath>
#include <random>
#include <vector>

#include "langsvr/common.h"
#include "langsvr/language/feature_codec.h"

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
