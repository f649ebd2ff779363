// SPDX-License-Identifier: Apache-2.0
/// @file clip_text_model.h
/// @brief CLIP's text transformer in C++ (no Python at run time), and a TextEncoder over it.
///
/// token + positional embedding -> `layers` pre-LayerNorm residual blocks (causal multi-head
/// self-attention, MLP with GELU or QuickGELU) -> final LayerNorm -> the row at the end token
/// (the largest id) -> times the text projection. Weights come from a safetensors file with
/// OpenCLIP names (what scripts/convert_clip_weights.py writes) or Hugging Face
/// CLIPTextModelWithProjection names; docs/clip.md describes both and the metadata keys.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "langsvr/language/clip_tokenizer.h"
#include "langsvr/language/text_encoder.h"

namespace langsvr {

class SafetensorsFile;

enum class ClipActivation {
    unspecified,  ///< not known: loading fails unless the file's metadata names one
    gelu,         ///< x * Phi(x), exact (erf): OpenCLIP's LAION-trained models
    quick_gelu,   ///< x * sigmoid(1.702 x): OpenAI's original weights
};
/// "gelu", "quick_gelu", "unspecified".
const char* clip_activation_name(ClipActivation a);

/// The shape of a text tower. Loading reads it from the file.
struct ClipTextConfig {
    int width = 512;  ///< W, the residual stream
    int heads = 8;
    int layers = 12;
    int mlp_width = 2048;
    int context_length = 77;  ///< rows of the positional embedding
    int output_dim = 512;     ///< D, the projected embedding
    int vocab_size = 49408;
    ClipActivation activation = ClipActivation::gelu;
};

/// What the file may not say. The file's `__metadata__` wins where it has the value; a caller's
/// value that disagrees with it is an Error(invalid_argument).
struct ClipTextModelOptions {
    /// Attention heads when the metadata has no "heads"; 0 means width / 64 (OpenCLIP's rule for
    /// its text towers: 8 for ViT-B, 12 for ViT-L).
    int heads = 0;
    /// Activation when the metadata has no "activation"; without either, loading fails.
    ClipActivation activation = ClipActivation::unspecified;
    /// Merge list (bpe_simple_vocab_16e6.txt.gz, or a plain-text list) for the tokenizer. When
    /// empty, the metadata's "bpe_merges" text is used if present; else the model has no tokenizer
    /// (embed_tokens works, encode does not).
    std::string merges_path;
};

class ClipTextModel {
public:
    /// Loads a text tower from a safetensors file (F32, F16 or BF16 weights, upcast to float).
    /// Error(io_error) if unreadable; Error(format_error) naming the tensor and the file for a
    /// missing, misshaped or non-finite tensor, or bad metadata; Error(invalid_argument) when the
    /// heads or activation are not known or conflict with the metadata.
    static ClipTextModel load(const std::string& path, const ClipTextModelOptions& options = {});
    static ClipTextModel load(const SafetensorsFile& file, const ClipTextModelOptions& options = {});
    /// A model of the given shape with seeded random weights (benchmarks and tests), no tokenizer.
    static ClipTextModel with_random_weights(const ClipTextConfig& config, uint64_t seed);

    const ClipTextConfig& config() const;
    /// "open_clip" or "hugging_face": the parameter names the file used.
    const std::string& layout() const;
    /// The file it came from ("random" for with_random_weights).
    const std::string& source() const;
    /// The metadata's "model" (e.g. "ViT-B-16") and "pretrained" (e.g. "laion2b_s34b_b88k"), else "".
    const std::string& model_name() const;
    const std::string& pretrained() const;

    bool has_tokenizer() const;
    /// Error(not_found) when the model has none.
    const ClipTokenizer& tokenizer() const;
    void set_tokenizer(ClipTokenizer tokenizer);

    /// The pooled, projected embedding (D floats, not normalized) of token ids as
    /// ClipTokenizer::tokenize gives them: 1..context_length ids, each in [0, vocab_size). Only
    /// positions up to the end token are computed: with the causal mask, later ones cannot change
    /// it. Error(invalid_argument) for bad ids. Thread-safe.
    std::vector<float> embed_tokens(const std::vector<int32_t>& ids) const;
    /// embed_tokens(tokenizer().tokenize(text, context_length)).
    std::vector<float> encode(const std::string& text) const;
    /// encode(text) scaled to unit length (what CLIP compares by cosine). Error(format_error)
    /// if the embedding is zero or not finite.
    std::vector<float> encode_normalized(const std::string& text) const;

    struct Weights;  // defined in the .cpp

private:
    ClipTextModel() = default;  // only load() and with_random_weights() make one
    std::shared_ptr<const Weights> m_weights;  ///< immutable, shared by copies
    std::shared_ptr<const ClipTokenizer> m_tokenizer;
};

/// A TextEncoder (unit embeddings) over ClipTextModel::load(path, options). The model must get a
/// tokenizer: from the file's "bpe_merges" metadata or options.merges_path, else
/// Error(not_found). name() is "CLIP <model> (native, <path>)".
std::unique_ptr<TextEncoder> make_clip_text_encoder(const std::string& path, const ClipTextModelOptions& options = {});
/// The same over a model already loaded (it must have a tokenizer).
std::unique_ptr<TextEncoder> make_clip_text_encoder(ClipTextModel model);

}  // namespace langsvr
