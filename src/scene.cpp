// SPDX-License-Identifier: Apache-2.0
#include "langsvr/scene.h"

#include <fmt/format.h>

namespace langsvr {

void Scene::check_invariants() const {
    voxels.check_invariants();
    if (!language) return;
    try {
        language->codec.check();
    } catch (const Error& e) {
        // check() reports caller values as invalid_argument; inside a Scene a bad codec is a broken invariant.
        throw Error(Status::internal, fmt::format("scene: language codec: {}", e.what()));
    }
    const std::vector<int>& levels = language->levels;
    if (levels.empty()) throw Error(Status::internal, "scene: language has no feature levels");
    for (int level : levels)
        if (level < 1 || level > 3)
            throw Error(Status::internal, fmt::format("scene: language feature level {} out of range 1..3", level));
    const int64_t expected = int64_t(levels.size()) * language->codec.latent_dim;
    if (voxels.fields.feature_dim != expected)
        throw Error(Status::internal,
                    fmt::format("scene: feature_dim {} is not levels ({}) x codec latent_dim ({})",
                                voxels.fields.feature_dim, levels.size(), language->codec.latent_dim));
    if (!language->modulation.empty()) {
        try {
            language->modulation.check();
        } catch (const Error& e) {
            throw Error(Status::internal, fmt::format("scene: feature modulation: {}", e.what()));
        }
        if (language->modulation.k != language->codec.latent_dim || levels.size() != 1)
            throw Error(Status::internal, fmt::format("scene: the feature modulation is for k = {} and one level; the codec has "
                                                      "k = {} and the scene {} levels",
                                                      language->modulation.k, language->codec.latent_dim, levels.size()));
    }
    const size_t negatives = language->negatives.size();
    if (negatives != 0 && negatives != size_t(4) * size_t(language->codec.input_dim))
        throw Error(Status::internal, fmt::format("scene: {} negative-embedding values, expected 4 x {}", negatives,
                                                  language->codec.input_dim));
}

}  // namespace langsvr
