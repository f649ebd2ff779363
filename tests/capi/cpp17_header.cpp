// SPDX-License-Identifier: Apache-2.0
// Compile-only: langsvr.hpp (and through it langsvr.h) under strict C++17 with -Werror, using no
// header of the C++ core. Instantiates the inline members an engine uses.
#include "langsvr/langsvr.hpp"

#include <algorithm>
#include <type_traits>

static_assert(std::is_nothrow_move_constructible_v<langsvr::api::Scene>);
static_assert(std::is_copy_constructible_v<langsvr::api::QueryResult>);
static_assert(sizeof(langsvr::api::Camera) == sizeof(langsvr_camera));

int langsvr_cpp17_usage(const char* path);
int langsvr_cpp17_usage(const char* path) {
    namespace api = langsvr::api;
    try {
        api::Context ctx = api::Context::create(LANGSVR_BACKEND_CPU);
        api::TrainOptions t;
        t.iterations = 2;
        t.option_overrides = {"lr_sh0=0.01"};
        t.on_progress = [](const langsvr_progress& p) { return p.iteration < 10; };
        api::Scene trained = ctx.train("synth", t);
        api::Scene scene = ctx.load(path);
        api::Scene copy = scene;
        scene = std::move(copy);
        const api::Camera cam = scene.num_cameras() ? scene.camera(0)
                                                    : api::Camera::look_at(scene.center(), {0, 0, 0}, {0, 0, 1}, 8, 8);
        const api::Images img =
            scene.render(cam, LANGSVR_CHANNEL_RGB | LANGSVR_CHANNEL_DEPTH | LANGSVR_CHANNEL_FEATURE);
        const std::vector<float> rgb = scene.render_rgb(cam);
        const api::QueryResult q = scene.query("red ball", &cam);
        api::MeshOptions mo;
        mo.query = q.get();
        const api::Mesh mesh = scene.extract_mesh(mo);
        mesh.save("mesh.glb");
        float extent = 0;
        for (float p : mesh.positions()) extent = std::max(extent, p);
        for (int32_t l : mesh.labels()) extent += float(l) * 0.0f;
        api::QueryOptions qo;
        qo.voxel_threshold = 0.6f;
        const api::QueryResult q2 = scene.query_embedding(std::vector<float>(512, 1.0f), qo);
        const auto px = q.best_pixel();
        const auto box = q.best_box();
        const api::ImageView<float> map = q.relevancy_map();
        const api::ImageView<uint8_t> mask = q.mask();
        float sum = 0;
        for (float v : q.voxel_relevancy()) sum += v;
        for (const api::Instance& i : q.instances()) sum += float(i.voxels);
        q.save_ply(path);
        scene.save(path);
        return int(img.rgb.size() + rgb.size()) + (px ? px->first : 0) + (box ? int(box->center[0]) : 0) +
               int(map.size() + mask.size()) + int(sum) + q2.num_instances() + ctx.backend() +
               int(ctx.backend_name().size()) + int(api::library_matches_headers()) + int(api::version());
    } catch (const api::Error& e) {
        return e.status();
    }
}
