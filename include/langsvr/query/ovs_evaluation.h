// SPDX-License-Identifier: Apache-2.0
/// @file ovs_evaluation.h
/// @brief The LERF-OVS evaluation of a trained scene (langsplat-protocol.md §4): every category
/// annotated in a labelled view is queried in that view; the segmentation IoU and the
/// localization hit of each (view, category) pair are averaged into mIoU and accuracy.
///
/// Per view the scene's latent maps are rendered once at the label's resolution and shared by
/// its categories; each category's relevancy map per trained level goes through evaluate_query
/// (canonical negatives, 0.5-mixed 30x30 smoothing, threshold 0.4, level choice by score).
#pragma once

#include <functional>
#include <map>
#include <string>
#include <vector>

#include "langsvr/camera.h"
#include "langsvr/language/text_encoder.h"
#include "langsvr/query/ovs_labels.h"
#include "langsvr/scene.h"
#include "langsvr/synth/procedural_scene.h"

namespace langsvr::query {

/// One labelled view: where it was taken from and what it shows.
struct OvsView {
    std::string name;                     ///< e.g. "frame_00041"
    Camera camera;                        ///< at the labels' resolution
    std::vector<OvsCategory> categories;  ///< ground truth at camera.width x camera.height
};

/// The result of one (view, category) query.
struct OvsPair {
    std::string view, category;
    double iou = 0;
    bool hit = false;
    int segmentation_level = 0, localization_level = 0;  ///< LangSplat levels (1 s, 2 m, 3 l)
    size_t predicted_pixels = 0, true_pixels = 0;        ///< mask sizes at the chosen level
};

struct OvsReport {
    double miou = 0, accuracy = 0;  ///< means over pairs (0 without pairs)
    std::vector<OvsPair> pairs;     ///< view order, then the view's category order
    struct Category {
        int pairs = 0, hits = 0;
        double miou = 0;  ///< mean IoU over this category's pairs
    };
    std::map<std::string, Category> per_category;
};

/// Called after each view with (views done, views in all).
using OvsProgress = std::function<void(size_t done, size_t total)>;

/// Evaluates `scene` on `views`. Throws Error(invalid_argument) for a scene without language
/// features or a view whose ground truth does not match its camera's size.
OvsReport evaluate_ovs(const Scene& scene, const TextEncoder& encoder, const std::vector<OvsView>& views,
                       const OvsProgress& progress = {});

/// The labelled views of a LERF-OVS label folder: every `*.json` in `label_dir` (natural file-name
/// order), each matched to the camera whose name is its info.name without the extension, resized
/// to the label's width x height (scene cameras are often stored at a training resolution).
/// Throws Error(io_error) for a missing or empty folder, Error(format_error) naming the file for a
/// malformed label, Error(not_found) naming the file and the frame when no camera has its name.
std::vector<OvsView> read_ovs_views(const std::string& label_dir, const std::vector<SceneCamera>& cameras);

/// The labelled evaluation views of the procedural room (SynthScene::eval_views and eval_labels),
/// with each category's exact visible pixels and boxes: what `langsvr demo` and the language
/// benchmark score against.
std::vector<OvsView> synth_ovs_views(const synth::SynthScene& synth);

/// One labelled view's categories: the union of its objects' visible pixels and their boxes.
std::vector<OvsCategory> synth_ovs_categories(const std::vector<synth::EvalLabel>& labels, int width, int height);

}  // namespace langsvr::query
