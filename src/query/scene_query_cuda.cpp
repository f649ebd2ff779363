// SPDX-License-Identifier: Apache-2.0
#include "langsvr/query/scene_query_cuda.h"

#include <fmt/format.h>

#include "../cuda/query_kernels.h"
#include "scene_query_internal.h"

namespace langsvr::query {

struct CudaSceneQuery::Impl {
    const Scene* scene = nullptr;
    std::unique_ptr<gpu_detail::VoxelRelevancyGpu> gpu;
    std::vector<StageTime> stages;  // of the last query
};

CudaSceneQuery::CudaSceneQuery(const Scene& scene, int device) : m(std::make_unique<Impl>()) {
    if (!scene.language) throw Error(Status::invalid_argument, "the scene has no language features (it was trained RGB-only)");
    const SceneLanguage& lang = *scene.language;
    if (!lang.modulation.empty())
        throw Error(Status::unsupported, "CudaSceneQuery: scenes with feature modulation are answered by query_scene on the CPU");
    lang.codec.check();
    m->scene = &scene;
    std::vector<gpu_detail::DenseLayerView> decoder;
    if (lang.codec.kind == "autoencoder")
        for (const DenseLayer& l : lang.codec.decoder.layers) decoder.push_back({l.in, l.out, l.weight.data(), l.bias.data()});
    const VoxelScene& vs = scene.voxels;
    const std::vector<float> opacity = voxel_opacity(vs);
    m->gpu = std::make_unique<gpu_detail::VoxelRelevancyGpu>(device, vs.fields.feature.data(), vs.num_voxels(), vs.fields.feature_dim,
                                                             opacity.data(), decoder);
}

CudaSceneQuery::~CudaSceneQuery() = default;

SceneQueryResult CudaSceneQuery::query(const QueryEmbeddings& e, const SceneQueryOptions& options) const {
    if (options.camera) throw Error(Status::invalid_argument, "CudaSceneQuery answers in 3D only: use query_scene for a camera's 2D map");
    const Scene& scene = *m->scene;
    const SceneLanguage& lang = *scene.language;
    if (e.dim != lang.codec.input_dim || e.query.size() != size_t(e.dim))
        throw Error(Status::invalid_argument,
                    fmt::format("query embedding is {}-d, the scene's language space is {}-d", e.dim, lang.codec.input_dim));
    const size_t n = scene.voxels.num_voxels();
    if (n != m->gpu->count())
        throw Error(Status::invalid_argument,
                    fmt::format("CudaSceneQuery: the scene has {} voxels, {} when it was uploaded (build a new CudaSceneQuery)", n,
                                m->gpu->count()));
    const int k = lang.codec.latent_dim;
    m->stages.clear();
    StageLaps laps(&m->stages);
    m->gpu->reset();
    if (lang.codec.kind == "autoencoder") {
        std::vector<float> phrases(e.query);
        phrases.insert(phrases.end(), e.negatives.begin(), e.negatives.end());
        for (size_t li = 0; li < lang.levels.size(); ++li) m->gpu->add_decoded_level(int(li) * k, phrases.data(), 1 + e.num_negatives());
    } else {
        const LinearProjection p = project(lang.codec, e);
        const gpu_detail::LinearProjectionView view{p.k, p.phrases, p.Bq.data(), p.mean_q.data(), p.Bm.data(), p.mean2};
        for (size_t li = 0; li < lang.levels.size(); ++li) m->gpu->add_linear_level(int(li) * k, view);
    }
    SceneQueryResult r;
    std::vector<uint32_t> masked;
    laps.lap("relevancy passes (queued, then waited for)");
    const float* relevancy = m->gpu->finish({options.min_opacity, options.voxel_threshold, options.relative_threshold}, masked);
    r.voxel_relevancy.assign(relevancy, relevancy + n);  // one pass: no zero fill, then copy
    laps.lap("mask kernels, downloads and the relevancy copy");
    r.voxel_mask.assign(n, 0);
    for (uint32_t v : masked) r.voxel_mask[v] = 1;
    laps.lap("mask array");
    add_instances(scene.voxels.grid, masked, r, &m->stages);
    return r;
}

double CudaSceneQuery::last_device_ms() const { return m->gpu->last_device_ms(); }
std::vector<StageTime> CudaSceneQuery::last_host_stages() const { return m->stages; }

}  // namespace langsvr::query
