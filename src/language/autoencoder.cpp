// SPDX-License-Identifier: Apache-2.0
// The dense MLP and the feature autoencoder's training (language/autoencoder.h). The matrix
// products are dense_kernels.h's; everything here is written for both float and double so the
// backward pass can be checked against finite differences in double.
#include "langsvr/language/autoencoder.h"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numbers>

#include "langsvr/common.h"
#include "langsvr/optim/adam.h"
#include "langsvr/synth/random.h"
#include "langsvr/util/parallel.h"
#include "language/dense_kernels.h"

namespace langsvr {

namespace {

[[noreturn]] void bad_argument(const std::string& what) { throw Error(Status::invalid_argument, what); }

template <class T>
struct LayerRef {
    size_t in = 0, out = 0;
    const T* weight = nullptr;  // [out, in]
    const T* bias = nullptr;    // [out]
};

/// The layers of a flat parameter array W0, b0, W1, b1, ...
template <class T>
std::vector<LayerRef<T>> layers_of(const std::vector<int>& widths, const T* params) {
    if (widths.size() < 2) bad_argument(fmt::format("MLP: {} widths given, at least 2 needed", widths.size()));
    if (!params) bad_argument("MLP: null parameter array");
    std::vector<LayerRef<T>> layers;
    size_t offset = 0;
    for (size_t l = 0; l + 1 < widths.size(); ++l) {
        if (widths[l] < 1 || widths[l + 1] < 1)
            bad_argument(fmt::format("MLP: layer {} has invalid size {} -> {}", l, widths[l], widths[l + 1]));
        LayerRef<T> L;
        L.in = size_t(widths[l]);
        L.out = size_t(widths[l + 1]);
        L.weight = params + offset;
        L.bias = params + offset + L.in * L.out;
        offset += L.in * L.out + L.out;
        layers.push_back(L);
    }
    return layers;
}

size_t flat_size(const std::vector<int>& widths) {
    size_t n = 0;
    for (size_t l = 0; l + 1 < widths.size(); ++l) n += size_t(widths[l]) * size_t(widths[l + 1]) + size_t(widths[l + 1]);
    return n;
}

/// y [rows, out] = x [rows, in] (rows ldx apart) W^T + b, then ReLU if asked.
template <class T>
void dense_forward(const LayerRef<T>& L, const T* x, size_t ldx, size_t rows, T* y, bool relu) {
    dense::gemm_nt(x, ldx, L.weight, L.in, y, L.out, rows, L.in, L.out);
    for (size_t r = 0; r < rows; ++r) {
        T* yr = y + r * L.out;
        for (size_t o = 0; o < L.out; ++o) {
            const T v = yr[o] + L.bias[o];
            yr[o] = relu ? (v > T(0) ? v : T(0)) : v;
        }
    }
}

/// Deterministic standard normal values: Box-Muller on a splitmix64 counter stream.
class Gaussian {
public:
    explicit Gaussian(uint64_t seed) : m_state(seed) {}
    double next() {
        const double u1 = 1.0 - synth::to_unit_double(synth::splitmix64(m_state++));  // (0, 1]
        const double u2 = synth::to_unit_double(synth::splitmix64(m_state++));
        return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * std::numbers::pi * u2);
    }

private:
    uint64_t m_state;
};

/// Fisher-Yates with a splitmix64 counter stream (std::shuffle's algorithm is unspecified).
void shuffle(std::vector<size_t>& v, uint64_t& state) {
    for (size_t i = v.size(); i > 1; --i) std::swap(v[i - 1], v[synth::splitmix64(state++) % i]);
}

/// Rows of `rows` listed in `index`, at most `limit` of them evenly spaced, copied contiguously.
std::vector<float> gather(const float* rows, int dim, const std::vector<size_t>& index, size_t limit, size_t* used) {
    const size_t n = index.size(), m = std::min(n, limit);
    std::vector<float> out(m * size_t(dim));
    for (size_t j = 0; j < m; ++j) {
        const size_t i = index[m == n ? j : j * n / m];
        std::copy_n(rows + i * size_t(dim), dim, out.data() + j * size_t(dim));
    }
    *used = m;
    return out;
}

/// The MLP's layers after a cheap shape check (sizes and chaining; values are not read).
std::vector<LayerRef<float>> layers_of(const Mlp& mlp, const char* what) {
    if (mlp.layers.empty()) bad_argument(fmt::format("{}: the MLP has no layers", what));
    std::vector<LayerRef<float>> out;
    for (size_t i = 0; i < mlp.layers.size(); ++i) {
        const DenseLayer& L = mlp.layers[i];
        if (L.in < 1 || L.out < 1 || L.weight.size() != size_t(L.in) * size_t(L.out) || L.bias.size() != size_t(L.out))
            bad_argument(fmt::format("{}: layer {} ({} -> {}) has {} weights and {} biases", what, i, L.in, L.out,
                                     L.weight.size(), L.bias.size()));
        if (i > 0 && L.in != mlp.layers[i - 1].out)
            bad_argument(fmt::format("{}: layer {} takes {} inputs but layer {} gives {}", what, i, L.in, i - 1,
                                     mlp.layers[i - 1].out));
        out.push_back({size_t(L.in), size_t(L.out), L.weight.data(), L.bias.data()});
    }
    return out;
}

constexpr size_t kForwardBlock = 128;  // rows per block of Mlp::forward: activations stay in L2
constexpr size_t kTrainChunk = 64;     // rows per gradient chunk: fixed, so sums do not depend on threads
constexpr size_t kEvalRows = 16384;    // rows scored for the reported cosines

}  // namespace

// ---- Mlp ---------------------------------------------------------------------------------------

std::vector<int> Mlp::widths() const {
    std::vector<int> w;
    if (layers.empty()) return w;
    w.push_back(layers.front().in);
    for (const DenseLayer& L : layers) w.push_back(L.out);
    return w;
}

size_t Mlp::parameter_count() const {
    size_t n = 0;
    for (const DenseLayer& L : layers) n += L.weight.size() + L.bias.size();
    return n;
}

std::vector<float> Mlp::flat_parameters() const {
    std::vector<float> out;
    out.reserve(parameter_count());
    for (const DenseLayer& L : layers) {
        out.insert(out.end(), L.weight.begin(), L.weight.end());
        out.insert(out.end(), L.bias.begin(), L.bias.end());
    }
    return out;
}

Mlp Mlp::from_flat(const std::vector<int>& widths, const float* params) {
    Mlp mlp;
    for (const LayerRef<float>& L : layers_of(widths, params)) {
        DenseLayer d;
        d.in = int(L.in);
        d.out = int(L.out);
        d.weight.assign(L.weight, L.weight + L.in * L.out);
        d.bias.assign(L.bias, L.bias + L.out);
        mlp.layers.push_back(std::move(d));
    }
    return mlp;
}

void Mlp::check(const std::string& what) const {
    (void)layers_of(*this, what.c_str());
    for (size_t i = 0; i < layers.size(); ++i) {
        for (float v : layers[i].weight)
            if (!std::isfinite(v)) bad_argument(fmt::format("{}: layer {} has a weight that is not finite", what, i));
        for (float v : layers[i].bias)
            if (!std::isfinite(v)) bad_argument(fmt::format("{}: layer {} has a bias that is not finite", what, i));
    }
}

void Mlp::forward(const float* x, size_t rows, size_t stride, float* y) const {
    const std::vector<LayerRef<float>> L = layers_of(*this, "MLP");
    if (stride < L.front().in)
        bad_argument(fmt::format("MLP: input stride {} is less than the input width {}", stride, L.front().in));
    if (rows == 0) return;
    if (!x || !y) bad_argument("MLP: null input or output");
    size_t widest = 0;
    for (const LayerRef<float>& l : L) widest = std::max(widest, l.out);
    const size_t block = std::min(rows, kForwardBlock);
    // Per-thread buffers: a query decodes thousands of blocks per thread, and fresh large
    // allocations would be fresh pages every time.
    thread_local std::vector<float> buffers[2];
    for (std::vector<float>& b : buffers)
        if (b.size() < block * widest) b.resize(block * widest);
    const size_t out_dim = L.back().out;
    for (size_t r0 = 0; r0 < rows; r0 += block) {
        const size_t n = std::min(block, rows - r0);
        const float* cur = x + r0 * stride;
        size_t ld = stride;
        for (size_t l = 0; l < L.size(); ++l) {
            const bool last = l + 1 == L.size();
            float* dst = last ? y + r0 * out_dim : buffers[l % 2].data();
            dense_forward(L[l], cur, ld, n, dst, !last);
            cur = dst;
            ld = L[l].out;
        }
    }
}

// ---- batch forward / backward ------------------------------------------------------------------

template <class T>
void mlp_forward(const std::vector<int>& widths, const T* params, const T* x, size_t rows, size_t stride,
                 MlpTape<T>& tape) {
    const std::vector<LayerRef<T>> L = layers_of(widths, params);
    if (stride < L.front().in) bad_argument(fmt::format("MLP: input stride {} is less than the input width {}", stride, L.front().in));
    if (rows > 0 && !x) bad_argument("MLP: null input");
    tape.input = x;
    tape.stride = stride;
    tape.rows = rows;
    tape.outputs.resize(L.size());
    for (size_t l = 0; l < L.size(); ++l) {
        tape.outputs[l].resize(rows * L[l].out);
        const T* in = l == 0 ? x : tape.outputs[l - 1].data();
        const size_t ld = l == 0 ? stride : L[l - 1].out;
        dense_forward(L[l], in, ld, rows, tape.outputs[l].data(), l + 1 < L.size());
    }
}

template <class T>
void mlp_backward(const std::vector<int>& widths, const T* params, const MlpTape<T>& tape, const T* dL_dy,
                  T* dL_dparams, T* dL_dx, bool accumulate) {
    const std::vector<LayerRef<T>> L = layers_of(widths, params);
    if (tape.outputs.size() != L.size()) bad_argument("MLP backward: the tape belongs to another network");
    for (size_t l = 0; l < L.size(); ++l)
        if (tape.outputs[l].size() != tape.rows * L[l].out) bad_argument("MLP backward: the tape belongs to another network");
    const size_t rows = tape.rows;
    if (rows == 0) return;
    if (!dL_dy || !dL_dparams) bad_argument("MLP backward: null gradient pointer");
    std::vector<size_t> offset(L.size());
    for (size_t l = 1; l < L.size(); ++l) offset[l] = offset[l - 1] + L[l - 1].in * L[l - 1].out + L[l - 1].out;

    // g: dL/d(pre-activation) of the current layer, [rows, out]. The workspace lives in the
    // tape, so a training loop allocates (and page-faults) nothing per step.
    std::vector<T>&g = tape.scratch[0], &gx = tape.scratch[1], &gT = tape.scratch[2], &dW = tape.scratch[3];
    g.assign(dL_dy, dL_dy + rows * L.back().out);
    for (size_t l = L.size(); l-- > 0;) {
        const size_t in = L[l].in, out = L[l].out;
        const T* x = l == 0 ? tape.input : tape.outputs[l - 1].data();
        const size_t ldx = l == 0 ? tape.stride : in;
        // dW (+)= g^T x, summed over the rows in order (gemm_nn's chain over its inner index).
        gT.resize(out * rows);
        for (size_t r = 0; r < rows; ++r)
            for (size_t o = 0; o < out; ++o) gT[o * rows + r] = g[r * out + o];
        T* dweight = dL_dparams + offset[l];
        T* dbias = dweight + out * in;
        if (accumulate) {
            dW.resize(out * in);
            dense::gemm_nn(gT.data(), rows, x, ldx, dW.data(), in, out, rows, in);
            for (size_t j = 0; j < out * in; ++j) dweight[j] += dW[j];
        } else {
            dense::gemm_nn(gT.data(), rows, x, ldx, dweight, in, out, rows, in);
            std::fill_n(dbias, out, T(0));
        }
        for (size_t r = 0; r < rows; ++r)
            for (size_t o = 0; o < out; ++o) dbias[o] += g[r * out + o];
        if (l == 0 && !dL_dx) break;
        // dx = g W; through the previous layer's ReLU (derivative 0 where its output is 0).
        gx.resize(rows * in);
        dense::gemm_nn(g.data(), out, L[l].weight, in, gx.data(), in, rows, out, in);
        if (l == 0) {
            std::copy(gx.begin(), gx.end(), dL_dx);
            break;
        }
        const std::vector<T>& h = tape.outputs[l - 1];
        for (size_t j = 0; j < gx.size(); ++j)
            if (!(h[j] > T(0))) gx[j] = T(0);
        g.swap(gx);
    }
}

template void mlp_forward<float>(const std::vector<int>&, const float*, const float*, size_t, size_t, MlpTape<float>&);
template void mlp_forward<double>(const std::vector<int>&, const double*, const double*, size_t, size_t, MlpTape<double>&);
template void mlp_backward<float>(const std::vector<int>&, const float*, const MlpTape<float>&, const float*, float*, float*,
                                  bool);
template void mlp_backward<double>(const std::vector<int>&, const double*, const MlpTape<double>&, const double*, double*,
                                   double*, bool);

// ---- reconstruction quality ---------------------------------------------------------------------

double reconstruction_cosine(const Mlp& encoder, const Mlp& decoder, const float* rows, size_t count, int dim) {
    if (dim < 1 || encoder.input_dim() != dim || decoder.output_dim() != dim || encoder.output_dim() != decoder.input_dim())
        bad_argument(fmt::format("autoencoder: networks {} -> {} and {} -> {} do not fit {}-d rows", encoder.input_dim(),
                                 encoder.output_dim(), decoder.input_dim(), decoder.output_dim(), dim));
    if (count == 0) return std::numeric_limits<double>::quiet_NaN();
    if (!rows) bad_argument("autoencoder: null rows");
    constexpr size_t kBlock = 256;
    const size_t blocks = (count + kBlock - 1) / kBlock, d = size_t(dim), k = size_t(encoder.output_dim());
    std::vector<double> cosine(count);
    parallel_for(blocks, [&](size_t b, int) {
        const size_t r0 = b * kBlock, n = std::min(kBlock, count - r0);
        std::vector<float> z(n * k), y(n * d);
        encoder.forward(rows + r0 * d, n, d, z.data());
        decoder.forward(z.data(), n, k, y.data());
        for (size_t r = 0; r < n; ++r) {
            const float* x = rows + (r0 + r) * d;
            const float* yr = y.data() + r * d;
            double xy = 0, xx = 0, yy = 0;
            for (size_t c = 0; c < d; ++c) {
                xy += double(x[c]) * yr[c];
                xx += double(x[c]) * x[c];
                yy += double(yr[c]) * yr[c];
            }
            cosine[r0 + r] = xx > 0 && yy > 0 ? xy / std::sqrt(xx * yy) : 0.0;
        }
    });
    double sum = 0;
    for (double c : cosine) sum += c;
    return sum / double(count);
}

// ---- training ------------------------------------------------------------------------------------

AutoencoderResult train_autoencoder(const float* rows, size_t count, int dim, int k, const AutoencoderOptions& o,
                                    const AutoencoderCallback& progress) {
    using Clock = std::chrono::steady_clock;
    const Clock::time_point start = Clock::now();
    const auto seconds = [&] { return std::chrono::duration<double>(Clock::now() - start).count(); };
    auto bad = [](const std::string& what) { bad_argument("autoencoder: " + what); };
    if (!rows || count == 0) bad("no feature rows to train on");
    if (dim < 1 || k < 1 || k > dim) bad(fmt::format("dimensions {} -> {} are invalid (need 1 <= k <= dim)", dim, k));
    for (const std::vector<int>* hidden : {&o.encoder_hidden, &o.decoder_hidden})
        for (int w : *hidden)
            if (w < 1 || w > 65536) bad(fmt::format("hidden width {} out of range 1..65536", w));
    if (o.epochs < 1 || o.max_steps < 1 || o.batch_size < 1) bad("epochs, max_steps and batch_size must be >= 1");
    if (!(o.learning_rate > 0) || !std::isfinite(o.learning_rate)) bad("learning_rate must be finite and > 0");
    if (!(o.final_lr_fraction >= 0 && o.final_lr_fraction <= 1)) bad("final_lr_fraction must be in [0, 1]");
    if (!(o.cosine_weight >= 0) || !std::isfinite(o.cosine_weight)) bad("cosine_weight must be finite and >= 0");
    if (!(o.heldout_fraction >= 0 && o.heldout_fraction <= 0.5)) bad("heldout_fraction must be in [0, 0.5]");
    if (!(o.latent_scale >= 0) || !std::isfinite(o.latent_scale)) bad("latent_scale must be finite and >= 0");

    // Held-out rows: every round(1/f)-th row, so every view (its rows are consecutive) keeps some.
    std::vector<size_t> train, heldout;
    const size_t every = o.heldout_fraction > 0 ? size_t(std::max(2L, std::lround(1.0 / o.heldout_fraction))) : 0;
    for (size_t i = 0; i < count; ++i) (every && i % every == every - 1 ? heldout : train).push_back(i);
    if (train.empty()) bad("no rows left for training");

    std::vector<int> enc_w = {dim}, dec_w = {k};
    enc_w.insert(enc_w.end(), o.encoder_hidden.begin(), o.encoder_hidden.end());
    enc_w.push_back(k);
    dec_w.insert(dec_w.end(), o.decoder_hidden.begin(), o.decoder_hidden.end());
    dec_w.push_back(dim);
    const size_t p_enc = flat_size(enc_w), p_dec = flat_size(dec_w), P = p_enc + p_dec;

    // He initialization (variance 2 / fan-in) for layers followed by a ReLU, 1 / fan-in for the
    // last layer of each network; zero biases.
    std::vector<float> params(P, 0.0f);
    std::vector<uint8_t> is_bias(P, 0);
    {
        Gaussian gauss(synth::derive_seed(o.seed, "autoencoder.init"));
        size_t at = 0;
        for (const std::vector<int>* w : {&enc_w, &dec_w})
            for (size_t l = 0; l + 1 < w->size(); ++l) {
                const size_t in = size_t((*w)[l]), out = size_t((*w)[l + 1]);
                const double sigma = std::sqrt((l + 2 < w->size() ? 2.0 : 1.0) / double(in));
                for (size_t j = 0; j < in * out; ++j) params[at++] = float(sigma * gauss.next());
                std::fill_n(is_bias.begin() + ptrdiff_t(at), out, uint8_t(1));
                at += out;
            }
    }

    const size_t ntrain = train.size();
    const size_t B = std::min<size_t>(size_t(o.batch_size), ntrain);
    const uint64_t steps_per_epoch = (ntrain + B - 1) / B;
    const int steps = int(std::min<uint64_t>(uint64_t(o.max_steps), uint64_t(o.epochs) * steps_per_epoch));
    const size_t chunks = (B + kTrainChunk - 1) / kTrainChunk;
    const size_t d = size_t(dim), kk = size_t(k);

    struct Chunk {
        std::vector<float> grad, dy, dz;
        MlpTape<float> enc, dec;
        double loss = 0, cosine = 0;
    };
    std::vector<Chunk> work(chunks);
    for (Chunk& c : work) c.grad.resize(P);
    std::vector<float> xb(B * d), grad(P);
    std::vector<size_t> order = train;
    size_t next = ntrain;  // forces a shuffle before the first batch
    uint64_t shuffle_state = synth::derive_seed(o.seed, "autoencoder.shuffle");
    optim::AdamState adam;
    optim::AdamSettings settings;
    settings.beta1 = 0.9;
    settings.beta2 = 0.999;
    settings.eps = 1e-8;
    const double w_cos = o.cosine_weight;
    const int log_every = std::max(1, o.log_every);
    double report_loss = 0, report_cos = 0;
    int report_steps = 0;

    for (int step = 0; step < steps; ++step) {
        for (size_t b = 0; b < B; ++b) {
            if (next == ntrain) {
                shuffle(order, shuffle_state);
                next = 0;
            }
            std::copy_n(rows + order[next++] * d, d, xb.data() + b * d);
        }
        parallel_for(chunks, [&](size_t c, int) {
            Chunk& w = work[c];
            const size_t r0 = c * kTrainChunk, n = std::min(kTrainChunk, B - r0);
            const float* x = xb.data() + r0 * d;
            mlp_forward(enc_w, params.data(), x, n, d, w.enc);
            mlp_forward(dec_w, params.data() + p_enc, w.enc.output().data(), n, kk, w.dec);
            // Loss per row |y - x|^2 + w (1 - cos(y, x)), averaged over the batch.
            const std::vector<float>& y = w.dec.output();
            w.dy.resize(n * d);
            w.loss = w.cosine = 0;
            for (size_t r = 0; r < n; ++r) {
                const float* xr = x + r * d;
                const float* yr = y.data() + r * d;
                double xx = 0, yy = 0, xy = 0, sq = 0;
                for (size_t j = 0; j < d; ++j) {
                    xx += double(xr[j]) * xr[j];
                    yy += double(yr[j]) * yr[j];
                    xy += double(xr[j]) * yr[j];
                    sq += (double(yr[j]) - xr[j]) * (double(yr[j]) - xr[j]);
                }
                const bool has_cos = xx > 0 && yy > 1e-24;
                const double nx = std::sqrt(xx), ny = std::sqrt(yy);
                const double cos = has_cos ? xy / (nx * ny) : 0.0;
                w.loss += sq + w_cos * (1.0 - cos);
                w.cosine += cos;
                // d(1 - cos)/dy = -(x / (|x||y|) - cos y / |y|^2).
                const double a = has_cos ? w_cos / (nx * ny) : 0.0, c2 = has_cos ? w_cos * cos / yy : 0.0;
                float* g = w.dy.data() + r * d;
                for (size_t j = 0; j < d; ++j)
                    g[j] = float((2.0 * (double(yr[j]) - xr[j]) - a * xr[j] + c2 * yr[j]) / double(B));
            }
            w.dz.resize(n * kk);
            // Overwrites this chunk's whole gradient (every parameter belongs to one layer).
            mlp_backward(dec_w, params.data() + p_enc, w.dec, w.dy.data(), w.grad.data() + p_enc, w.dz.data(), false);
            mlp_backward(enc_w, params.data(), w.enc, w.dz.data(), w.grad.data(), static_cast<float*>(nullptr), false);
        }, 1);
        // Chunk gradients summed in chunk order: the same bits for any thread count.
        grad = work[0].grad;
        double loss = work[0].loss, cos = work[0].cosine;
        for (size_t c = 1; c < chunks; ++c) {
            const std::vector<float>& g = work[c].grad;
            for (size_t j = 0; j < P; ++j) grad[j] += g[j];
            loss += work[c].loss;
            cos += work[c].cosine;
        }
        if (!o.bias)
            for (size_t j = 0; j < P; ++j)
                if (is_bias[j]) grad[j] = 0.0f;  // the biases stay exactly zero
        const double t = steps > 1 ? double(step) / double(steps - 1) : 1.0;
        settings.lr = o.learning_rate *
                      (o.final_lr_fraction + (1.0 - o.final_lr_fraction) * 0.5 * (1.0 + std::cos(std::numbers::pi * t)));
        optim::adam_step(params, grad, adam, settings);

        report_loss += loss / double(B);
        report_cos += cos / double(B);
        ++report_steps;
        if (progress && ((step + 1) % log_every == 0) && step + 1 < steps) {
            AutoencoderProgress p;
            p.step = step + 1;
            p.steps = steps;
            p.loss = report_loss / report_steps;
            p.batch_cosine = report_cos / report_steps;
            p.elapsed_seconds = seconds();
            progress(p);
            report_loss = report_cos = 0;
            report_steps = 0;
        }
    }

    AutoencoderResult result;
    result.encoder = Mlp::from_flat(enc_w, params.data());
    result.decoder = Mlp::from_flat(dec_w, params.data() + p_enc);
    result.train_rows = ntrain;
    result.heldout_rows = heldout.size();
    result.steps = steps;
    size_t n_train_eval = 0, n_heldout_eval = 0;
    const std::vector<float> train_eval = gather(rows, dim, train, kEvalRows, &n_train_eval);
    const std::vector<float> heldout_eval = gather(rows, dim, heldout, kEvalRows, &n_heldout_eval);

    // Latent scale: z -> z / s through the encoder's last layer and the decoder's first layer
    // times s. Neither side has a ReLU at the latent, so the composition is unchanged.
    if (o.latent_scale > 0) {
        std::vector<float> z(n_train_eval * kk);
        result.encoder.forward(train_eval.data(), n_train_eval, d, z.data());
        double sum = 0;
        for (size_t r = 0; r < n_train_eval; ++r) {
            double n2 = 0;
            for (size_t j = 0; j < kk; ++j) n2 += double(z[r * kk + j]) * z[r * kk + j];
            sum += std::sqrt(n2);
        }
        const double mean = sum / double(std::max<size_t>(1, n_train_eval));
        if (mean > 0 && std::isfinite(mean)) {
            const double s = o.latent_scale / mean;
            DenseLayer& e = result.encoder.layers.back();
            for (float& v : e.weight) v = float(v * s);
            for (float& v : e.bias) v = float(v * s);
            for (float& v : result.decoder.layers.front().weight) v = float(v / s);
        }
    }
    result.train_cosine = reconstruction_cosine(result.encoder, result.decoder, train_eval.data(), n_train_eval, dim);
    result.heldout_cosine = reconstruction_cosine(result.encoder, result.decoder, heldout_eval.data(), n_heldout_eval, dim);
    result.seconds = seconds();
    if (progress) {
        AutoencoderProgress p;
        p.step = p.steps = steps;
        p.loss = report_steps ? report_loss / report_steps : 0.0;
        p.batch_cosine = report_steps ? report_cos / report_steps : 0.0;
        p.done = true;
        p.train_cosine = result.train_cosine;
        p.heldout_cosine = result.heldout_cosine;
        p.elapsed_seconds = result.seconds;
        progress(p);
    }
    return result;
}

}  // namespace langsvr
