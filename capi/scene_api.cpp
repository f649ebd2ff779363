// SPDX-License-Identifier: Apache-2.0
// Scene files, scene facts and rendering.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "capi_internal.h"
#include "langsvr/io/lsvr_file.h"
#include "langsvr/loss/language_losses.h"
#include "langsvr/render/scene_render.h"
#include "langsvr/render/supersample.h"

using namespace langsvr;

namespace {

constexpr size_t kSceneInfoV1 = sizeof(langsvr_scene_info);
// The first layout ended at `alpha`; `median_depth` came with LANGSVR_CHANNEL_MEDIAN_DEPTH.
constexpr size_t kRenderBuffersV1 = offsetof(langsvr_render_buffers, median_depth);
constexpr uint32_t kKnownChannels = LANGSVR_CHANNEL_RGB | LANGSVR_CHANNEL_DEPTH | LANGSVR_CHANNEL_NORMAL | LANGSVR_CHANNEL_FEATURE |
                                    LANGSVR_CHANNEL_CONFIDENCE | LANGSVR_CHANNEL_ALPHA | LANGSVR_CHANNEL_MEDIAN_DEPTH;

}  // namespace

extern "C" {

LANGSVR_API langsvr_status langsvr_scene_load(langsvr_scene** out, langsvr_context* context, const char* path_utf8) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(out, "out is NULL");
    *out = nullptr;
    LANGSVR_CHECK_ARG(context, "context is NULL");
    LANGSVR_CHECK_ARG(path_utf8, "path is NULL");
    auto s = std::make_unique<langsvr_scene>();
    s->scene = read_scene_file(path_utf8);
    langsvr_context_retain(context);
    s->context = context;
    *out = s.release();
    return LANGSVR_OK;
    LANGSVR_API_END(context)
}

LANGSVR_API langsvr_status langsvr_scene_save(const langsvr_scene* scene, const char* path_utf8) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(scene, "scene is NULL");
    LANGSVR_CHECK_ARG(path_utf8, "path is NULL");
    write_scene_file(path_utf8, scene->scene);
    return LANGSVR_OK;
    LANGSVR_API_END(scene ? scene->context : nullptr)
}

LANGSVR_API void langsvr_scene_retain(langsvr_scene* scene) {
    if (scene) scene->refs.fetch_add(1, std::memory_order_relaxed);
}

LANGSVR_API void langsvr_scene_release(langsvr_scene* scene) {
    if (scene && scene->refs.fetch_sub(1, std::memory_order_acq_rel) == 1) {
        langsvr_context* ctx = scene->context;
        delete scene;
        langsvr_context_release(ctx);
    }
}

LANGSVR_API langsvr_status langsvr_scene_get_info(const langsvr_scene* scene, langsvr_scene_info* out) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(scene && out, "scene or out is NULL");
    if (out->struct_size == 0 || out->struct_size < kSceneInfoV1)
        return capi::fail(LANGSVR_ERROR_VERSION, fmt::format("langsvr_scene_get_info: struct_size {} is smaller than the oldest layout ({})",
                                                             out->struct_size, kSceneInfoV1));
    langsvr_scene_info info{};
    info.struct_size = out->struct_size;
    const Scene& sc = scene->scene;
    const VoxelScene& vs = sc.voxels;
    info.num_voxels = vs.num_voxels();
    info.num_grid_points = vs.grid.num_points();
    const double h = 0.5 * vs.inside_extent;
    const double c[3] = {vs.inside_center.x, vs.inside_center.y, vs.inside_center.z};
    for (int i = 0; i < 3; ++i) {
        info.bounds_min[i] = c[i] - h;
        info.bounds_max[i] = c[i] + h;
    }
    info.unbounded = vs.unbounded;
    info.sh_degree = vs.active_sh_degree;
    info.feature_dim = vs.fields.feature_dim;
    info.has_language = sc.language.has_value();
    info.embedding_dim = sc.language ? sc.language->codec.input_dim : 0;
    info.num_levels = sc.language ? int32_t(sc.language->levels.size()) : 0;
    info.num_cameras = int32_t(sc.cameras.size());
    info.background = vs.background;
    std::memcpy(static_cast<void*>(out), &info, std::min<size_t>(out->struct_size, sizeof info));
    return LANGSVR_OK;
    LANGSVR_API_END(scene ? scene->context : nullptr)
}

LANGSVR_API langsvr_status langsvr_scene_get_camera(const langsvr_scene* scene, int32_t index, langsvr_camera* out) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(scene && out, "scene or out is NULL");
    if (index < 0 || size_t(index) >= scene->scene.cameras.size())
        return capi::fail(LANGSVR_ERROR_NOT_FOUND,
                          fmt::format("langsvr_scene_get_camera: index {} out of range (the scene has {} cameras)", index,
                                      scene->scene.cameras.size()),
                          scene->context);
    *out = capi::from_camera(scene->scene.cameras[size_t(index)].camera);
    return LANGSVR_OK;
    LANGSVR_API_END(scene ? scene->context : nullptr)
}

LANGSVR_API langsvr_status langsvr_render(const langsvr_scene* scene, const langsvr_camera* camera,
                                          const langsvr_render_buffers* buffers) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(scene && camera && buffers, "scene, camera or buffers is NULL");
    langsvr_render_buffers b{};
    capi::copy_versioned(buffers, buffers->struct_size, kRenderBuffersV1, b, "langsvr_render_buffers");
    LANGSVR_CHECK_ARG((b.channels & ~kKnownChannels) == 0, fmt::format("unknown channel bits 0x{:x}", b.channels & ~kKnownChannels));
    LANGSVR_CHECK_ARG(b.channels != 0, "no channel requested");
    const struct {
        uint32_t bit;
        float* buffer;
        const char* name;
    } wanted[] = {{LANGSVR_CHANNEL_RGB, b.rgb, "rgb"},           {LANGSVR_CHANNEL_DEPTH, b.depth, "depth"},
                  {LANGSVR_CHANNEL_NORMAL, b.normal, "normal"},  {LANGSVR_CHANNEL_FEATURE, b.feature, "feature"},
                  {LANGSVR_CHANNEL_CONFIDENCE, b.confidence, "confidence"}, {LANGSVR_CHANNEL_ALPHA, b.alpha, "alpha"},
                  {LANGSVR_CHANNEL_MEDIAN_DEPTH, b.median_depth, "median_depth"}};
    for (const auto& w : wanted)
        if ((b.channels & w.bit) && !w.buffer)
            return capi::fail(LANGSVR_ERROR_INVALID_ARGUMENT, fmt::format("langsvr_render: the {} channel is requested but its buffer is NULL", w.name),
                              scene->context);
    const VoxelScene& vs = scene->scene.voxels;
    if ((b.channels & LANGSVR_CHANNEL_FEATURE) && vs.fields.feature_dim == 0)
        return capi::fail(LANGSVR_ERROR_INVALID_ARGUMENT, "langsvr_render: the scene has no feature channels", scene->context);
    const Camera cam = capi::to_camera(*camera);
    uint32_t channels = 0;
    if (b.channels & LANGSVR_CHANNEL_RGB) channels |= raster::channel_rgb;
    if (b.channels & LANGSVR_CHANNEL_DEPTH) channels |= raster::channel_depth;
    if (b.channels & LANGSVR_CHANNEL_NORMAL) channels |= raster::channel_normal;
    if (b.channels & LANGSVR_CHANNEL_FEATURE) channels |= raster::channel_feature;
    if (b.channels & LANGSVR_CHANNEL_CONFIDENCE) channels |= raster::channel_confidence;
    if (b.channels & LANGSVR_CHANNEL_MEDIAN_DEPTH) channels |= raster::channel_median_depth;
    const double supersample = b.supersample == 0.0f ? capi::scene_supersample(scene->scene) : double(b.supersample);
    LANGSVR_CHECK_ARG(supersample >= 1.0 && supersample <= 4.0, fmt::format("supersample {} is not 0 or in [1, 4]", b.supersample));
    raster::RenderResult<float> r;
    const Camera render_camera = raster::supersampled_camera(cam, supersample);
    if (render_camera.width == cam.width && render_camera.height == cam.height) {
        capi::render_scene(*scene, cam, channels, r);
    } else {
        raster::RenderResult<float> hi;
        capi::render_scene(*scene, render_camera, channels, hi);
        r = raster::downsample_channels(hi, cam.width, cam.height);
    }
    const size_t pixels = size_t(cam.width) * cam.height;
    if (b.channels & LANGSVR_CHANNEL_RGB)
        for (size_t i = 0; i < pixels * 3; ++i) b.rgb[i] = std::clamp(r.rgb[i], 0.0f, 1.0f);
    if (b.channels & LANGSVR_CHANNEL_DEPTH) std::copy_n(r.depth.data(), pixels, b.depth);
    if (b.channels & LANGSVR_CHANNEL_NORMAL) std::copy_n(r.normal.data(), pixels * 3, b.normal);
    if (b.channels & LANGSVR_CHANNEL_FEATURE) std::copy_n(r.feature.data(), pixels * size_t(vs.fields.feature_dim), b.feature);
    if (b.channels & LANGSVR_CHANNEL_CONFIDENCE)
        for (size_t i = 0; i < pixels; ++i) b.confidence[i] = float(loss::sigmoid(double(r.confidence[i])));
    if (b.channels & LANGSVR_CHANNEL_ALPHA)
        for (size_t i = 0; i < pixels; ++i) b.alpha[i] = 1.0f - r.transmittance[i];
    if (b.channels & LANGSVR_CHANNEL_MEDIAN_DEPTH) std::copy_n(r.median_depth.data(), pixels, b.median_depth);
    return LANGSVR_OK;
    LANGSVR_API_END(scene ? scene->context : nullptr)
}

}  // extern "C"
