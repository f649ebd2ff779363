// SPDX-License-Identifier: Apache-2.0
#include "langsvr/language/text_encoder.h"

#include <fmt/format.h>

#include <cmath>

#include "langsvr/language/clip_text_model.h"
#include "langsvr/synth/lexicon_encoder.h"

namespace langsvr {

namespace {

class LexiconEncoderAdapter final : public TextEncoder {
public:
    LexiconEncoderAdapter(int dim, uint64_t salt) : m_encoder(dim, salt) {}
    std::vector<float> encode(const std::string& text) const override { return m_encoder.encode(text); }
    int dim() const override { return m_encoder.dim(); }
    std::string name() const override { return "lexicon (the procedural scene's word-vector encoder, not CLIP)"; }

private:
    synth::LexiconTextEncoder m_encoder;
};

class CustomEncoder final : public TextEncoder {
public:
    explicit CustomEncoder(const TextEncoderSettings& s) : m_fn(s.custom), m_dim(s.custom_dim) {}
    std::vector<float> encode(const std::string& text) const override {
        std::vector<float> out(size_t(m_dim), 0.0f);
        if (!m_fn(text, out.data(), out.size()))
            throw Error(Status::invalid_argument, fmt::format("the caller's text encoder failed on '{}'", text));
        double n2 = 0;
        for (float v : out) {
            if (!std::isfinite(v)) throw Error(Status::invalid_argument, fmt::format("the caller's text encoder returned a non-finite value for '{}'", text));
            n2 += double(v) * v;
        }
        if (n2 <= 0) throw Error(Status::invalid_argument, fmt::format("the caller's text encoder returned a zero vector for '{}'", text));
        const float inv = float(1.0 / std::sqrt(n2));
        for (float& v : out) v *= inv;
        return out;
    }
    int dim() const override { return m_dim; }
    std::string name() const override { return "the caller's text encoder"; }

private:
    std::function<bool(const std::string&, float*, size_t)> m_fn;
    int m_dim;
};

}  // namespace

std::unique_ptr<TextEncoder> make_text_encoder(const TextEncoderId& id, const TextEncoderSettings& settings) {
    if (id.kind == "lexicon") return std::make_unique<LexiconEncoderAdapter>(id.dim > 0 ? id.dim : 512, id.salt);
    if (settings.custom && settings.custom_dim > 0) {
        if (id.dim > 0 && settings.custom_dim != id.dim)
            throw Error(Status::invalid_argument, fmt::format("the caller's text encoder gives {}-d embeddings, the scene's features are {}-d",
                                                             settings.custom_dim, id.dim));
        return std::make_unique<CustomEncoder>(settings);
    }
    if (id.kind == "clip") {
        if (!settings.clip_model && settings.clip_model_path.empty())
            throw Error(Status::unsupported,
                        fmt::format("this scene's features are CLIP {} embeddings: configure a CLIP text model file "
                                    "(langsvr_context_options.clip_model_path, made by scripts/convert_clip_weights.py) "
                                    "or a text encoder callback (langsvr_context_options.encode_text)",
                                    id.model.empty() ? std::string("ViT-B-16") : id.model));
        std::unique_ptr<TextEncoder> clip = settings.clip_model ? make_clip_text_encoder(*settings.clip_model)
                                                                : make_clip_text_encoder(settings.clip_model_path);
        if (id.dim > 0 && clip->dim() != id.dim)
            throw Error(Status::invalid_argument,
                        fmt::format("the CLIP text model {} gives {}-d embeddings, the scene's features are {}-d",
                                    settings.clip_model_path.empty() ? std::string("(preloaded)") : settings.clip_model_path,
                                    clip->dim(), id.dim));
        return clip;
    }
    throw Error(Status::unsupported,
                "this scene names no text encoder: pass a text encoder callback (langsvr_context_options.encode_text)");
}

}  // namespace langsvr
