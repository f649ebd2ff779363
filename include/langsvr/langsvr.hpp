// SPDX-License-Identifier: Apache-2.0
/// @file langsvr.hpp
/// @brief Header-only C++17 RAII wrappers over the stable C ABI (langsvr.h), for engines in C++.
///
/// Everything here is inline over the C functions, so it adds nothing to the ABI: a program built
/// with this header links liblangsvr.so exactly as a C program does. The namespace is
/// `langsvr::api`, apart from the library's internal C++ namespace `langsvr`.
///
///     langsvr::api::Context ctx = langsvr::api::Context::create();
///     langsvr::api::Scene scene = ctx.load("room.lsvr");
///     langsvr::api::Camera cam = scene.num_cameras() ? scene.camera(0) : langsvr::api::Camera::look_at(...);
///     std::vector<float> rgb = scene.render_rgb(cam);                  // [h, w, 3]
///     langsvr::api::QueryResult hit = scene.query("red ball", &cam);
///     if (auto box = hit.best_box()) use(box->center);
///
/// @note Handles: Context, Scene and QueryResult hold one reference each. Copying retains, moving
///       transfers, the destructor releases; a default-constructed one is empty (`!handle`). The C
///       handles retain their parents, so objects may be destroyed in any order.
/// @note Errors: every failing C call throws api::Error, a std::runtime_error carrying the status
///       and langsvr_last_error()'s message. Answers that are legitimately absent (no best box, no
///       2D map) are std::optional / empty views instead.
/// @note Thread safety is the C API's: a Scene may be rendered and queried from many threads;
///       the handle objects themselves are not synchronised (copy them per thread, that is cheap).
#ifndef LANGSVR_HPP
#define LANGSVR_HPP

#include <array>
#include <cstddef>
#include <cstdint>
#include <exception>
#include <functional>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "langsvr/langsvr.h"

namespace langsvr::api {

// ---- errors -------------------------------------------------------------------------------------

/// A failed C call: status() is the langsvr_status, what() the thread's langsvr_last_error().
class Error : public std::runtime_error {
public:
    Error(langsvr_status status, const std::string& message) : std::runtime_error(message), m_status(status) {}
    langsvr_status status() const noexcept { return m_status; }
    /// "LANGSVR_ERROR_IO" etc.
    const char* status_name() const noexcept { return langsvr_status_string(m_status); }

private:
    langsvr_status m_status;
};

/// Throws Error for a failed status, with langsvr_last_error() (or the status name if it is empty).
inline void check(langsvr_status status) {
    if (status == LANGSVR_OK) return;
    const char* message = langsvr_last_error();
    throw Error(status, message && *message ? std::string(message) : std::string(langsvr_status_string(status)));
}

/// The library's version at run time, and whether it is the one these headers describe.
inline uint32_t version() noexcept { return langsvr_version(); }
inline std::string version_string() { return langsvr_version_string(); }
inline bool library_matches_headers() noexcept { return langsvr_version() == uint32_t(LANGSVR_VERSION_NUMBER); }

// ---- small value types --------------------------------------------------------------------------

using Vec3 = std::array<double, 3>;

/// An axis-aligned world-space box with its centre (the centroid of the voxels for instances).
struct Box {
    Vec3 min{}, max{}, center{};
};

/// One connected group of voxels answering a query.
struct Instance {
    Box box;
    uint64_t voxels = 0;
    float peak_relevancy = 0;
};

/// A pinhole camera (OpenCV axes: x right, y down, z forward), layout-compatible with langsvr_camera.
struct Camera : langsvr_camera {
    Camera() : langsvr_camera{} {}
    Camera(const langsvr_camera& c) : langsvr_camera(c) {}  // NOLINT: implicit on purpose

    /// A camera at `eye` looking at `target`, `up` appearing up, horizontal field of view in degrees.
    static Camera look_at(const Vec3& eye, const Vec3& target, const Vec3& up, int32_t width, int32_t height,
                          double fov_x_degrees = 60.0) {
        Camera c;
        check(langsvr_camera_look_at(&c, eye.data(), target.data(), up.data(), width, height, fov_x_degrees));
        return c;
    }
    Vec3 eye() const { return {position[0], position[1], position[2]}; }
    /// Viewing direction (camera +z) in world space.
    Vec3 forward() const { return {rotation[2], rotation[5], rotation[8]}; }
    std::size_t pixels() const { return std::size_t(width > 0 ? width : 0) * std::size_t(height > 0 ? height : 0); }
};

/// A borrowed, read-only row-major image owned by a QueryResult (valid while that result lives).
template <class T>
struct ImageView {
    const T* data = nullptr;
    int32_t width = 0, height = 0;
    bool empty() const noexcept { return data == nullptr; }
    explicit operator bool() const noexcept { return data != nullptr; }
    std::size_t size() const noexcept { return std::size_t(width) * std::size_t(height); }
    const T& operator()(int32_t x, int32_t y) const {
        return data[std::size_t(y) * std::size_t(width) + std::size_t(x)];
    }
    std::vector<T> to_vector() const { return data ? std::vector<T>(data, data + size()) : std::vector<T>{}; }
};

/// A borrowed, read-only array owned by a QueryResult (per voxel).
template <class T>
struct ArrayView {
    const T* data = nullptr;
    uint64_t count = 0;
    const T* begin() const noexcept { return data; }
    const T* end() const noexcept { return data + count; }
    std::size_t size() const noexcept { return std::size_t(count); }
    const T& operator[](std::size_t i) const { return data[i]; }
};

/// Rendered images, each [height, width, channels] row-major, top row first; empty if not asked for.
struct Images {
    int32_t width = 0, height = 0;
    int32_t feature_dim = 0;
    std::vector<float> rgb;         ///< 3 floats per pixel, linear [0, 1]
    std::vector<float> depth;       ///< z-depth, 0 where empty
    std::vector<float> normal;      ///< 3 floats per pixel, world space
    std::vector<float> feature;     ///< feature_dim floats per pixel
    std::vector<float> confidence;  ///< in (0, 1)
    std::vector<float> alpha;       ///< opacity
    std::vector<float> median_depth;  ///< z-depth where the transmittance falls to 0.5, 0 where it never does
};

// ---- option structs: the C structs with their defaults filled in ----------------------------------

/// langsvr_context_options with defaults (AUTO backend, all cores).
struct ContextOptions : langsvr_context_options {
    ContextOptions() : langsvr_context_options{} {
        check(langsvr_context_options_init(this, uint32_t(sizeof(langsvr_context_options))));
    }
};

/// langsvr_query_options with defaults; `camera` asks for a 2D relevancy map and mask.
struct QueryOptions : langsvr_query_options {
    QueryOptions() : langsvr_query_options{} {
        check(langsvr_query_options_init(this, uint32_t(sizeof(langsvr_query_options))));
    }
};

/// langsvr_mesh_options with defaults (the scene's cameras, adaptive band, alpha 0.5).
struct MeshOptions : langsvr_mesh_options {
    MeshOptions() : langsvr_mesh_options{} {
        check(langsvr_mesh_options_init(this, uint32_t(sizeof(langsvr_mesh_options))));
    }
};

/// langsvr_train_options with defaults, plus C++ conveniences used by Context::train().
struct TrainOptions : langsvr_train_options {
    TrainOptions() : langsvr_train_options{} {
        check(langsvr_train_options_init(this, uint32_t(sizeof(langsvr_train_options))));
    }
    /// "name=value" overrides, passed after any in the C `overrides` array.
    std::vector<std::string> option_overrides;
    /// Called every progress_every iterations (on the training thread); return false to cancel.
    /// An exception thrown here cancels training and is rethrown from train().
    std::function<bool(const langsvr_progress&)> on_progress;
};

// ---- handles ------------------------------------------------------------------------------------

namespace detail {

template <class T>
struct HandleTraits;
template <>
struct HandleTraits<langsvr_context> {
    static void retain(langsvr_context* h) noexcept { langsvr_context_retain(h); }
    static void release(langsvr_context* h) noexcept { langsvr_context_release(h); }
};
template <>
struct HandleTraits<langsvr_scene> {
    static void retain(langsvr_scene* h) noexcept { langsvr_scene_retain(h); }
    static void release(langsvr_scene* h) noexcept { langsvr_scene_release(h); }
};
template <>
struct HandleTraits<langsvr_query_result> {
    static void retain(langsvr_query_result* h) noexcept { langsvr_query_result_retain(h); }
    static void release(langsvr_query_result* h) noexcept { langsvr_query_result_release(h); }
};
template <>
struct HandleTraits<langsvr_mesh> {
    static void retain(langsvr_mesh* h) noexcept { langsvr_mesh_retain(h); }
    static void release(langsvr_mesh* h) noexcept { langsvr_mesh_release(h); }
};

/// One counted reference to a C handle.
template <class T>
class Handle {
public:
    Handle() noexcept = default;
    Handle(const Handle& other) noexcept : m_handle(other.m_handle) { HandleTraits<T>::retain(m_handle); }
    Handle(Handle&& other) noexcept : m_handle(std::exchange(other.m_handle, nullptr)) {}
    Handle& operator=(const Handle& other) noexcept {
        if (this != &other) {
            HandleTraits<T>::retain(other.m_handle);
            HandleTraits<T>::release(m_handle);
            m_handle = other.m_handle;
        }
        return *this;
    }
    Handle& operator=(Handle&& other) noexcept {
        if (this != &other) {
            HandleTraits<T>::release(m_handle);
            m_handle = std::exchange(other.m_handle, nullptr);
        }
        return *this;
    }
    ~Handle() { HandleTraits<T>::release(m_handle); }

    /// The C handle (borrowed: still owned by this object).
    T* get() const noexcept { return m_handle; }
    explicit operator bool() const noexcept { return m_handle != nullptr; }
    /// Gives up this object's reference and returns it (the caller must release it).
    T* detach() noexcept { return std::exchange(m_handle, nullptr); }
    /// Drops the reference; the object becomes empty.
    void reset() noexcept { HandleTraits<T>::release(std::exchange(m_handle, nullptr)); }

protected:
    struct Adopt {};
    Handle(T* handle, Adopt) noexcept : m_handle(handle) {}
    /// Throws Error(INVALID_ARGUMENT) from a method called on an empty object.
    T* checked(const char* what) const {
        if (!m_handle) throw Error(LANGSVR_ERROR_INVALID_ARGUMENT, std::string(what) + ": the object is empty");
        return m_handle;
    }

private:
    T* m_handle = nullptr;
};

}  // namespace detail

class Scene;
class QueryResult;

/// A backend (CPU or CUDA) with its logging and text-encoder settings; shared by scenes.
class Context : public detail::Handle<langsvr_context> {
public:
    Context() noexcept = default;
    /// Takes over one reference of `handle` (as returned by langsvr_context_create).
    static Context adopt(langsvr_context* handle) noexcept { return Context(handle, Adopt{}); }
    /// Shares `handle`, adding a reference.
    static Context share(langsvr_context* handle) noexcept {
        langsvr_context_retain(handle);
        return adopt(handle);
    }

    /// A context for `backend` (LANGSVR_BACKEND_AUTO, _CPU or _CUDA) with default settings.
    static Context create(int32_t backend = LANGSVR_BACKEND_AUTO) {
        ContextOptions options;
        options.backend = backend;
        return create(options);
    }
    static Context create(const langsvr_context_options& options) {
        langsvr_context* handle = nullptr;
        check(langsvr_context_create(&handle, &options));
        return adopt(handle);
    }

    /// LANGSVR_BACKEND_CPU or LANGSVR_BACKEND_CUDA (never AUTO).
    int32_t backend() const { return langsvr_context_backend(checked("Context::backend")); }
    std::string backend_name() const { return langsvr_context_backend_name(checked("Context::backend_name")); }

    /// Loads a `.lsvr` scene (Error IO, FORMAT or VERSION on failure).
    inline Scene load(const std::string& path) const;
    /// Trains a scene from "synth", "synth:SEED", a NeRF transforms json or a COLMAP folder. Blocks.
    inline Scene train(const std::string& dataset, const TrainOptions& options = TrainOptions()) const;

private:
    using Handle::Handle;
};

/// The answer to one text or embedding query; keeps its scene alive.
class QueryResult : public detail::Handle<langsvr_query_result> {
public:
    QueryResult() noexcept = default;
    static QueryResult adopt(langsvr_query_result* handle) noexcept { return QueryResult(handle, Adopt{}); }
    static QueryResult share(langsvr_query_result* handle) noexcept {
        langsvr_query_result_retain(handle);
        return adopt(handle);
    }

    /// 2D relevancy in (0, 1) for the query's camera; empty if the query had no camera.
    ImageView<float> relevancy_map() const {
        ImageView<float> v;
        v.data = langsvr_query_result_relevancy_map(checked("QueryResult::relevancy_map"), &v.width, &v.height);
        return v;
    }
    /// 2D mask (1 = the object) for the query's camera; empty if the query had no camera.
    ImageView<uint8_t> mask() const {
        ImageView<uint8_t> v;
        v.data = langsvr_query_result_mask(checked("QueryResult::mask"), &v.width, &v.height);
        return v;
    }
    /// Pixel (x, y) of the best 2D match, or nullopt without a 2D map.
    std::optional<std::pair<int32_t, int32_t>> best_pixel() const {
        int32_t x = 0, y = 0;
        const langsvr_status s = langsvr_query_result_best_pixel(checked("QueryResult::best_pixel"), &x, &y);
        if (s == LANGSVR_ERROR_NOT_FOUND) return std::nullopt;
        check(s);
        return std::make_pair(x, y);
    }
    /// Per-voxel relevancy, in the scene's voxel order.
    ArrayView<float> voxel_relevancy() const {
        ArrayView<float> v;
        v.data = langsvr_query_result_voxel_relevancy(checked("QueryResult::voxel_relevancy"), &v.count);
        return v;
    }
    /// Per-voxel 3D mask (1 = relevant and not empty).
    ArrayView<uint8_t> voxel_mask() const {
        ArrayView<uint8_t> v;
        v.data = langsvr_query_result_voxel_mask(checked("QueryResult::voxel_mask"), &v.count);
        return v;
    }
    /// The box of the best-matching instance, or nullopt if no voxel passed the threshold.
    std::optional<Box> best_box() const {
        Box b;
        const langsvr_status s = langsvr_query_result_best_box(checked("QueryResult::best_box"), b.min.data(),
                                                               b.max.data(), b.center.data());
        if (s == LANGSVR_ERROR_NOT_FOUND) return std::nullopt;
        check(s);
        return b;
    }
    int32_t num_instances() const { return langsvr_query_result_num_instances(checked("QueryResult::num_instances")); }
    /// Instance `index` (< num_instances()), largest peak relevancy first.
    Instance instance(int32_t index) const {
        Instance i;
        check(langsvr_query_result_instance(checked("QueryResult::instance"), index, i.box.min.data(), i.box.max.data(),
                                            i.box.center.data(), &i.voxels, &i.peak_relevancy));
        return i;
    }
    std::vector<Instance> instances() const {
        std::vector<Instance> all;
        const int32_t n = num_instances();
        all.reserve(std::size_t(n > 0 ? n : 0));
        for (int32_t i = 0; i < n; ++i) all.push_back(instance(i));
        return all;
    }
    /// Writes the masked voxels as a binary PLY point cloud.
    void save_ply(const std::string& path) const {
        check(langsvr_query_result_save_ply(checked("QueryResult::save_ply"), path.c_str()));
    }
    /// Writes the masked voxels as boxes: .ply, .gltf or .glb by the extension (one glTF node per instance).
    void save_voxels(const std::string& path) const {
        check(langsvr_query_result_save_voxels(checked("QueryResult::save_voxels"), path.c_str()));
    }

private:
    using Handle::Handle;
};

/// A surface mesh extracted from a scene (Scene::extract_mesh).
class Mesh : public detail::Handle<langsvr_mesh> {
public:
    Mesh() noexcept = default;
    static Mesh adopt(langsvr_mesh* handle) noexcept { return Mesh(handle, Adopt{}); }
    static Mesh share(langsvr_mesh* handle) noexcept {
        langsvr_mesh_retain(handle);
        return adopt(handle);
    }

    /// Vertex positions, 3 floats each (count = vertices).
    ArrayView<float> positions() const {
        ArrayView<float> v;
        v.data = langsvr_mesh_positions(checked("Mesh::positions"), &v.count);
        v.count *= 3;
        return v;
    }
    /// Unit vertex normals, 3 floats each.
    ArrayView<float> normals() const {
        ArrayView<float> v;
        v.data = langsvr_mesh_normals(checked("Mesh::normals"), &v.count);
        v.count *= 3;
        return v;
    }
    /// 8-bit vertex colours, 3 bytes each.
    ArrayView<uint8_t> colors() const {
        ArrayView<uint8_t> v;
        v.data = langsvr_mesh_colors(checked("Mesh::colors"), &v.count);
        v.count *= 3;
        return v;
    }
    /// Triangle vertex indices, 3 each.
    ArrayView<uint32_t> triangles() const {
        ArrayView<uint32_t> v;
        v.data = langsvr_mesh_triangles(checked("Mesh::triangles"), &v.count);
        v.count *= 3;
        return v;
    }
    /// Per-vertex query relevancy; empty for a mesh made without a query.
    ArrayView<float> relevancy() const {
        ArrayView<float> v;
        v.data = langsvr_mesh_relevancy(checked("Mesh::relevancy"), &v.count);
        return v;
    }
    /// Per-vertex query instance (-1: none); empty without a query.
    ArrayView<int32_t> labels() const {
        ArrayView<int32_t> v;
        v.data = langsvr_mesh_labels(checked("Mesh::labels"), &v.count);
        return v;
    }
    /// Writes .ply, .gltf or .glb by the extension (with a query, one glTF node per instance).
    void save(const std::string& path) const { check(langsvr_mesh_save(checked("Mesh::save"), path.c_str())); }

private:
    using Handle::Handle;
};

/// A loaded or trained scene: immutable, renderable and queryable from many threads.
class Scene : public detail::Handle<langsvr_scene> {
public:
    Scene() noexcept = default;
    static Scene adopt(langsvr_scene* handle) noexcept { return Scene(handle, Adopt{}); }
    static Scene share(langsvr_scene* handle) noexcept {
        langsvr_scene_retain(handle);
        return adopt(handle);
    }

    langsvr_scene_info info() const {
        langsvr_scene_info i{};
        i.struct_size = uint32_t(sizeof i);
        check(langsvr_scene_get_info(checked("Scene::info"), &i));
        return i;
    }
    /// The centre of the main region's bounds.
    Vec3 center() const {
        const langsvr_scene_info i = info();
        return {0.5 * (i.bounds_min[0] + i.bounds_max[0]), 0.5 * (i.bounds_min[1] + i.bounds_max[1]),
                0.5 * (i.bounds_min[2] + i.bounds_max[2])};
    }
    int32_t num_cameras() const { return info().num_cameras; }
    /// Stored camera `index` (Error NOT_FOUND if out of range).
    Camera camera(int32_t index) const {
        Camera c;
        check(langsvr_scene_get_camera(checked("Scene::camera"), index, &c));
        return c;
    }
    void save(const std::string& path) const { check(langsvr_scene_save(checked("Scene::save"), path.c_str())); }

    /// Renders into caller-owned buffers (no allocation: for an engine's own framebuffers).
    void render_into(const langsvr_camera& camera, const langsvr_render_buffers& buffers) const {
        check(langsvr_render(checked("Scene::render_into"), &camera, &buffers));
    }
    /// Renders the LANGSVR_CHANNEL_* `channels` into new buffers; `supersample` as in
    /// langsvr_render_buffers (0: the scene's own factor).
    Images render(const langsvr_camera& camera, uint32_t channels = LANGSVR_CHANNEL_RGB, float supersample = 0.0f) const {
        Images out;
        out.width = camera.width;
        out.height = camera.height;
        const std::size_t n = Camera(camera).pixels();
        langsvr_render_buffers b{};
        b.struct_size = uint32_t(sizeof b);
        b.channels = channels;
        auto take = [&](uint32_t bit, std::vector<float>& v, std::size_t per_pixel) -> float* {
            if (!(channels & bit)) return nullptr;
            v.assign(n * per_pixel, 0.0f);
            return v.data();
        };
        if (channels & LANGSVR_CHANNEL_FEATURE) out.feature_dim = info().feature_dim;
        b.rgb = take(LANGSVR_CHANNEL_RGB, out.rgb, 3);
        b.depth = take(LANGSVR_CHANNEL_DEPTH, out.depth, 1);
        b.normal = take(LANGSVR_CHANNEL_NORMAL, out.normal, 3);
        b.feature = take(LANGSVR_CHANNEL_FEATURE, out.feature, std::size_t(out.feature_dim > 0 ? out.feature_dim : 0));
        b.confidence = take(LANGSVR_CHANNEL_CONFIDENCE, out.confidence, 1);
        b.alpha = take(LANGSVR_CHANNEL_ALPHA, out.alpha, 1);
        b.median_depth = take(LANGSVR_CHANNEL_MEDIAN_DEPTH, out.median_depth, 1);
        b.supersample = supersample;
        render_into(camera, b);
        return out;
    }
    /// Renders linear RGB in [0, 1], [height, width, 3].
    std::vector<float> render_rgb(const langsvr_camera& camera) const {
        return std::move(render(camera, LANGSVR_CHANNEL_RGB).rgb);
    }

    /// Relevancy of `text` over the scene; with a camera, also its 2D map and mask.
    QueryResult query(const std::string& text, const langsvr_camera* camera = nullptr) const {
        QueryOptions options;
        options.camera = camera;
        return query(text, options);
    }
    QueryResult query(const std::string& text, const langsvr_query_options& options) const {
        langsvr_query_result* handle = nullptr;
        check(langsvr_query_text(&handle, checked("Scene::query"), text.c_str(), &options));
        return QueryResult::adopt(handle);
    }
    /// The scene's surface: median depth of the cameras (default: the stored ones) fused at the
    /// grid points, then marching cubes; options.query attaches a query's answer per vertex.
    Mesh extract_mesh(const langsvr_mesh_options& options = MeshOptions()) const {
        langsvr_mesh* handle = nullptr;
        check(langsvr_mesh_extract(&handle, checked("Scene::extract_mesh"), &options));
        return Mesh::adopt(handle);
    }
    /// The same for a caller-computed embedding (e.g. from the engine's own CLIP).
    QueryResult query_embedding(const std::vector<float>& embedding,
                                const langsvr_query_options& options = QueryOptions()) const {
        langsvr_query_result* handle = nullptr;
        check(langsvr_query_embedding(&handle, checked("Scene::query_embedding"), embedding.data(), embedding.size(),
                                      &options));
        return QueryResult::adopt(handle);
    }

private:
    using Handle::Handle;
};

inline Scene Context::load(const std::string& path) const {
    langsvr_scene* handle = nullptr;
    check(langsvr_scene_load(&handle, checked("Context::load"), path.c_str()));
    return Scene::adopt(handle);
}

namespace detail {

/// Carries a C++ progress callback through the C function pointer; exceptions stop at the ABI.
struct ProgressTrampoline {
    const std::function<bool(const langsvr_progress&)>* fn = nullptr;
    std::exception_ptr error;
    static int32_t call(void* payload, const langsvr_progress* progress) noexcept {
        auto* self = static_cast<ProgressTrampoline*>(payload);
        try {
            return (*self->fn)(*progress) ? 0 : 1;
        } catch (...) {
            self->error = std::current_exception();
            return 1;
        }
    }
};

}  // namespace detail

inline Scene Context::train(const std::string& dataset, const TrainOptions& options) const {
    langsvr_train_options c = options;  // the C part
    c.struct_size = uint32_t(sizeof c);
    std::vector<const char*> overrides;
    if (!options.option_overrides.empty()) {
        for (uint32_t i = 0; i < c.num_overrides; ++i) overrides.push_back(c.overrides[i]);
        for (const std::string& o : options.option_overrides) overrides.push_back(o.c_str());
        c.overrides = overrides.data();
        c.num_overrides = uint32_t(overrides.size());
    }
    detail::ProgressTrampoline trampoline;
    if (options.on_progress) {
        trampoline.fn = &options.on_progress;
        c.progress_fn = &detail::ProgressTrampoline::call;
        c.progress_payload = &trampoline;
    }
    langsvr_scene* handle = nullptr;
    const langsvr_status s = langsvr_train(&handle, checked("Context::train"), dataset.c_str(), &c);
    if (trampoline.error) std::rethrow_exception(trampoline.error);
    check(s);
    return Scene::adopt(handle);
}

}  // namespace langsvr::api

#endif  // LANGSVR_HPP
