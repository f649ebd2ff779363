// SPDX-License-Identifier: Apache-2.0
// The procedural room written to disk reads back through the file loaders as the same dataset,
// trains to the same scene, and its label files give the same ground truth.
#include <doctest/doctest.h>

#include <map>

#include "langsvr/dataset.h"
#include "langsvr/query/ovs_evaluation.h"
#include "langsvr/synth/procedural_scene.h"
#include "langsvr/train/data_source.h"
#include "langsvr/train/trainer.h"
#include "test_support.h"

using namespace langsvr;
using langsvr::test::TempDir;

namespace {

synth::SynthOptions small_room() {
    synth::SynthOptions o;
    o.num_views = 10;
    o.width = 40;
    o.height = 32;
    o.num_eval_views = 2;
    o.eval_width = 96;
    o.eval_height = 80;
    return o;
}

void check_same_views(const std::vector<View>& a, const std::vector<View>& b) {
    REQUIRE(a.size() == b.size());
    for (size_t i = 0; i < a.size(); ++i) {
        INFO("view " << a[i].name);
        CHECK(a[i].name == b[i].name);
        CHECK(a[i].image.data == b[i].image.data);
        const Camera &x = a[i].camera, &y = b[i].camera;
        CHECK(x.width == y.width);
        CHECK(x.height == y.height);
        for (double d : {x.fx - y.fx, x.fy - y.fy, x.cx - y.cx, x.cy - y.cy, x.position.x - y.position.x,
                         x.position.y - y.position.y, x.position.z - y.position.z})
            CHECK(std::abs(d) < 1e-12);
        for (size_t k = 0; k < 9; ++k) CHECK(std::abs(x.rotation[k] - y.rotation[k]) < 1e-12);
        REQUIRE(a[i].language.has_value());
        REQUIRE(b[i].language.has_value());
        CHECK(a[i].language->rows == b[i].language->rows);
        CHECK(a[i].depth_prior.data == b[i].depth_prior.data);
        CHECK(a[i].depth_prior.width == b[i].depth_prior.width);
        CHECK(a[i].geometry_features.data == b[i].geometry_features.data);
        CHECK(a[i].geometry_features.channels == b[i].geometry_features.channels);
        for (size_t l = 0; l < 4; ++l) CHECK(a[i].language->levels[l].data == b[i].language->levels[l].data);
    }
}

}  // namespace

TEST_CASE("synth files: the written room loads as the in-memory dataset and trains to the same scene") {
    TempDir dir;
    const synth::SynthScene room = synth::make_synth_scene(small_room());
    synth::write_synth_dataset(room, dir.path().string());
    const Dataset loaded = load_dataset(dir.path().string());
    check_same_views(loaded.train, room.dataset.train);
    check_same_views(loaded.test, room.dataset.test);
    CHECK_FALSE(loaded.unbounded);
    CHECK(loaded.background < 0);
    CHECK(loaded.bounds.radius == room.dataset.bounds.radius);
    CHECK(loaded.bounds.center.x == room.dataset.bounds.center.x);
    CHECK(loaded.text_encoder.kind == "lexicon");
    CHECK(loaded.text_encoder.dim == room.dataset.text_encoder.dim);

    // Same data, same options: the same scene bit for bit (one loader serves both).
    TrainOptions o = default_train_options(room.dataset, 30);
    o.log_every = 1000;
    Trainer from_memory(room.dataset, o), from_files(loaded, o);
    from_memory.run();
    from_files.run();
    CHECK(from_memory.scene().fields.density == from_files.scene().fields.density);
    CHECK(from_memory.scene().fields.feature == from_files.scene().fields.feature);
    CHECK(from_memory.scene().fields.sh == from_files.scene().fields.sh);
}

TEST_CASE("synth files: the label files give the exact visible masks and boxes of the labelled views") {
    TempDir dir;
    const synth::SynthScene room = synth::make_synth_scene(small_room());
    synth::write_synth_dataset(room, dir.path().string());
    std::vector<SceneCamera> cameras;
    for (const View& v : room.eval_views) cameras.push_back({v.name, "eval", v.camera.resized(48, 40)});  // stored smaller
    const std::vector<query::OvsView> views = query::read_ovs_views((dir.path() / "labels").string(), cameras);
    REQUIRE(views.size() == room.eval_views.size());
    size_t categories = 0;
    for (size_t v = 0; v < views.size(); ++v) {
        CHECK(views[v].name == room.eval_views[v].name);
        CHECK(views[v].camera.width == 96);  // resized back to the label size
        CHECK(std::abs(views[v].camera.fx - room.eval_views[v].camera.fx) < 1e-9);
        std::map<std::string, std::vector<uint8_t>> truth;
        std::map<std::string, query::Box2i> box;
        for (const synth::EvalLabel& l : room.eval_labels[v]) {
            auto& m = truth[l.category];
            m.resize(l.mask.data.size(), 0);
            for (size_t p = 0; p < m.size(); ++p) m[p] |= l.mask.data[p];
            box[l.category] = {l.x0, l.y0, l.x1, l.y1};
        }
        REQUIRE(views[v].categories.size() == truth.size());
        for (const query::OvsCategory& c : views[v].categories) {
            INFO(c.category);
            REQUIRE(truth.count(c.category));
            CHECK(c.mask.data == truth[c.category]);
            for (const query::Box2i& b : c.boxes) {
                CHECK(b.x0 == box[c.category].x0);
                CHECK(b.y1 == box[c.category].y1);
            }
            ++categories;
        }
    }
    CHECK(categories > 3);

    LANGSVR_CHECK_ERROR_CONTAINS(query::read_ovs_views((dir.path() / "labels").string(), {}), "no camera named 'eval_00000'");
    LANGSVR_CHECK_ERROR_CONTAINS(query::read_ovs_views(dir.file("nowhere"), cameras), "nowhere: label folder not found");
}
