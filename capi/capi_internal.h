// SPDX-License-Identifier: Apache-2.0
// The C ABI's internals: handle structs, the try/catch shell every entry point runs in, and the
// thread-local error message. The only place that sees both the C header and the C++ core.
#pragma once

#include <algorithm>
#include <atomic>
#include <cstring>
#include <memory>
#include <mutex>
#include <new>
#include <string>

#include "langsvr/common.h"
#include "langsvr/langsvr.h"
#include "langsvr/language/text_encoder.h"
#include "langsvr/query/scene_query.h"
#include "langsvr/query/scene_query_cuda.h"
#include "langsvr/render/rasterizer_cuda.h"
#include "langsvr/scene.h"

struct langsvr_context {
    std::atomic<int> refs{1};
    int32_t backend = LANGSVR_BACKEND_CPU;  ///< what AUTO resolved to, never AUTO
    bool backend_asked = false;             ///< the caller named the backend (no fallback to the CPU)
    int cuda_device = 0;
    std::string backend_name;
    void (*log_fn)(void*, int32_t, const char*) = nullptr;
    void* log_payload = nullptr;
    langsvr::TextEncoderSettings text_settings;
};

struct langsvr_scene {
    std::atomic<int> refs{1};
    langsvr_context* context = nullptr;  ///< retained
    langsvr::Scene scene;
    /// With the CUDA backend: the scene's device copies, made by the first render or 3D query
    /// that needs them (scenes never change after creation) and used by one call at a time.
    mutable std::mutex gpu_mutex;
    mutable std::unique_ptr<langsvr::raster::CudaRasterizer> gpu_raster;
    mutable std::unique_ptr<langsvr::query::CudaSceneQuery> gpu_query;
};

struct langsvr_query_result {
    std::atomic<int> refs{1};
    langsvr_scene* scene = nullptr;  ///< retained
    langsvr::query::SceneQueryResult result;
};

namespace langsvr::capi {

/// Records `message` as this thread's last error (and sends it to the context's log) and returns `status`.
langsvr_status fail(langsvr_status status, const std::string& message, const langsvr_context* context = nullptr);
/// Clears this thread's last error (called on entry of every function that can fail).
void clear_error();
langsvr_status status_of(Status s);
/// Maps the exception in flight (inside a catch block) to a status and records its message.
langsvr_status handle_exception(const char* function, const langsvr_context* context);

/// Copies a versioned struct from the caller: `size` bytes of it at most (older callers pass
/// smaller structs; the rest keeps the defaults in `out`). Throws Error(version_mismatch) for a
/// size of 0 or smaller than the first published version `min_size`.
template <class T>
void copy_versioned(const T* in, uint32_t size, size_t min_size, T& out, const char* name) {
    if (size == 0 || size < min_size)
        throw Error(Status::version_mismatch, std::string(name) + ": struct_size " + std::to_string(size) +
                                                  " is smaller than the oldest supported layout (" + std::to_string(min_size) + ")");
    std::memcpy(static_cast<void*>(&out), in, std::min<size_t>(size, sizeof(T)));
}

/// Fills a caller's options struct of `size` bytes with `defaults` (the *_options_init
/// functions): fields this library does not know (a newer caller's) are zeroed.
template <class T>
void init_versioned(T* out, uint32_t size, size_t min_size, const T& defaults, const char* name) {
    if (size == 0 || size < min_size)
        throw Error(Status::version_mismatch, std::string(name) + ": struct_size " + std::to_string(size) +
                                                  " is smaller than the oldest supported layout (" + std::to_string(min_size) + ")");
    std::memset(static_cast<void*>(out), 0, size);
    std::memcpy(static_cast<void*>(out), &defaults, std::min<size_t>(size, sizeof(T)));
    out->struct_size = size;
}

Camera to_camera(const langsvr_camera& c);
langsvr_camera from_camera(const Camera& c);

/// The factor langsvr_render's supersample 0 means: the scene's training factor when it was
/// trained supersampled (metadata "training_options"), else 1 (capi/backend.cpp).
double scene_supersample(const Scene& scene);
/// Renders raster channels of the scene with its context's backend (capi/backend.cpp).
void render_scene(const langsvr_scene& scene, const Camera& camera, uint32_t channels, raster::RenderResult<float>& out);
/// query::query_scene with the context's backend: on the GPU the feature render of the 2D answer
/// and, without a camera, the whole 3D answer (query::CudaSceneQuery; scenes with feature
/// modulation are answered on the CPU).
query::SceneQueryResult answer_query(const langsvr_scene& scene, const query::QueryEmbeddings& embeddings,
                                     query::SceneQueryOptions options);

}  // namespace langsvr::capi

/// Every entry point that can fail: clears the error, runs the body, maps exceptions.
#define LANGSVR_API_BEGIN \
    langsvr::capi::clear_error(); \
    try {
#define LANGSVR_API_END(context) \
    } \
    catch (...) { \
        return langsvr::capi::handle_exception(__func__, context); \
    }

#define LANGSVR_CHECK_ARG(cond, message) \
    do { \
        if (!(cond)) return langsvr::capi::fail(LANGSVR_ERROR_INVALID_ARGUMENT, std::string(__func__) + ": " + (message)); \
    } while (0)
