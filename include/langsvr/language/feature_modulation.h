// SPDX-License-Identifier: Apache-2.0
/// @file feature_modulation.h
/// @brief LangSVR's feature modulation module on top of the renderer: a softmax embedding of the
/// rendered latent and a small convolutional network that modulates the rendered image with it.
///
/// Per pixel, the rasterizer renders a k-channel latent m_r and an RGB image m_i. The module
/// computes
///
///   m_f = softmax(m_r E1) E2                      E1 [k, M], E2 [M, k]   (semantic embedding)
///   (a, b) = F_c(concat(m_f, m_i))                6 channels: a = (a_r, a_g, a_b), b likewise
///   alpha_c = 1 + a_c,  beta_c = b_c
///   m_m = alpha_c * m_i + beta_c                  (modulated image, per colour channel c)
///
/// m_f is what the language loss compares to the encoded targets and what queries decode; the
/// image loss is applied to m_m. F_c is three 3x3 convolutions (stride 1, zero padding: pixels
/// outside the image count as 0), ReLU after the first two and nothing after the last:
///
///   layer 0: k + 3 -> hidden,  layer 1: hidden -> hidden,  layer 2: hidden -> 6
///
/// Shapes and layouts (all row-major, channels innermost, top image row first):
///  - images: m_r, m_f [H*W, k]; m_i, m_m [H*W, 3]. The conv input is (m_f[0..k), m_i[0..3)).
///  - E1: e1[j * M + a] (latent channel j, slot a). E2: e2[a * k + j].
///  - conv layer l: weight [3, 3, in_l, out_l] ("HWIO"):
///      weight[((ky * 3 + kx) * in_l + c) * out_l + o] multiplies input channel c at pixel
///      (x + kx - 1, y + ky - 1) for output channel o at (x, y) (a cross-correlation, as
///      PyTorch's conv2d). bias [out_l].
///  - the 6 outputs of layer 2: channels 0..2 are a (alpha - 1) for R, G, B; 3..5 are beta.
///
/// Initialization (init): everything is drawn from one splitmix64 stream seeded with `seed`, in
/// the order E1, E2, conv weight 0, conv weight 1; a draw u is uniform in [-1, 1) (53 bits).
///  - E1 = u / sqrt(k), E2 = u / sqrt(M): small, so the softmax starts near uniform.
///  - conv layers 0 and 1: He-uniform weights u * sqrt(6 / (9 * in_l)), zero biases.
///  - conv layer 2: zero weights and zero bias, so a = b = 0, alpha = 1, beta = 0 and at
///    initialization m_m == m_i exactly (bit for bit), whatever m_r and m_i are.
///
/// Computation: row by row, each convolution as an im2col row times the [9 in_l, out_l] weight
/// matrix, and the embedding as two matrix products (Eigen), in the scalar type T.
///
/// Threads and determinism: forward and backward run over image rows with parallel_for
/// (Workspace::threads > 0 pins an explicit count with parallel_for_static instead). Every row
/// writes only its own outputs, and parameter gradients are accumulated in double per fixed
/// block of kModulationRowsPerBlock rows and summed in block order, so the results are bit for
/// bit the same for any thread count.
///
/// Errors: Error(invalid_argument) with a message starting "feature modulation:" for bad sizes,
/// null pointers, an uninitialized module, a workspace from another module or image, or gradient
/// buffers of the wrong shape; check() also rejects non-finite parameters.
#pragma once

#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "langsvr/common.h"

namespace langsvr {

/// Default M, the embedding slots: 2k at k = 32, room for the few dozen labels of a scene as
/// separate prototypes (rows of E2).
inline constexpr int kModulationSlots = 64;
/// Default hidden width of F_c. 16 keeps F_c at about 8k multiply-adds per pixel forward (k = 32)
/// on the CPU; the module only has to learn a smooth per-pixel colour correction.
inline constexpr int kModulationHidden = 16;
inline constexpr int kModulationOutputs = 6;       ///< F_c outputs: (alpha - 1, beta) x RGB
inline constexpr int kModulationMaxDim = 1024;     ///< largest k and M accepted
inline constexpr int kModulationMaxHidden = 256;   ///< largest hidden width accepted
inline constexpr int kModulationRowsPerBlock = 8;  ///< rows per parameter-gradient partial

/// The softmax embedding of one latent, m_f = softmax(m_r E1) E2, with the softmax taken after
/// subtracting the largest logit (stable for any finite logits). `prob` [slots] receives the
/// softmax probabilities (scratch the caller provides); m_f [k] is overwritten. m_f must not
/// alias m_r or prob. Allocates nothing.
template <class T>
LANGSVR_HOST_DEVICE inline void modulation_embed(const T* e1, const T* e2, int k, int slots, const T* m_r, T* prob,
                                                 T* m_f) {
    for (int a = 0; a < slots; ++a) prob[a] = T(0);
    for (int j = 0; j < k; ++j) {
        const T r = m_r[j];
        const T* row = e1 + size_t(j) * slots;
        for (int a = 0; a < slots; ++a) prob[a] += r * row[a];
    }
    T top = prob[0];
    for (int a = 1; a < slots; ++a) top = prob[a] > top ? prob[a] : top;
    T sum = T(0);
    for (int a = 0; a < slots; ++a) {
        prob[a] = std::exp(prob[a] - top);
        sum += prob[a];
    }
    const T inv = T(1) / sum;
    for (int a = 0; a < slots; ++a) prob[a] *= inv;
    for (int j = 0; j < k; ++j) m_f[j] = T(0);
    for (int a = 0; a < slots; ++a) {
        const T p = prob[a];
        const T* row = e2 + size_t(a) * k;
        for (int j = 0; j < k; ++j) m_f[j] += p * row[j];
    }
}

/// One 3x3, stride-1, zero-padded convolution over a whole image, in the layout above:
/// in [height * width, cin], out [height * width, cout] (overwritten; must not alias in); bias
/// [cout] may be null (zero). No activation.
/// threads: 0 = num_threads() with parallel_for, otherwise that many with parallel_for_static.
/// This is F_c's layer; it is public so that its border handling can be tested on its own.
/// Throws Error(invalid_argument) for non-positive sizes, cin or cout above the limits, or nulls.
template <class T>
void modulation_conv3x3(const T* in, int width, int height, int cin, const T* weight, const T* bias, int cout, T* out,
                        int threads = 0);

/// The module's parameters. FeatureModulationT<float> (FeatureModulation) is what training and
/// the scene use; the double instantiation serves gradient checks. The same type holds the
/// parameter gradients (zeros_like), so parameters and gradients pair up group by group.
template <class T>
struct FeatureModulationT {
    int k = 0;       ///< latent (and embedding) width
    int slots = 0;   ///< M
    int hidden = 0;  ///< hidden width of F_c
    std::vector<T> e1;                          ///< [k, M]
    std::vector<T> e2;                          ///< [M, k]
    std::array<std::vector<T>, 3> conv_weight;  ///< layer l: [3, 3, in_l, out_l]
    std::array<std::vector<T>, 3> conv_bias;    ///< layer l: [out_l]

    /// What forward keeps for backward, and backward's scratch. Reuse one per image size to
    /// avoid reallocations; it is tied to the module and image of the last forward.
    struct Workspace {
        /// Threads for forward and backward: 0 = num_threads() (parallel_for); n > 0 = exactly n
        /// (parallel_for_static). Results do not depend on it.
        int threads = 0;
        int width = 0, height = 0;
        int k = 0, slots = 0, hidden = 0;  ///< the module's sizes at forward
        std::vector<T> m_r;   ///< [P, k] copy of the input latent
        std::vector<T> prob;  ///< [P, M] softmax probabilities
        std::vector<T> x0;    ///< [P, k + 3] conv input: m_f then m_i
        std::vector<T> h1;    ///< [P, hidden] after ReLU
        std::vector<T> h2;    ///< [P, hidden] after ReLU
        std::vector<T> out;   ///< [P, 6] (alpha - 1, beta)
        // backward scratch
        std::vector<T> d_out;  ///< [P, 6] dL/d(layer 2 output)
        std::vector<T> d_h2;   ///< [P, hidden] dL/d(layer 1 pre-activation)
        std::vector<T> d_h1;   ///< [P, hidden] dL/d(layer 0 pre-activation)
        /// Layer l's weights with the taps reversed, as [3, 3, out_l, in_l]: the input gradient
        /// is the convolution of the output gradient with them.
        std::array<std::vector<T>, 3> weight_flip;
        std::vector<double> partials;  ///< [blocks, num_params()] parameter-gradient partials
        /// Per-thread buffers (im2col rows and row-sized temporaries).
        struct Scratch {
            std::vector<T> col, gcol, a, b, c;
        };
        std::vector<Scratch> scratch;
    };

    static constexpr int kNumGroups = 8;

    /// Sets the sizes and draws the initial parameters (see the file comment). Throws
    /// Error(invalid_argument) unless 1 <= k, slots <= kModulationMaxDim and
    /// 1 <= hidden <= kModulationMaxHidden.
    void init(int k, int slots = kModulationSlots, int hidden = kModulationHidden, uint64_t seed = 0);
    /// Replaces the random embedding with prototypes of the training targets, so that m_f
    /// starts as a soft nearest-prototype lookup of m_r instead of a near-uniform mix: the rows
    /// of E2 are `slots` of the `count` latents [count, k], chosen farthest-point first (the
    /// first row, then each time the latent farthest from those chosen; duplicates are not
    /// chosen twice, and slots left over keep their random rows), and E1 = sharpness E2^T / s,
    /// s the mean squared length of the chosen rows. With the random init the softmax is nearly
    /// uniform, m_f is nearly constant and L_f's gradient reaching m_r is ~1/M of its size.
    /// Throws Error(invalid_argument) on an uninitialized module, null latents or sharpness <= 0.
    void init_embedding_prototypes(const T* latents, size_t count, double sharpness = 10.0);
    /// Same sizes as `other`, every value zero (a gradient buffer for `other`).
    void zeros_like(const FeatureModulationT& other);
    /// Sets every value to zero, keeping the sizes.
    void set_zero();
    /// Throws Error(invalid_argument) if the sizes are out of range or disagree with k, slots
    /// and hidden, or a value is not finite.
    void check() const;
    bool empty() const { return k == 0; }

    int in_channels(int layer) const { return layer == 0 ? k + 3 : hidden; }
    int out_channels(int layer) const { return layer == 2 ? kModulationOutputs : hidden; }
    /// Total parameter count over all groups.
    size_t num_params() const;
    /// The parameter groups in a fixed order: e1, e2, conv0.weight, conv0.bias, conv1.weight,
    /// conv1.bias, conv2.weight, conv2.bias (one Adam state per group).
    std::array<std::vector<T>*, kNumGroups> groups();
    std::array<const std::vector<T>*, kNumGroups> groups() const;
    static const char* group_name(int group);

    /// m_f [k] = softmax(m_r E1) E2 for one latent m_r [k]. Allocates nothing.
    void embed(const T* m_r, T* m_f) const;
    /// embed on `count` latents: latent i starts at z + i * stride (stride >= k, so z may be a
    /// voxel feature array with several level blocks: pass z + block offset and feature_dim);
    /// out [count, k] is overwritten (must not overlap z). Parallel over chunks of 256 latents,
    /// each a pair of matrix products, so it is much faster than embed in a loop; the two agree
    /// up to float rounding, not bit for bit.
    void embed_batch(const T* z, size_t count, size_t stride, T* out) const;

    /// Forward over one image. m_r [W*H, k], m_i [W*H, 3]; m_f_out [W*H, k] and m_m_out
    /// [W*H, 3] are overwritten (either may be null: not written). Fills `ws` for backward.
    void forward(const T* m_r, const T* m_i, int width, int height, Workspace& ws, T* m_f_out, T* m_m_out) const;

    /// Backward of the last forward on `ws` (same parameters, unchanged since). dL_dm_m
    /// [W*H, 3] is required; dL_dm_f [W*H, k] (the language loss's gradient on m_f) may be null.
    /// ADDS dL/dm_r to dL_dm_r_out [W*H, k] and dL/dm_i to dL_dm_i_out [W*H, 3] (either may be
    /// null: skipped), and ADDS the parameter gradients to param_grads, which must be shaped
    /// like this module or entirely empty (then it is sized and zeroed first).
    void backward(Workspace& ws, const T* dL_dm_m, const T* dL_dm_f, T* dL_dm_r_out, T* dL_dm_i_out,
                  FeatureModulationT& param_grads) const;
};

using FeatureModulation = FeatureModulationT<float>;

}  // namespace langsvr
