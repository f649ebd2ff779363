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
///  - "autoencoder": LangSVR's autoencoder (language/autoencoder.h), trained on the same rows
///    before the scene: six linear layers from input_dim to k with ReLU between them and six back.
///    `encoder` and `decoder` hold the layers (`mean` and `basis` are empty); the `.lsvr` file
///    stores both. Queries decode the latents (decode_batch), as LangSplat decodes rendered ones.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "langsvr/language/autoencoder.h"

namespace langsvr {

struct FeatureCodec {
    std::string kind = "pca";     ///< "pca" or "autoencoder"
    int input_dim = 0;            ///< CLIP width, 512
    int latent_dim = 0;           ///< k
    std::vector<float> mean;      ///< pca: [input_dim]
    std::vector<float> basis;     ///< pca: [latent_dim, input_dim], orthonormal rows
    Mlp encoder;                  ///< autoencoder: input_dim -> latent_dim
    Mlp decoder;                  ///< autoencoder: latent_dim -> input_dim

    bool empty() const { return latent_dim == 0; }
    /// pca: z = basis (x - mean); autoencoder: z = encoder(x). x [input_dim], z [latent_dim].
    void encode(const float* x, float* z) const;
    /// pca: x = mean + basis^T z; autoencoder: x = decoder(z). Then L2-normalized (the decoded
    /// feature is compared by cosine; a zero result stays zero).
    void decode(const float* z, float* x) const;
    /// `count` rows x (`stride` floats apart, stride >= input_dim) to z [count, latent_dim].
    void encode_batch(const float* x, size_t count, size_t stride, float* z) const;
    /// `count` latents z (`stride` floats apart, stride >= latent_dim) to out [count, input_dim],
    /// each row exactly what decode gives for it. The autoencoder decodes blocks of rows with
    /// matrix-matrix products; single-threaded, so callers parallelize over blocks.
    void decode_batch(const float* z, size_t count, size_t stride, float* out) const;
    /// Throws Error(invalid_argument) if the kind is unknown, the sizes disagree (for the
    /// autoencoder: layer shapes that do not chain input_dim -> latent_dim -> input_dim) or a
    /// value is not finite.
    void check() const;
};

/// Fits an uncentred PCA codec to `count` rows of `dim` floats (at most `max_rows` of them, an evenly spaced
/// subset, so the fit stays fast on large datasets). latent_dim is min(k, dim).
FeatureCodec fit_pca_codec(const float* rows, size_t count, int dim, int k, size_t max_rows = 20000);

/// How a codec was fitted to a dataset's rows (reported by the trainer).
struct CodecFitReport {
    std::string kind;
    size_t rows = 0;          ///< rows the codec was fitted on (training rows for the autoencoder)
    size_t heldout_rows = 0;  ///< autoencoder: rows held out of its training
    int steps = 0;            ///< autoencoder: Adam steps
    /// Mean cosine between a row and its decoded reconstruction: over the fitted rows (at most
    /// 16384, evenly spaced) and over the held-out rows (NaN for PCA, which holds none out).
    double train_cosine = 0, heldout_cosine = 0;
    double seconds = 0;
};

/// One line for progress output, e.g. "autoencoder codec: 4827 rows, held-out cosine 0.617, 12.3 s".
std::string describe(const CodecFitReport& report);

/// An "autoencoder" codec from trained networks (input_dim and latent_dim from their widths).
/// Throws Error(invalid_argument) as check() does.
FeatureCodec autoencoder_codec(Mlp encoder, Mlp decoder);

}  // namespace langsvr
