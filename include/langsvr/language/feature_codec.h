// SPDX-License-Identifier: Apache-2.0
/// @file feature_codec.h
/// @brief The map between the 512-d CLIP space of the training features and the k-d latent the
/// voxels store (k = 32 by default).
///
/// Kinds:
///  - "pca": a linear codec fitted to the dataset's feature rows before training: the top-k
///    principal directions of the uncentred rows (mean stored, and zero for fitted codecs, so a
///    zero latent decodes to nothing rather than to the average feature). Exact for features that span at most k directions; on the
///    procedural scene it keeps the label directions and drops most of the per-view noise.
///  - "autoencoder": LangSVR's six-layer-per-side autoencoder (its own issue); its decoder
///    weights are stored in the same place.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace langsvr {

struct FeatureCodec {
    std::string kind = "pca";
    int input_dim = 0;            ///< CLIP width, 512
    int latent_dim = 0;           ///< k
    std::vector<float> mean;      ///< [input_dim]
    std::vector<float> basis;     ///< [latent_dim, input_dim], orthonormal rows

    bool empty() const { return latent_dim == 0; }
    /// z = basis (x - mean). x [input_dim], z [latent_dim].
    void encode(const float* x, float* z) const;
    /// x = mean + basis^T z, then L2-normalized (the decoded feature is compared by cosine).
    void decode(const float* z, float* x) const;
    /// Throws Error(invalid_argument) if the sizes disagree or a value is not finite.
    void check() const;
};

/// Fits an uncentred PCA codec to `count` rows of `dim` floats (at most `max_rows` of them, an evenly spaced
/// subset, so the fit stays fast on large datasets). latent_dim is min(k, dim).
FeatureCodec fit_pca_codec(const float* rows, size_t count, int dim, int k, size_t max_rows = 20000);

}  // namespace langsvr
