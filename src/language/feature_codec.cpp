// SPDX-License-Identifier: Apache-2.0
#include "langsvr/language/feature_codec.h"

#include <fmt/format.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>

#include "langsvr/common.h"

namespace langsvr {

void FeatureCodec::encode(const float* x, float* z) const {
    for (int j = 0; j < latent_dim; ++j) {
        const float* b = basis.data() + size_t(j) * input_dim;
        double acc = 0;
        for (int i = 0; i < input_dim; ++i) acc += double(b[i]) * (double(x[i]) - mean[i]);
        z[j] = float(acc);
    }
}

void FeatureCodec::decode(const float* z, float* x) const {
    for (int i = 0; i < input_dim; ++i) x[i] = mean[i];
    for (int j = 0; j < latent_dim; ++j) {
        const float* b = basis.data() + size_t(j) * input_dim;
        for (int i = 0; i < input_dim; ++i) x[i] += z[j] * b[i];
    }
    double norm2 = 0;
    for (int i = 0; i < input_dim; ++i) norm2 += double(x[i]) * x[i];
    const float inv = norm2 > 0 ? float(1.0 / std::sqrt(norm2)) : 0.0f;
    for (int i = 0; i < input_dim; ++i) x[i] *= inv;
}

void FeatureCodec::check() const {
    auto bad = [](const std::string& what) { throw Error(Status::invalid_argument, "feature codec: " + what); };
    if (kind != "pca") bad(fmt::format("unknown kind '{}' (this build knows 'pca')", kind));
    if (input_dim < 1 || latent_dim < 1 || latent_dim > input_dim)
        bad(fmt::format("dimensions {} -> {} are invalid", input_dim, latent_dim));
    if (mean.size() != size_t(input_dim)) bad(fmt::format("mean has {} values, expected {}", mean.size(), input_dim));
    if (basis.size() != size_t(input_dim) * latent_dim)
        bad(fmt::format("basis has {} values, expected {} x {}", basis.size(), latent_dim, input_dim));
    for (float v : mean)
        if (!std::isfinite(v)) bad("mean is not finite");
    for (float v : basis)
        if (!std::isfinite(v)) bad("basis is not finite");
}

FeatureCodec fit_pca_codec(const float* rows, size_t count, int dim, int k, size_t max_rows) {
    if (count == 0 || dim < 1 || k < 1) throw Error(Status::invalid_argument, "PCA codec: no feature rows to fit");
    const size_t used = std::min(count, std::max<size_t>(1, max_rows));
    // An evenly spaced subset keeps every view's rows represented.
    auto row = [&](size_t i) { return rows + (used == count ? i : i * count / used) * size_t(dim); };
    // Uncentred: the principal directions of the raw rows (their second moment), with a zero
    // mean. A latent near zero (a weakly fitted pixel or voxel) then decodes to no direction at
    // all and is neutral to every query; with the data mean it decoded to the average of every
    // label, which scored as relevant to any query.
    Eigen::VectorXd mean = Eigen::VectorXd::Zero(dim);
    Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(dim, dim);
    for (size_t i = 0; i < used; ++i) {
        const Eigen::VectorXd d = Eigen::Map<const Eigen::VectorXf>(row(i), dim).cast<double>() - mean;
        cov.selfadjointView<Eigen::Lower>().rankUpdate(d);
    }
    cov = cov.selfadjointView<Eigen::Lower>();
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(cov);
    if (eig.info() != Eigen::Success) throw Error(Status::internal, "PCA codec: eigen decomposition failed");

    FeatureCodec c;
    c.kind = "pca";
    c.input_dim = dim;
    c.latent_dim = std::min<int>(k, dim);
    c.mean.assign(dim, 0.0f);
    for (int i = 0; i < dim; ++i) c.mean[i] = float(mean[i]);
    c.basis.assign(size_t(c.latent_dim) * dim, 0.0f);
    // Eigenvalues come in increasing order: the last columns are the principal directions. Each
    // direction's sign is fixed (largest component positive) so the fit is reproducible.
    for (int j = 0; j < c.latent_dim; ++j) {
        Eigen::VectorXd v = eig.eigenvectors().col(dim - 1 - j);
        Eigen::Index big = 0;
        v.cwiseAbs().maxCoeff(&big);
        if (v[big] < 0) v = -v;
        for (int i = 0; i < dim; ++i) c.basis[size_t(j) * dim + i] = float(v[i]);
    }
    return c;
}

}  // namespace langsvr
