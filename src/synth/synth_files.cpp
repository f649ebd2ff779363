// SPDX-License-Identifier: Apache-2.0
// The procedural room written to disk in the file loaders' layouts (see write_synth_dataset).
#include <fmt/format.h>

#include <filesystem>
#include <nlohmann/json.hpp>

#include "langsvr/common.h"
#include "langsvr/io/langsplat_features.h"
#include "langsvr/io/npy.h"
#include "langsvr/io/view_priors.h"
#include "langsvr/synth/procedural_scene.h"
#include "langsvr/util/files.h"
#include "langsvr/util/parallel.h"

namespace langsvr::synth {

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

/// A NeRF transforms frame: camera-to-world in OpenGL axes (camera y up, z backward).
json frame_json(const View& v) {
    const Camera& c = v.camera;
    json m = json::array();
    for (int r = 0; r < 3; ++r)
        m.push_back({c.rotation[size_t(r * 3 + 0)], -c.rotation[size_t(r * 3 + 1)], -c.rotation[size_t(r * 3 + 2)],
                     r == 0 ? c.position.x : r == 1 ? c.position.y : c.position.z});
    m.push_back({0.0, 0.0, 0.0, 1.0});
    return {{"file_path", "images/" + v.name + ".png"}, {"transform_matrix", m}, {"fl_x", c.fx}, {"fl_y", c.fy},
            {"cx", c.cx}, {"cy", c.cy}, {"w", c.width}, {"h", c.height}};
}

void write_json(const fs::path& path, const json& j) {
    const std::string text = j.dump(1) + "\n";
    write_file_atomically(path.string(), text.data(), text.size());
}

void write_transforms(const fs::path& path, const std::vector<View>& views, const SceneBounds& bounds) {
    json frames = json::array();
    for (const View& v : views) frames.push_back(frame_json(v));
    write_json(path, {{"langsvr_bounds", {{"center", {bounds.center.x, bounds.center.y, bounds.center.z}}, {"radius", bounds.radius}}},
                      {"frames", frames}});
}

/// LERF-OVS label JSON of one evaluation view, every visible object written exactly (see the
/// header): one object per horizontal pixel run, each with the object's bbox.
json label_json(const View& v, const std::vector<EvalLabel>& labels) {
    json objects = json::array();
    for (const EvalLabel& l : labels) {
        const json bbox = {l.x0, l.y0, l.x1, l.y1};
        for (int y = 0; y < l.mask.height; ++y)
            for (int x = 0; x < l.mask.width;) {
                if (!l.mask.at(x, y, 0)) {
                    ++x;
                    continue;
                }
                int end = x;
                while (end + 1 < l.mask.width && l.mask.at(end + 1, y, 0)) ++end;
                objects.push_back({{"category", l.category}, {"bbox", bbox}, {"segmentation", {{x, y}, {end, y}}}});
                x = end + 1;
            }
    }
    return {{"info", {{"name", v.name + ".png"}, {"width", v.camera.width}, {"height", v.camera.height}}}, {"objects", objects}};
}

}  // namespace

void write_synth_dataset(const SynthScene& scene, const std::string& dir) {
    const fs::path root(dir);
    const fs::path images = root / "images", features = root / kLanguageFeaturesFolder, labels = root / "labels";
    const fs::path depth = root / kDepthPriorsFolder, geometry = root / kGeometryFeaturesFolder;
    std::error_code ec;
    for (const fs::path& d : {root, images, features, labels, depth, geometry}) {
        fs::create_directories(d, ec);
        if (!fs::is_directory(d, ec)) throw Error(Status::io_error, fmt::format("{}: cannot create the folder", d.string()));
    }
    const Dataset& ds = scene.dataset;
    std::vector<const View*> all;
    for (const View& v : ds.train) all.push_back(&v);
    for (const View& v : ds.test) all.push_back(&v);
    for (const View& v : scene.eval_views) all.push_back(&v);
    parallel_for(all.size(), [&](size_t i, int) {
        const View& v = *all[i];
        write_png((images / (v.name + ".png")).string(), v.image);
        if (v.language) write_langsplat_features(features.string(), v.name, *v.language);
        if (!v.depth_prior.empty())
            write_npy((depth / (v.name + ".npy")).string(), {v.depth_prior.height, v.depth_prior.width}, v.depth_prior.data.data());
        if (!v.geometry_features.empty())
            write_npy((geometry / (v.name + ".npy")).string(),
                      {v.geometry_features.height, v.geometry_features.width, v.geometry_features.channels},
                      v.geometry_features.data.data());
    });
    write_language_encoder_id(features.string(), ds.text_encoder);
    write_transforms(root / "transforms_train.json", ds.train, ds.bounds);
    if (!ds.test.empty()) write_transforms(root / "transforms_test.json", ds.test, ds.bounds);
    if (!scene.eval_views.empty()) write_transforms(root / "transforms_eval.json", scene.eval_views, ds.bounds);
    for (size_t i = 0; i < scene.eval_views.size(); ++i)
        write_json(labels / (scene.eval_views[i].name + ".json"), label_json(scene.eval_views[i], scene.eval_labels[i]));
}

}  // namespace langsvr::synth
