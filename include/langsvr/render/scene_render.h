// SPDX-License-Identifier: Apache-2.0
/// @file scene_render.h
/// @brief Rendering a whole VoxelScene with its own settings: the one place that turns a scene
/// into rasterizer inputs.
#pragma once

#include <vector>

#include "langsvr/grid/voxel_scene.h"
#include "langsvr/image.h"
#include "langsvr/render/rasterizer.h"

namespace langsvr {

/// Rasterizer views of a scene's fields.
inline raster::SceneParams<float> params_of(const VoxelScene& scene) {
    return {scene.fields.density.data(), scene.fields.sh.data(), scene.fields.feature.data(), scene.fields.feature_dim,
            scene.fields.confidence.data()};
}

/// Render settings a scene carries: its active SH degree and its background.
raster::RenderSettings render_settings_for(const VoxelScene& scene);

/// Renders an RGB image of a scene (float [0,1], clamped) with the given settings.
ImageF render_rgb(const VoxelScene& scene, const Camera& camera, const raster::RenderSettings& settings);

/// The image of a rendered RGB channel ([H, W, 3], as RenderResult::rgb), clamped to [0,1]: what
/// render_rgb returns, for renders made otherwise (e.g. on the GPU).
ImageF rgb_image(int width, int height, const std::vector<float>& rgb);

}  // namespace langsvr
