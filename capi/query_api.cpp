// SPDX-License-Identifier: Apache-2.0
// Text and embedding queries, 2D and 3D answers.
#include <fmt/format.h>

#include "capi_internal.h"

using namespace langsvr;

namespace {

constexpr size_t kQueryOptionsV1 = sizeof(langsvr_query_options);

langsvr_query_options default_query_options() {
    langsvr_query_options o{};
    o.struct_size = sizeof o;
    o.camera = nullptr;
    o.voxel_threshold = 0.5f;
    o.min_opacity = 0.1f;
    o.relative_threshold = 0.5f;
    return o;
}

query::SceneQueryOptions to_options(const langsvr_query_options* options) {
    langsvr_query_options o = default_query_options();
    if (options) capi::copy_versioned(options, options->struct_size, kQueryOptionsV1, o, "langsvr_query_options");
    if (!(o.voxel_threshold >= 0 && o.voxel_threshold <= 1))
        throw Error(Status::invalid_argument, "langsvr_query_options: voxel_threshold must be in [0, 1]");
    if (!(o.min_opacity >= 0 && o.min_opacity <= 1))
        throw Error(Status::invalid_argument, "langsvr_query_options: min_opacity must be in [0, 1]");
    if (!(o.relative_threshold >= 0 && o.relative_threshold < 1))
        throw Error(Status::invalid_argument, "langsvr_query_options: relative_threshold must be in [0, 1)");
    query::SceneQueryOptions q;
    if (o.camera) q.camera = capi::to_camera(*o.camera);
    q.voxel_threshold = o.voxel_threshold;
    q.min_opacity = o.min_opacity;
    q.relative_threshold = o.relative_threshold;
    return q;
}

const SceneLanguage& language_of(const langsvr_scene* scene) {
    if (!scene->scene.language)
        throw Error(Status::invalid_argument, "the scene has no language features (it was trained RGB-only): nothing to query");
    return *scene->scene.language;
}

langsvr_status finish(langsvr_query_result** out, const langsvr_scene* scene, query::SceneQueryResult&& result) {
    auto r = std::make_unique<langsvr_query_result>();
    r->result = std::move(result);
    langsvr_scene_retain(const_cast<langsvr_scene*>(scene));
    r->scene = const_cast<langsvr_scene*>(scene);
    *out = r.release();
    return LANGSVR_OK;
}

}  // namespace

extern "C" {

LANGSVR_API langsvr_status langsvr_query_options_init(langsvr_query_options* options, uint32_t struct_size) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(options, "options is NULL");
    capi::init_versioned(options, struct_size, kQueryOptionsV1, default_query_options(), "langsvr_query_options_init");
    return LANGSVR_OK;
    LANGSVR_API_END(nullptr)
}

LANGSVR_API langsvr_status langsvr_query_text(langsvr_query_result** out, const langsvr_scene* scene, const char* text_utf8,
                                              const langsvr_query_options* options) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(out, "out is NULL");
    *out = nullptr;
    LANGSVR_CHECK_ARG(scene, "scene is NULL");
    LANGSVR_CHECK_ARG(text_utf8, "text is NULL");
    const SceneLanguage& lang = language_of(scene);
    const query::SceneQueryOptions q = to_options(options);
    const std::unique_ptr<TextEncoder> encoder = make_text_encoder(lang.text_encoder, scene->context->text_settings);
    // The canonical negatives are stored in trained scenes: encode only the query then.
    if (!lang.negatives.empty()) {
        const std::vector<float> e = encoder->encode(text_utf8);
        return finish(out, scene, capi::answer_query(*scene, query::embed_vector(lang, e.data(), e.size()), q));
    }
    return finish(out, scene, capi::answer_query(*scene, query::embed_text(*encoder, text_utf8), q));
    LANGSVR_API_END(scene ? scene->context : nullptr)
}

LANGSVR_API langsvr_status langsvr_query_embedding(langsvr_query_result** out, const langsvr_scene* scene,
                                                   const float* embedding, size_t embedding_dim,
                                                   const langsvr_query_options* options) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(out, "out is NULL");
    *out = nullptr;
    LANGSVR_CHECK_ARG(scene, "scene is NULL");
    LANGSVR_CHECK_ARG(embedding, "embedding is NULL");
    const SceneLanguage& lang = language_of(scene);
    const query::SceneQueryOptions q = to_options(options);
    // The canonical negatives come from the scene if it stores them, else from its text encoder.
    if (!lang.negatives.empty())
        return finish(out, scene, capi::answer_query(*scene, query::embed_vector(lang, embedding, embedding_dim), q));
    const std::unique_ptr<TextEncoder> encoder = make_text_encoder(lang.text_encoder, scene->context->text_settings);
    return finish(out, scene, capi::answer_query(*scene, query::embed_vector(*encoder, embedding, embedding_dim), q));
    LANGSVR_API_END(scene ? scene->context : nullptr)
}

LANGSVR_API void langsvr_query_result_retain(langsvr_query_result* result) {
    if (result) result->refs.fetch_add(1, std::memory_order_relaxed);
}

LANGSVR_API void langsvr_query_result_release(langsvr_query_result* result) {
    if (result && result->refs.fetch_sub(1, std::memory_order_acq_rel) == 1) {
        langsvr_scene* scene = result->scene;
        delete result;
        langsvr_scene_release(scene);
    }
}

LANGSVR_API const float* langsvr_query_result_relevancy_map(const langsvr_query_result* result, int32_t* width, int32_t* height) {
    const bool ok = result && result->result.has_map;
    if (width) *width = ok ? result->result.width : 0;
    if (height) *height = ok ? result->result.height : 0;
    return ok ? result->result.relevancy.data.data() : nullptr;
}

LANGSVR_API const uint8_t* langsvr_query_result_mask(const langsvr_query_result* result, int32_t* width, int32_t* height) {
    const bool ok = result && result->result.has_map;
    if (width) *width = ok ? result->result.width : 0;
    if (height) *height = ok ? result->result.height : 0;
    return ok ? result->result.mask.data.data() : nullptr;
}

LANGSVR_API langsvr_status langsvr_query_result_best_pixel(const langsvr_query_result* result, int32_t* x, int32_t* y) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(result && x && y, "result, x or y is NULL");
    if (!result->result.has_map || result->result.best_x < 0)
        return capi::fail(LANGSVR_ERROR_NOT_FOUND, "langsvr_query_result_best_pixel: the query was made without a camera");
    *x = result->result.best_x;
    *y = result->result.best_y;
    return LANGSVR_OK;
    LANGSVR_API_END(nullptr)
}

LANGSVR_API const float* langsvr_query_result_voxel_relevancy(const langsvr_query_result* result, uint64_t* count) {
    if (count) *count = result ? result->result.voxel_relevancy.size() : 0;
    return result ? result->result.voxel_relevancy.data() : nullptr;
}

LANGSVR_API const uint8_t* langsvr_query_result_voxel_mask(const langsvr_query_result* result, uint64_t* count) {
    if (count) *count = result ? result->result.voxel_mask.size() : 0;
    return result ? result->result.voxel_mask.data() : nullptr;
}

LANGSVR_API int32_t langsvr_query_result_num_instances(const langsvr_query_result* result) {
    return result ? int32_t(result->result.instances.size()) : 0;
}

LANGSVR_API langsvr_status langsvr_query_result_instance(const langsvr_query_result* result, int32_t index, double box_min[3],
                                                         double box_max[3], double center[3], uint64_t* voxel_count,
                                                         float* peak_relevancy) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(result, "result is NULL");
    const auto& inst = result->result.instances;
    if (index < 0 || size_t(index) >= inst.size())
        return capi::fail(LANGSVR_ERROR_NOT_FOUND, fmt::format("langsvr_query_result_instance: index {} out of range ({} instances)", index, inst.size()));
    const query::QueryInstance& q = inst[size_t(index)];
    if (box_min) box_min[0] = q.box_min.x, box_min[1] = q.box_min.y, box_min[2] = q.box_min.z;
    if (box_max) box_max[0] = q.box_max.x, box_max[1] = q.box_max.y, box_max[2] = q.box_max.z;
    if (center) center[0] = q.center.x, center[1] = q.center.y, center[2] = q.center.z;
    if (voxel_count) *voxel_count = q.voxels;
    if (peak_relevancy) *peak_relevancy = q.peak_relevancy;
    return LANGSVR_OK;
    LANGSVR_API_END(nullptr)
}

LANGSVR_API langsvr_status langsvr_query_result_best_box(const langsvr_query_result* result, double box_min[3],
                                                         double box_max[3], double center[3]) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(result && box_min && box_max, "result, box_min or box_max is NULL");
    if (result->result.instances.empty())
        return capi::fail(LANGSVR_ERROR_NOT_FOUND, "langsvr_query_result_best_box: no voxel passed the relevancy threshold");
    return langsvr_query_result_instance(result, 0, box_min, box_max, center, nullptr, nullptr);
    LANGSVR_API_END(nullptr)
}

LANGSVR_API langsvr_status langsvr_query_result_save_ply(const langsvr_query_result* result, const char* path_utf8) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(result && path_utf8, "result or path is NULL");
    query::write_query_ply(path_utf8, result->scene->scene, result->result);
    return LANGSVR_OK;
    LANGSVR_API_END(result ? result->scene->context : nullptr)
}

LANGSVR_API langsvr_status langsvr_query_result_save_voxels(const langsvr_query_result* result, const char* path_utf8) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(result && path_utf8, "result or path is NULL");
    query::write_query_voxels(path_utf8, result->scene->scene, result->result);
    return LANGSVR_OK;
    LANGSVR_API_END(result ? result->scene->context : nullptr)
}

}  // extern "C"
