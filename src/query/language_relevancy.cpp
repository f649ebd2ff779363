// SPDX-License-Identifier: Apache-2.0
// Relevancy of a scene's latents: through the feature modulation's embedding, then the codec.
#include <algorithm>
#include <vector>

#include "langsvr/query/scene_query.h"
#include "langsvr/util/parallel.h"

namespace langsvr::query {

void language_relevancy(const SceneLanguage& language, const QueryEmbeddings& e, const float* z, size_t count, size_t stride,
                        float* out) {
    if (language.modulation.empty()) {
        latent_relevancy(language.codec, e, z, count, stride, out);
        return;
    }
    // Blocks keep the embedded copy small for millions of voxels or pixels.
    const int k = language.modulation.k;
    constexpr size_t kBlock = 1 << 16;
    std::vector<float> m_f;
    for (size_t begin = 0; begin < count; begin += kBlock) {
        const size_t n = std::min(kBlock, count - begin);
        m_f.resize(n * size_t(k));
        const size_t chunks = (n + 4095) / 4096;
        parallel_for(chunks, [&](size_t c, int) {
            const size_t b = c * 4096, m = std::min<size_t>(4096, n - b);
            language.modulation.embed_batch(z + (begin + b) * stride, m, stride, m_f.data() + b * size_t(k));
        });
        latent_relevancy(language.codec, e, m_f.data(), n, size_t(k), out + begin);
    }
}

}  // namespace langsvr::query
