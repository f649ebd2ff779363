// SPDX-License-Identifier: Apache-2.0
// Scene queries: latent-space relevancy equals decoding then relevancy, 3D masks and instances
// on a hand-built scene, PLY output, and errors for scenes or embeddings that do not fit.
#include <doctest/doctest.h>

#include <cmath>
#include <random>
#include <vector>

#include "langsvr/language/text_encoder.h"
#include "langsvr/query/ovs_evaluation.h"
#include "langsvr/query/relevancy.h"
#include "langsvr/query/scene_query.h"
#include "langsvr/render/scene_render.h"
#include "langsvr/synth/lexicon_encoder.h"
#include "langsvr/util/files.h"
#include "test_scenes.h"
#include "test_support.h"

using namespace langsvr;

namespace {

FeatureCodec random_codec(std::mt19937_64& rng, int dim, int k) {
    std::normal_distribution<double> g(0, 1);
    std::vector<float> rows(size_t(200) * dim);
    for (float& v : rows) v = float(g(rng));
    return fit_pca_codec(rows.data(), 200, dim, k);
}

query::QueryEmbeddings random_embeddings(std::mt19937_64& rng, int dim) {
    std::normal_distribution<double> g(0, 1);
    query::QueryEmbeddings e;
    e.dim = dim;
    auto unit = [&] {
        std::vector<float> v(dim);
        double n = 0;
        for (float& x : v) {
            x = float(g(rng));
            n += double(x) * x;
        }
        for (float& x : v) x = float(x / std::sqrt(n));
        return v;
    };
    e.query = unit();
    for (int i = 0; i < 4; ++i) {
        const auto n = unit();
        e.negatives.insert(e.negatives.end(), n.begin(), n.end());
    }
    return e;
}

}  // namespace

TEST_CASE("scene query: latent relevancy equals decode + relevancy on fresh random data") {
    std::mt19937_64 rng(21);
    for (int trial = 0; trial < 3; ++trial) {
        const int dim = 48, k = 6;
        const FeatureCodec codec = random_codec(rng, dim, k);
        const query::QueryEmbeddings e = random_embeddings(rng, dim);
        std::normal_distribution<double> g(0, 2);
        const size_t count = 100, stride = 9;  // latent blocks inside wider rows
        std::vector<float> z(count * stride);
        for (float& v : z) v = float(g(rng));
        std::vector<float> fast(count), slow(count), decoded(count * dim);
        query::latent_relevancy(codec, e, z.data(), count, stride, fast.data());
        for (size_t i = 0; i < count; ++i) codec.decode(z.data() + i * stride, decoded.data() + i * dim);
        query::relevancy(decoded.data(), count, dim, e.query.data(), e.negatives.data(), 4, slow.data());
        for (size_t i = 0; i < count; ++i) CHECK(fast[i] == doctest::Approx(slow[i]).epsilon(1e-4));
    }
}

TEST_CASE("scene query: the 3D mask keeps relevant opaque voxels and groups them into instances") {
    // 512-d word vectors: unrelated words have |cos| ~ 0.04, so an unrelated query stays far
    // below the 0.9 threshold used here (sigmoid(10 * 0.2) = 0.88) while the encoded word gives ~1.
    const synth::LexiconTextEncoder lex(512);
    // The codec spans the words' directions (and noise), so they are representable.
    const FeatureCodec codec = test::ball_mug_wall_codec(22);
    // Two separated groups of "ball" voxels (corners of the 4^3 block) plus empty space.
    std::vector<uint8_t> solid(64, 0);
    Scene probe;
    probe.voxels.grid = Grid::dense({0, 0, 0}, 1.0, 2);
    for (size_t v = 0; v < 64; ++v) {
        const Vec3d c = probe.voxels.grid.voxel_center(v);
        solid[v] = (c.x < -0.2 && c.y < -0.2 && c.z < -0.2) || (c.x > 0.2 && c.y > 0.2 && c.z > 0.2 && c.x > 0.3);
    }
    const Scene scene = test::block_language_scene(codec, lex.encode("ball"), solid, lex.encode("wall"));
    const auto encoder = make_text_encoder(scene.language->text_encoder, {});
    query::SceneQueryOptions strict;
    strict.voxel_threshold = 0.9f;
    const query::SceneQueryResult ball = query::query_scene(scene, query::embed_text(*encoder, "ball"), strict);
    CHECK_FALSE(ball.has_map);
    size_t masked = 0;
    for (size_t v = 0; v < 64; ++v) {
        CHECK(bool(ball.voxel_mask[v]) == bool(solid[v]));
        masked += ball.voxel_mask[v];
    }
    CHECK(masked > 0);
    CHECK(ball.instances.size() == 2);
    for (const auto& inst : ball.instances) {
        CHECK(inst.box_min.x < inst.box_max.x);
        CHECK(inst.peak_relevancy > 0.5f);
    }
    // Best first: the larger group, whatever the peaks (they saturate near 1 in trained scenes).
    for (size_t i = 1; i < ball.instances.size(); ++i) {
        const auto &a = ball.instances[i - 1], &b = ball.instances[i];
        CHECK((a.voxels > b.voxels || (a.voxels == b.voxels && a.peak_relevancy >= b.peak_relevancy)));
    }
    const query::SceneQueryResult mug = query::query_scene(scene, query::embed_text(*encoder, "mug"), strict);
    for (size_t v = 0; v < 64; ++v) CHECK(mug.voxel_mask[v] == 0);
    CHECK(mug.instances.empty());

    // A camera gives a map of its size with the protocol's outputs.
    query::SceneQueryOptions o;
    o.camera = Camera::look_at({0, -2.5, 0.3}, {0, 0, 0}, {0, 0, 1}, 40, 30, 0.9);
    const query::SceneQueryResult r = query::query_scene(scene, query::embed_text(*encoder, "ball"), o);
    REQUIRE(r.has_map);
    CHECK(r.relevancy.width == 40);
    CHECK(r.mask.data.size() == 40 * 30);
    CHECK(r.level == 2);
    CHECK(r.best_x >= 0);

    // The PLY lists exactly the masked voxels.
    const test::TempDir dir;
    const std::string path = dir.file("query.ply");
    query::write_query_ply(path, scene, ball);
    const std::string ply = read_file_text(path);
    CHECK(ply.find("element vertex " + std::to_string(masked) + "\n") != std::string::npos);
    const size_t header = ply.find("end_header\n") + 11;
    CHECK(ply.size() - header == masked * (12 + 3 + 4 + 4));

    // Every masked voxel knows its instance (best first), and the instance sizes add up.
    REQUIRE(ball.voxel_instance.size() == 64);
    std::vector<size_t> per_instance(ball.instances.size(), 0);
    for (size_t v = 0; v < 64; ++v) {
        CHECK((ball.voxel_instance[v] >= 0) == bool(ball.voxel_mask[v]));
        if (ball.voxel_instance[v] >= 0) per_instance[size_t(ball.voxel_instance[v])] += 1;
    }
    for (size_t i = 0; i < ball.instances.size(); ++i) {
        CHECK(per_instance[i] == ball.instances[i].voxels);
        CHECK(ball.voxel_instance[ball.instances[i].peak_voxel] == int(i));
    }
    const std::string glb = dir.file("query.glb");
    query::write_query_voxels(glb, scene, ball);
    CHECK(read_file_text(glb).substr(0, 4) == "glTF");
    query::write_query_voxels(dir.file("query_boxes.ply"), scene, ball);
    CHECK(read_file_text(dir.file("query_boxes.ply")).find("element face " + std::to_string(masked * 12) + "\n") != std::string::npos);
    LANGSVR_CHECK_ERROR_CONTAINS(query::write_query_voxels(dir.file("query.obj"), scene, ball), "written as .ply, .gltf or .glb");
}

TEST_CASE("scene query: scenes without language and embeddings of the wrong width are refused") {
    std::mt19937_64 rng(23);
    const FeatureCodec codec = random_codec(rng, 32, 4);
    Scene scene = test::block_language_scene(codec, std::vector<float>(32, 0.1f), std::vector<uint8_t>(64, 1), std::vector<float>(32, 0.1f));
    query::QueryEmbeddings e = random_embeddings(rng, 16);
    CHECK_THROWS_WITH_AS(query::query_scene(scene, e, {}), doctest::Contains("16-d"), Error);
    scene.language.reset();
    CHECK_THROWS_WITH_AS(query::query_scene(scene, random_embeddings(rng, 32), {}), doctest::Contains("no language"), Error);
    const auto lexicon = make_text_encoder({"lexicon", "", 32, 0}, {});
    CHECK_THROWS_AS(query::embed_vector(*lexicon, e.query.data(), 16), Error);
    CHECK_THROWS_WITH_AS(make_text_encoder({"clip", "ViT-B-16", 512, 0}, {}), doctest::Contains("text encoder callback"), Error);
    CHECK_THROWS_AS(make_text_encoder({}, {}), Error);
}

TEST_CASE("scene query: evaluate_ovs segments and localizes two objects against their rendered silhouettes") {
    const synth::LexiconTextEncoder lex(512);
    std::vector<float> rows;
    for (const char* w : {"ball", "wall", "mug"}) {
        const std::vector<float> v = lex.encode(w);
        rows.insert(rows.end(), v.begin(), v.end());
    }
    const FeatureCodec codec = fit_pca_codec(rows.data(), 3, 512, 3);
    // A 16^3 grid: a "ball" block on the left, a "wall" slab on the right, empty elsewhere. The
    // one-voxel shell around each object (partly opaque: it shares the object's corners) carries
    // the object's feature, the rest of the empty space "mug", which no query asks for.
    Scene scene;
    scene.voxels.grid = Grid::dense({0, 0, 0}, 1.0, 4);
    reset_fields(scene.voxels, 3);
    scene.voxels.inside_extent = 1.0;
    const size_t n = scene.voxels.num_voxels();
    std::vector<uint8_t> ball(n, 0), wall(n, 0), both(n, 0);
    auto in_ball = [](Vec3d c, double pad) { return c.x > -0.45 - pad && c.x < -0.15 + pad && c.y > -0.15 - pad && c.y < 0.15 + pad && c.z > -0.15 - pad && c.z < 0.15 + pad; };
    auto in_wall = [](Vec3d c, double pad) { return c.x > 0.2 - pad && c.x < 0.45 + pad && c.y > 0.3 - pad && c.y < 0.45 + pad && std::abs(c.z) < 0.4 + pad; };
    std::vector<float> z_ball(3), z_wall(3), z_mug(3);
    codec.encode(lex.encode("ball").data(), z_ball.data());
    codec.encode(lex.encode("wall").data(), z_wall.data());
    codec.encode(lex.encode("mug").data(), z_mug.data());
    const double shell = 1.0 / 16;
    for (size_t v = 0; v < n; ++v) {
        const Vec3d c = scene.voxels.grid.voxel_center(v);
        ball[v] = in_ball(c, 0);
        wall[v] = in_wall(c, 0);
        both[v] = ball[v] || wall[v];
        const std::vector<float>& z = in_ball(c, shell) ? z_ball : in_wall(c, shell) ? z_wall : z_mug;
        std::copy(z.begin(), z.end(), scene.voxels.fields.feature.begin() + v * 3);
    }
    auto densities = [&](const std::vector<uint8_t>& solid) {
        std::vector<float> d(scene.voxels.grid.num_points(), -10.0f);
        for (size_t v = 0; v < n; ++v)
            if (solid[v])
                for (int c = 0; c < 8; ++c) d[scene.voxels.grid.corners[v * 8 + c]] = 5.0f;
        return d;
    };
    scene.voxels.fields.density = densities(both);
    SceneLanguage lang;
    lang.codec = codec;
    lang.levels = {2};
    lang.text_encoder = {"lexicon", "", 512, 0};
    scene.language = lang;
    const Camera cam = Camera::look_at({0, -2.0, 0.1}, {0, 0, 0}, {0, 0, 1}, 320, 240, 0.9);
    // Ground truth: where each object alone is opaque in the view.
    auto silhouette = [&](const std::vector<uint8_t>& solid) {
        VoxelScene only = scene.voxels;
        only.fields.density = densities(solid);
        raster::RenderResult<float> r;
        raster::render_forward(only.grid, params_of(only), cam, render_settings_for(only), 0u, r);
        ImageT<uint8_t> m(cam.width, cam.height, 1);
        for (size_t p = 0; p < m.data.size(); ++p) m.data[p] = r.transmittance[p] < 0.5f;
        return m;
    };
    auto box_of = [](const ImageT<uint8_t>& m) {
        query::Box2i b{m.width, m.height, -1, -1};
        for (int y = 0; y < m.height; ++y)
            for (int x = 0; x < m.width; ++x)
                if (m.at(x, y, 0)) b = {std::min(b.x0, x), std::min(b.y0, y), std::max(b.x1, x), std::max(b.y1, y)};
        return b;
    };
    const ImageT<uint8_t> ball_mask = silhouette(ball), wall_mask = silhouette(wall);
    query::OvsView view{"v0", cam, {{"ball", ball_mask, {box_of(ball_mask)}}, {"wall", wall_mask, {box_of(wall_mask)}}}};
    const auto encoder = make_text_encoder(scene.language->text_encoder, {});
    const query::OvsReport r = query::evaluate_ovs(scene, *encoder, {view});
    REQUIRE(r.pairs.size() == 2);
    for (const query::OvsPair& p : r.pairs) {
        INFO(p.category << " IoU " << p.iou << " predicted " << p.predicted_pixels << " true " << p.true_pixels);
        CHECK(p.iou > 0.6);
        CHECK(p.hit);
        CHECK(p.segmentation_level == 2);
        CHECK(p.true_pixels > 20);
    }
    CHECK(r.miou == doctest::Approx((r.pairs[0].iou + r.pairs[1].iou) / 2));
    CHECK(r.accuracy == 1.0);
    CHECK(r.per_category.at("ball").pairs == 1);
    // Swapped ground truth scores badly: the evaluation is not blind to where things are.
    query::OvsView swapped{"v0", cam, {{"ball", wall_mask, {box_of(wall_mask)}}, {"wall", ball_mask, {box_of(ball_mask)}}}};
    const query::OvsReport bad = query::evaluate_ovs(scene, *encoder, {swapped});
    CHECK(bad.miou < 0.2);
    CHECK(bad.accuracy == 0.0);
    // A mask of another size is refused.
    query::OvsView wrong{"v0", cam.resized(32, 24), view.categories};
    LANGSVR_CHECK_ERROR_CONTAINS(query::evaluate_ovs(scene, *encoder, {wrong}), "the mask of 'ball' is 320x240, the camera 32x24");
}
