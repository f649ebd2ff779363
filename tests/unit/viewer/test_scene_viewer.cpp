// SPDX-License-Identifier: Apache-2.0
// The viewer core (viewer/scene_viewer.h) on a hand-built scene: frames equal the library's own
// renders, the relevancy view heats exactly the queried object, the best match's box is drawn
// where the camera projects it, answers and exports agree with query_scene, and bad requests
// are refused with a message.
#include <doctest/doctest.h>

#include <algorithm>
#include <cstdlib>
#include <random>
#include <thread>

#include "langsvr/query/scene_query.h"
#include "langsvr/render/rasterizer_cuda.h"
#include "langsvr/render/scene_render.h"
#include "langsvr/synth/lexicon_encoder.h"
#include "langsvr/viewer/scene_viewer.h"
#include "test_scenes.h"
#include "test_support.h"

using namespace langsvr;

namespace {

/// A 4^3 block scene with "ball" voxels in the -x,-y,-z octant's corner (2x2x2 voxels) and
/// "wall" features elsewhere, coloured so the RGB view is not uniform.
Scene ball_scene() {
    const synth::LexiconTextEncoder lex(512);
    std::mt19937_64 rng(31);
    const FeatureCodec codec = test::ball_mug_wall_codec(31);
    Scene probe;
    probe.voxels.grid = Grid::dense({0, 0, 0}, 1.0, 2);
    std::vector<uint8_t> solid(64, 0);
    for (size_t v = 0; v < 64; ++v) {
        const Vec3d c = probe.voxels.grid.voxel_center(v);
        solid[v] = c.x < 0 && c.y < 0 && c.z < 0;
    }
    Scene s = test::block_language_scene(codec, lex.encode("ball"), solid, lex.encode("wall"));
    std::uniform_real_distribution<float> u(-1, 1);
    for (float& v : s.voxels.fields.sh) v = 0.3f * u(rng);
    return s;
}

/// Looks at the ball block's centre (-0.25, -0.25, -0.25) from the -y side, 3 units away.
Camera ball_camera(int width = 96, int height = 72) {
    return Camera::look_at({-0.25, -3.25, -0.25}, {-0.25, -0.25, -0.25}, {0, 0, 1}, width, height, 0.6);
}

viewer::ViewerOptions cpu_options() {
    viewer::ViewerOptions o;
    o.backend = "cpu";
    return o;
}

size_t differing_pixels(const Image8& a, const Image8& b) {
    REQUIRE(a.data.size() == b.data.size());
    size_t n = 0;
    for (size_t p = 0; p * 3 < a.data.size(); ++p)
        if (a.data[p * 3] != b.data[p * 3] || a.data[p * 3 + 1] != b.data[p * 3 + 1] || a.data[p * 3 + 2] != b.data[p * 3 + 2]) ++n;
    return n;
}

const uint8_t* pixel(const Image8& img, int x, int y) { return &img.data[(size_t(y) * img.width + size_t(x)) * 3]; }

}  // namespace

TEST_CASE("viewer: channel names round-trip and unknown ones are refused") {
    for (const char* name : {"rgb", "depth", "normal", "confidence", "relevancy"})
        CHECK(std::string(viewer::channel_name(viewer::parse_channel(name))) == name);
    LANGSVR_CHECK_ERROR_CONTAINS(viewer::parse_channel("albedo"), "unknown channel 'albedo'");
}

TEST_CASE("viewer: the RGB frame is the library's render of the same camera") {
    const Scene scene = ball_scene();
    viewer::SceneViewer v(scene, cpu_options());
    CHECK(v.backend_name().find("CPU") == 0);
    const Camera cam = ball_camera();
    const viewer::Frame f = v.render({cam, viewer::Channel::rgb, "", true});
    CHECK(f.image.width == cam.width);
    CHECK(f.image.channels == 3);
    CHECK(f.render_ms >= 0);
    CHECK(f.total_ms >= f.render_ms);
    const Image8 expected = to_image8(render_rgb(scene.voxels, cam, render_settings_for(scene.voxels)));
    CHECK(differing_pixels(f.image, expected) == 0);
}

TEST_CASE("viewer: the relevancy view heats the queried object only, and its box is drawn around it") {
    const Scene scene = ball_scene();
    viewer::SceneViewer v(scene, cpu_options());
    const Camera cam = ball_camera();
    const auto answer = v.query("ball");
    REQUIRE(!answer->result.instances.empty());
    const query::QueryInstance& best = answer->result.instances.front();
    // The 3D answer is query_scene's with the viewer's options.
    const auto encoder = make_text_encoder(scene.language->text_encoder, {});
    const query::SceneQueryResult direct = query::query_scene(scene, query::embed_text(*encoder, "ball"), {});
    CHECK(direct.instances.size() == answer->result.instances.size());
    CHECK(direct.voxel_mask == answer->result.voxel_mask);
    CHECK(best.box_max.x <= 0.01);
    CHECK(best.box_max.z <= 0.01);
    float highest_peak = 0;
    for (const query::QueryInstance& q : answer->result.instances) highest_peak = std::max(highest_peak, q.peak_relevancy);
    CHECK(answer->display_high == doctest::Approx(highest_peak));
    CHECK(v.query("ball").get() == answer.get());  // cached

    const viewer::Frame rgb = v.render({cam, viewer::Channel::rgb, "", false});
    const viewer::Frame heat = v.render({cam, viewer::Channel::relevancy, "ball", false});
    // The camera looks at the ball block's centre: the centre pixel is heated, a pixel that
    // sees only the "wall" voxels (x > 0 half, seen right of the centre) is not.
    CHECK(differing_pixels(rgb.image, heat.image) > 0);
    const uint8_t* c_rgb = pixel(rgb.image, cam.width / 2, cam.height / 2);
    const uint8_t* c_heat = pixel(heat.image, cam.width / 2, cam.height / 2);
    CHECK((c_rgb[0] != c_heat[0] || c_rgb[1] != c_heat[1] || c_rgb[2] != c_heat[2]));
    // x = +0.25 projects right of the centre by fx * 0.5 / 3 pixels.
    const int wall_x = int(cam.cx + cam.fx * 0.5 / 3.0);
    const uint8_t* w_rgb = pixel(rgb.image, wall_x, cam.height / 2);
    const uint8_t* w_heat = pixel(heat.image, wall_x, cam.height / 2);
    CHECK((w_rgb[0] == w_heat[0] && w_rgb[1] == w_heat[1] && w_rgb[2] == w_heat[2]));

    // With the box: the box's nearest face's corners land on box-coloured pixels.
    const viewer::Frame boxed = v.render({cam, viewer::Channel::rgb, "ball", true});
    for (double x : {best.box_min.x, best.box_max.x})
        for (double z : {best.box_min.z, best.box_max.z}) {
            const Vec3d p = cam.to_camera({x, best.box_min.y, z});
            const int px = int(std::floor(cam.fx * p.x / p.z + cam.cx)), py = int(std::floor(cam.fy * p.y / p.z + cam.cy));
            if (px < 0 || py < 0 || px >= cam.width || py >= cam.height) continue;
            const uint8_t* q = pixel(boxed.image, px, py);
            CHECK(q[0] == 255);
            CHECK(q[1] == 220);
            CHECK(q[2] == 0);
        }
    CHECK(differing_pixels(boxed.image, rgb.image) > 0);
}

TEST_CASE("viewer: geometry channels show the object over the background") {
    const Scene scene = ball_scene();
    viewer::SceneViewer v(scene, cpu_options());
    const Camera cam = ball_camera();
    for (viewer::Channel c : {viewer::Channel::depth, viewer::Channel::normal, viewer::Channel::confidence}) {
        INFO(viewer::channel_name(c));
        const Image8 img = v.render({cam, c, "", false}).image;
        // A corner pixel misses the scene (the block spans the middle of the view): background gray.
        const uint8_t* corner = pixel(img, 0, 0);
        CHECK(corner[0] == 31);
        CHECK(corner[1] == 31);
        const uint8_t* centre = pixel(img, cam.width / 2, cam.height / 2);
        CHECK((centre[0] != 31 || centre[1] != 31 || centre[2] != 31));
    }
}

TEST_CASE("viewer: info, default camera, exports and concurrent renders") {
    const Scene scene = ball_scene();
    viewer::SceneViewer v(scene, cpu_options());
    const nlohmann::json info = v.info();
    CHECK(info["voxels"] == 64);
    CHECK(info["language"] == true);
    CHECK(info["channels"].size() == 5);
    CHECK(info["bounds"]["min"][0].get<double>() == doctest::Approx(-0.5));
    // The default camera looks at the centre of the foreground cube.
    const Camera d = v.default_camera(64, 48);
    const Vec3d c = d.to_camera(scene.voxels.inside_center);
    CHECK(c.z > 0);
    CHECK(d.fx * c.x / c.z + d.cx == doctest::Approx(32.0));
    CHECK(d.fy * c.y / c.z + d.cy == doctest::Approx(24.0));

    const std::vector<uint8_t> ply = v.export_matches("ball", "ply");
    CHECK(std::string(ply.begin(), ply.begin() + 4) == "ply\n");
    const std::vector<uint8_t> glb = v.export_matches("ball", "glb");
    CHECK(std::string(glb.begin(), glb.begin() + 4) == "glTF");
    LANGSVR_CHECK_ERROR_CONTAINS(v.export_matches("ball", "obj"), "not ply or glb");
    const nlohmann::json answer = viewer::to_json(*v.query("ball"));
    CHECK(answer["instances"].size() == v.query("ball")->result.instances.size());
    CHECK(answer["matched_voxels"].get<size_t>() > 0);

    // Renders from several threads at once, of two queries that nobody asked before (a cold
    // cache), give the frames one thread gets.
    const Camera cam = ball_camera(64, 48);
    viewer::SceneViewer fresh(scene, cpu_options());
    std::vector<Image8> got(6);
    std::vector<std::thread> threads;
    for (size_t t = 0; t < got.size(); ++t)
        threads.emplace_back([&, t] { got[t] = fresh.render({cam, viewer::Channel::relevancy, t % 2 ? "ball" : "mug", true}).image; });
    for (auto& t : threads) t.join();
    const Image8 ball = v.render({cam, viewer::Channel::relevancy, "ball", true}).image;
    const Image8 mug = v.render({cam, viewer::Channel::relevancy, "mug", true}).image;
    for (size_t t = 0; t < got.size(); ++t) CHECK(differing_pixels(got[t], t % 2 ? ball : mug) == 0);
}

TEST_CASE("viewer: bad requests and scenes are refused with a message") {
    Scene scene = ball_scene();
    {
        viewer::SceneViewer v(scene, cpu_options());
        LANGSVR_CHECK_ERROR_CONTAINS(v.render({ball_camera(), viewer::Channel::relevancy, "", true}), "needs a query text");
        LANGSVR_CHECK_ERROR_CONTAINS(v.query(""), "empty");
        Camera bad = ball_camera();
        bad.width = 0;
        CHECK_THROWS_AS(v.render({bad, viewer::Channel::rgb, "", true}), Error);
    }
    viewer::ViewerOptions o;
    o.backend = "gpu";
    LANGSVR_CHECK_ERROR_CONTAINS(viewer::SceneViewer(scene, o), "not auto, cpu or cuda");
    if (!raster::cuda_device_available()) {
        o.backend = "cuda";
        LANGSVR_CHECK_ERROR_STATUS(viewer::SceneViewer(scene, o), Status::unsupported);
    }
    scene.language.reset();
    viewer::SceneViewer rgb_only(scene, cpu_options());
    CHECK(rgb_only.info()["channels"].size() == 3);
    LANGSVR_CHECK_ERROR_CONTAINS(rgb_only.query("ball"), "no language features");
    LANGSVR_CHECK_ERROR_CONTAINS(rgb_only.render({ball_camera(), viewer::Channel::confidence, "", true}), "needs a scene with language");
}

TEST_CASE("viewer: draw_world_box draws a projected box's edges and skips boxes behind the camera") {
    const Camera cam = Camera::look_at({0, -4, 0}, {0, 0, 0}, {0, 0, 1}, 80, 60, 0.8);
    Image8 img(80, 60, 3);
    viewer::draw_world_box(img, cam, {-0.5, -0.5, -0.5}, {0.5, 0.5, 0.5}, {10, 20, 30}, 1);
    // The near face's top-left corner (-0.5, -0.5, 0.5) is drawn.
    const Vec3d p = cam.to_camera({-0.5, -0.5, 0.5});
    const int px = int(std::floor(cam.fx * p.x / p.z + cam.cx)), py = int(std::floor(cam.fy * p.y / p.z + cam.cy));
    CHECK(pixel(img, px, py)[0] == 10);
    CHECK(pixel(img, px, py)[2] == 30);
    CHECK(pixel(img, 40, 30)[0] == 0);  // the inside stays untouched
    // Entirely behind the camera: nothing; straddling the camera: finite, no crash.
    Image8 behind(80, 60, 3);
    viewer::draw_world_box(behind, cam, {-0.5, -6.5, -0.5}, {0.5, -5.5, 0.5}, {255, 255, 255}, 2);
    CHECK(std::all_of(behind.data.begin(), behind.data.end(), [](uint8_t b) { return b == 0; }));
    Image8 around(80, 60, 3);
    viewer::draw_world_box(around, cam, {-0.5, -6, -0.5}, {0.5, 0, 0.5}, {255, 255, 255}, 2);
    CHECK(std::any_of(around.data.begin(), around.data.end(), [](uint8_t b) { return b == 255; }));
    Image8 wrong(10, 10, 3);
    LANGSVR_CHECK_ERROR_CONTAINS(viewer::draw_world_box(wrong, cam, {0, 0, 0}, {1, 1, 1}, {1, 1, 1}), "camera's size");
}

TEST_CASE("viewer: the GPU backend's frames equal the CPU backend's (where a GPU is usable)") {
    std::string reason;
    if (!raster::cuda_device_available(&reason)) {
        MESSAGE("no usable GPU, skipping: " << reason);
        return;
    }
    const Scene scene = ball_scene();
    viewer::SceneViewer cpu(scene, cpu_options());
    viewer::ViewerOptions o;
    o.backend = "cuda";
    viewer::SceneViewer gpu(scene, o);
    CHECK(gpu.backend_name().find("CUDA") == 0);
    const Camera cam = ball_camera(120, 90);
    for (viewer::Channel c : {viewer::Channel::rgb, viewer::Channel::depth, viewer::Channel::normal, viewer::Channel::confidence,
                              viewer::Channel::relevancy}) {
        INFO(viewer::channel_name(c));
        // Three times for relevancy (ball, mug, ball): each change of query replaces the relevancy
        // on the GPU, and switching back must not show the previous query's.
        for (int repeat = 0; repeat < (c == viewer::Channel::relevancy ? 3 : 1); ++repeat) {
            const std::string text = c == viewer::Channel::relevancy ? (repeat == 1 ? "mug" : "ball") : "";
            const Image8 a = cpu.render({cam, c, text, true}).image, b = gpu.render({cam, c, text, true}).image;
            int worst = 0;
            for (size_t i = 0; i < a.data.size(); ++i) worst = std::max(worst, std::abs(int(a.data[i]) - int(b.data[i])));
            // fp32 sums in another order: at most a rounding step of the 8-bit output, except
            // where a depth colour's percentile window moves by a hair.
            CHECK(worst <= (c == viewer::Channel::depth ? 3 : 1));
        }
    }
}
