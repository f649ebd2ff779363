// SPDX-License-Identifier: Apache-2.0
// The CLIP text transformer: the shared reference towers against OpenCLIP's float64 embeddings,
// the Hugging Face layout against the OpenCLIP one, random towers against a plain double-precision
// forward pass over the full zero-padded context, and errors naming the tensor and the file.
#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <functional>
#include <map>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "clip_fixtures.h"
#include "langsvr/common.h"
#include "langsvr/io/safetensors.h"
#include "langsvr/language/clip_text_model.h"

using namespace langsvr;

namespace {

std::filesystem::path reference_file(const std::string& name) { return test::clip_dir() / "reference" / name; }

ClipActivation activation_of(const std::string& s) { return s == "quick_gelu" ? ClipActivation::quick_gelu : ClipActivation::gelu; }

ClipTextModelOptions options(int heads, ClipActivation activation = ClipActivation::unspecified) {
    ClipTextModelOptions o;
    o.heads = heads;
    o.activation = activation;
    return o;
}

// A small random tower with OpenCLIP names, and a direct double-precision forward pass over it.
struct RandomTower {
    int W = 16, heads = 2, layers = 2, M = 40, C = 12, D = 6, V = 60;
    ClipActivation activation = ClipActivation::gelu;
    std::map<std::string, std::vector<float>> t;
    std::map<std::string, std::vector<int64_t>> shape;

    explicit RandomTower(uint64_t seed, ClipActivation a = ClipActivation::gelu) : activation(a) {
        std::mt19937_64 rng(seed);
        std::normal_distribution<float> g(0.0f, 0.3f);
        auto add = [&](const std::string& name, std::vector<int64_t> s, float offset = 0.0f) {
            size_t n = 1;
            for (int64_t d : s) n *= size_t(d);
            std::vector<float> v(n);
            for (float& x : v) x = offset + g(rng);
            t[name] = v;
            shape[name] = s;
        };
        add("token_embedding.weight", {V, W});
        add("positional_embedding", {C, W});
        for (int i = 0; i < layers; ++i) {
            const std::string p = "transformer.resblocks." + std::to_string(i) + ".";
            add(p + "ln_1.weight", {W}, 1.0f);
            add(p + "ln_1.bias", {W});
            add(p + "attn.in_proj_weight", {3 * W, W});
            add(p + "attn.in_proj_bias", {3 * W});
            add(p + "attn.out_proj.weight", {W, W});
            add(p + "attn.out_proj.bias", {W});
            add(p + "ln_2.weight", {W}, 1.0f);
            add(p + "ln_2.bias", {W});
            add(p + "mlp.c_fc.weight", {M, W});
            add(p + "mlp.c_fc.bias", {M});
            add(p + "mlp.c_proj.weight", {W, M});
            add(p + "mlp.c_proj.bias", {W});
        }
        add("ln_final.weight", {W}, 1.0f);
        add("ln_final.bias", {W});
        add("text_projection", {W, D});
    }

    std::vector<SafetensorsWriteTensor> tensors(const std::string& dtype = "F32") const {
        std::vector<SafetensorsWriteTensor> out;
        for (const auto& [name, v] : t) out.push_back({name, shape.at(name), v, dtype});
        return out;
    }
    std::map<std::string, std::string> metadata() const {
        return {{"heads", std::to_string(heads)}, {"activation", clip_activation_name(activation)}};
    }
    ClipTextModel model(const std::string& dtype = "F32") const {
        return ClipTextModel::load(SafetensorsFile::from_bytes(encode_safetensors(tensors(dtype), metadata()), "random.safetensors"));
    }

    // OpenCLIP's computation as written: all C positions (ids zero-padded), the causal mask, the
    // row at argmax(ids). `weights` may be the rounded values of a half-precision file.
    std::vector<double> forward(std::vector<int32_t> ids, const std::map<std::string, std::vector<float>>& w) const {
        const size_t pool = size_t(std::max_element(ids.begin(), ids.end()) - ids.begin());
        ids.resize(size_t(C), 0);
        using Mat = std::vector<std::vector<double>>;
        auto linear = [&](const Mat& x, const std::string& name, int out, int in) {
            Mat y(x.size(), std::vector<double>(size_t(out)));
            const auto& wt = w.at(name + "weight");
            const auto& b = w.at(name + "bias");
            for (size_t r = 0; r < x.size(); ++r)
                for (int o = 0; o < out; ++o) {
                    double s = b[size_t(o)];
                    for (int i = 0; i < in; ++i) s += double(wt[size_t(o * in + i)]) * x[r][size_t(i)];
                    y[r][size_t(o)] = s;
                }
            return y;
        };
        auto ln = [&](const Mat& x, const std::string& name) {
            Mat y = x;
            for (auto& row : y) {
                double mean = 0, var = 0;
                for (double v : row) mean += v;
                mean /= double(row.size());
                for (double v : row) var += (v - mean) * (v - mean);
                var /= double(row.size());
                for (size_t i = 0; i < row.size(); ++i)
                    row[i] = (row[i] - mean) / std::sqrt(var + 1e-5) * w.at(name + "weight")[i] + w.at(name + "bias")[i];
            }
            return y;
        };
        Mat x(static_cast<size_t>(C), std::vector<double>(static_cast<size_t>(W)));
        for (int p = 0; p < C; ++p)
            for (int i = 0; i < W; ++i)
                x[size_t(p)][size_t(i)] = w.at("token_embedding.weight")[size_t(ids[size_t(p)] * W + i)] + w.at("positional_embedding")[size_t(p * W + i)];
        const int hd = W / heads;
        for (int l = 0; l < layers; ++l) {
            const std::string p = "transformer.resblocks." + std::to_string(l) + ".";
            std::map<std::string, std::vector<float>> in_proj = {{"weight", w.at(p + "attn.in_proj_weight")}, {"bias", w.at(p + "attn.in_proj_bias")}};
            const Mat h = ln(x, p + "ln_1.");
            Mat qkv(size_t(C), std::vector<double>(size_t(3 * W)));
            for (int r = 0; r < C; ++r)
                for (int o = 0; o < 3 * W; ++o) {
                    double s = in_proj["bias"][size_t(o)];
                    for (int i = 0; i < W; ++i) s += double(in_proj["weight"][size_t(o * W + i)]) * h[size_t(r)][size_t(i)];
                    qkv[size_t(r)][size_t(o)] = s;
                }
            Mat att(size_t(C), std::vector<double>(size_t(W), 0.0));
            for (int hh = 0; hh < heads; ++hh)
                for (int q = 0; q < C; ++q) {
                    std::vector<double> s(size_t(C), -INFINITY);
                    double mx = -INFINITY;
                    for (int k = 0; k <= q; ++k) {
                        double d = 0;
                        for (int i = 0; i < hd; ++i) d += qkv[size_t(q)][size_t(hh * hd + i)] * qkv[size_t(k)][size_t(W + hh * hd + i)];
                        s[size_t(k)] = d / std::sqrt(double(hd));
                        mx = std::max(mx, s[size_t(k)]);
                    }
                    double z = 0;
                    for (int k = 0; k <= q; ++k) z += std::exp(s[size_t(k)] - mx);
                    for (int k = 0; k <= q; ++k)
                        for (int i = 0; i < hd; ++i) att[size_t(q)][size_t(hh * hd + i)] += std::exp(s[size_t(k)] - mx) / z * qkv[size_t(k)][size_t(2 * W + hh * hd + i)];
                }
            const Mat a = linear(att, p + "attn.out_proj.", W, W);
            for (int r = 0; r < C; ++r)
                for (int i = 0; i < W; ++i) x[size_t(r)][size_t(i)] += a[size_t(r)][size_t(i)];
            Mat f = linear(ln(x, p + "ln_2."), p + "mlp.c_fc.", M, W);
            for (auto& row : f)
                for (double& v : row)
                    v = activation == ClipActivation::quick_gelu ? v / (1.0 + std::exp(-1.702 * v)) : 0.5 * v * (1.0 + std::erf(v / std::sqrt(2.0)));
            const Mat m = linear(f, p + "mlp.c_proj.", W, M);
            for (int r = 0; r < C; ++r)
                for (int i = 0; i < W; ++i) x[size_t(r)][size_t(i)] += m[size_t(r)][size_t(i)];
        }
        const Mat y = ln(x, "ln_final.");
        std::vector<double> out(size_t(D), 0.0);
        for (int d = 0; d < D; ++d)
            for (int i = 0; i < W; ++i) out[size_t(d)] += y[pool][size_t(i)] * w.at("text_projection")[size_t(i * D + d)];
        return out;
    }
    std::vector<double> forward(const std::vector<int32_t>& ids) const { return forward(ids, t); }
};

// The same tower with Hugging Face CLIPTextModelWithProjection names.
std::vector<SafetensorsWriteTensor> to_hugging_face(const std::map<std::string, std::vector<float>>& t,
                                                    const std::map<std::string, std::vector<int64_t>>& shape, int layers, const std::string& dtype) {
    std::vector<SafetensorsWriteTensor> out;
    auto put = [&](const std::string& name, std::vector<int64_t> s, std::vector<float> v) { out.push_back({name, std::move(s), std::move(v), dtype}); };
    const int64_t W = shape.at("positional_embedding")[1];
    put("text_model.embeddings.token_embedding.weight", shape.at("token_embedding.weight"), t.at("token_embedding.weight"));
    put("text_model.embeddings.position_embedding.weight", shape.at("positional_embedding"), t.at("positional_embedding"));
    for (int i = 0; i < layers; ++i) {
        const std::string o = "transformer.resblocks." + std::to_string(i) + ".", h = "text_model.encoder.layers." + std::to_string(i) + ".";
        const auto& in_w = t.at(o + "attn.in_proj_weight");
        const auto& in_b = t.at(o + "attn.in_proj_bias");
        const char* qkv[3] = {"q_proj", "k_proj", "v_proj"};
        for (int k = 0; k < 3; ++k) {
            put(h + "self_attn." + qkv[k] + ".weight", {W, W}, std::vector<float>(in_w.begin() + k * W * W, in_w.begin() + (k + 1) * W * W));
            put(h + "self_attn." + qkv[k] + ".bias", {W}, std::vector<float>(in_b.begin() + k * W, in_b.begin() + (k + 1) * W));
        }
        const std::pair<const char*, const char*> same[] = {
            {"attn.out_proj.weight", "self_attn.out_proj.weight"}, {"attn.out_proj.bias", "self_attn.out_proj.bias"},
            {"ln_1.weight", "layer_norm1.weight"}, {"ln_1.bias", "layer_norm1.bias"}, {"ln_2.weight", "layer_norm2.weight"},
            {"ln_2.bias", "layer_norm2.bias"}, {"mlp.c_fc.weight", "mlp.fc1.weight"}, {"mlp.c_fc.bias", "mlp.fc1.bias"},
            {"mlp.c_proj.weight", "mlp.fc2.weight"}, {"mlp.c_proj.bias", "mlp.fc2.bias"}};
        for (const auto& [a, b] : same) put(h + b, shape.at(o + a), t.at(o + a));
    }
    put("text_model.final_layer_norm.weight", shape.at("ln_final.weight"), t.at("ln_final.weight"));
    put("text_model.final_layer_norm.bias", shape.at("ln_final.bias"), t.at("ln_final.bias"));
    const auto& p = t.at("text_projection");  // [W, D] -> nn.Linear's [D, W]
    const int64_t D = shape.at("text_projection")[1];
    std::vector<float> pt(p.size());
    for (int64_t i = 0; i < W; ++i)
        for (int64_t d = 0; d < D; ++d) pt[size_t(d * W + i)] = p[size_t(i * D + d)];
    put("text_projection.weight", {D, W}, pt);
    put("text_model.embeddings.position_ids", {1, shape.at("positional_embedding")[0]},
        std::vector<float>(size_t(shape.at("positional_embedding")[0]), 0.0f));  // a buffer HF files carry; ignored
    return out;
}

// A tower file's tensors as a name -> values map (upcast), with shapes.
void read_all(const SafetensorsFile& f, std::map<std::string, std::vector<float>>& t, std::map<std::string, std::vector<int64_t>>& shape) {
    for (const auto& info : f.tensors()) {
        t[info.name] = f.read_floats(info.name);
        shape[info.name] = info.shape;
    }
}

std::vector<int32_t> random_ids(std::mt19937_64& rng, int vocab, int max_len) {
    const int n = 1 + int(rng() % uint64_t(max_len));
    std::vector<int32_t> ids(static_cast<size_t>(n));
    for (auto& id : ids) id = int32_t(rng() % uint64_t(vocab - 1));
    ids[rng() % ids.size()] = vocab - 1;  // the "end token": the largest id, anywhere
    return ids;
}

}  // namespace

TEST_CASE("clip text model: both reference towers match OpenCLIP's float64 embeddings (relative error <= 1e-4)") {
    const nlohmann::json* ref = test::clip_reference_or_skip();
    const ClipTokenizer* tok = test::clip_tokenizer_or_skip();
    if (!ref || !tok) return;
    for (const auto& item : (*ref)["models"].items()) {
        // Not a structured binding: clang 14 cannot capture one in INFO's lambda.
        const std::string key = item.key();
        const nlohmann::json& m = item.value();
        INFO("model " << key);
        ClipTextModelOptions o;
        o.heads = m["heads"];  // the files' metadata does not say (width 32 is not 64 per head)
        o.activation = activation_of(m["activation"]);
        ClipTextModel model = ClipTextModel::load(reference_file(m["file"]).string(), o);
        CHECK(model.layout() == "open_clip");
        CHECK(model.config().width == m["width"].get<int>());
        CHECK(model.config().layers == m["layers"].get<int>());
        CHECK(model.config().output_dim == m["output_dim"].get<int>());
        CHECK(model.config().heads == 4);
        CHECK(model.config().mlp_width == 128);
        CHECK(model.config().context_length == 77);
        CHECK(model.config().vocab_size == 49408);
        CHECK(!model.has_tokenizer());
        model.set_tokenizer(*tok);
        const auto& embeddings = m["embeddings_float64_from_stored_weights"];
        const auto& strings = (*ref)["strings"];
        REQUIRE(embeddings.size() == strings.size());
        double worst = 0;
        for (size_t i = 0; i < strings.size(); ++i) {
            const std::vector<double> expected = embeddings[i].get<std::vector<double>>();
            const std::vector<float> got = model.embed_tokens(strings[i]["ids"].get<std::vector<int32_t>>());
            const double err = test::relative_error(got, expected);
            worst = std::max(worst, err);
            INFO("text '" << strings[i]["text"].get<std::string>() << "'");
            CHECK(err <= 1e-4);
            CHECK(model.encode(strings[i]["text"]) == got);  // the tokenizer gives the same ids
        }
        MESSAGE(key << ": worst relative error " << worst);
    }
}

TEST_CASE("clip text model: the reference files name no heads or activation, so loading asks for them") {
    if (test::clip_dir().empty()) {
        MESSAGE("skipped: no CLIP data under LANGSVR_SHARED_DIR");
        return;
    }
    const std::string path = reference_file("tiny_gelu_fp32.safetensors").string();
    ClipTextModelOptions o;
    o.activation = ClipActivation::gelu;
    LANGSVR_CHECK_ERROR_CONTAINS(ClipTextModel::load(path, o), "ClipTextModelOptions::heads");
    o.heads = 4;
    o.activation = ClipActivation::unspecified;
    LANGSVR_CHECK_ERROR_CONTAINS(ClipTextModel::load(path, o), "ClipTextModelOptions::activation");
    o.heads = 3;  // 32 is not divisible by 3
    o.activation = ClipActivation::gelu;
    LANGSVR_CHECK_ERROR_CONTAINS(ClipTextModel::load(path, o), "not divisible by 3 heads");
    LANGSVR_CHECK_ERROR_CONTAINS(make_clip_text_encoder(path, options(4, ClipActivation::gelu)), "no tokenizer");
}

TEST_CASE("clip text model: a Hugging Face copy of a reference tower (F32 and F16) gives the same embeddings") {
    const nlohmann::json* ref = test::clip_reference_or_skip();
    if (!ref) return;
    for (const char* file : {"tiny_gelu_fp32.safetensors", "tiny_quickgelu_fp16.safetensors"}) {
        INFO(file);
        const SafetensorsFile src = SafetensorsFile::open(reference_file(file).string());
        std::map<std::string, std::vector<float>> t;
        std::map<std::string, std::vector<int64_t>> shape;
        read_all(src, t, shape);
        const std::string dtype = src.at("positional_embedding").dtype;  // F16 values are exact in F16 again
        test::TempDir dir;
        const std::string hf = dir.file("hf.safetensors");
        write_safetensors(hf, to_hugging_face(t, shape, 2, dtype), {{"format", "pt"}});
        const bool quick = std::string(file).find("quick") != std::string::npos;
        const ClipTextModelOptions o = options(4, quick ? ClipActivation::quick_gelu : ClipActivation::gelu);
        const ClipTextModel a = ClipTextModel::load(src, o);
        const ClipTextModel b = ClipTextModel::load(hf, o);
        CHECK(b.layout() == "hugging_face");
        for (const auto& s : (*ref)["strings"]) {
            const auto ids = s["ids"].get<std::vector<int32_t>>();
            CHECK(a.embed_tokens(ids) == b.embed_tokens(ids));
        }
    }
}

TEST_CASE("clip text model: a converted file (metadata with heads, activation and merges) is a TextEncoder on its own") {
    const nlohmann::json* ref = test::clip_reference_or_skip();
    if (!ref || test::clip_dir().empty()) return;
    const SafetensorsFile src = SafetensorsFile::open(reference_file("tiny_quickgelu_fp16.safetensors").string());
    std::vector<SafetensorsWriteTensor> tensors;
    for (const auto& info : src.tensors()) tensors.push_back({info.name, info.shape, src.read_floats(info.name), "F16"});
    // scripts/convert_clip_weights.py's keys, and the merge list as it stores it: the version line
    // and the merges CLIP uses.
    test::TempDir dir;
    const std::string path = dir.file("clip.safetensors");
    write_safetensors(path, tensors,
                      {{"format", "pt"}, {"langsvr_format", "clip_text"}, {"model", "tiny-test"}, {"pretrained", "seeded"}, {"heads", "4"}, {"activation", "quick_gelu"},
                       {"bpe_merges", test::clip_merges_text(ClipTokenizer::kNumMerges)}});
    CHECK(ClipTextModel::load(path).pretrained() == "seeded");
    const auto enc = make_clip_text_encoder(path);
    CHECK(enc->dim() == 16);
    CHECK(enc->name().find("CLIP tiny-test (native, ") == 0);
    const auto& m = (*ref)["models"]["tiny_quickgelu_fp16"];
    for (size_t i = 0; i < (*ref)["strings"].size(); ++i) {
        const std::vector<float> e = enc->encode((*ref)["strings"][i]["text"]);
        std::vector<double> expected = m["embeddings_float64_from_stored_weights"][i].get<std::vector<double>>();
        double n2 = 0;
        for (double v : expected) n2 += v * v;
        for (double& v : expected) v /= std::sqrt(n2);
        CHECK(test::relative_error(e, expected) <= 1e-4);
    }
    // The caller's heads or activation must agree with the file's.
    LANGSVR_CHECK_ERROR_CONTAINS(ClipTextModel::load(path, options(2)), "the file says 4 attention heads");
    LANGSVR_CHECK_ERROR_CONTAINS(ClipTextModel::load(path, options(0, ClipActivation::gelu)), "the file says activation quick_gelu");
}

TEST_CASE("clip text model: random towers match a plain double-precision pass over the zero-padded context") {
    std::mt19937_64 rng(11);
    for (const ClipActivation a : {ClipActivation::gelu, ClipActivation::quick_gelu}) {
        const RandomTower tower(a == ClipActivation::gelu ? 1 : 2, a);
        const ClipTextModel model = tower.model();
        CHECK(model.config().width == tower.W);
        CHECK(model.config().heads == tower.heads);
        CHECK(model.config().mlp_width == tower.M);
        CHECK(model.config().context_length == tower.C);
        CHECK(model.config().vocab_size == tower.V);
        CHECK(model.config().activation == a);
        for (int trial = 0; trial < 40; ++trial) {
            const std::vector<int32_t> ids = random_ids(rng, tower.V, tower.C);
            INFO("trial " << trial << ", " << ids.size() << " ids");
            CHECK(test::relative_error(model.embed_tokens(ids), tower.forward(ids)) <= 1e-5);
        }
    }
}

TEST_CASE("clip text model: positions after the end token change nothing; the first largest id is pooled") {
    const RandomTower tower(3);
    const ClipTextModel model = tower.model();
    const std::vector<int32_t> ids = {5, 17, 3, 59};
    const std::vector<float> e = model.embed_tokens(ids);
    CHECK(model.embed_tokens({5, 17, 3, 59, 0, 0, 0}) == e);
    CHECK(model.embed_tokens({5, 17, 3, 59, 12, 40, 59}) == e);
    CHECK(model.embed_tokens({5, 17, 3, 58}) != e);
}

TEST_CASE("clip text model: F16 and BF16 files are upcast; the embedding follows the rounded weights") {
    const RandomTower tower(4);
    std::mt19937_64 rng(5);
    for (const char* dtype : {"F16", "BF16"}) {
        INFO(dtype);
        const ClipTextModel model = tower.model(dtype);
        std::map<std::string, std::vector<float>> rounded = tower.t;
        for (auto& [name, v] : rounded)
            for (float& x : v) x = std::string(dtype) == "F16" ? half_to_float(float_to_half(x)) : bfloat16_to_float(float_to_bfloat16(x));
        for (int trial = 0; trial < 10; ++trial) {
            const std::vector<int32_t> ids = random_ids(rng, tower.V, tower.C);
            CHECK(test::relative_error(model.embed_tokens(ids), tower.forward(ids, rounded)) <= 1e-5);
        }
    }
}

TEST_CASE("clip text model: a random tower in Hugging Face layout equals the OpenCLIP one") {
    const RandomTower tower(6, ClipActivation::quick_gelu);
    const ClipTextModel a = tower.model();
    const ClipTextModel b =
        ClipTextModel::load(SafetensorsFile::from_bytes(encode_safetensors(to_hugging_face(tower.t, tower.shape, tower.layers, "F32")), "hf.safetensors"),
                            options(2, ClipActivation::quick_gelu));
    CHECK(b.layout() == "hugging_face");
    std::mt19937_64 rng(9);
    for (int trial = 0; trial < 20; ++trial) {
        const std::vector<int32_t> ids = random_ids(rng, tower.V, tower.C);
        CHECK(a.embed_tokens(ids) == b.embed_tokens(ids));
    }
}

TEST_CASE("clip text model: missing, misshaped, non-float and non-finite tensors and bad metadata name the tensor and the file") {
    const RandomTower tower(7);
    auto load_with = [&](const std::function<void(std::vector<SafetensorsWriteTensor>&, std::map<std::string, std::string>&)>& edit) {
        std::vector<SafetensorsWriteTensor> t = tower.tensors();
        std::map<std::string, std::string> m = tower.metadata();
        edit(t, m);
        return ClipTextModel::load(SafetensorsFile::from_bytes(encode_safetensors(t, m), "edited.safetensors"));
    };
    auto find = [](std::vector<SafetensorsWriteTensor>& t, const std::string& name) -> SafetensorsWriteTensor& {
        for (auto& x : t)
            if (x.name == name) return x;
        FAIL("no tensor " << name);
        return t[0];
    };
    CHECK_NOTHROW(load_with([](auto&, auto&) {}));
    LANGSVR_CHECK_ERROR_CONTAINS(load_with([&](auto& t, auto&) { std::erase_if(t, [](const auto& x) { return x.name == "transformer.resblocks.1.mlp.c_proj.bias"; }); }),
                                 "edited.safetensors: missing tensor 'transformer.resblocks.1.mlp.c_proj.bias' (open_clip layout)");
    LANGSVR_CHECK_ERROR_CONTAINS(load_with([&](auto& t, auto&) {
                                     auto& x = find(t, "transformer.resblocks.0.attn.in_proj_weight");
                                     x.shape = {3 * 16 - 1, 16};
                                     x.values.resize(size_t(47 * 16));
                                 }),
                                 "edited.safetensors: tensor 'transformer.resblocks.0.attn.in_proj_weight' has shape [47, 16], expected [48, 16]");
    LANGSVR_CHECK_ERROR_CONTAINS(load_with([&](auto& t, auto&) { find(t, "ln_final.bias").values[3] = NAN; }),
                                 "edited.safetensors: tensor 'ln_final.bias' holds a non-finite value at 3");
    LANGSVR_CHECK_ERROR_CONTAINS(load_with([&](auto& t, auto&) { find(t, "text_projection").values[0] = INFINITY; }), "'text_projection' holds a non-finite");
    LANGSVR_CHECK_ERROR_CONTAINS(load_with([&](auto& t, auto&) { std::erase_if(t, [](const auto& x) { return x.name == "token_embedding.weight"; }); }),
                                 "edited.safetensors: not a CLIP text tower");
    LANGSVR_CHECK_ERROR_CONTAINS(load_with([&](auto& t, auto&) { t.push_back({"transformer.resblocks.x.ln_1.weight", {1}, {1.0f}, "F32"}); }),
                                 "'transformer.resblocks.x.ln_1.weight' has no valid layer index");
    LANGSVR_CHECK_ERROR_CONTAINS(load_with([&](auto& t, auto&) { t.push_back({"transformer.resblocks.3.ln_1.weight", {16}, std::vector<float>(16, 1.0f), "F32"}); }),
                                 "missing tensor 'transformer.resblocks.2.ln_1.weight'");  // a gap in the layer numbers
    LANGSVR_CHECK_ERROR_CONTAINS(load_with([&](auto&, auto& m) { m["heads"] = "two"; }), "edited.safetensors: __metadata__ 'heads' is 'two'");
    LANGSVR_CHECK_ERROR_CONTAINS(load_with([&](auto&, auto& m) { m["heads"] = "3"; }), "width 16 is not divisible by 3 heads");
    LANGSVR_CHECK_ERROR_CONTAINS(load_with([&](auto&, auto& m) { m["activation"] = "relu"; }), "__metadata__ 'activation' is 'relu'");

    // A non-float tensor: written by hand, since the writer only writes floats.
    std::vector<SafetensorsWriteTensor> t = tower.tensors();
    const std::vector<uint8_t> good = encode_safetensors(t, tower.metadata());
    std::vector<uint8_t> bytes = good;
    uint64_t n = 0;
    std::memcpy(&n, bytes.data(), 8);
    std::string header(reinterpret_cast<const char*>(bytes.data()) + 8, size_t(n));
    const size_t at = header.find("\"ln_final.bias\":{\"data_offsets\"");
    REQUIRE(at != std::string::npos);
    const size_t dt = header.find("\"F32\"", at);
    header.replace(dt, 5, "\"I32\"");
    std::memcpy(bytes.data() + 8, header.data(), header.size());
    LANGSVR_CHECK_ERROR_CONTAINS(ClipTextModel::load(SafetensorsFile::from_bytes(bytes, "ints.safetensors")),
                                 "ints.safetensors: tensor 'ln_final.bias' is I32, not a float type");
}

TEST_CASE("clip text model: bad token ids and a missing tokenizer are errors") {
    const RandomTower tower(8);
    const ClipTextModel model = tower.model();
    LANGSVR_CHECK_ERROR_CONTAINS(model.embed_tokens({}), "0 token ids");
    LANGSVR_CHECK_ERROR_CONTAINS(model.embed_tokens(std::vector<int32_t>(13, 1)), "13 token ids, expected 1 to 12");
    LANGSVR_CHECK_ERROR_CONTAINS(model.embed_tokens({1, 60}), "token id 60 is outside [0, 60)");
    LANGSVR_CHECK_ERROR_CONTAINS(model.embed_tokens({-1, 5}), "token id -1");
    LANGSVR_CHECK_ERROR_CONTAINS(model.encode("cat"), "random.safetensors: the CLIP text model has no tokenizer");
    LANGSVR_CHECK_ERROR_CONTAINS(make_clip_text_encoder(model), "no tokenizer");
    LANGSVR_CHECK_ERROR_CONTAINS(ClipTextModel::load("/nonexistent/model.safetensors"), "/nonexistent/model.safetensors");
    ClipTextConfig bad;
    bad.width = 30;
    bad.heads = 4;
    LANGSVR_CHECK_ERROR_CONTAINS(ClipTextModel::with_random_weights(bad, 1), "invalid CLIP text model shape");
}

TEST_CASE("clip text model: with_random_weights builds the requested shape, deterministically") {
    ClipTextConfig c;
    c.width = 64;
    c.heads = 2;
    c.layers = 2;
    c.mlp_width = 128;
    c.context_length = 10;
    c.output_dim = 8;
    c.vocab_size = 100;
    const ClipTextModel a = ClipTextModel::with_random_weights(c, 3), b = ClipTextModel::with_random_weights(c, 3);
    CHECK(a.config().width == 64);
    CHECK(a.source() == "random");
    const std::vector<float> e = a.embed_tokens({1, 2, 99});
    CHECK(e.size() == 8);
    CHECK(e == b.embed_tokens({1, 2, 99}));
    CHECK(e != ClipTextModel::with_random_weights(c, 4).embed_tokens({1, 2, 99}));
}

TEST_CASE("clip text model: concurrent encodings from several threads equal the serial ones") {
    const RandomTower tower(10);
    const ClipTextModel model = tower.model();
    std::mt19937_64 rng(12);
    std::vector<std::vector<int32_t>> inputs;
    std::vector<std::vector<float>> serial;
    for (int i = 0; i < 32; ++i) {
        inputs.push_back(random_ids(rng, tower.V, tower.C));
        serial.push_back(model.embed_tokens(inputs.back()));
    }
    std::vector<std::vector<std::vector<float>>> got(4, std::vector<std::vector<float>>(inputs.size()));
    std::vector<std::thread> threads;
    for (size_t t = 0; t < got.size(); ++t)
        threads.emplace_back([&, t] {
            for (size_t i = 0; i < inputs.size(); ++i) got[t][i] = model.embed_tokens(inputs[(i + t) % inputs.size()]);
        });
    for (auto& th : threads) th.join();
    for (size_t t = 0; t < got.size(); ++t)
        for (size_t i = 0; i < inputs.size(); ++i) CHECK(got[t][i] == serial[(i + t) % inputs.size()]);
}
