// SPDX-License-Identifier: Apache-2.0
#include "langsvr/query/ovs_evaluation.h"

#include <fmt/format.h>

#include <algorithm>
#include <filesystem>

#include "langsvr/io/loading.h"
#include "langsvr/query/relevancy.h"
#include "langsvr/query/scene_query.h"
#include "langsvr/render/scene_render.h"

namespace langsvr::query {

namespace fs = std::filesystem;

OvsReport evaluate_ovs(const Scene& scene, const TextEncoder& encoder, const std::vector<OvsView>& views, const OvsProgress& progress) {
    if (!scene.language) throw Error(Status::invalid_argument, "evaluate_ovs: the scene has no language features (it was trained RGB-only)");
    const SceneLanguage& lang = *scene.language;
    const int k = lang.codec.latent_dim, channels = scene.voxels.fields.feature_dim;
    std::map<std::string, QueryEmbeddings> embeddings;  // each category encoded once
    OvsReport report;
    for (size_t vi = 0; vi < views.size(); ++vi) {
        const OvsView& view = views[vi];
        const Camera& cam = view.camera;
        validate_camera(cam, fmt::format("evaluate_ovs: view '{}'", view.name));
        raster::RenderResult<float> fwd;
        raster::render_forward(scene.voxels.grid, params_of(scene.voxels), cam, render_settings_for(scene.voxels),
                               raster::channel_feature, fwd);
        const size_t pixels = size_t(cam.width) * cam.height;
        for (const OvsCategory& c : view.categories) {
            if (c.mask.width != cam.width || c.mask.height != cam.height)
                throw Error(Status::invalid_argument, fmt::format("evaluate_ovs: view '{}': the mask of '{}' is {}x{}, the camera {}x{}",
                                                                  view.name, c.category, c.mask.width, c.mask.height, cam.width, cam.height));
            auto it = embeddings.find(c.category);
            if (it == embeddings.end()) it = embeddings.emplace(c.category, embed_text(encoder, c.category)).first;
            std::vector<ImageF> level_maps;
            for (size_t li = 0; li < lang.levels.size(); ++li) {
                ImageF map(cam.width, cam.height, 1);
                language_relevancy(lang, it->second, fwd.feature.data() + li * size_t(k), pixels, size_t(channels), map.data.data());
                level_maps.push_back(std::move(map));
            }
            const QueryEvaluation e = evaluate_query(level_maps, c.mask, c.boxes);
            OvsPair pair;
            pair.view = view.name;
            pair.category = c.category;
            pair.iou = e.iou;
            pair.hit = e.hit;
            pair.segmentation_level = lang.levels[size_t(e.segmentation_level)];
            pair.localization_level = lang.levels[size_t(e.localization_level)];
            pair.predicted_pixels = e.predicted_pixels;
            for (uint8_t m : c.mask.data) pair.true_pixels += m != 0;
            report.miou += e.iou;
            report.accuracy += e.hit ? 1 : 0;
            OvsReport::Category& cat = report.per_category[c.category];
            cat.pairs += 1;
            cat.hits += e.hit ? 1 : 0;
            cat.miou += e.iou;
            report.pairs.push_back(std::move(pair));
        }
        if (progress) progress(vi + 1, views.size());
    }
    if (!report.pairs.empty()) {
        report.miou /= double(report.pairs.size());
        report.accuracy /= double(report.pairs.size());
    }
    for (auto& [name, cat] : report.per_category) cat.miou /= cat.pairs;
    return report;
}

std::vector<OvsView> read_ovs_views(const std::string& label_dir, const std::vector<SceneCamera>& cameras) {
    std::error_code ec;
    if (!fs::is_directory(label_dir, ec)) throw Error(Status::io_error, fmt::format("{}: label folder not found", label_dir));
    std::vector<std::string> files;
    for (const auto& entry : fs::directory_iterator(label_dir, ec))
        if (entry.is_regular_file(ec) && entry.path().extension() == ".json") files.push_back(entry.path().string());
    if (files.empty()) throw Error(Status::io_error, fmt::format("{}: no label files (*.json) in this folder", label_dir));
    std::sort(files.begin(), files.end(), [](const std::string& a, const std::string& b) {
        return natural_less(fs::path(a).filename().string(), fs::path(b).filename().string());
    });
    std::vector<OvsView> views;
    for (const std::string& file : files) {
        const OvsFrame frame = read_ovs_label(file);
        const std::string stem = fs::path(frame.name).stem().string();
        const auto cam = std::find_if(cameras.begin(), cameras.end(), [&](const SceneCamera& c) { return c.name == stem; });
        if (cam == cameras.end())
            throw Error(Status::not_found, fmt::format("{}: no camera named '{}' (the frame {}) in the scene or the camera file", file,
                                                       stem, frame.name));
        OvsView v;
        v.name = stem;
        v.camera = cam->camera.width == frame.width && cam->camera.height == frame.height ? cam->camera
                                                                                          : cam->camera.resized(frame.width, frame.height);
        v.categories = frame_categories(frame);
        views.push_back(std::move(v));
    }
    return views;
}

std::vector<OvsCategory> synth_ovs_categories(const std::vector<synth::EvalLabel>& labels, int width, int height) {
    std::map<std::string, size_t> index;
    std::vector<OvsCategory> out;
    for (const synth::EvalLabel& l : labels) {
        auto [it, added] = index.emplace(l.category, out.size());
        if (added) out.push_back({l.category, ImageT<uint8_t>(width, height, 1, 0), {}});
        OvsCategory& c = out[it->second];
        for (size_t p = 0; p < l.mask.data.size(); ++p) c.mask.data[p] |= l.mask.data[p];
        c.boxes.push_back({l.x0, l.y0, l.x1, l.y1});
    }
    return out;
}

std::vector<OvsView> synth_ovs_views(const synth::SynthScene& synth) {
    std::vector<OvsView> views;
    for (size_t v = 0; v < synth.eval_views.size(); ++v) {
        const Camera& cam = synth.eval_views[v].camera;
        views.push_back({synth.eval_views[v].name, cam, synth_ovs_categories(synth.eval_labels[v], cam.width, cam.height)});
    }
    return views;
}

}  // namespace langsvr::query
