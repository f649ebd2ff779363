// SPDX-License-Identifier: Apache-2.0
/// @file text_encoder.h
/// @brief Text queries to embeddings: the interface and the choice of encoder for a scene.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "langsvr/dataset.h"

namespace langsvr {

class TextEncoder {
public:
    virtual ~TextEncoder() = default;
    /// Unit embedding of `text`, dim() floats. Throws Error on failure.
    virtual std::vector<float> encode(const std::string& text) const = 0;
    virtual int dim() const = 0;
    /// What it is, for messages ("lexicon (not CLIP)", "CLIP ViT-B-16").
    virtual std::string name() const = 0;
};

class ClipTextModel;

/// Where a caller's own encoder or CLIP weights come from.
struct TextEncoderSettings {
    /// A CLIP text model file (scripts/convert_clip_weights.py, docs/clip.md) for scenes trained
    /// on CLIP features; loaded on every make_text_encoder call unless clip_model is set.
    std::string clip_model_path;
    /// The same model already loaded (the C ABI loads it once per context): make_text_encoder
    /// then only wraps the shared weights.
    std::shared_ptr<const ClipTextModel> clip_model;
    /// Caller-supplied encoder (e.g. the C ABI's callback), used for every scene whose encoder
    /// is not the built-in lexicon. Writes `dim` floats, returns false on failure.
    std::function<bool(const std::string& text, float* out, size_t dim)> custom;
    int custom_dim = 0;
};

/// The encoder for a scene's text_encoder id: the lexicon encoder for procedural scenes, else the
/// custom encoder when one is set, else (CLIP scenes) the native CLIP encoder from clip_model or
/// clip_model_path. A CLIP scene with neither, or a scene naming no encoder, throws
/// Error(unsupported) saying what to configure.
std::unique_ptr<TextEncoder> make_text_encoder(const TextEncoderId& id, const TextEncoderSettings& settings);

}  // namespace langsvr
