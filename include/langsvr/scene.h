// SPDX-License-Identifier: Apache-2.0
/// @file scene.h
/// @brief What a `.lsvr` file holds: the voxel scene, its language model, optional cameras and
/// free-form metadata.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "langsvr/camera.h"
#include "langsvr/grid/voxel_scene.h"
#include "langsvr/language/feature_codec.h"
#include "langsvr/language/feature_modulation.h"

namespace langsvr {

/// The language half of a scene. Fields::feature holds levels.size() blocks of codec.latent_dim
/// channels, block i trained on LangSplat level levels[i] (1 s, 2 m, 3 l).
struct SceneLanguage {
    FeatureCodec codec;
    std::vector<int> levels;
    TextEncoderId text_encoder;
    /// Embeddings of the canonical negatives ("object", "things", "stuff", "texture"),
    /// [4, codec.input_dim], so queries by embedding need no text encoder; may be empty.
    std::vector<float> negatives;
    /// LangSVR's feature modulation (language/feature_modulation.h), or empty. When present the
    /// scene has one level, and a rendered or stored latent z means m_f = softmax(z E1) E2 in the
    /// codec's latent space: queries embed before they decode (query::language_relevancy).
    FeatureModulation modulation;
};

/// A camera the scene was trained or evaluated with.
struct SceneCamera {
    std::string name;
    std::string split;       ///< "train", "test" or "eval"
    Camera camera;
};

struct Scene {
    VoxelScene voxels;
    std::optional<SceneLanguage> language;
    std::vector<SceneCamera> cameras;
    /// Free-form facts; trained scenes carry "source" (dataset), "training_options",
    /// "iterations_done", "library_version" and "created_utc".
    nlohmann::json metadata = nlohmann::json::object();

    /// Throws Error(internal) if the fields, the codec and the levels disagree.
    void check_invariants() const;
};

}  // namespace langsvr
