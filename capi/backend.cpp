// SPDX-License-Identifier: Apache-2.0
// Where a context's work runs: the CPU rasterizer and query, or their CUDA versions with the
// scene kept in device memory (LANGSVR_BACKEND_CUDA). The one place that chooses between them.
#include "capi_internal.h"
#include "langsvr/render/scene_render.h"

namespace langsvr::capi {

namespace {

bool on_gpu(const langsvr_scene& scene) { return scene.context && scene.context->backend == LANGSVR_BACKEND_CUDA; }

/// The scene's device copy, uploaded by the first call (with scene.gpu_mutex held).
raster::CudaRasterizer& gpu_rasterizer(const langsvr_scene& scene) {
    if (!scene.gpu_raster) {
        auto gpu = std::make_unique<raster::CudaRasterizer>(scene.context->cuda_device);
        gpu->upload(scene.scene.voxels.grid, params_of(scene.scene.voxels));
        scene.gpu_raster = std::move(gpu);
    }
    return *scene.gpu_raster;
}

}  // namespace

double scene_supersample(const Scene& scene) {
    const nlohmann::json& m = scene.metadata;
    if (!m.is_object() || !m.contains("training_options") || !m["training_options"].is_object()) return 1.0;
    const nlohmann::json& o = m["training_options"];
    if (!o.contains("supersample_max") || !o["supersample_max"].is_number()) return 1.0;
    const double f = o["supersample_max"].get<double>();
    return f > 1.0 && f <= 4.0 ? f : 1.0;  // anything else (0: unresolved, garbage) renders plainly
}

void render_scene(const langsvr_scene& scene, const Camera& camera, uint32_t channels, raster::RenderResult<float>& out) {
    const VoxelScene& vs = scene.scene.voxels;
    const raster::RenderSettings settings = render_settings_for(vs);
    if (on_gpu(scene)) {
        try {
            std::lock_guard<std::mutex> lock(scene.gpu_mutex);
            raster::CudaRasterizer& gpu = gpu_rasterizer(scene);
            gpu.render_forward(camera, settings, channels);
            gpu.download(out);
            return;
        } catch (const Error& e) {
            // What only the GPU cannot do (more than 65536 tiles, more shared memory than the
            // device has): a context that chose the GPU by itself renders it on the CPU.
            if (e.status() != Status::unsupported || scene.context->backend_asked) throw;
            out = raster::RenderResult<float>{};
        }
    }
    raster::render_forward(vs.grid, params_of(vs), camera, settings, channels, out);
}

query::SceneQueryResult answer_query(const langsvr_scene& scene, const query::QueryEmbeddings& embeddings,
                                     query::SceneQueryOptions options) {
    if (!on_gpu(scene)) return query::query_scene(scene.scene, embeddings, options);
    if (options.camera) {
        // The 2D answer's feature render on the GPU; the rest is query_scene's.
        options.render_features = [&scene](const Camera& camera, raster::RenderResult<float>& out) {
            render_scene(scene, camera, raster::channel_feature, out);
        };
        return query::query_scene(scene.scene, embeddings, options);
    }
    const SceneLanguage* lang = scene.scene.language ? &*scene.scene.language : nullptr;
    if (lang && !lang->modulation.empty()) return query::query_scene(scene.scene, embeddings, options);  // no GPU version
    std::lock_guard<std::mutex> lock(scene.gpu_mutex);
    if (!scene.gpu_query) scene.gpu_query = std::make_unique<query::CudaSceneQuery>(scene.scene, scene.context->cuda_device);
    return scene.gpu_query->query(embeddings, options);
}

}  // namespace langsvr::capi
