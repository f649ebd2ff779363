// SPDX-License-Identifier: Apache-2.0
/// @file autoencoder.h
/// @brief LangSVR's feature autoencoder: a small dense MLP type (forward and backward on a batch)
/// and its training on the dataset's CLIP feature rows (512 -> k -> 512, six linear layers each
/// way, ReLU between layers and none after the last).
///
/// The arithmetic is deterministic: every output of a matrix product is one fixed-order chain of
/// fused multiply-adds, whatever the batch blocking, the thread count or the instruction set
/// (an AVX2 + FMA kernel on x86-64 CPUs that have it, and portable code elsewhere that performs
/// the same operations in the same order, so both give the same bits). Training splits each
/// batch into fixed 64-row chunks whose gradients are summed in chunk order, so a seed gives
/// the same networks with one thread or many.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace langsvr {

/// One fully connected layer, y = W x + b.
struct DenseLayer {
    int in = 0, out = 0;
    std::vector<float> weight;  ///< [out, in], row-major (as nn.Linear stores it)
    std::vector<float> bias;    ///< [out]
};

/// A stack of dense layers with a ReLU between consecutive layers and none after the last.
struct Mlp {
    std::vector<DenseLayer> layers;

    bool empty() const { return layers.empty(); }
    int input_dim() const { return layers.empty() ? 0 : layers.front().in; }
    int output_dim() const { return layers.empty() ? 0 : layers.back().out; }
    /// {layers[0].in, layers[0].out, layers[1].out, ...}; empty for an empty MLP.
    std::vector<int> widths() const;
    /// Number of weights and biases of all layers.
    size_t parameter_count() const;
    /// All parameters in the order W0, b0, W1, b1, ... (the `.lsvr` layout and the trainer's).
    std::vector<float> flat_parameters() const;
    /// Layers of the given widths (at least two) from such a flat array of parameter_count values.
    static Mlp from_flat(const std::vector<int>& widths, const float* params);
    /// Throws Error(invalid_argument) "<what>: layer i ..." if a layer's sizes are inconsistent,
    /// consecutive layers do not chain (out of layer i != in of layer i + 1) or a value is not
    /// finite. An empty MLP is refused too.
    void check(const std::string& what) const;
    /// y [rows, output_dim] from x [rows, input_dim] (rows `stride` floats apart, stride >=
    /// input_dim). Single-threaded: callers parallelize over blocks of rows. The layer sizes must
    /// chain (check()); throws Error(invalid_argument) otherwise.
    void forward(const float* x, size_t rows, size_t stride, float* y) const;
};

// ---- batch forward and backward on a flat parameter array (float or double) -----------------

/// What a forward pass keeps for the backward pass.
template <class T>
struct MlpTape {
    const T* input = nullptr;  ///< the caller's x; must stay alive until the backward pass
    size_t stride = 0, rows = 0;
    /// outputs[l]: [rows, widths[l + 1]], layer l's output (after its ReLU for hidden layers).
    std::vector<std::vector<T>> outputs;
    const std::vector<T>& output() const { return outputs.back(); }
    /// Workspace of mlp_backward, kept so that repeated passes allocate nothing.
    mutable std::vector<T> scratch[4];
};

/// Forward pass of the MLP with layer widths `widths` (widths.size() - 1 layers) and parameters
/// `params` (W0, b0, W1, b1, ...) on x [rows, widths[0]], rows `stride` values apart.
template <class T>
void mlp_forward(const std::vector<int>& widths, const T* params, const T* x, size_t rows, size_t stride,
                 MlpTape<T>& tape);

/// Backward pass: given dL/dy [rows, widths.back()] for the tape's rows, adds dL/dparams (same
/// layout as params) to `dL_dparams`, or overwrites it with accumulate = false, and, if dL_dx is
/// not null, writes dL/dx [rows, widths[0]] (contiguous). The ReLU derivative at 0 is taken as 0.
/// Each weight's gradient is one chain of fused multiply-adds over the rows in order.
template <class T>
void mlp_backward(const std::vector<int>& widths, const T* params, const MlpTape<T>& tape, const T* dL_dy,
                  T* dL_dparams, T* dL_dx, bool accumulate = true);

// ---- training --------------------------------------------------------------------------------

/// Options of train_autoencoder. The defaults train in seconds on two cores (see max_steps).
struct AutoencoderOptions {
    /// Hidden widths between the input and k: encoder 512-256-256-128-128-64-k, six linear
    /// layers (LangSplat's widths, doc langsplat-protocol.md §2.4, with one more 256 and 128 layer
    /// and without BatchNorm). The decoder mirrors it: k-64-128-128-256-256-512.
    std::vector<int> encoder_hidden = {256, 256, 128, 128, 64};
    std::vector<int> decoder_hidden = {64, 128, 128, 256, 256};
    /// Learn biases. Off by default: a bias-free ReLU network is positively homogeneous,
    /// dec(a z) = a dec(z) for a >= 0, so (as with the uncentred PCA) a zero latent (an untrained
    /// or empty voxel) decodes to no direction and is neutral to every query, and a composited,
    /// half-transparent latent decodes to the same direction as an opaque one. With biases, the
    /// constant dec(0) would make every untrained solid voxel look relevant to some queries.
    bool bias = false;
    /// Work cap: at most epochs x ceil(train_rows / batch_size) steps and at most max_steps. A
    /// row costs ~1.4 M multiply-adds forward and backward with the default widths, a step of 256
    /// rows ~0.7 GFLOP, so 600 steps (154k row passes, ~430 GFLOP: 12-14 s of CPU time on the
    /// shared 2-core EPYC used for docs/benchmarks.md) bound the fit whatever the dataset size;
    /// 5k rows get ~30 epochs, 50k rows ~3.
    int epochs = 100;
    int max_steps = 600;
    int batch_size = 256;
    /// Adam (beta 0.9, 0.999, eps 1e-8), learning rate decayed with a half cosine from
    /// learning_rate to final_lr_fraction x learning_rate over the steps.
    double learning_rate = 1e-3;
    double final_lr_fraction = 0.1;
    /// Weight of the per-row cosine term of the loss (see train_autoencoder).
    double cosine_weight = 1.0;
    uint64_t seed = 1;
    /// Every round(1 / heldout_fraction)-th row (rows 9, 19, 29, ... for 0.1) is held out of
    /// training and used only to report the held-out cosine; 0 holds out nothing. At most 0.5.
    double heldout_fraction = 0.1;
    /// Rescale the latent (encoder's last layer / decoder's first, which leaves the composition
    /// unchanged) so that the mean latent length over the training rows is this value; 1 gives
    /// latents as long as the PCA codec's for unit rows, so the voxel feature learning rate
    /// suits both. 0 keeps the trained scale.
    double latent_scale = 1.0;
    int log_every = 100;  ///< steps between progress reports (the final one is always sent)
};

/// What the progress callback sees.
struct AutoencoderProgress {
    int step = 0, steps = 0;
    double loss = 0;            ///< mean loss over the steps since the last report
    double batch_cosine = 0;    ///< mean reconstruction cosine of those steps' batches
    bool done = false;          ///< the final report, with the cosines below filled in
    double train_cosine = 0, heldout_cosine = 0;
    double elapsed_seconds = 0;
};
using AutoencoderCallback = std::function<void(const AutoencoderProgress&)>;

struct AutoencoderResult {
    Mlp encoder, decoder;
    size_t train_rows = 0, heldout_rows = 0;
    int steps = 0;
    /// Mean cosine between each row and its decoded reconstruction: over the training rows (an
    /// evenly spaced subset of at most 16384) and over the held-out rows (at most 16384; NaN when
    /// none are held out).
    double train_cosine = 0, heldout_cosine = 0;
    double seconds = 0;  ///< wall time of the fit (the only non-deterministic field)
};

/// Trains the autoencoder dim -> k -> dim on `count` rows of `dim` floats with Adam.
///
/// Loss per row x with reconstruction y (mean over the batch):
///   |y - x|^2 + cosine_weight (1 - cos(y, x)).
/// Queries compare decoded features by cosine, so the cosine term aims at what matters; alone it
/// is blind to the output's length, which would then drift freely and leave the problem badly
/// conditioned. The squared error (summed over channels, not averaged, so the two terms have
/// comparable weight) pins the length: for unit rows |y - x|^2 = (|y| - 1)^2 + 2 |y| (1 - cos).
/// LangSplat uses MSE + 0.001 x (1 - cosine) instead (with its cosine taken across the batch).
///
/// Deterministic for a seed whatever the thread count. Throws Error(invalid_argument) for bad
/// sizes or options, or when no row is left for training.
AutoencoderResult train_autoencoder(const float* rows, size_t count, int dim, int k, const AutoencoderOptions& options,
                                    const AutoencoderCallback& progress = {});

/// Mean cosine between rows x and decoder(encoder(x)) for `count` rows (parallel over blocks,
/// summed in a fixed order; a zero row counts as cosine 0).
double reconstruction_cosine(const Mlp& encoder, const Mlp& decoder, const float* rows, size_t count, int dim);

}  // namespace langsvr
