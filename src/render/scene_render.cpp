// SPDX-License-Identifier: Apache-2.0
#include "langsvr/render/scene_render.h"

#include <algorithm>
#include <string>
#include <vector>

#include "langsvr/common.h"

namespace langsvr {

raster::RenderSettings render_settings_for(const VoxelScene& scene) {
    raster::RenderSettings s;
    s.sh_degree = scene.active_sh_degree;
    if (scene.background >= 0) {
        s.use_background = true;
        s.background = {scene.background, scene.background, scene.background};
    }
    return s;
}

ImageF render_rgb(const VoxelScene& scene, const Camera& camera, const raster::RenderSettings& settings) {
    raster::RenderResult<float> r;
    raster::render_forward(scene.grid, params_of(scene), camera, settings, raster::channel_rgb, r);
    return rgb_image(camera.width, camera.height, r.rgb);
}

ImageF rgb_image(int width, int height, const std::vector<float>& rgb) {
    ImageF img(width, height, 3);
    if (rgb.size() != img.data.size())
        throw Error(Status::invalid_argument, "rgb_image: " + std::to_string(rgb.size()) + " values for a " + std::to_string(width) +
                                                  "x" + std::to_string(height) + " RGB image");
    for (size_t i = 0; i < img.data.size(); ++i) img.data[i] = std::clamp(rgb[i], 0.0f, 1.0f);
    return img;
}

}  // namespace langsvr
