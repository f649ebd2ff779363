// SPDX-License-Identifier: Apache-2.0
#include "test_scenes.h"

#include <algorithm>

#include <random>

#include "langsvr/grid/voxel_scene.h"
#include "langsvr/synth/lexicon_encoder.h"

namespace langsvr::test {

FeatureCodec ball_mug_wall_codec(uint64_t seed) {
    const synth::LexiconTextEncoder lex(512);
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> g(0, 0.05);
    std::vector<float> rows;
    for (int i = 0; i < 100; ++i)
        for (const char* w : {"ball", "mug", "wall"}) {
            std::vector<float> v = lex.encode(w);
            for (float& x : v) x += float(g(rng));
            rows.insert(rows.end(), v.begin(), v.end());
        }
    return fit_pca_codec(rows.data(), 300, 512, 4);
}

Scene block_language_scene(const FeatureCodec& codec, const std::vector<float>& vec, const std::vector<uint8_t>& solid,
                           const std::vector<float>& other) {
    Scene s;
    s.voxels.grid = Grid::dense({0, 0, 0}, 1.0, 2);
    reset_fields(s.voxels, codec.latent_dim);
    s.voxels.inside_extent = 1.0;
    std::vector<float> z(codec.latent_dim), z_other(codec.latent_dim), corner_density(s.voxels.num_voxels() * 8, -10.0f);
    codec.encode(vec.data(), z.data());
    codec.encode(other.data(), z_other.data());
    for (size_t v = 0; v < s.voxels.num_voxels(); ++v) {
        const std::vector<float>& zv = solid[v] ? z : z_other;
        std::copy(zv.begin(), zv.end(), s.voxels.fields.feature.begin() + v * codec.latent_dim);
        if (!solid[v]) continue;
        for (int c = 0; c < 8; ++c) corner_density[v * 8 + c] = 5.0f;
    }
    s.voxels.fields.density = average_into_points(s.voxels.grid, corner_density);
    // Corners shared with empty voxels were averaged down; keep solid voxels solid.
    for (size_t v = 0; v < s.voxels.num_voxels(); ++v)
        if (solid[v])
            for (int c = 0; c < 8; ++c) s.voxels.fields.density[s.voxels.grid.corners[v * 8 + c]] = 5.0f;
    SceneLanguage lang;
    lang.codec = codec;
    lang.levels = {2};
    lang.text_encoder = {"lexicon", "", codec.input_dim, 0};
    s.language = lang;
    return s;
}


}  // namespace langsvr::test
