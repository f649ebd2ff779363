// SPDX-License-Identifier: Apache-2.0
// Contexts (backend choice, logging, text encoders) and cameras.
#include <fmt/format.h>

#include <cmath>

#include "capi_internal.h"
#include "langsvr/language/clip_text_model.h"
#include "langsvr/camera.h"
#include "langsvr/util/parallel.h"

namespace langsvr::capi {

Camera to_camera(const langsvr_camera& c) {
    Camera cam;
    cam.width = c.width;
    cam.height = c.height;
    cam.fx = c.fx;
    cam.fy = c.fy;
    cam.cx = c.cx;
    cam.cy = c.cy;
    for (int i = 0; i < 9; ++i) cam.rotation[i] = c.rotation[i];
    cam.position = {c.position[0], c.position[1], c.position[2]};
    validate_camera(cam, "camera");
    return cam;
}

langsvr_camera from_camera(const Camera& c) {
    langsvr_camera out{};
    out.width = c.width;
    out.height = c.height;
    out.fx = c.fx;
    out.fy = c.fy;
    out.cx = c.cx;
    out.cy = c.cy;
    for (int i = 0; i < 9; ++i) out.rotation[i] = c.rotation[i];
    out.position[0] = c.position.x;
    out.position[1] = c.position.y;
    out.position[2] = c.position.z;
    return out;
}

}  // namespace langsvr::capi

using namespace langsvr;

namespace {

/// The first published layout of langsvr_context_options ends after encode_text_dim.
constexpr size_t kContextOptionsV1 = sizeof(langsvr_context_options);

langsvr_context_options default_context_options() {
    langsvr_context_options o{};
    o.struct_size = sizeof(o);
    o.backend = LANGSVR_BACKEND_AUTO;
    o.num_threads = 0;
    o.cuda_device = -1;
    return o;
}

}  // namespace

extern "C" {

LANGSVR_API langsvr_status langsvr_context_options_init(langsvr_context_options* options, uint32_t struct_size) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(options, "options is NULL");
    capi::init_versioned(options, struct_size, kContextOptionsV1, default_context_options(), "langsvr_context_options_init");
    return LANGSVR_OK;
    LANGSVR_API_END(nullptr)
}

LANGSVR_API langsvr_status langsvr_context_create(langsvr_context** out, const langsvr_context_options* options) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(out, "out is NULL");
    *out = nullptr;
    langsvr_context_options o = default_context_options();
    if (options) capi::copy_versioned(options, options->struct_size, kContextOptionsV1, o, "langsvr_context_options");
    if (o.backend != LANGSVR_BACKEND_AUTO && o.backend != LANGSVR_BACKEND_CPU && o.backend != LANGSVR_BACKEND_CUDA)
        return capi::fail(LANGSVR_ERROR_INVALID_ARGUMENT, fmt::format("langsvr_context_create: unknown backend {}", o.backend));
    if (o.cuda_device < -1) return capi::fail(LANGSVR_ERROR_INVALID_ARGUMENT, "langsvr_context_create: cuda_device must be >= -1");
    if (o.num_threads < 0) return capi::fail(LANGSVR_ERROR_INVALID_ARGUMENT, "langsvr_context_create: num_threads must be >= 0");
    if (o.encode_text && o.encode_text_dim <= 0)
        return capi::fail(LANGSVR_ERROR_INVALID_ARGUMENT, "langsvr_context_create: encode_text needs encode_text_dim > 0");
    auto ctx = std::make_unique<langsvr_context>();
    ctx->log_fn = o.log_fn;
    ctx->log_payload = o.log_payload;
    if (o.num_threads > 0 && !set_num_threads(o.num_threads) && ctx->log_fn) {
        const std::string msg = fmt::format("num_threads {} ignored: the process already uses {} threads", o.num_threads, num_threads());
        ctx->log_fn(ctx->log_payload, LANGSVR_LOG_WARNING, msg.c_str());
    }
    // AUTO takes the GPU when this build has CUDA and the device can run its kernels.
    ctx->cuda_device = o.cuda_device < 0 ? 0 : o.cuda_device;
    ctx->backend_asked = o.backend != LANGSVR_BACKEND_AUTO;
    std::string no_gpu;
    const bool gpu = o.backend != LANGSVR_BACKEND_CPU && raster::cuda_device_available(&no_gpu, ctx->cuda_device);
    if (o.backend == LANGSVR_BACKEND_CUDA && !gpu)
        return capi::fail(LANGSVR_ERROR_UNSUPPORTED, fmt::format("langsvr_context_create: CUDA backend asked for, but {}", no_gpu));
    ctx->backend = gpu ? LANGSVR_BACKEND_CUDA : LANGSVR_BACKEND_CPU;
    ctx->backend_name = gpu ? "CUDA: " + raster::cuda_device_description(ctx->cuda_device)
                            : fmt::format("CPU, {} threads", num_threads());
    if (o.backend == LANGSVR_BACKEND_AUTO && !gpu) ctx->backend_name += " (no GPU: " + no_gpu + ")";
    if (o.clip_model_path) {
        // Loaded once here: a bad file fails the context (naming it), and queries share the weights.
        ctx->text_settings.clip_model_path = o.clip_model_path;
        ctx->text_settings.clip_model = std::make_shared<const langsvr::ClipTextModel>(langsvr::ClipTextModel::load(o.clip_model_path));
    }
    if (o.encode_text) {
        const langsvr_encode_text_fn fn = o.encode_text;
        void* payload = o.encode_text_payload;
        ctx->text_settings.custom = [fn, payload](const std::string& text, float* dst, size_t dim) {
            return fn(payload, text.c_str(), dst, dim) == 0;
        };
        ctx->text_settings.custom_dim = o.encode_text_dim;
    }
    if (ctx->log_fn) {
        const std::string msg = "langsvr " LANGSVR_VERSION_STRING ": backend " + ctx->backend_name;
        ctx->log_fn(ctx->log_payload, LANGSVR_LOG_INFO, msg.c_str());
    }
    *out = ctx.release();
    return LANGSVR_OK;
    LANGSVR_API_END(nullptr)
}

LANGSVR_API void langsvr_context_retain(langsvr_context* context) {
    if (context) context->refs.fetch_add(1, std::memory_order_relaxed);
}

LANGSVR_API void langsvr_context_release(langsvr_context* context) {
    if (context && context->refs.fetch_sub(1, std::memory_order_acq_rel) == 1) delete context;
}

LANGSVR_API int32_t langsvr_context_backend(const langsvr_context* context) { return context ? context->backend : -1; }

LANGSVR_API const char* langsvr_context_backend_name(const langsvr_context* context) {
    return context ? context->backend_name.c_str() : "";
}

LANGSVR_API langsvr_status langsvr_camera_look_at(langsvr_camera* out, const double eye[3], const double target[3],
                                                  const double up[3], int32_t width, int32_t height, double fov_x_degrees) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(out && eye && target && up, "a pointer argument is NULL");
    LANGSVR_CHECK_ARG(width > 0 && height > 0 && width <= 65535 && height <= 65535, "width and height must be in 1..65535");
    LANGSVR_CHECK_ARG(fov_x_degrees > 0 && fov_x_degrees < 180, "fov_x_degrees must be in (0, 180)");
    const Vec3d e{eye[0], eye[1], eye[2]}, t{target[0], target[1], target[2]}, u{up[0], up[1], up[2]};
    const Camera cam = Camera::look_at(e, t, u, width, height, fov_x_degrees * M_PI / 180.0);
    validate_camera(cam, "langsvr_camera_look_at");
    *out = capi::from_camera(cam);
    return LANGSVR_OK;
    LANGSVR_API_END(nullptr)
}

}  // extern "C"
