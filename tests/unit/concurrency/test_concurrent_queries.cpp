// SPDX-License-Identifier: Apache-2.0
// One loaded scene rendered and queried from 8 threads at once gives, call for call, the same
// bits as the same calls made one after another. Covered: the C ABI (langsvr_render of every
// channel, langsvr_query_text and langsvr_query_embedding with and without a camera and every
// result getter, langsvr_scene_get_info / get_camera / save, retain / release) and the C++ core
// (raster::render_forward, query::query_scene) on the same scene file.
//
// Self-contained and short (a few seconds in Release), so that it can be rebuilt and run under
// ThreadSanitizer by itself. The scene is trained in-process through the C ABI on a tiny
// procedural room.
#include <doctest/doctest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <functional>
#include <latch>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "langsvr/io/lsvr_file.h"
#include "langsvr/langsvr.h"
#include "langsvr/language/text_encoder.h"
#include "langsvr/query/scene_query.h"
#include "langsvr/render/rasterizer.h"
#include "langsvr/render/scene_render.h"
#include "langsvr/util/files.h"
#include "langsvr/util/parallel.h"
#include "test_support.h"

namespace fs = std::filesystem;
using langsvr::test::TempDir;

namespace {

constexpr int kThreads = 8;
constexpr int kPasses = 3;  // each thread makes every call this many times

/// The bytes of everything a call returned, in a fixed order: equal blobs, equal answers.
struct Blob {
    std::vector<uint8_t> bytes;
    template <class T>
    void add(const T* data, size_t count) {
        add_value(uint64_t(count));
        const auto* p = reinterpret_cast<const uint8_t*>(data);
        if (count) bytes.insert(bytes.end(), p, p + count * sizeof(T));
    }
    template <class T>
    void add_value(const T& v) {
        add_raw(&v, sizeof v);
    }
    template <class T>
    void add(const std::vector<T>& v) {
        add(v.data(), v.size());
    }

private:
    void add_raw(const void* p, size_t n) {
        const auto* b = static_cast<const uint8_t*>(p);
        bytes.insert(bytes.end(), b, b + n);
    }
};

/// A named call whose answer must not depend on what other threads do meanwhile. `thread` is
/// the calling thread's index (only the save call uses it, for a file of its own).
struct Job {
    std::string name;
    std::function<Blob(int thread)> run;
};

#define CALL_OK(expr)                                                        \
    do {                                                                     \
        const langsvr_status s_ = (expr);                                    \
        if (s_ != LANGSVR_OK) throw std::runtime_error(std::string(#expr) + ": " + langsvr_last_error()); \
    } while (0)

Blob render_c(const langsvr_scene* scene, const langsvr_camera& cam, int feature_dim) {
    const size_t pixels = size_t(cam.width) * size_t(cam.height);
    std::vector<float> rgb(pixels * 3), depth(pixels), normal(pixels * 3), feature(pixels * size_t(feature_dim)),
        confidence(pixels), alpha(pixels), median(pixels);
    langsvr_render_buffers b{};
    b.struct_size = sizeof b;
    b.channels = LANGSVR_CHANNEL_RGB | LANGSVR_CHANNEL_DEPTH | LANGSVR_CHANNEL_NORMAL | LANGSVR_CHANNEL_FEATURE |
                 LANGSVR_CHANNEL_CONFIDENCE | LANGSVR_CHANNEL_ALPHA | LANGSVR_CHANNEL_MEDIAN_DEPTH;
    b.rgb = rgb.data();
    b.depth = depth.data();
    b.normal = normal.data();
    b.feature = feature.data();
    b.confidence = confidence.data();
    b.alpha = alpha.data();
    b.median_depth = median.data();
    CALL_OK(langsvr_render(scene, &cam, &b));
    Blob out;
    for (const std::vector<float>* v : {&rgb, &depth, &normal, &feature, &confidence, &alpha, &median}) out.add(*v);
    return out;
}

/// Every getter of a query result.
Blob describe_c(const langsvr_query_result* r) {
    Blob out;
    int32_t w = -1, h = -1;
    const float* map = langsvr_query_result_relevancy_map(r, &w, &h);
    out.add(map, map ? size_t(w) * size_t(h) : 0);
    const uint8_t* mask = langsvr_query_result_mask(r, &w, &h);
    out.add(mask, mask ? size_t(w) * size_t(h) : 0);
    int32_t x = -1, y = -1;
    out.add_value(langsvr_query_result_best_pixel(r, &x, &y));
    out.add_value(x);
    out.add_value(y);
    uint64_t count = 0;
    const float* rel = langsvr_query_result_voxel_relevancy(r, &count);
    out.add(rel, size_t(count));
    const uint8_t* vmask = langsvr_query_result_voxel_mask(r, &count);
    out.add(vmask, size_t(count));
    const int32_t n = langsvr_query_result_num_instances(r);
    out.add_value(n);
    for (int32_t i = 0; i < n; ++i) {
        double bmin[3], bmax[3], center[3];
        uint64_t voxels = 0;
        float peak = 0;
        CALL_OK(langsvr_query_result_instance(r, i, bmin, bmax, center, &voxels, &peak));
        out.add(bmin, 3);
        out.add(bmax, 3);
        out.add(center, 3);
        out.add_value(voxels);
        out.add_value(peak);
    }
    double bmin[3] = {}, bmax[3] = {}, center[3] = {};
    out.add_value(langsvr_query_result_best_box(r, bmin, bmax, center));
    out.add(bmin, 3);
    out.add(bmax, 3);
    out.add(center, 3);
    return out;
}

// The scene trains for a short while only, so its voxels are still faint: below the default
// min_opacity (0.1) no voxel would be masked and instances and boxes would go untested.
constexpr float kMinOpacity = 0.02f;

langsvr_query_options query_options(const langsvr_camera* cam, float voxel_threshold) {
    langsvr_query_options q;
    CALL_OK(langsvr_query_options_init(&q, sizeof q));
    q.camera = cam;
    q.voxel_threshold = voxel_threshold;
    q.min_opacity = kMinOpacity;
    return q;
}

Blob query_text_c(const langsvr_scene* scene, const std::string& text, const langsvr_camera* cam, float threshold) {
    const langsvr_query_options q = query_options(cam, threshold);
    langsvr_query_result* r = nullptr;
    CALL_OK(langsvr_query_text(&r, scene, text.c_str(), &q));
    Blob out = describe_c(r);
    langsvr_query_result_release(r);
    return out;
}

Blob query_embedding_c(const langsvr_scene* scene, const std::vector<float>& e, const langsvr_camera* cam) {
    const langsvr_query_options q = query_options(cam, 0.5f);
    langsvr_query_result* r = nullptr;
    CALL_OK(langsvr_query_embedding(&r, scene, e.data(), e.size(), &q));
    Blob out = describe_c(r);
    langsvr_query_result_release(r);
    return out;
}

Blob render_core(const langsvr::Scene& scene, const langsvr::Camera& cam) {
    using namespace langsvr;
    raster::RenderResult<float> r;
    raster::render_forward(scene.voxels.grid, params_of(scene.voxels), cam, render_settings_for(scene.voxels),
                           raster::channel_rgb | raster::channel_depth | raster::channel_median_depth | raster::channel_normal |
                               raster::channel_feature | raster::channel_confidence,
                           r);
    Blob out;
    for (const std::vector<float>* v : {&r.rgb, &r.depth, &r.median_depth, &r.normal, &r.feature, &r.confidence, &r.transmittance})
        out.add(*v);
    return out;
}

Blob query_core(const langsvr::Scene& scene, const std::string& text, const std::optional<langsvr::Camera>& cam) {
    using namespace langsvr;
    const auto encoder = make_text_encoder(scene.language->text_encoder, {});
    query::SceneQueryOptions o;
    o.camera = cam;
    o.min_opacity = kMinOpacity;
    const query::SceneQueryResult r = query::query_scene(scene, query::embed_text(*encoder, text), o);
    Blob out;
    out.add_value(r.has_map);
    out.add_value(r.width);
    out.add_value(r.height);
    out.add_value(r.level);
    out.add(r.relevancy.data);
    for (const ImageF& m : r.level_maps) out.add(m.data);
    out.add(r.mask.data);
    out.add_value(r.best_x);
    out.add_value(r.best_y);
    out.add(r.voxel_relevancy);
    out.add(r.voxel_mask);
    for (const query::QueryInstance& i : r.instances) {
        out.add(&i.box_min.x, 3);
        out.add(&i.box_max.x, 3);
        out.add(&i.center.x, 3);
        out.add_value(i.voxels);
        out.add_value(i.peak_relevancy);
        out.add_value(i.peak_voxel);
    }
    out.add(r.voxel_instance);
    return out;
}

}  // namespace

TEST_CASE("one scene rendered and queried from 8 threads at once answers exactly as serial calls") {
    // Two worker threads per call (the machine's cores); the 8 callers are on top of that. The
    // C ABI's copy of the core gets its count from the context, the core linked here directly.
    langsvr::set_num_threads(2);
    langsvr_context_options co;
    REQUIRE(langsvr_context_options_init(&co, sizeof co) == LANGSVR_OK);
    co.num_threads = 2;
    langsvr_context* ctx = nullptr;
    REQUIRE(langsvr_context_create(&ctx, &co) == LANGSVR_OK);

    // A tiny trained room with language, saved and loaded back by both APIs.
    const auto train_start = std::chrono::steady_clock::now();
    langsvr_train_options t;
    REQUIRE(langsvr_train_options_init(&t, sizeof t) == LANGSVR_OK);
    t.iterations = 120;
    t.synth_views = 8;
    t.synth_width = 32;
    t.synth_height = 32;
    t.seed = 3;
    langsvr_scene* trained = nullptr;
    REQUIRE_MESSAGE(langsvr_train(&trained, ctx, "synth", &t) == LANGSVR_OK, langsvr_last_error());
    TempDir dir;
    const std::string path = dir.file("scene.lsvr");
    REQUIRE(langsvr_scene_save(trained, path.c_str()) == LANGSVR_OK);
    langsvr_scene_release(trained);
    langsvr_scene* scene = nullptr;
    REQUIRE(langsvr_scene_load(&scene, ctx, path.c_str()) == LANGSVR_OK);
    langsvr_context_release(ctx);  // the scene holds its context
    const langsvr::Scene core_scene = langsvr::read_scene_file(path);
    REQUIRE(core_scene.language.has_value());
    MESSAGE("trained in " << std::chrono::duration<double>(std::chrono::steady_clock::now() - train_start).count() << " s");

    langsvr_scene_info info{};
    info.struct_size = sizeof info;
    REQUIRE(langsvr_scene_get_info(scene, &info) == LANGSVR_OK);
    REQUIRE(info.has_language == 1);
    REQUIRE(info.num_cameras >= 4);

    // Cameras: four stored ones and two of other sizes looking at the room's centre.
    std::vector<langsvr_camera> cams(4);
    for (int i = 0; i < 4; ++i) REQUIRE(langsvr_scene_get_camera(scene, i * (info.num_cameras / 4), &cams[size_t(i)]) == LANGSVR_OK);
    const double center[3] = {0.5 * (info.bounds_min[0] + info.bounds_max[0]), 0.5 * (info.bounds_min[1] + info.bounds_max[1]),
                              0.5 * (info.bounds_min[2] + info.bounds_max[2])};
    const double up[3] = {0, 1, 0};
    for (const double dx : {0.1, -0.2}) {
        langsvr_camera c;
        const double eye[3] = {center[0] + dx, center[1] + 0.05, center[2] + 0.1};
        REQUIRE(langsvr_camera_look_at(&c, eye, center, up, 40, 28, 70.0) == LANGSVR_OK);
        cams.push_back(c);
    }
    auto to_core = [](const langsvr_camera& c) {
        langsvr::Camera cam;
        cam.width = c.width;
        cam.height = c.height;
        cam.fx = c.fx;
        cam.fy = c.fy;
        cam.cx = c.cx;
        cam.cy = c.cy;
        for (int i = 0; i < 9; ++i) cam.rotation[i] = c.rotation[i];
        cam.position = {c.position[0], c.position[1], c.position[2]};
        return cam;
    };

    const std::vector<std::string> texts = {"red ball", "glass of water", "wooden chair"};
    const auto encoder = langsvr::make_text_encoder(core_scene.language->text_encoder, {});
    const std::vector<float> embedding = encoder->encode("red ball");

    std::vector<Job> jobs;
    for (size_t c = 0; c < cams.size(); ++c) {
        const langsvr_camera cam = cams[c];
        const std::string tag = " camera " + std::to_string(c);
        jobs.push_back({"langsvr_render" + tag, [=](int) { return render_c(scene, cam, info.feature_dim); }});
        jobs.push_back({"render_forward" + tag, [&, cam](int) { return render_core(core_scene, to_core(cam)); }});
    }
    for (size_t q = 0; q < texts.size(); ++q) {
        const std::string text = texts[q];
        const langsvr_camera cam = cams[q % cams.size()];
        jobs.push_back({"langsvr_query_text 3D '" + text + "'", [=](int) { return query_text_c(scene, text, nullptr, 0.5f); }});
        jobs.push_back({"langsvr_query_text 2D+3D '" + text + "'", [=](int) { return query_text_c(scene, text, &cam, 0.5f); }});
        jobs.push_back({"langsvr_query_text low threshold '" + text + "'", [=](int) { return query_text_c(scene, text, &cam, 0.3f); }});
        jobs.push_back({"query_scene 3D '" + text + "'", [&, text](int) { return query_core(core_scene, text, std::nullopt); }});
        jobs.push_back({"query_scene 2D+3D '" + text + "'", [&, text, cam](int) { return query_core(core_scene, text, to_core(cam)); }});
    }
    const langsvr_camera cam0 = cams[0];
    jobs.push_back({"langsvr_query_embedding 3D", [&](int) { return query_embedding_c(scene, embedding, nullptr); }});
    jobs.push_back({"langsvr_query_embedding 2D+3D", [&, cam0](int) { return query_embedding_c(scene, embedding, &cam0); }});
    jobs.push_back({"langsvr_scene_get_info and get_camera", [=](int) {
                        langsvr_scene_info i{};
                        i.struct_size = sizeof i;
                        CALL_OK(langsvr_scene_get_info(scene, &i));
                        Blob out;
                        out.add_value(i);
                        for (int32_t k = 0; k < i.num_cameras; ++k) {
                            langsvr_camera c;
                            CALL_OK(langsvr_scene_get_camera(scene, k, &c));
                            out.add_value(c);
                        }
                        return out;
                    }});
    std::atomic<int> saves{0};
    jobs.push_back({"langsvr_scene_save", [&](int thread) {
                        const std::string file = dir.file("save-" + std::to_string(thread) + "-" + std::to_string(saves++) + ".lsvr");
                        CALL_OK(langsvr_scene_save(scene, file.c_str()));
                        Blob out;
                        out.add(langsvr::read_file_bytes(file));
                        fs::remove(file);
                        return out;
                    }});

    // The serial answers.
    std::vector<Blob> serial;
    for (const Job& j : jobs) {
        CAPTURE(j.name);
        Blob b;
        REQUIRE_NOTHROW(b = j.run(0));
        serial.push_back(std::move(b));
    }
    // The reference answers are not trivial: every query masks voxels and finds instances
    // (so boxes are compared too), and 2D maps vary across the image.
    for (const std::string& text : texts) {
        CAPTURE(text);
        const langsvr_query_options q = query_options(&cams[0], 0.5f);
        langsvr_query_result* r = nullptr;
        REQUIRE(langsvr_query_text(&r, scene, text.c_str(), &q) == LANGSVR_OK);
        uint64_t count = 0;
        const uint8_t* mask = langsvr_query_result_voxel_mask(r, &count);
        CHECK(count == info.num_voxels);
        CHECK(std::count(mask, mask + count, uint8_t(1)) > 0);
        CHECK(langsvr_query_result_num_instances(r) > 0);
        int32_t w = 0, h = 0;
        const float* map = langsvr_query_result_relevancy_map(r, &w, &h);
        REQUIRE(map != nullptr);
        CHECK(std::any_of(map, map + size_t(w) * size_t(h), [&](float v) { return v != map[0]; }));
        langsvr_query_result_release(r);
    }

    // The same calls from 8 threads released together, each in its own rotated order, so that
    // different calls (and the same call) overlap. Mismatches are collected and checked on
    // this thread (doctest's assertions stay on one thread).
    std::latch start(kThreads);
    std::vector<std::vector<std::string>> mismatches(kThreads), errors(kThreads);
    std::vector<std::thread> threads;
    const auto parallel_start = std::chrono::steady_clock::now();
    for (int th = 0; th < kThreads; ++th) {
        threads.emplace_back([&, th] {
            langsvr_scene_retain(scene);  // a reference per thread, as docs/threading.md asks
            start.arrive_and_wait();
            for (int pass = 0; pass < kPasses; ++pass) {
                for (size_t k = 0; k < jobs.size(); ++k) {
                    const size_t j = (k + size_t(th) * 5 + size_t(pass) * 3) % jobs.size();
                    try {
                        if (jobs[j].run(th).bytes != serial[j].bytes) mismatches[size_t(th)].push_back(jobs[j].name);
                    } catch (const std::exception& e) {
                        errors[size_t(th)].push_back(jobs[j].name + ": " + e.what());
                    }
                }
            }
            langsvr_scene_release(scene);
        });
    }
    for (std::thread& th : threads) th.join();
    MESSAGE(kThreads << " threads x " << kPasses << " passes x " << jobs.size() << " calls in "
                     << std::chrono::duration<double>(std::chrono::steady_clock::now() - parallel_start).count() << " s");
    for (int th = 0; th < kThreads; ++th) {
        CAPTURE(th);
        for (const std::string& m : mismatches[size_t(th)]) FAIL_CHECK("differs from the serial answer: " << m);
        for (const std::string& e : errors[size_t(th)]) FAIL_CHECK("failed: " << e);
        CHECK(mismatches[size_t(th)].empty());
        CHECK(errors[size_t(th)].empty());
    }
    CHECK(saves.load() == 1 + kThreads * kPasses);
    langsvr_scene_release(scene);
}
