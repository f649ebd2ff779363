// SPDX-License-Identifier: Apache-2.0
#include "langsvr/language/feature_codec.h"

#include <Eigen/Dense>
#include <fmt/format.h>
#include <algorithm>
#include <cmath>

#include "langsvr/common.h"

namespace langsvr {

namespace {

[[noreturn]] void codec_error(const std::string& what) {
    throw Error(Status::invalid_argument, "feature codec: " + what);
}

/// The cheap part of check() for the autoencoder: the networks' end widths (every call).
void check_networks(const FeatureCodec& c) {
    if (c.encoder.input_dim() != c.input_dim || c.encoder.output_dim() != c.latent_dim)
        codec_error(fmt::format("the encoder maps {} -> {}, the codec {} -> {}", c.encoder.input_dim(),
                                c.encoder.output_dim(), c.input_dim, c.latent_dim));
    if (c.decoder.input_dim() != c.latent_dim || c.decoder.output_dim() != c.input_dim)
        codec_error(fmt::format("the decoder maps {} -> {}, the codec {} -> {}", c.decoder.input_dim(),
                                c.decoder.output_dim(), c.latent_dim, c.input_dim));
}

/// Scales x [n] to unit length in place (double accumulation); a zero vector stays zero.
void normalize(float* x, int n) {
    double norm2 = 0;
    for (int i = 0; i < n; ++i) norm2 += double(x[i]) * x[i];
    const float inv = norm2 > 0 ? float(1.0 / std::sqrt(norm2)) : 0.0f;
    for (int i = 0; i < n; ++i) x[i] *= inv;
}

bool is_autoencoder(const FeatureCodec& c) { return c.kind == "autoencoder"; }

}  // namespace

void FeatureCodec::encode(const float* x, float* z) const {
    if (is_autoencoder(*this)) return encode_batch(x, 1, size_t(input_dim), z);
    for (int j = 0; j < latent_dim; ++j) {
        const float* b = basis.data() + size_t(j) * input_dim;
        double acc = 0;
        for (int i = 0; i < input_dim; ++i) acc += double(b[i]) * (double(x[i]) - mean[i]);
        z[j] = float(acc);
    }
}

void FeatureCodec::decode(const float* z, float* x) const {
    if (is_autoencoder(*this)) return decode_batch(z, 1, size_t(latent_dim), x);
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

void FeatureCodec::encode_batch(const float* x, size_t count, size_t stride, float* z) const {
    if (stride < size_t(std::max(input_dim, 0)))
        codec_error(fmt::format("encode: row stride {} is less than the input width {}", stride, input_dim));
    if (count == 0) return;
    if (!x || !z) codec_error("encode: null input or output");
    if (!is_autoencoder(*this)) {
        for (size_t i = 0; i < count; ++i) encode(x + i * stride, z + i * size_t(latent_dim));
        return;
    }
    check_networks(*this);
    encoder.forward(x, count, stride, z);
}

void FeatureCodec::decode_batch(const float* z, size_t count, size_t stride, float* out) const {
    if (stride < size_t(std::max(latent_dim, 0)))
        codec_error(fmt::format("decode: latent stride {} is less than the latent width {}", stride, latent_dim));
    if (count == 0) return;
    if (!z || !out) codec_error("decode: null input or output");
    const size_t d = size_t(input_dim);
    if (!is_autoencoder(*this)) {
        for (size_t i = 0; i < count; ++i) decode(z + i * stride, out + i * d);
        return;
    }
    check_networks(*this);
    decoder.forward(z, count, stride, out);  // blocks of rows, matrix-matrix products
    for (size_t i = 0; i < count; ++i) normalize(out + i * d, input_dim);
}

void FeatureCodec::check() const {
    auto bad = [](const std::string& what) { codec_error(what); };
    if (kind != "pca" && kind != "autoencoder")
        bad(fmt::format("unknown kind '{}' (this build knows 'pca' and 'autoencoder')", kind));
    if (input_dim < 1 || latent_dim < 1 || latent_dim > input_dim)
        bad(fmt::format("dimensions {} -> {} are invalid", input_dim, latent_dim));
    if (kind == "autoencoder") {
        if (!mean.empty() || !basis.empty()) bad("an autoencoder codec has no mean or basis");
        encoder.check("feature codec: encoder");
        decoder.check("feature codec: decoder");
        check_networks(*this);
        return;
    }
    if (!encoder.empty() || !decoder.empty()) bad("a pca codec has no encoder or decoder layers");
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

FeatureCodec autoencoder_codec(Mlp encoder, Mlp decoder) {
    FeatureCodec c;
    c.kind = "autoencoder";
    c.input_dim = encoder.input_dim();
    c.latent_dim = encoder.output_dim();
    c.encoder = std::move(encoder);
    c.decoder = std::move(decoder);
    c.check();
    return c;
}

std::string describe(const CodecFitReport& r) {
    std::string text = fmt::format("{} codec: {} rows, reconstruction cosine {:.3f}", r.kind, r.rows, r.train_cosine);
    if (r.heldout_rows > 0) text += fmt::format(", held-out {:.3f} ({} rows, {} Adam steps)", r.heldout_cosine, r.heldout_rows, r.steps);
    return text + fmt::format(", {:.1f} s", r.seconds);
}

}  // namespace langsvr
