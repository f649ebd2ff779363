// SPDX-License-Identifier: Apache-2.0
// CLIP's text transformer (OpenCLIP's TextTransformer with the causal mask and argmax pooling),
// written from its description. Row-major Eigen matrices hold the weights as nn.Linear stores
// them, [out, in], so each linear layer is one product X * W^T over the rows of the sequence.
#include "langsvr/language/clip_text_model.h"

#include <fmt/format.h>

#include <Eigen/Core>
#include <algorithm>
#include <charconv>
#include <cmath>
#include <limits>

#include "langsvr/common.h"
#include "langsvr/io/safetensors.h"
#include "langsvr/synth/random.h"

namespace langsvr {

using RowMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using RowVector = Eigen::Matrix<float, 1, Eigen::Dynamic>;

struct ClipTextModel::Weights {
    struct Layer {
        RowVector ln1_w, ln1_b, ln2_w, ln2_b;
        RowMatrix in_w;  ///< [3W, W]: q, k, v stacked
        RowVector in_b;
        RowMatrix out_w;  ///< [W, W]
        RowVector out_b;
        RowMatrix fc_w;  ///< [M, W]
        RowVector fc_b;
        RowMatrix proj_w;  ///< [W, M]
        RowVector proj_b;
    };
    ClipTextConfig config;
    std::string layout, source, model_name, pretrained;
    RowMatrix token_embedding;       ///< [V, W]
    RowMatrix positional_embedding;  ///< [C, W]
    std::vector<Layer> layers;
    RowVector final_w, final_b;
    RowMatrix projection;  ///< [D, W] (nn.Linear's orientation; OpenCLIP's [W, D] is transposed at load)
};

const char* clip_activation_name(ClipActivation a) {
    switch (a) {
        case ClipActivation::gelu: return "gelu";
        case ClipActivation::quick_gelu: return "quick_gelu";
        default: return "unspecified";
    }
}

namespace {

constexpr float kLayerNormEps = 1e-5f;

// Row-wise LayerNorm of `x` into `out`.
void layer_norm(const Eigen::Ref<const RowMatrix>& x, const RowVector& w, const RowVector& b, RowMatrix& out) {
    out.resize(x.rows(), x.cols());
    for (Eigen::Index r = 0; r < x.rows(); ++r) {
        const float mean = x.row(r).mean();
        const float var = (x.row(r).array() - mean).square().mean();
        out.row(r) = ((x.row(r).array() - mean) * (1.0f / std::sqrt(var + kLayerNormEps))) * w.array() + b.array();
    }
}

// y = x W^T + b (W as nn.Linear stores it, [out, in]). For a short query Eigen's GEMM spends
// more time packing W than multiplying; instead W is walked in blocks of 64 of its rows (128 KB
// for ViT-B), each multiplied with every row of x while it is in cache, by Eigen's matrix-vector
// kernel: every weight comes from memory once and nothing is packed. On one core (SSE2) this
// takes the matrix products of a 6-token query from ~43 to ~29 ms; GEMM wins beyond ~32 rows.
void linear(const Eigen::Ref<const RowMatrix>& x, const RowMatrix& w, const RowVector& b, RowMatrix& y) {
    constexpr Eigen::Index kBlock = 64, kFewRows = 32;
    y.resize(x.rows(), w.rows());
    if (x.rows() > kFewRows) {
        y.noalias() = x * w.transpose();
    } else {
        for (Eigen::Index o = 0; o < w.rows(); o += kBlock) {
            const Eigen::Index m = std::min(kBlock, w.rows() - o);
            for (Eigen::Index r = 0; r < x.rows(); ++r) y.row(r).segment(o, m).transpose().noalias() = w.middleRows(o, m) * x.row(r).transpose();
        }
    }
    y.rowwise() += b;
}

void activate(RowMatrix& h, ClipActivation a) {
    if (a == ClipActivation::quick_gelu) {
        h.array() = h.array() / (1.0f + (-1.702f * h.array()).exp());
    } else {
        h = h.unaryExpr([](float v) { return 0.5f * v * (1.0f + std::erf(v * 0.70710678118654752f)); });
    }
}

// ---- loading ----

std::string shape_text(const std::vector<int64_t>& s) {
    std::string out = "[";
    for (size_t i = 0; i < s.size(); ++i) out += (i ? ", " : "") + std::to_string(s[i]);
    return out + "]";
}

class TensorReader {
public:
    TensorReader(const SafetensorsFile& f, std::string layout) : m_file(f), m_layout(std::move(layout)) {}

    const SafetensorsTensorInfo& info(const std::string& name) const {
        const SafetensorsTensorInfo* t = m_file.find(name);
        if (!t) throw Error(Status::format_error, fmt::format("{}: missing tensor '{}' ({} layout)", m_file.source(), name, m_layout));
        return *t;
    }
    // `name`, which must have exactly `shape`, read into `out` (sized to it) and checked finite.
    template <class M>
    void read(const std::string& name, const std::vector<int64_t>& shape, M& out) const {
        const SafetensorsTensorInfo& t = info(name);
        if (t.shape != shape)
            throw Error(Status::format_error,
                        fmt::format("{}: tensor '{}' has shape {}, expected {}", m_file.source(), name, shape_text(t.shape), shape_text(shape)));
        if (shape.size() == 1) out.resize(1, shape[0]);
        else out.resize(shape[0], shape[1]);
        try {
            m_file.read_floats(name, out.data(), size_t(out.size()));
        } catch (const Error& e) {
            if (e.status() != Status::unsupported) throw;
            throw Error(Status::format_error, e.what());
        }
        for (Eigen::Index i = 0; i < out.size(); ++i)
            if (!std::isfinite(out.data()[i]))
                throw Error(Status::format_error, fmt::format("{}: tensor '{}' holds a non-finite value at {}", m_file.source(), name, i));
    }
    RowMatrix matrix(const std::string& name, int64_t rows, int64_t cols) const {
        RowMatrix m;
        read(name, {rows, cols}, m);
        return m;
    }
    RowVector vector(const std::string& name, int64_t n) const {
        RowVector v;
        read(name, {n}, v);
        return v;
    }
    // A 2-d tensor's dimensions (checked to be 2-d) for reading the model's shape.
    std::pair<int64_t, int64_t> dims2(const std::string& name) const {
        const SafetensorsTensorInfo& t = info(name);
        if (t.shape.size() != 2 || t.shape[0] <= 0 || t.shape[1] <= 0 || t.shape[0] > INT32_MAX || t.shape[1] > INT32_MAX)
            throw Error(Status::format_error, fmt::format("{}: tensor '{}' has shape {}, expected a non-empty matrix", m_file.source(), name, shape_text(t.shape)));
        return {t.shape[0], t.shape[1]};
    }
    bool has(const std::string& name) const { return m_file.find(name) != nullptr; }

private:
    const SafetensorsFile& m_file;
    std::string m_layout;
};

// The parameter names of the two layouts.
struct Names {
    std::string layout, token, position, final_w, final_b, projection;
    std::string layer_prefix;  ///< "transformer.resblocks." or "text_model.encoder.layers."
    bool hugging_face;         ///< separate q/k/v, layer_norm1/2, fc1/fc2, and a [D, W] projection (nn.Linear's)
};

const Names kOpenClip = {"open_clip", "token_embedding.weight", "positional_embedding", "ln_final.weight", "ln_final.bias",
                         "text_projection", "transformer.resblocks.", false};
const Names kHuggingFace = {"hugging_face", "text_model.embeddings.token_embedding.weight", "text_model.embeddings.position_embedding.weight",
                            "text_model.final_layer_norm.weight", "text_model.final_layer_norm.bias", "text_projection.weight",
                            "text_model.encoder.layers.", true};

// Layers are numbered 0..L-1 without gaps; returns L.
int count_layers(const SafetensorsFile& f, const Names& n) {
    int count = 0;
    for (const auto& t : f.tensors()) {
        if (t.name.rfind(n.layer_prefix, 0) != 0) continue;
        const char* p = t.name.c_str() + n.layer_prefix.size();
        int index = -1;
        const auto [end, ec] = std::from_chars(p, t.name.c_str() + t.name.size(), index);
        if (ec != std::errc() || *end != '.' || index < 0 || index > 1000)
            throw Error(Status::format_error, fmt::format("{}: tensor '{}' has no valid layer index", f.source(), t.name));
        count = std::max(count, index + 1);
    }
    if (count == 0) throw Error(Status::format_error, fmt::format("{}: no transformer layers ('{}0.*')", f.source(), n.layer_prefix));
    return count;
}

int metadata_int(const std::map<std::string, std::string>& m, const std::string& key, const std::string& source) {
    const std::string& s = m.at(key);
    int v = 0;
    const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    if (ec != std::errc() || end != s.data() + s.size() || v <= 0)
        throw Error(Status::format_error, fmt::format("{}: __metadata__ '{}' is '{}', not a positive integer", source, key, s));
    return v;
}

ClipActivation parse_activation(const std::string& s, const std::string& source) {
    if (s == "gelu") return ClipActivation::gelu;
    if (s == "quick_gelu") return ClipActivation::quick_gelu;
    throw Error(Status::format_error, fmt::format("{}: __metadata__ 'activation' is '{}', expected 'gelu' or 'quick_gelu'", source, s));
}

// The file's value where it has one, else the caller's; disagreement is an error.
int choose_heads(const SafetensorsFile& f, const ClipTextModelOptions& o, int width) {
    const std::string& src = f.source();
    int heads = 0;
    if (f.metadata().count("heads")) {
        heads = metadata_int(f.metadata(), "heads", src);
        if (o.heads > 0 && o.heads != heads)
            throw Error(Status::invalid_argument, fmt::format("{}: the file says {} attention heads, the options {}", src, heads, o.heads));
    } else if (o.heads > 0) {
        heads = o.heads;
    } else {
        if (width % 64 != 0)
            throw Error(Status::invalid_argument,
                        fmt::format("{}: the file names no attention heads (__metadata__ 'heads') and width {} is not a multiple of 64: "
                                    "pass ClipTextModelOptions::heads",
                                    src, width));
        heads = width / 64;
    }
    if (width % heads != 0)
        throw Error(f.metadata().count("heads") ? Status::format_error : Status::invalid_argument,
                    fmt::format("{}: width {} is not divisible by {} heads", src, width, heads));
    return heads;
}

ClipActivation choose_activation(const SafetensorsFile& f, const ClipTextModelOptions& o) {
    const std::string& src = f.source();
    const auto it = f.metadata().find("activation");
    if (it == f.metadata().end()) {
        if (o.activation == ClipActivation::unspecified)
            throw Error(Status::invalid_argument,
                        fmt::format("{}: the file names no activation (__metadata__ 'activation'): pass ClipTextModelOptions::activation "
                                    "(gelu for OpenCLIP's LAION-trained ViT-B-16, quick_gelu for OpenAI's weights), or convert the "
                                    "checkpoint with scripts/convert_clip_weights.py",
                                    src));
        return o.activation;
    }
    const ClipActivation a = parse_activation(it->second, src);
    if (o.activation != ClipActivation::unspecified && o.activation != a)
        throw Error(Status::invalid_argument, fmt::format("{}: the file says activation {}, the options {}", src, clip_activation_name(a),
                                                          clip_activation_name(o.activation)));
    return a;
}

// `where` names the file (or "CLIP text model"); `status` is format_error for a file's shape.
void check_config(const ClipTextConfig& c, const std::string& where, Status status) {
    if (c.width <= 0 || c.heads <= 0 || c.width % c.heads != 0 || c.layers <= 0 || c.mlp_width <= 0 || c.context_length < 2 ||
        c.output_dim <= 0 || c.vocab_size <= 0 || c.activation == ClipActivation::unspecified)
        throw Error(status,
                    fmt::format("{}: invalid CLIP text model shape (width {}, heads {}, layers {}, mlp {}, context {}, output {}, vocab {}, activation {})",
                                where, c.width, c.heads, c.layers, c.mlp_width, c.context_length, c.output_dim, c.vocab_size,
                                clip_activation_name(c.activation)));
}

}  // namespace

ClipTextModel ClipTextModel::load(const std::string& path, const ClipTextModelOptions& options) {
    return load(SafetensorsFile::open(path), options);
}

ClipTextModel ClipTextModel::load(const SafetensorsFile& f, const ClipTextModelOptions& options) {
    const std::string& src = f.source();
    const Names* names = f.find(kOpenClip.token) ? &kOpenClip : f.find(kHuggingFace.token) ? &kHuggingFace : nullptr;
    if (!names)
        throw Error(Status::format_error, fmt::format("{}: not a CLIP text tower: neither '{}' (OpenCLIP) nor '{}' (Hugging Face) is present",
                                                      src, kOpenClip.token, kHuggingFace.token));
    const Names& n = *names;
    const TensorReader r(f, n.layout);

    auto w = std::make_shared<Weights>();
    ClipTextConfig& c = w->config;
    const auto [vocab, width] = r.dims2(n.token);
    c.vocab_size = int(vocab);
    c.width = int(width);
    c.context_length = int(r.dims2(n.position).first);
    c.layers = count_layers(f, n);
    const std::string first = n.layer_prefix + "0.";
    c.mlp_width = int(r.dims2(first + (n.hugging_face ? "mlp.fc1.weight" : "mlp.c_fc.weight")).first);
    const auto proj = r.dims2(n.projection);
    c.output_dim = int(n.hugging_face ? proj.first : proj.second);
    c.heads = choose_heads(f, options, c.width);
    c.activation = choose_activation(f, options);
    check_config(c, src, Status::format_error);

    const int64_t W = c.width, M = c.mlp_width, D = c.output_dim;
    w->layout = n.layout;
    w->source = src;
    if (const auto it = f.metadata().find("model"); it != f.metadata().end()) w->model_name = it->second;
    if (const auto it = f.metadata().find("pretrained"); it != f.metadata().end()) w->pretrained = it->second;
    w->token_embedding = r.matrix(n.token, c.vocab_size, W);
    w->positional_embedding = r.matrix(n.position, c.context_length, W);
    w->final_w = r.vector(n.final_w, W);
    w->final_b = r.vector(n.final_b, W);
    w->projection = n.hugging_face ? r.matrix(n.projection, D, W) : RowMatrix(r.matrix(n.projection, W, D).transpose());
    for (int i = 0; i < c.layers; ++i) {
        const std::string p = n.layer_prefix + std::to_string(i) + ".";
        Weights::Layer L;
        if (!n.hugging_face) {
            L.ln1_w = r.vector(p + "ln_1.weight", W);
            L.ln1_b = r.vector(p + "ln_1.bias", W);
            L.ln2_w = r.vector(p + "ln_2.weight", W);
            L.ln2_b = r.vector(p + "ln_2.bias", W);
            L.in_w = r.matrix(p + "attn.in_proj_weight", 3 * W, W);
            L.in_b = r.vector(p + "attn.in_proj_bias", 3 * W);
            L.out_w = r.matrix(p + "attn.out_proj.weight", W, W);
            L.out_b = r.vector(p + "attn.out_proj.bias", W);
            L.fc_w = r.matrix(p + "mlp.c_fc.weight", M, W);
            L.fc_b = r.vector(p + "mlp.c_fc.bias", M);
            L.proj_w = r.matrix(p + "mlp.c_proj.weight", W, M);
            L.proj_b = r.vector(p + "mlp.c_proj.bias", W);
        } else {
            L.ln1_w = r.vector(p + "layer_norm1.weight", W);
            L.ln1_b = r.vector(p + "layer_norm1.bias", W);
            L.ln2_w = r.vector(p + "layer_norm2.weight", W);
            L.ln2_b = r.vector(p + "layer_norm2.bias", W);
            L.in_w.resize(3 * W, W);
            L.in_b.resize(3 * W);
            const char* qkv[3] = {"q_proj", "k_proj", "v_proj"};  // stacked as OpenCLIP's in_proj
            for (int k = 0; k < 3; ++k) {
                L.in_w.middleRows(k * W, W) = r.matrix(p + "self_attn." + qkv[k] + ".weight", W, W);
                L.in_b.segment(k * W, W) = r.vector(p + "self_attn." + qkv[k] + ".bias", W);
            }
            L.out_w = r.matrix(p + "self_attn.out_proj.weight", W, W);
            L.out_b = r.vector(p + "self_attn.out_proj.bias", W);
            L.fc_w = r.matrix(p + "mlp.fc1.weight", M, W);
            L.fc_b = r.vector(p + "mlp.fc1.bias", M);
            L.proj_w = r.matrix(p + "mlp.fc2.weight", W, M);
            L.proj_b = r.vector(p + "mlp.fc2.bias", W);
        }
        w->layers.push_back(std::move(L));
    }

    ClipTextModel m;
    m.m_weights = std::move(w);
    if (!options.merges_path.empty()) {
        m.m_tokenizer = std::make_shared<const ClipTokenizer>(ClipTokenizer::from_file(options.merges_path));
    } else if (const auto merges = f.metadata().find("bpe_merges"); merges != f.metadata().end()) {
        m.m_tokenizer = std::make_shared<const ClipTokenizer>(ClipTokenizer::from_text(merges->second, src + " (__metadata__ 'bpe_merges')"));
    }
    return m;
}

ClipTextModel ClipTextModel::with_random_weights(const ClipTextConfig& config, uint64_t seed) {
    check_config(config, "CLIP text model", Status::invalid_argument);
    auto w = std::make_shared<Weights>();
    w->config = config;
    w->layout = "open_clip";
    w->source = "random";
    const int64_t W = config.width, M = config.mlp_width;
    uint64_t state = synth::splitmix64(seed);  // a counter stream from a scrambled start
    // Uniform values of standard deviation `std` (splitmix64: fast for the 63M values of ViT-B).
    auto fill = [&](auto& m, int64_t rows, int64_t cols, float std) {
        m.resize(rows, cols);
        const float a = std * 1.7320508f;
        for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = a * float(2.0 * synth::to_unit_double(synth::splitmix64(state++)) - 1.0);
    };
    auto ones = [](RowVector& v, int64_t n) { v = RowVector::Ones(n); };
    const float s = 1.0f / std::sqrt(float(W));
    fill(w->token_embedding, config.vocab_size, W, 0.02f);
    fill(w->positional_embedding, config.context_length, W, 0.01f);
    for (int i = 0; i < config.layers; ++i) {
        Weights::Layer L;
        ones(L.ln1_w, W);
        fill(L.ln1_b, 1, W, 0.01f);
        ones(L.ln2_w, W);
        fill(L.ln2_b, 1, W, 0.01f);
        fill(L.in_w, 3 * W, W, s);
        fill(L.in_b, 1, 3 * W, 0.01f);
        fill(L.out_w, W, W, s);
        fill(L.out_b, 1, W, 0.01f);
        fill(L.fc_w, M, W, s);
        fill(L.fc_b, 1, M, 0.01f);
        fill(L.proj_w, W, M, 1.0f / std::sqrt(float(M)));
        fill(L.proj_b, 1, W, 0.01f);
        w->layers.push_back(std::move(L));
    }
    ones(w->final_w, W);
    fill(w->final_b, 1, W, 0.01f);
    fill(w->projection, config.output_dim, W, s);
    ClipTextModel m;
    m.m_weights = std::move(w);
    return m;
}

const ClipTextConfig& ClipTextModel::config() const { return m_weights->config; }
const std::string& ClipTextModel::layout() const { return m_weights->layout; }
const std::string& ClipTextModel::source() const { return m_weights->source; }
const std::string& ClipTextModel::model_name() const { return m_weights->model_name; }
const std::string& ClipTextModel::pretrained() const { return m_weights->pretrained; }
bool ClipTextModel::has_tokenizer() const { return m_tokenizer != nullptr; }
void ClipTextModel::set_tokenizer(ClipTokenizer tokenizer) { m_tokenizer = std::make_shared<const ClipTokenizer>(std::move(tokenizer)); }

const ClipTokenizer& ClipTextModel::tokenizer() const {
    if (!m_tokenizer)
        throw Error(Status::not_found, fmt::format("{}: the CLIP text model has no tokenizer: the file carries no BPE merges (__metadata__ "
                                                   "'bpe_merges') and none were given (ClipTextModelOptions::merges_path)",
                                                   m_weights->source));
    return *m_tokenizer;
}

std::vector<float> ClipTextModel::embed_tokens(const std::vector<int32_t>& ids) const {
    const Weights& w = *m_weights;
    const ClipTextConfig& c = w.config;
    if (ids.empty() || ids.size() > size_t(c.context_length))
        throw Error(Status::invalid_argument, fmt::format("CLIP text model: {} token ids, expected 1 to {}", ids.size(), c.context_length));
    for (int32_t id : ids)
        if (id < 0 || id >= c.vocab_size) throw Error(Status::invalid_argument, fmt::format("CLIP text model: token id {} is outside [0, {})", id, c.vocab_size));
    // Pooled at the first largest id (the end token); later rows cannot reach it through the
    // causal mask, and OpenCLIP's zero padding after it does not matter either.
    const Eigen::Index pool = std::max_element(ids.begin(), ids.end()) - ids.begin();
    const Eigen::Index n = pool + 1, W = c.width, hd = W / c.heads;
    const float scale = 1.0f / std::sqrt(float(hd));

    RowMatrix x(n, W), h, qkv, attn, scores, mlp, y;
    for (Eigen::Index t = 0; t < n; ++t) x.row(t) = w.token_embedding.row(ids[size_t(t)]) + w.positional_embedding.row(t);
    for (size_t li = 0; li < w.layers.size(); ++li) {
        const Weights::Layer& L = w.layers[li];
        // The last layer only needs its output at the pooled row; keys and values still cover all rows.
        const Eigen::Index q0 = li + 1 == w.layers.size() ? n - 1 : 0, nq = n - q0;
        layer_norm(x, L.ln1_w, L.ln1_b, h);
        linear(h, L.in_w, L.in_b, qkv);
        attn.resize(nq, W);
        for (int head = 0; head < c.heads; ++head) {
            const auto q = qkv.block(q0, head * hd, nq, hd);
            const auto k = qkv.block(0, W + head * hd, n, hd);
            const auto v = qkv.block(0, 2 * W + head * hd, n, hd);
            scores.noalias() = (q * k.transpose()) * scale;
            for (Eigen::Index i = 0; i < nq; ++i) {  // causal softmax: query q0 + i sees keys 0..q0 + i
                const Eigen::Index visible = q0 + i + 1;
                auto row = scores.row(i);
                const float mx = row.head(visible).maxCoeff();
                row.head(visible) = (row.head(visible).array() - mx).exp();
                row.head(visible) /= row.head(visible).sum();
                row.tail(n - visible).setZero();
            }
            attn.middleCols(head * hd, hd).noalias() = scores * v;
        }
        auto xq = x.bottomRows(nq);
        linear(attn, L.out_w, L.out_b, y);
        xq += y;
        layer_norm(xq, L.ln2_w, L.ln2_b, h);
        linear(h, L.fc_w, L.fc_b, mlp);
        activate(mlp, c.activation);
        linear(mlp, L.proj_w, L.proj_b, y);
        xq += y;
    }
    RowMatrix last = x.row(n - 1), normed;
    layer_norm(last, w.final_w, w.final_b, normed);
    const Eigen::VectorXf out = w.projection * normed.row(0).transpose();
    return std::vector<float>(out.data(), out.data() + out.size());
}

std::vector<float> ClipTextModel::encode(const std::string& text) const {
    return embed_tokens(tokenizer().tokenize(text, m_weights->config.context_length));
}

std::vector<float> ClipTextModel::encode_normalized(const std::string& text) const {
    std::vector<float> e = encode(text);
    double n2 = 0;
    for (float v : e) n2 += double(v) * v;
    if (!(n2 > 0) || !std::isfinite(n2))
        throw Error(Status::format_error, fmt::format("{}: the CLIP text model gave a zero or non-finite embedding for '{}'", m_weights->source, text));
    const float inv = float(1.0 / std::sqrt(n2));
    for (float& v : e) v *= inv;
    return e;
}

namespace {

class ClipTextEncoder final : public TextEncoder {
public:
    explicit ClipTextEncoder(ClipTextModel model) : m_model(std::move(model)) {
        (void)m_model.tokenizer();  // fails now, naming the file, rather than at the first query
        m_name = fmt::format("CLIP {} (native, {})", m_model.model_name().empty() ? std::string("text encoder") : m_model.model_name(),
                             m_model.source());
    }
    std::vector<float> encode(const std::string& text) const override { return m_model.encode_normalized(text); }
    int dim() const override { return m_model.config().output_dim; }
    std::string name() const override { return m_name; }

private:
    ClipTextModel m_model;
    std::string m_name;
};

}  // namespace

std::unique_ptr<TextEncoder> make_clip_text_encoder(const std::string& path, const ClipTextModelOptions& options) {
    return make_clip_text_encoder(ClipTextModel::load(path, options));
}

std::unique_ptr<TextEncoder> make_clip_text_encoder(ClipTextModel model) { return std::make_unique<ClipTextEncoder>(std::move(model)); }

}  // namespace langsvr
