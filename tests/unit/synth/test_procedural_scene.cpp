// SPDX-License-Identifier: Apache-2.0
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <set>
#include <string>
#include <vector>

#include "langsvr/synth/lexicon_encoder.h"
#include "langsvr/synth/procedural_scene.h"
#include "langsvr/synth/random.h"
#include "test_support.h"

using namespace langsvr;
using namespace langsvr::synth;

namespace {

// The default scene, built once for the tests that only read it.
const SynthScene& default_scene() {
    static const SynthScene scene = make_synth_scene({});
    return scene;
}

SynthOptions small_options(uint64_t seed) {
    SynthOptions o;
    o.seed = seed;
    o.num_views = 5;
    o.num_eval_views = 2;
    o.width = 48;
    o.height = 40;
    o.test_every = 4;
    return o;
}

// Every view with its truth, train, test and eval alike.
std::vector<std::pair<const View*, const SynthGroundTruth*>> all_views(const SynthScene& s) {
    std::vector<std::pair<const View*, const SynthGroundTruth*>> out;
    for (size_t i = 0; i < s.dataset.train.size(); ++i) out.emplace_back(&s.dataset.train[i], &s.train_truth[i]);
    for (size_t i = 0; i < s.dataset.test.size(); ++i) out.emplace_back(&s.dataset.test[i], &s.test_truth[i]);
    for (size_t i = 0; i < s.eval_views.size(); ++i) out.emplace_back(&s.eval_views[i], &s.eval_truth[i]);
    return out;
}

double dot_rows(const float* a, const std::vector<float>& b) {
    double s = 0;
    for (size_t i = 0; i < b.size(); ++i) s += double(a[i]) * b[i];
    return s;
}

bool same_view(const View& a, const View& b) {
    return a.image.data == b.image.data && a.depth_prior.data == b.depth_prior.data &&
           a.geometry_features.data == b.geometry_features.data && a.language->rows == b.language->rows &&
           a.language->levels[0].data == b.language->levels[0].data && a.language->levels[1].data == b.language->levels[1].data &&
           a.language->levels[3].data == b.language->levels[3].data && a.camera.position.x == b.camera.position.x;
}

}  // namespace

TEST_CASE("synth: same seed gives bit-identical data, another seed different data") {
    const auto a = make_synth_scene(small_options(3)), b = make_synth_scene(small_options(3));
    const auto c = make_synth_scene(small_options(4));
    REQUIRE(a.dataset.train.size() == b.dataset.train.size());
    REQUIRE(a.dataset.train.size() == c.dataset.train.size());
    for (size_t i = 0; i < a.dataset.train.size(); ++i) {
        CHECK(same_view(a.dataset.train[i], b.dataset.train[i]));
        CHECK(a.train_truth[i].depth.data == b.train_truth[i].depth.data);
        CHECK(a.dataset.train[i].image.data != c.dataset.train[i].image.data);
        CHECK(a.dataset.train[i].language->rows != c.dataset.train[i].language->rows);
        CHECK(a.dataset.train[i].depth_prior.data != c.dataset.train[i].depth_prior.data);
    }
    for (size_t i = 0; i < a.eval_views.size(); ++i) CHECK(same_view(a.eval_views[i], b.eval_views[i]));
    // Layout jitter moves objects with the seed; without it the layout is fixed.
    CHECK(a.objects[0].bbox_min.x != c.objects[0].bbox_min.x);
    CHECK(ProceduralScene(3, false).objects()[0].bbox_min.x == ProceduralScene(4, false).objects()[0].bbox_min.x);
}

TEST_CASE("synth: dataset structure, split, bounds and cameras") {
    const auto& s = default_scene();
    CHECK(s.dataset.source == "synth:1");
    CHECK(s.dataset.train.size() == 21);  // views 0, 8, 16 are held out
    CHECK(s.dataset.test.size() == 3);
    CHECK(s.dataset.test[1].name == "synth_00008");
    CHECK(s.eval_views.size() == 6);
    CHECK(s.eval_labels.size() == 6);
    CHECK(!s.dataset.unbounded);
    CHECK(s.dataset.background < 0);
    const auto& bd = s.dataset.bounds;
    const ProceduralScene scene(1);
    for (const auto& o : s.objects)
        for (int a = 0; a < 3; ++a) {
            CHECK(o.bbox_min[a] >= bd.center[a] - bd.radius);
            CHECK(o.bbox_max[a] <= bd.center[a] + bd.radius);
        }
    for (const auto& [v, t] : all_views(s)) {
        const Camera& cam = v->camera;
        CHECK(cam.width == 128);
        CHECK(cam.height == 128);
        CHECK(v->image.width == 128);
        CHECK(v->image.channels == 3);
        CHECK(cam.position.z >= 1.1);  // two rings: 1.1-1.35 m and 1.65-1.9 m
        CHECK(cam.position.z <= 1.9);
        CHECK(std::abs(cam.position.x) < 1.9);
        CHECK(std::abs(cam.position.y) < 1.9);
        // Inward-facing: the scene centre is near the optical axis.
        const Vec3d to_focus = normalized(scene.focus() - cam.position);
        CHECK(dot(to_focus, cam.forward()) > 0.95);
        CHECK_NOTHROW(validate_camera(cam, v->name));
    }
}

TEST_CASE("synth: at least 8 distinct labelled objects of varied shape, colour and size") {
    const ProceduralScene scene(1);
    std::set<std::string> labels, shapes;
    double smallest = 1e9, largest = 0;
    int rgb_distinct = 0;
    std::vector<Vec3f> colours;
    for (int i = 0; i < scene.num_objects(); ++i) {
        const auto& o = scene.objects()[size_t(i)];
        CHECK(o.instance_id == i);
        CHECK(!o.room_surface);
        labels.insert(o.label);
        shapes.insert(o.shape);
        const Vec3d ext = o.bbox_max - o.bbox_min;
        const double size = std::max({ext.x, ext.y, ext.z});
        smallest = std::min(smallest, size);
        largest = std::max(largest, size);
        bool distinct = true;
        for (const auto& c : colours)
            if (std::abs(c.x - o.color.x) + std::abs(c.y - o.color.y) + std::abs(c.z - o.color.z) < 0.15f) distinct = false;
        rgb_distinct += distinct;
        colours.push_back(o.color);
    }
    CHECK(labels.size() >= 8);
    CHECK(labels.count("red ball") == 1);
    CHECK(labels.count("blue mug") == 1);
    CHECK(labels.count("wooden table") == 1);
    CHECK(shapes.size() >= 5);
    CHECK(rgb_distinct >= 8);
    CHECK(smallest < 0.09);  // the tennis ball
    CHECK(largest > 1.0);    // the table
    // Room surfaces follow the objects.
    int walls = 0;
    for (size_t i = size_t(scene.num_objects()); i < scene.objects().size(); ++i) {
        CHECK(scene.objects()[i].room_surface);
        walls += scene.objects()[i].label == "wall";
    }
    CHECK(walls == 4);
    // Items on the table touch it: their lowest point is the table top height.
    const auto& objs = scene.objects();
    const auto table = std::find_if(objs.begin(), objs.end(), [](const SynthObject& o) { return o.label == "wooden table"; });
    int on_table = 0;
    for (const auto& o : objs)
        if (o.group_id == table->instance_id && o.instance_id != table->instance_id) {
            ++on_table;
            CHECK(o.bbox_min.z == doctest::Approx(table->bbox_max.z).epsilon(0.02));
        }
    CHECK(on_table >= 4);
}

TEST_CASE("synth: depth is z-depth to the traced surface, normals are unit and face the camera") {
    const auto& s = default_scene();
    const ProceduralScene scene(1);
    Rng rng(99);
    int checked_sphere = 0, checked_floor = 0;
    for (const auto& [v, t] : all_views(s)) {
        const Camera& cam = v->camera;
        for (int k = 0; k < 200; ++k) {
            const int x = rng.index(cam.width), y = rng.index(cam.height);
            const double depth = t->depth.at(x, y, 0);
            const int id = t->instance.at(x, y, 0);
            REQUIRE(id >= 0);
            REQUIRE(depth > 0);
            const Vec3d dir = cam.to_world_direction(cam.camera_direction(x + 0.5, y + 0.5));  // camera z = 1
            const Vec3d p = cam.position + dir * depth;
            CHECK(cam.to_camera(p).z == doctest::Approx(depth).epsilon(1e-5));
            // Re-trace with a unit direction: the first hit is at p, on the same instance.
            const auto hit = scene.trace(cam.position, normalized(dir));
            REQUIRE(hit);
            CHECK(hit->instance_id == id);
            CHECK(norm(hit->position - p) < 1e-4);
            // Independent of the tracer: points on spheres and on the floor satisfy their equations.
            for (const auto& prim : scene.primitives())
                if (prim.instance_id == id && prim.kind == ProceduralScene::Primitive::Kind::sphere &&
                    scene.objects()[size_t(id)].shape == "sphere") {
                    CHECK(norm(p - prim.a) == doctest::Approx(prim.r0).epsilon(1e-4));
                    ++checked_sphere;
                }
            if (scene.objects()[size_t(id)].label == "floor") {
                CHECK(std::abs(p.z) < 1e-6);
                ++checked_floor;
            }
            const Vec3d n{t->normal.at(x, y, 0), t->normal.at(x, y, 1), t->normal.at(x, y, 2)};
            CHECK(norm(n) == doctest::Approx(1.0).epsilon(1e-5));
            CHECK(dot(n, dir) < 0);
        }
    }
    CHECK(checked_sphere > 20);
    CHECK(checked_floor > 100);
}

TEST_CASE("synth: analytic primitives (ray from outside, and a miss)") {
    const ProceduralScene scene(1, false);
    // Straight down onto each object from above its bbox centre: hits that object's top,
    // unless something higher is in the way (nothing is, except on the table: check alone).
    for (int id = 0; id < scene.num_objects(); ++id) {
        const auto& o = scene.objects()[size_t(id)];
        const Vec3d c = (o.bbox_min + o.bbox_max) * 0.5;
        // (1 mm off the centre line: not exactly through the cone's apex.)
        const auto h = scene.trace_instance(id, {c.x + 1e-3, c.y, 2.4}, {0, 0, -1});
        if (o.label == "wooden table" || o.label == "blue mug" || o.label == "white vase") {
            CHECK(h);  // centre of the table top, the mug body, the vase neck opening is capped
        }
        if (!h) continue;
        CHECK(h->instance_id == id);
        CHECK(h->position.z <= o.bbox_max.z + 1e-9);
        CHECK(h->position.z >= o.bbox_min.z - 1e-9);
        CHECK(h->normal.z > 0);
    }
    // A ray along the floor level towards a wall from outside the room misses everything.
    CHECK(!scene.trace({0, 0, 5}, {0, 0, 1}));
    LANGSVR_CHECK_ERROR_CONTAINS(scene.trace_instance(999, {0, 0, 1}, {1, 0, 0}), "no instance");
}

TEST_CASE("synth: every object is visible somewhere, and some object is partly occluded") {
    const auto& s = default_scene();
    const ProceduralScene scene(1);
    std::vector<int> seen(s.objects.size(), 0);
    for (const auto& [v, t] : all_views(s))
        for (int id : t->instance.data) ++seen[size_t(id)];
    for (size_t id = 0; id < s.objects.size(); ++id) {
        INFO(s.objects[id].label);
        if (!s.objects[id].room_surface || s.objects[id].label == "floor") CHECK(seen[id] > 0);
    }
    // Occlusion: compare visible pixels with the object rendered alone.
    int occluded = 0;
    double min_ratio = 1.0;
    for (size_t k = 0; k < s.eval_views.size(); ++k) {
        for (const auto& label : s.eval_labels[k]) {
            const auto alone = scene.render_truth(s.eval_views[k].camera, label.instance_id);
            int n_alone = 0, n_visible = 0, visible_not_alone = 0;
            for (size_t i = 0; i < alone.instance.data.size(); ++i) {
                n_alone += alone.instance.data[i] == label.instance_id;
                n_visible += label.mask.data[i] != 0;
                visible_not_alone += label.mask.data[i] != 0 && alone.instance.data[i] != label.instance_id;
            }
            CHECK(visible_not_alone == 0);  // visible in the scene => there when alone
            const double ratio = double(n_visible) / std::max(n_alone, 1);
            min_ratio = std::min(min_ratio, ratio);
            occluded += ratio < 0.8;
        }
    }
    MESSAGE("partly occluded (eval object, view) pairs: " << occluded << ", smallest visible fraction " << min_ratio);
    CHECK(occluded >= 3);
}

TEST_CASE("synth: RGB is anti-aliased, view-independent shading, render_rgb matches the dataset") {
    const auto& s = default_scene();
    const ProceduralScene scene(1);
    const View& v = s.dataset.train[2];
    CHECK(scene.render_rgb(v.camera).data == v.image.data);  // same tracer, same supersampling
    // Anti-aliasing: some pixels are blends of colours (not equal to the centre-ray colour).
    const Image8 centre_only = scene.render_rgb(v.camera, 1);
    int differ = 0;
    for (size_t i = 0; i < centre_only.data.size(); ++i) differ += centre_only.data[i] != v.image.data[i];
    CHECK(differ > 100);
    // View independence: the shaded colour of a point does not depend on the viewing ray.
    const auto h1 = scene.trace({0.5, -1.0, 1.5}, Vec3d{-0.3, 1.0, -1.5});
    REQUIRE(h1);
    const Vec3d p = h1->position;
    const auto h2 = scene.trace({-1.0, -1.2, 1.3}, p - Vec3d{-1.0, -1.2, 1.3});
    REQUIRE(h2);
    if (h2->instance_id == h1->instance_id && norm(h2->position - p) < 1e-6) {
        const Vec3f c1 = scene.shade(*h1), c2 = scene.shade(*h2);
        CHECK(c1.x == doctest::Approx(c2.x));
        CHECK(c1.y == doctest::Approx(c2.y));
    }
    // Not a flat image: mean intensity reasonable and a spread of values.
    double mean = 0;
    for (uint8_t b : v.image.data) mean += b;
    mean /= double(v.image.data.size());
    CHECK(mean > 50);
    CHECK(mean < 220);
}

TEST_CASE("synth: language features follow the LangSplat layout") {
    const auto& s = default_scene();
    const LexiconTextEncoder enc;
    bool saw_leg = false, saw_top = false, saw_group = false;
    for (const auto& [v, t] : all_views(s)) {
        REQUIRE(v->language.has_value());
        const auto& lf = *v->language;
        CHECK(lf.dim == 512);
        REQUIRE(lf.rows.size() == size_t(lf.num_rows) * 512);
        REQUIRE(lf.levels.size() == 4);
        REQUIRE(t->masks.size() == size_t(lf.num_rows));
        for (int r = 0; r < lf.num_rows; ++r) {
            double n = 0;
            for (int i = 0; i < 512; ++i) n += double(lf.rows[size_t(r) * 512 + i]) * lf.rows[size_t(r) * 512 + i];
            CHECK(std::sqrt(n) == doctest::Approx(1.0).epsilon(1e-5));
        }
        // Rows are grouped by level in the order default, s, m, l.
        for (int r = 1; r < lf.num_rows; ++r) CHECK(t->masks[size_t(r)].level >= t->masks[size_t(r - 1)].level);
        int max_index = -1;
        for (int level = 0; level < 4; ++level) {
            const auto& map = lf.levels[size_t(level)];
            REQUIRE(map.width == v->camera.width);
            REQUIRE(map.height == v->camera.height);
            int wrong = 0;
            for (int y = 0; y < map.height; ++y)
                for (int x = 0; x < map.width; ++x) {
                    const int idx = map.at(x, y, 0);
                    if (idx < 0) continue;
                    max_index = std::max(max_index, idx);
                    if (idx >= lf.num_rows) {
                        ++wrong;
                        continue;
                    }
                    const auto& m = t->masks[size_t(idx)];
                    const int id = t->instance.at(x, y, 0);
                    bool ok = m.level == level;
                    if (level == 0 || level == 2) ok &= m.instance_id == id;
                    if (level == 1) ok &= m.instance_id == id && m.part_id == t->part.at(x, y, 0);
                    if (level == 3) ok &= m.instance_id == s.objects[size_t(id)].group_id;
                    wrong += !ok;
                    saw_leg |= level == 1 && m.label == "table leg";
                    saw_top |= level == 1 && m.label == "table top";
                    saw_group |= level == 3 && m.label.find("blue mug") != std::string::npos &&
                                 m.label.find("wooden table") != std::string::npos;
                }
            CHECK(wrong == 0);
        }
        CHECK(max_index + 1 == lf.num_rows);
        // default = m: the same masks with the same rows.
        const int n_default = int(std::count_if(t->masks.begin(), t->masks.end(), [](const auto& m) { return m.level == 0; }));
        const int n_s = int(std::count_if(t->masks.begin(), t->masks.end(), [](const auto& m) { return m.level == 1; }));
        for (int r = 0; r < n_default; ++r) {
            const int rm = n_default + n_s + r;
            CHECK(t->masks[size_t(rm)].level == 2);
            CHECK(t->masks[size_t(rm)].label == t->masks[size_t(r)].label);
            CHECK(std::equal(lf.rows.begin() + r * 512, lf.rows.begin() + (r + 1) * 512, lf.rows.begin() + rm * 512));
        }
        int coverage_differs = 0;
        for (size_t i = 0; i < lf.levels[0].data.size(); ++i)
            coverage_differs += (lf.levels[0].data[i] < 0) != (lf.levels[2].data[i] < 0);
        CHECK(coverage_differs == 0);
    }
    CHECK(saw_leg);
    CHECK(saw_top);
    CHECK(saw_group);
}

TEST_CASE("synth: inconsistent masks occur at the requested rate and are really inconsistent") {
    const auto& s = default_scene();
    const LexiconTextEncoder enc;
    int total = 0, flagged = 0;
    double min_good = 1, max_bad = -1, sum_good = 0, sum_bad = 0;
    int n_good = 0, n_bad = 0;
    for (const auto& [v, t] : all_views(s)) {
        const auto& lf = *v->language;
        for (int r = 0; r < lf.num_rows; ++r) {
            const auto& m = t->masks[size_t(r)];
            if (m.level == 0) continue;  // default copies m: count each mask once
            ++total;
            flagged += m.inconsistent;
            const double c = dot_rows(&lf.rows[size_t(r) * 512], enc.encode(m.label));
            if (m.inconsistent) max_bad = std::max(max_bad, c), sum_bad += c, ++n_bad;
            else min_good = std::min(min_good, c), sum_good += c, ++n_good;
        }
    }
    const double frac = double(flagged) / total;
    MESSAGE("masks " << total << ", inconsistent fraction " << frac << ", clean cos >= " << min_good
                     << ", inconsistent cos <= " << max_bad);
    CHECK(total > 500);
    CHECK(std::abs(frac - 0.15) < 0.04);
    // feature_noise 0.05 in 512-d leaves a clean row at cos a / sqrt(1 + 0.05^2 * 512) ~ 0.66 a
    // with its label (a = image_text_similarity); a wrong row near 0 (a little more where the
    // other label shares a word).
    const double a = SynthOptions{}.image_text_similarity;
    MESSAGE("mean cos: clean " << sum_good / n_good << ", inconsistent " << sum_bad / n_bad);
    CHECK(sum_good / n_good == doctest::Approx(0.662 * a).epsilon(0.15));
    CHECK(sum_bad / n_bad < 0.08);
    CHECK(min_good > 0.05);

    SynthOptions o = small_options(5);
    o.inconsistent_mask_fraction = 0;
    o.feature_noise = 0;
    const auto clean = make_synth_scene(o);
    for (size_t i = 0; i < clean.dataset.train.size(); ++i) {
        const auto& lf = *clean.dataset.train[i].language;
        for (int r = 0; r < lf.num_rows; ++r) {
            CHECK(!clean.train_truth[i].masks[size_t(r)].inconsistent);
            // a + sqrt(1 - a^2) cos(image direction, label): the shared direction is random, so
            // within ~4 standard deviations (1 / sqrt(512) each) of a.
            const double c = dot_rows(&lf.rows[size_t(r) * 512], enc.encode(clean.train_truth[i].masks[size_t(r)].label));
            CHECK(std::abs(c - o.image_text_similarity) < 0.18);
        }
    }
}

TEST_CASE("synth: depth prior is an affine, noisy version of depth") {
    const auto& s = default_scene();
    std::set<float> slopes;
    for (const auto& [v, t] : all_views(s)) {
        const auto& d = t->depth.data;
        const auto& p = v->depth_prior.data;
        REQUIRE(p.size() == d.size());
        double md = 0, mp = 0;
        for (size_t i = 0; i < d.size(); ++i) {
            md += d[i];
            mp += p[i];
        }
        md /= double(d.size());
        mp /= double(d.size());
        double sdd = 0, spp = 0, sdp = 0, max_diff = 0;
        for (size_t i = 0; i < d.size(); ++i) {
            sdd += (d[i] - md) * (d[i] - md);
            spp += (p[i] - mp) * (p[i] - mp);
            sdp += (d[i] - md) * (p[i] - mp);
            max_diff = std::max(max_diff, double(std::abs(d[i] - p[i])));
        }
        const double pearson = sdp / std::sqrt(sdd * spp);
        CHECK(pearson > 0.95);
        CHECK(max_diff > 0.01);
        const double slope = sdp / sdd;
        CHECK(slope > 0.45);
        CHECK(slope < 2.05);
        slopes.insert(float(slope));
    }
    CHECK(slopes.size() > 10);  // the distortion changes per view
}

TEST_CASE("synth: geometry features are smooth within surfaces and change at boundaries") {
    const auto& s = default_scene();
    double within = 0, across = 0;
    long n_within = 0, n_across = 0;
    for (const auto& [v, t] : all_views(s)) {
        const auto& g = v->geometry_features;
        REQUIRE(g.channels == 16);
        REQUIRE(g.width == v->camera.width);
        CHECK(std::all_of(g.data.begin(), g.data.end(), [](float f) { return f >= -1.0f && f <= 1.0f; }));
        for (int y = 0; y < g.height; ++y)
            for (int x = 0; x + 1 < g.width; ++x) {
                double d = 0;
                for (int c = 0; c < g.channels; ++c) d += std::abs(g.at(x, y, c) - g.at(x + 1, y, c));
                if (t->instance.at(x, y, 0) == t->instance.at(x + 1, y, 0)) {
                    within += d;
                    ++n_within;
                } else {
                    across += d;
                    ++n_across;
                }
            }
    }
    within /= double(n_within);
    across /= double(n_across);
    MESSAGE("mean L1 neighbour difference within " << within << ", across " << across);
    CHECK(across > 5 * within);
}

TEST_CASE("synth: eval labels (bbox, polygon, mask) are consistent") {
    const auto& s = default_scene();
    std::set<std::string> categories;
    for (size_t k = 0; k < s.eval_views.size(); ++k) {
        CHECK(s.eval_labels[k].size() >= 4);
        const auto& truth = s.eval_truth[k];
        for (const auto& l : s.eval_labels[k]) {
            categories.insert(l.category);
            CHECK(l.category == s.objects[size_t(l.instance_id)].label);
            CHECK(!s.objects[size_t(l.instance_id)].room_surface);
            REQUIRE(l.mask.width == truth.instance.width);
            int count = 0, mismatch = 0;
            int bx0 = 1 << 30, by0 = 1 << 30, bx1 = -1, by1 = -1;
            for (int y = 0; y < l.mask.height; ++y)
                for (int x = 0; x < l.mask.width; ++x) {
                    const bool in = l.mask.at(x, y, 0) != 0;
                    mismatch += in != (truth.instance.at(x, y, 0) == l.instance_id);
                    if (!in) continue;
                    ++count;
                    bx0 = std::min(bx0, x);
                    by0 = std::min(by0, y);
                    bx1 = std::max(bx1, x);
                    by1 = std::max(by1, y);
                }
            CHECK(mismatch == 0);
            CHECK(count >= 20);
            CHECK(l.x0 == bx0);  // the bbox is tight around the mask
            CHECK(l.y0 == by0);
            CHECK(l.x1 == bx1);
            CHECK(l.y1 == by1);
            REQUIRE(!l.polygon.empty());
            for (const auto& [px, py] : l.polygon) {
                CHECK(px >= float(l.x0));
                CHECK(px <= float(l.x1));
                CHECK(py >= float(l.y0));
                CHECK(py <= float(l.y1));
                CHECK(l.mask.at(int(px), int(py), 0) != 0);  // vertices are boundary pixels
            }
        }
    }
    CHECK(categories.size() >= 8);
}

TEST_CASE("synth: mask outline tracing") {
    ImageT<uint8_t> m(10, 8, 1, 0);
    CHECK(trace_mask_outline(m).empty());
    m.at(4, 4, 0) = 1;
    CHECK(trace_mask_outline(m) == std::vector<std::pair<float, float>>{{4.f, 4.f}});
    for (int y = 2; y <= 5; ++y)
        for (int x = 3; x <= 7; ++x) m.at(x, y, 0) = 1;
    // A rectangle: its four corners, clockwise on screen from the top-left.
    CHECK(trace_mask_outline(m) == std::vector<std::pair<float, float>>{{3.f, 2.f}, {7.f, 2.f}, {7.f, 5.f}, {3.f, 5.f}});
    // An L shape (remove the top-right block): the inner corner is cut diagonally.
    for (int y = 2; y <= 3; ++y)
        for (int x = 6; x <= 7; ++x) m.at(x, y, 0) = 0;
    CHECK(trace_mask_outline(m) ==
          std::vector<std::pair<float, float>>{{3.f, 2.f}, {5.f, 2.f}, {5.f, 3.f}, {6.f, 4.f}, {7.f, 4.f}, {7.f, 5.f}, {3.f, 5.f}});
    // The largest component wins over a smaller one found first.
    m.at(0, 0, 0) = 1;
    CHECK(trace_mask_outline(m).front() == std::pair<float, float>{3.f, 2.f});
}

TEST_CASE("synth: invalid options are rejected") {
    SynthOptions o;
    o.num_views = 0;
    LANGSVR_CHECK_ERROR_CONTAINS(make_synth_scene(o), "num_views");
    o = {};
    o.width = 2;
    LANGSVR_CHECK_ERROR_CONTAINS(make_synth_scene(o), "image size");
    o = {};
    o.inconsistent_mask_fraction = 1.5f;
    LANGSVR_CHECK_ERROR_CONTAINS(make_synth_scene(o), "inconsistent_mask_fraction");
    o = small_options(1);
    o.num_views = 1;  // a single view always trains
    const auto one = make_synth_scene(o);
    CHECK(one.dataset.train.size() == 1);
    CHECK(one.dataset.test.empty());
}

TEST_CASE("synth: training cameras span the configured arc at two heights") {
    for (double arc : {120.0, 360.0}) {
        CAPTURE(arc);
        synth::SynthOptions o;
        o.camera_arc_degrees = arc;
        const synth::ProceduralScene scene(o.seed, o.jitter_layout);
        const std::vector<Camera> cams = synth::make_synth_cameras(o, scene);
        REQUIRE(cams.size() == size_t(o.num_views + o.num_eval_views));
        // Angular spread around the focus of the training cameras (unwrapped from the first one).
        const Vec3d f = scene.focus();
        const double a0 = std::atan2(cams[0].position.y - f.y, cams[0].position.x - f.x);
        double lo = 0, hi = 0;
        int low = 0, high = 0;
        for (int i = 0; i < o.num_views; ++i) {
            double a = std::atan2(cams[size_t(i)].position.y - f.y, cams[size_t(i)].position.x - f.x) - a0;
            while (a < -3.14159265358979) a += 2 * 3.14159265358979;
            while (a > 3.14159265358979) a -= 2 * 3.14159265358979;
            lo = std::min(lo, a);
            hi = std::max(hi, a);
            (cams[size_t(i)].position.z < 1.5 ? low : high) += 1;
        }
        if (arc < 360) {
            CHECK((hi - lo) * 180 / 3.14159265358979 == doctest::Approx(arc).epsilon(0.15));
            CHECK(low == o.num_views / 2);
            CHECK(high == o.num_views - o.num_views / 2);
        } else {
            CHECK((hi - lo) * 180 / 3.14159265358979 > 300);
        }
    }
    synth::SynthOptions bad;
    bad.camera_arc_degrees = 0;
    CHECK_THROWS_AS(synth::make_synth_scene(bad), langsvr::Error);
}
