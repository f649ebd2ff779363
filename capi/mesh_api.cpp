// SPDX-License-Identifier: Apache-2.0
// The C ABI's meshes: surface extraction from a scene, vertex and triangle arrays, saving.
#include <fmt/format.h>

#include <cmath>

#include "capi_internal.h"
#include "langsvr/io/mesh_io.h"
#include "langsvr/mesh/scene_mesh.h"

using namespace langsvr;

// The accessors hand out the vectors' storage as flat arrays.
static_assert(sizeof(Vec3f) == 3 * sizeof(float), "Vec3f must be three packed floats");
static_assert(sizeof(std::array<uint8_t, 3>) == 3, "colours must be three packed bytes");

struct langsvr_mesh {
    std::atomic<int> refs{1};
    langsvr_context* context = nullptr;  ///< retained (for error logging)
    SceneMesh mesh;                      ///< the whole surface; with a query, relevancy and labels set
    std::vector<MeshPart> parts;         ///< what save writes: per instance + "rest", or one "scene"
};

namespace {

constexpr size_t kMeshOptionsV1 = sizeof(langsvr_mesh_options);

langsvr_mesh_options default_mesh_options() {
    langsvr_mesh_options o{};
    o.struct_size = sizeof o;
    o.min_alpha = 0.5f;
    return o;
}

}  // namespace

extern "C" {

LANGSVR_API langsvr_status langsvr_mesh_options_init(langsvr_mesh_options* options, uint32_t struct_size) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(options, "options is NULL");
    capi::init_versioned(options, struct_size, kMeshOptionsV1, default_mesh_options(), "langsvr_mesh_options_init");
    return LANGSVR_OK;
    LANGSVR_API_END(nullptr)
}

LANGSVR_API langsvr_status langsvr_mesh_extract(langsvr_mesh** out, const langsvr_scene* scene, const langsvr_mesh_options* options) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(out && scene, "out or scene is NULL");
    *out = nullptr;
    langsvr_mesh_options o = default_mesh_options();
    if (options) capi::copy_versioned(options, options->struct_size, kMeshOptionsV1, o, "langsvr_mesh_options");
    LANGSVR_CHECK_ARG(o.num_cameras >= 0 && (o.num_cameras == 0 || o.cameras), "cameras is NULL but num_cameras > 0");
    LANGSVR_CHECK_ARG(std::isfinite(o.band) && o.band >= 0, "band must be finite and >= 0");
    LANGSVR_CHECK_ARG(std::isfinite(o.min_alpha), "min_alpha must be finite");
    LANGSVR_CHECK_ARG(!o.query || o.query->scene == scene, "the query result belongs to another scene");
    std::vector<Camera> cameras;
    if (o.cameras)
        for (int32_t i = 0; i < o.num_cameras; ++i) {
            try {
                cameras.push_back(capi::to_camera(o.cameras[i]));
            } catch (const Error& e) {
                throw Error(e.status(), fmt::format("langsvr_mesh_extract: cameras[{}]: {}", i, e.what()));
            }
        }
    else
        for (const SceneCamera& c : scene->scene.cameras) cameras.push_back(c.camera);
    LANGSVR_CHECK_ARG(!cameras.empty(), "no cameras given and the scene stores none");
    SceneMeshOptions mo;
    mo.tsdf.band = o.band;
    mo.tsdf.min_alpha = o.min_alpha;
    mo.inside_only = o.all_voxels == 0;
    auto mesh = std::make_unique<langsvr_mesh>();
    mesh->mesh = extract_scene_mesh(scene->scene.voxels, cameras, mo);
    if (o.query) {
        mesh->parts = query_mesh_parts(mesh->mesh, o.query->result, true);
        apply_query(mesh->mesh, o.query->result);  // the arrays the accessors hand out
    } else {
        mesh->parts.push_back({"scene", -1, mesh->mesh.mesh});
    }
    mesh->context = scene->context;
    langsvr_context_retain(mesh->context);
    *out = mesh.release();
    return LANGSVR_OK;
    LANGSVR_API_END(scene ? scene->context : nullptr)
}

LANGSVR_API void langsvr_mesh_retain(langsvr_mesh* mesh) {
    if (mesh) mesh->refs.fetch_add(1, std::memory_order_relaxed);
}

LANGSVR_API void langsvr_mesh_release(langsvr_mesh* mesh) {
    if (mesh && mesh->refs.fetch_sub(1, std::memory_order_acq_rel) == 1) {
        langsvr_context* context = mesh->context;
        delete mesh;
        langsvr_context_release(context);
    }
}

LANGSVR_API const float* langsvr_mesh_positions(const langsvr_mesh* mesh, uint64_t* count) {
    if (count) *count = mesh ? mesh->mesh.mesh.num_vertices() : 0;
    return mesh && !mesh->mesh.mesh.positions.empty() ? &mesh->mesh.mesh.positions[0].x : nullptr;
}

LANGSVR_API const float* langsvr_mesh_normals(const langsvr_mesh* mesh, uint64_t* count) {
    if (count) *count = mesh ? mesh->mesh.mesh.normals.size() : 0;
    return mesh && !mesh->mesh.mesh.normals.empty() ? &mesh->mesh.mesh.normals[0].x : nullptr;
}

LANGSVR_API const uint8_t* langsvr_mesh_colors(const langsvr_mesh* mesh, uint64_t* count) {
    if (count) *count = mesh ? mesh->mesh.mesh.colors.size() : 0;
    return mesh && !mesh->mesh.mesh.colors.empty() ? mesh->mesh.mesh.colors[0].data() : nullptr;
}

LANGSVR_API const uint32_t* langsvr_mesh_triangles(const langsvr_mesh* mesh, uint64_t* count) {
    if (count) *count = mesh ? mesh->mesh.mesh.num_triangles() : 0;
    return mesh && !mesh->mesh.mesh.indices.empty() ? mesh->mesh.mesh.indices.data() : nullptr;
}

LANGSVR_API const float* langsvr_mesh_relevancy(const langsvr_mesh* mesh, uint64_t* count) {
    if (count) *count = mesh ? mesh->mesh.mesh.relevancy.size() : 0;
    return mesh && !mesh->mesh.mesh.relevancy.empty() ? mesh->mesh.mesh.relevancy.data() : nullptr;
}

LANGSVR_API const int32_t* langsvr_mesh_labels(const langsvr_mesh* mesh, uint64_t* count) {
    if (count) *count = mesh ? mesh->mesh.mesh.labels.size() : 0;
    return mesh && !mesh->mesh.mesh.labels.empty() ? mesh->mesh.mesh.labels.data() : nullptr;
}

LANGSVR_API langsvr_status langsvr_mesh_save(const langsvr_mesh* mesh, const char* path_utf8) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(mesh && path_utf8, "mesh or path is NULL");
    write_mesh(path_utf8, mesh->parts);
    return LANGSVR_OK;
    LANGSVR_API_END(mesh ? mesh->context : nullptr)
}

}  // extern "C"
