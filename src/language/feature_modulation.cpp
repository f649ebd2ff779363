// SPDX-License-Identifier: Apache-2.0
#include "langsvr/language/feature_modulation.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include <Eigen/Dense>
#include <fmt/format.h>

#include "langsvr/synth/random.h"
#include "langsvr/util/parallel.h"

namespace langsvr {

namespace {

constexpr int kMaxImageSide = 1 << 16;
constexpr int kMaxConvIn = kModulationMaxDim + 3;

[[noreturn]] void fail(const std::string& what) { throw Error(Status::invalid_argument, "feature modulation: " + what); }

template <class T>
using MatR = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
template <class T>
using MapR = Eigen::Map<MatR<T>>;
template <class T>
using CMapR = Eigen::Map<const MatR<T>>;
template <class T>
using MapRS = Eigen::Map<MatR<T>, 0, Eigen::OuterStride<>>;  // rows `stride` apart
template <class T>
using CMapRS = Eigen::Map<const MatR<T>, 0, Eigen::OuterStride<>>;

// Thread slots a run needs: explicit count, or parallel_for's thread indices.
int thread_slots(int threads) { return threads > 0 ? threads : num_threads(); }

// Runs fn(i, t) for i in [0, n), t the thread slot (< thread_slots(threads)): threads == 0 uses
// parallel_for (dynamic), threads > 0 exactly that many threads with a fixed assignment. Every i
// writes only its own outputs (t picks scratch only), so both give the same results.
template <class Fn>
void for_each_index(size_t n, int threads, Fn&& fn) {
    if (n == 0) return;
    if (threads > 0) {
        parallel_for_static(n, int(std::min<size_t>(size_t(threads), n)), [&](size_t i, int t) { fn(i, t); });
    } else {
        parallel_for(n, [&](size_t i, int t) { fn(i, t); });
    }
}

// Row y of the im2col matrix of a [height, width, cin] image for a 3x3 zero-padded window:
// col [width, 9 * cin], col[x][(ky * 3 + kx) * cin + c] = in(x + kx - 1, y + ky - 1)[c], or 0
// outside the image.
template <class T>
void im2col_row(const T* in, int width, int height, int cin, int y, T* col) {
    const size_t row = size_t(9) * cin;
    for (int x = 0; x < width; ++x) {
        T* dst = col + size_t(x) * row;
        for (int ky = 0; ky < 3; ++ky) {
            const int yy = y + ky - 1;
            T* d = dst + size_t(ky) * 3 * cin;
            if (yy < 0 || yy >= height) {
                std::fill_n(d, 3 * cin, T(0));
            } else if (x >= 1 && x + 1 < width) {  // the three taps of a row are adjacent pixels
                std::copy_n(in + (size_t(yy) * width + x - 1) * cin, 3 * cin, d);
            } else {
                for (int kx = 0; kx < 3; ++kx) {
                    const int xx = x + kx - 1;
                    if (xx < 0 || xx >= width) {
                        std::fill_n(d + size_t(kx) * cin, cin, T(0));
                    } else {
                        std::copy_n(in + (size_t(yy) * width + xx) * cin, cin, d + size_t(kx) * cin);
                    }
                }
            }
        }
    }
}

// One output row of a 3x3 zero-padded convolution as a matrix product: out_row [width, cout] =
// im2col_row [width, 9 cin] x weight [9 cin, cout] (+ bias, then ReLU if asked). `col` is scratch.
template <class T>
void conv_row(const T* in, int width, int height, int cin, const T* weight, const T* bias, int cout, int y, bool relu,
              std::vector<T>& col, T* out_row) {
    col.resize(size_t(width) * 9 * cin);
    im2col_row(in, width, height, cin, y, col.data());
    MapR<T> out(out_row, width, cout);
    out.noalias() = CMapR<T>(col.data(), width, 9 * cin) * CMapR<T>(weight, 9 * cin, cout);
    if (bias) out.rowwise() += Eigen::Map<const Eigen::Matrix<T, 1, Eigen::Dynamic>>(bias, cout);
    if (relu) out = out.cwiseMax(T(0));
}

// weight [3, 3, cin, cout] -> flip [3, 3, cout, cin] with the taps reversed: the input gradient
// of a 3x3 zero-padded convolution is the same convolution of the output gradient with flip.
template <class T>
void flip_taps(const std::vector<T>& weight, int cin, int cout, std::vector<T>& flip) {
    flip.resize(weight.size());
    for (int t = 0; t < 9; ++t)
        for (int c = 0; c < cin; ++c)
            for (int o = 0; o < cout; ++o) flip[(size_t(8 - t) * cout + o) * cin + c] = weight[(size_t(t) * cin + c) * cout + o];
}

// dst (double) += src (T), n values.
template <class T>
void add_to(double* dst, const T* src, size_t n) {
    for (size_t i = 0; i < n; ++i) dst[i] += double(src[i]);
}

// The softmax embedding of n latents (rows `stride` apart) as two matrix products:
// prob [n, M] = softmax_rows(Z E1), m_f (rows `mf_stride` apart) = prob E2.
template <class T>
void embed_rows(const std::vector<T>& e1, const std::vector<T>& e2, int k, int slots, const T* z, size_t n, size_t stride,
                T* prob, T* m_f, size_t mf_stride) {
    const Eigen::Index rows = Eigen::Index(n);
    MapR<T> P(prob, rows, slots);
    P.noalias() = CMapRS<T>(z, rows, k, Eigen::OuterStride<>(Eigen::Index(stride))) * CMapR<T>(e1.data(), k, slots);
    for (size_t i = 0; i < n; ++i) {
        T* p = prob + i * slots;
        T top = p[0];
        for (int a = 1; a < slots; ++a) top = std::max(top, p[a]);
        T sum = T(0);
        for (int a = 0; a < slots; ++a) sum += (p[a] = std::exp(p[a] - top));
        const T inv = T(1) / sum;
        for (int a = 0; a < slots; ++a) p[a] *= inv;
    }
    MapRS<T>(m_f, rows, k, Eigen::OuterStride<>(Eigen::Index(mf_stride))).noalias() = P * CMapR<T>(e2.data(), slots, k);
}

// True when every group has the size k, M and hidden call for (the cheap part of check()).
template <class T>
bool shapes_ok(const FeatureModulationT<T>& fm) {
    const auto g = fm.groups();
    if (g[0]->size() != size_t(fm.k) * fm.slots || g[1]->size() != size_t(fm.k) * fm.slots) return false;
    for (int l = 0; l < 3; ++l)
        if (g[2 + 2 * l]->size() != size_t(9) * fm.in_channels(l) * fm.out_channels(l) ||
            g[3 + 2 * l]->size() != size_t(fm.out_channels(l)))
            return false;
    return true;
}

void check_image_size(int width, int height) {
    if (width < 1 || height < 1 || width > kMaxImageSide || height > kMaxImageSide)
        fail(fmt::format("image is {}x{} (width and height must be in [1, {}])", width, height, kMaxImageSide));
}

}  // namespace

// ---- the standalone convolution -----------------------------------------------------------

template <class T>
void modulation_conv3x3(const T* in, int width, int height, int cin, const T* weight, const T* bias, int cout, T* out,
                        int threads) {
    check_image_size(width, height);
    if (cin < 1 || cin > kMaxConvIn) fail(fmt::format("convolution input has {} channels (must be in [1, {}])", cin, kMaxConvIn));
    if (cout < 1 || cout > kModulationMaxHidden)
        fail(fmt::format("convolution output has {} channels (must be in [1, {}])", cout, kModulationMaxHidden));
    if (!in || !weight || !out) fail("convolution input, weight and output must be non-null");
    std::vector<std::vector<T>> col(size_t(thread_slots(threads)));
    for_each_index(size_t(height), threads, [&](size_t y, int t) {
        conv_row(in, width, height, cin, weight, bias, cout, int(y), false, col[size_t(t)], out + size_t(y) * width * cout);
    });
}

// ---- parameters ---------------------------------------------------------------------------

template <class T>
size_t FeatureModulationT<T>::num_params() const {
    size_t n = 2 * size_t(k) * slots;
    for (int l = 0; l < 3; ++l) n += size_t(9) * in_channels(l) * out_channels(l) + out_channels(l);
    return n;
}

template <class T>
std::array<std::vector<T>*, FeatureModulationT<T>::kNumGroups> FeatureModulationT<T>::groups() {
    return {&e1, &e2, &conv_weight[0], &conv_bias[0], &conv_weight[1], &conv_bias[1], &conv_weight[2], &conv_bias[2]};
}

template <class T>
std::array<const std::vector<T>*, FeatureModulationT<T>::kNumGroups> FeatureModulationT<T>::groups() const {
    return {&e1, &e2, &conv_weight[0], &conv_bias[0], &conv_weight[1], &conv_bias[1], &conv_weight[2], &conv_bias[2]};
}

template <class T>
const char* FeatureModulationT<T>::group_name(int group) {
    static const char* const names[kNumGroups] = {"e1",           "e2",         "conv0.weight", "conv0.bias",
                                                  "conv1.weight", "conv1.bias", "conv2.weight", "conv2.bias"};
    return group >= 0 && group < kNumGroups ? names[group] : "?";
}

template <class T>
void FeatureModulationT<T>::init(int k_, int slots_, int hidden_, uint64_t seed) {
    if (k_ < 1 || k_ > kModulationMaxDim) fail(fmt::format("k = {} (must be in [1, {}])", k_, kModulationMaxDim));
    if (slots_ < 1 || slots_ > kModulationMaxDim)
        fail(fmt::format("M (embedding slots) = {} (must be in [1, {}])", slots_, kModulationMaxDim));
    if (hidden_ < 1 || hidden_ > kModulationMaxHidden)
        fail(fmt::format("hidden width = {} (must be in [1, {}])", hidden_, kModulationMaxHidden));
    k = k_;
    slots = slots_;
    hidden = hidden_;
    // The splitmix64 sequence of `seed`: word n = mix(seed + (n + 1) * golden).
    uint64_t counter = 0;
    auto draw = [&]() {  // uniform in [-1, 1)
        const uint64_t word = synth::splitmix64(seed + counter++ * 0x9E3779B97F4A7C15ull);
        return 2.0 * synth::to_unit_double(word) - 1.0;
    };
    e1.resize(size_t(k) * slots);
    e2.resize(size_t(slots) * k);
    const double s1 = 1.0 / std::sqrt(double(k)), s2 = 1.0 / std::sqrt(double(slots));
    for (T& v : e1) v = T(s1 * draw());
    for (T& v : e2) v = T(s2 * draw());
    for (int l = 0; l < 3; ++l) {
        conv_weight[l].assign(size_t(9) * in_channels(l) * out_channels(l), T(0));
        conv_bias[l].assign(size_t(out_channels(l)), T(0));
        if (l == 2) continue;  // zero last layer: alpha = 1, beta = 0, m_m == m_i at start
        const double bound = std::sqrt(6.0 / (9.0 * in_channels(l)));  // He-uniform for ReLU
        for (T& v : conv_weight[l]) v = T(bound * draw());
    }
}

template <class T>
void FeatureModulationT<T>::init_embedding_prototypes(const T* latents, size_t count, double sharpness) {
    if (empty()) fail("init_embedding_prototypes on an uninitialized module");
    if (!latents && count > 0) fail("init_embedding_prototypes: null latents");
    if (!(sharpness > 0) || !std::isfinite(sharpness)) fail(fmt::format("init_embedding_prototypes: sharpness {} must be > 0", sharpness));
    if (count == 0) return;
    auto distance2 = [&](size_t a, const T* b) {
        double d = 0;
        for (int j = 0; j < k; ++j) {
            const double x = double(latents[a * size_t(k) + size_t(j)]) - double(b[j]);
            d += x * x;
        }
        return d;
    };
    // Farthest-point order: each new prototype is the latent farthest from those already chosen;
    // stop early when every latent coincides with one (fewer distinct targets than slots).
    std::vector<double> nearest(count, std::numeric_limits<double>::infinity());
    size_t next = 0, chosen = 0;
    double mean_norm2 = 0;
    for (; chosen < size_t(slots); ++chosen) {
        const T* c = latents + next * size_t(k);
        std::copy(c, c + k, e2.begin() + std::ptrdiff_t(chosen * size_t(k)));
        for (int j = 0; j < k; ++j) mean_norm2 += double(c[j]) * double(c[j]);
        double farthest = -1;
        for (size_t i = 0; i < count; ++i) {
            nearest[i] = std::min(nearest[i], distance2(i, c));
            if (nearest[i] > farthest) {
                farthest = nearest[i];
                next = i;
            }
        }
        if (farthest <= 0) {
            ++chosen;
            break;
        }
    }
    mean_norm2 = std::max(mean_norm2 / double(chosen), 1e-12);
    // E1 = sharpness E2^T / mean |c|^2 on the chosen slots: logit_a = sharpness (m_r . c_a) / s.
    for (size_t a = 0; a < chosen; ++a)
        for (int j = 0; j < k; ++j) e1[size_t(j) * size_t(slots) + a] = T(sharpness * double(e2[a * size_t(k) + size_t(j)]) / mean_norm2);
}

template <class T>
void FeatureModulationT<T>::zeros_like(const FeatureModulationT& other) {
    k = other.k;
    slots = other.slots;
    hidden = other.hidden;
    auto dst = groups();
    const auto src = other.groups();
    for (int g = 0; g < kNumGroups; ++g) dst[g]->assign(src[g]->size(), T(0));
}

template <class T>
void FeatureModulationT<T>::set_zero() {
    for (std::vector<T>* g : groups()) std::fill(g->begin(), g->end(), T(0));
}

template <class T>
void FeatureModulationT<T>::check() const {
    if (k < 1 || k > kModulationMaxDim) fail(fmt::format("k = {} (must be in [1, {}])", k, kModulationMaxDim));
    if (slots < 1 || slots > kModulationMaxDim)
        fail(fmt::format("M (embedding slots) = {} (must be in [1, {}])", slots, kModulationMaxDim));
    if (hidden < 1 || hidden > kModulationMaxHidden)
        fail(fmt::format("hidden width = {} (must be in [1, {}])", hidden, kModulationMaxHidden));
    const auto g = groups();
    for (int i = 0; i < kNumGroups; ++i) {
        size_t expected = 0;
        if (i < 2) {
            expected = size_t(k) * slots;
        } else {
            const int l = (i - 2) / 2;
            expected = (i % 2 == 0) ? size_t(9) * in_channels(l) * out_channels(l) : size_t(out_channels(l));
        }
        if (g[i]->size() != expected)
            fail(fmt::format("{} has {} values, expected {} (k {}, M {}, hidden {})", group_name(i), g[i]->size(), expected, k,
                             slots, hidden));
        for (size_t j = 0; j < g[i]->size(); ++j)
            if (!std::isfinite(double((*g[i])[j]))) fail(fmt::format("{}[{}] is not finite", group_name(i), j));
    }
}

// ---- embedding ----------------------------------------------------------------------------

template <class T>
void FeatureModulationT<T>::embed(const T* m_r, T* m_f) const {
    if (empty()) fail("not initialized (call init)");
    if (!m_r || !m_f) fail("embed: m_r and m_f must be non-null");
    if (!shapes_ok(*this)) check();
    T prob[kModulationMaxDim];
    modulation_embed(e1.data(), e2.data(), k, slots, m_r, prob, m_f);
}

template <class T>
void FeatureModulationT<T>::embed_batch(const T* z, size_t count, size_t stride, T* out) const {
    if (empty()) fail("not initialized (call init)");
    if (stride < size_t(k)) fail(fmt::format("embed_batch: stride {} is smaller than k = {}", stride, k));
    if (count == 0) return;
    if (!z || !out) fail("embed_batch: z and out must be non-null");
    if (!shapes_ok(*this)) check();
    constexpr size_t chunk = 256;
    std::vector<std::vector<T>> prob(static_cast<size_t>(num_threads()));
    parallel_for((count + chunk - 1) / chunk, [&](size_t c, int t) {
        const size_t begin = c * chunk, n = std::min(count, begin + chunk) - begin;
        std::vector<T>& p = prob[size_t(t)];
        p.resize(chunk * size_t(slots));
        embed_rows(e1, e2, k, slots, z + begin * stride, n, stride, p.data(), out + begin * size_t(k), size_t(k));
    });
}

// ---- forward ------------------------------------------------------------------------------

template <class T>
void FeatureModulationT<T>::forward(const T* m_r, const T* m_i, int width, int height, Workspace& ws, T* m_f_out,
                                    T* m_m_out) const {
    if (empty()) fail("not initialized (call init)");
    check_image_size(width, height);
    if (!m_r || !m_i) fail("forward: m_r and m_i must be non-null");
    if (!shapes_ok(*this)) check();  // throws, naming the group
    const size_t P = size_t(width) * height;
    const int cin0 = k + 3;
    ws.width = width;
    ws.height = height;
    ws.k = k;
    ws.slots = slots;
    ws.hidden = hidden;
    ws.m_r.assign(m_r, m_r + P * k);
    ws.prob.resize(P * slots);
    ws.x0.resize(P * cin0);
    ws.h1.resize(P * hidden);
    ws.h2.resize(P * hidden);
    ws.out.resize(P * kModulationOutputs);
    const int threads = ws.threads;
    ws.scratch.resize(std::max(ws.scratch.size(), size_t(thread_slots(threads))));

    for_each_index(size_t(height), threads, [&](size_t y, int) {
        const size_t p0 = y * width;
        T* x0 = ws.x0.data() + p0 * cin0;
        embed_rows(e1, e2, k, slots, ws.m_r.data() + p0 * k, size_t(width), size_t(k), ws.prob.data() + p0 * slots, x0,
                   size_t(cin0));
        for (int x = 0; x < width; ++x) {
            std::copy_n(m_i + (p0 + x) * 3, 3, x0 + size_t(x) * cin0 + k);
            if (m_f_out) std::copy_n(x0 + size_t(x) * cin0, k, m_f_out + (p0 + x) * k);
        }
    });
    for_each_index(size_t(height), threads, [&](size_t y, int t) {
        conv_row(ws.x0.data(), width, height, cin0, conv_weight[0].data(), conv_bias[0].data(), hidden, int(y), true,
                 ws.scratch[size_t(t)].col, ws.h1.data() + y * width * hidden);
    });
    for_each_index(size_t(height), threads, [&](size_t y, int t) {
        conv_row(ws.h1.data(), width, height, hidden, conv_weight[1].data(), conv_bias[1].data(), hidden, int(y), true,
                 ws.scratch[size_t(t)].col, ws.h2.data() + y * width * hidden);
    });
    for_each_index(size_t(height), threads, [&](size_t y, int t) {
        T* out = ws.out.data() + y * width * kModulationOutputs;
        conv_row(ws.h2.data(), width, height, hidden, conv_weight[2].data(), conv_bias[2].data(), kModulationOutputs,
                 int(y), false, ws.scratch[size_t(t)].col, out);
        if (!m_m_out) return;
        for (size_t p = y * width; p < (y + 1) * width; ++p) {
            const T* o = ws.out.data() + p * kModulationOutputs;
            for (int c = 0; c < 3; ++c) {
                const T alpha = T(1) + o[c];
                m_m_out[p * 3 + c] = alpha * m_i[p * 3 + c] + o[3 + c];
            }
        }
    });
}

// ---- backward -----------------------------------------------------------------------------

template <class T>
void FeatureModulationT<T>::backward(Workspace& ws, const T* dL_dm_m, const T* dL_dm_f, T* dL_dm_r_out, T* dL_dm_i_out,
                                     FeatureModulationT& param_grads) const {
    if (empty()) fail("not initialized (call init)");
    if (ws.width < 1 || ws.height < 1) fail("backward before forward (the workspace is empty)");
    if (ws.k != k || ws.slots != slots || ws.hidden != hidden)
        fail(fmt::format("the workspace is from a module of other sizes (k {}, M {}, hidden {}; this one: k {}, M {}, hidden {})",
                         ws.k, ws.slots, ws.hidden, k, slots, hidden));
    const int width = ws.width, height = ws.height;
    const size_t P = size_t(width) * height;
    const int cin0 = k + 3;
    if (ws.m_r.size() != P * k || ws.prob.size() != P * slots || ws.x0.size() != P * cin0 || ws.h1.size() != P * hidden ||
        ws.h2.size() != P * hidden || ws.out.size() != P * kModulationOutputs)
        fail("the workspace's buffers do not match its image size (was it filled by forward?)");
    if (!dL_dm_m) fail("backward: dL_dm_m must be non-null");
    if (!shapes_ok(*this)) check();
    {
        bool all_empty = param_grads.k == 0;
        for (const std::vector<T>* g : param_grads.groups()) all_empty = all_empty && g->empty();
        if (all_empty) {
            param_grads.zeros_like(*this);
        } else {
            bool same = param_grads.k == k && param_grads.slots == slots && param_grads.hidden == hidden;
            const auto a = groups();
            const auto b = param_grads.groups();
            for (int i = 0; i < kNumGroups; ++i) same = same && a[i]->size() == b[i]->size();
            if (!same)
                fail(fmt::format("param_grads is shaped for k {}, M {}, hidden {} (or has other group sizes); expected k {}, M {}, "
                                 "hidden {} (use zeros_like)",
                                 param_grads.k, param_grads.slots, param_grads.hidden, k, slots, hidden));
        }
    }

    // Offsets of each group in a block's double partials (same order as groups()).
    std::array<size_t, kNumGroups + 1> offset{};
    {
        const auto g = groups();
        for (int i = 0; i < kNumGroups; ++i) offset[i + 1] = offset[i] + g[i]->size();
    }
    const size_t np = offset[kNumGroups];
    const size_t blocks = (size_t(height) + kModulationRowsPerBlock - 1) / kModulationRowsPerBlock;
    ws.partials.assign(blocks * np, 0.0);
    for (int l = 0; l < 3; ++l) flip_taps(conv_weight[l], in_channels(l), out_channels(l), ws.weight_flip[l]);
    ws.d_out.resize(P * kModulationOutputs);
    ws.d_h2.resize(P * hidden);
    ws.d_h1.resize(P * hidden);
    const int threads = ws.threads;
    ws.scratch.resize(std::max(ws.scratch.size(), size_t(thread_slots(threads))));
    auto block_rows = [&](size_t b) {
        const int y0 = int(b) * kModulationRowsPerBlock;
        return std::pair<int, int>(y0, std::min(height, y0 + kModulationRowsPerBlock));
    };

    // dL/d(alpha - 1) = dL/dm_m * m_i, dL/dbeta = dL/dm_m.
    for_each_index(size_t(height), threads, [&](size_t y, int) {
        for (size_t p = y * width; p < (y + 1) * width; ++p) {
            const T* g = dL_dm_m + p * 3;
            const T* mi = ws.x0.data() + p * cin0 + k;
            T* d = ws.d_out.data() + p * kModulationOutputs;
            for (int c = 0; c < 3; ++c) {
                d[c] = g[c] * mi[c];
                d[3 + c] = g[c];
            }
        }
    });

    // Parameter gradients of layer `layer` for row y, added to the block's partials:
    // dW += im2col(input)^T dL/d(output), db += column sums of dL/d(output).
    auto param_grad_row = [&](int layer, const std::vector<T>& layer_in, const std::vector<T>& d_layer_out, int y,
                              typename Workspace::Scratch& sc, double* part) {
        const int cin = in_channels(layer), cout = out_channels(layer);
        sc.col.resize(size_t(width) * 9 * cin);
        im2col_row(layer_in.data(), width, height, cin, y, sc.col.data());
        const CMapR<T> G(d_layer_out.data() + size_t(y) * width * cout, width, cout);
        sc.a.resize(size_t(9) * cin * cout);
        MapR<T>(sc.a.data(), 9 * cin, cout).noalias() = CMapR<T>(sc.col.data(), width, 9 * cin).transpose() * G;
        add_to(part + offset[2 + 2 * layer], sc.a.data(), sc.a.size());
        double* db = part + offset[3 + 2 * layer];
        for (int x = 0; x < width; ++x)
            for (int o = 0; o < cout; ++o) db[o] += double(G(x, o));
    };
    // dL/d(input) of layer `layer` for row y [width, in_l], overwritten: im2col(dL/d(output)) x flip.
    auto input_grad_row = [&](int layer, const std::vector<T>& d_layer_out, int y, typename Workspace::Scratch& sc, T* d_in) {
        const int cin = in_channels(layer), cout = out_channels(layer);
        sc.gcol.resize(size_t(width) * 9 * cout);
        im2col_row(d_layer_out.data(), width, height, cout, y, sc.gcol.data());
        MapR<T>(d_in, width, cin).noalias() =
            CMapR<T>(sc.gcol.data(), width, 9 * cout) * CMapR<T>(ws.weight_flip[layer].data(), 9 * cout, cin);
    };

    // Layers 2 and 1: parameter gradients of the layer, then dL/d(pre-activation) of the layer
    // below through its ReLU (h > 0, i.e. subgradient 0 at 0).
    auto hidden_layer_pass = [&](int layer, const std::vector<T>& layer_in, const std::vector<T>& d_layer_out,
                                 std::vector<T>& d_below) {
        const int cin = in_channels(layer);
        for_each_index(blocks, threads, [&](size_t b, int t) {
            typename Workspace::Scratch& sc = ws.scratch[size_t(t)];
            double* part = ws.partials.data() + b * np;
            const auto [y0, y1] = block_rows(b);
            for (int y = y0; y < y1; ++y) {
                param_grad_row(layer, layer_in, d_layer_out, y, sc, part);
                T* d = d_below.data() + size_t(y) * width * cin;
                input_grad_row(layer, d_layer_out, y, sc, d);
                const T* h = layer_in.data() + size_t(y) * width * cin;
                for (size_t i = 0; i < size_t(width) * cin; ++i)
                    if (!(h[i] > T(0))) d[i] = T(0);
            }
        });
    };
    hidden_layer_pass(2, ws.h2, ws.d_out, ws.d_h2);
    hidden_layer_pass(1, ws.h1, ws.d_h2, ws.d_h1);

    // Layer 0 and the embedding, m_f = prob E2, prob = softmax(s), s = m_r E1, row by row.
    for_each_index(blocks, threads, [&](size_t b, int t) {
        typename Workspace::Scratch& sc = ws.scratch[size_t(t)];
        double* part = ws.partials.data() + b * np;
        const auto [y0, y1] = block_rows(b);
        for (int y = y0; y < y1; ++y) {
            const size_t p0 = size_t(y) * width;
            param_grad_row(0, ws.x0, ws.d_h1, y, sc, part);
            sc.b.resize(size_t(width) * cin0);
            input_grad_row(0, ws.d_h1, y, sc, sc.b.data());  // dL/dx0 [width, k + 3]
            T* d_x0 = sc.b.data();
            // m_i: direct path alpha * dL/dm_m plus the conv input's last three channels.
            if (dL_dm_i_out)
                for (int x = 0; x < width; ++x) {
                    const size_t p = p0 + x;
                    const T* o = ws.out.data() + p * kModulationOutputs;
                    for (int c = 0; c < 3; ++c)
                        dL_dm_i_out[p * 3 + c] += (T(1) + o[c]) * dL_dm_m[p * 3 + c] + d_x0[size_t(x) * cin0 + k + c];
                }
            // dL/dm_f: the conv input's first k channels plus the language loss's gradient.
            if (dL_dm_f)
                for (int x = 0; x < width; ++x)
                    for (int j = 0; j < k; ++j) d_x0[size_t(x) * cin0 + j] += dL_dm_f[(p0 + x) * k + j];
            const CMapRS<T> Gf(d_x0, width, k, Eigen::OuterStride<>(cin0));
            const CMapR<T> Prob(ws.prob.data() + p0 * slots, width, slots);
            const CMapR<T> R(ws.m_r.data() + p0 * k, width, k);
            const CMapR<T> E1(e1.data(), k, slots), E2(e2.data(), slots, k);
            // dL/dprob = Gf E2^T; dL/ds = prob * (dL/dprob - <prob, dL/dprob>).
            sc.c.resize(size_t(width) * slots);
            MapR<T> dS(sc.c.data(), width, slots);
            dS.noalias() = Gf * E2.transpose();
            for (int x = 0; x < width; ++x) {
                const T pd = Prob.row(x).dot(dS.row(x));
                dS.row(x) = (Prob.row(x).array() * (dS.row(x).array() - pd)).matrix();
            }
            sc.a.resize(size_t(slots) * k);
            MapR<T>(sc.a.data(), slots, k).noalias() = Prob.transpose() * Gf;  // dL/dE2
            add_to(part + offset[1], sc.a.data(), sc.a.size());
            MapR<T>(sc.a.data(), k, slots).noalias() = R.transpose() * dS;  // dL/dE1
            add_to(part + offset[0], sc.a.data(), sc.a.size());
            if (dL_dm_r_out) MapR<T>(dL_dm_r_out + p0 * k, width, k).noalias() += dS * E1.transpose();
        }
    });

    // Sum the block partials in block order (fixed).
    auto dst = param_grads.groups();
    constexpr size_t chunk = 1024;
    for_each_index((np + chunk - 1) / chunk, threads, [&](size_t c, int) {
        const size_t end = std::min(np, (c + 1) * chunk);
        int g = 0;
        for (size_t i = c * chunk; i < end; ++i) {
            double s = 0;
            for (size_t b = 0; b < blocks; ++b) s += ws.partials[b * np + i];
            while (i >= offset[g + 1]) ++g;
            (*dst[g])[i - offset[g]] += T(s);
        }
    });
}

template void modulation_conv3x3<float>(const float*, int, int, int, const float*, const float*, int, float*, int);
template void modulation_conv3x3<double>(const double*, int, int, int, const double*, const double*, int, double*, int);
template struct FeatureModulationT<float>;
template struct FeatureModulationT<double>;

}  // namespace langsvr
