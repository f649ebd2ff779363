// SPDX-License-Identifier: Apache-2.0
/// @file supersample.h
/// @brief Supersampled training renders (SVRaster's ss): the rasterizer renders a view at s x its
/// size, every channel is box-averaged down to the photo's size for the losses, and their
/// gradients go back through the average's adjoint (area_resample.h).
#pragma once

#include <vector>

#include "langsvr/camera.h"
#include "langsvr/render/rasterizer.h"

namespace langsvr::raster {

/// `camera` rendered at `factor` (>= 1) times its size, the size rounded to whole pixels.
Camera supersampled_camera(const Camera& camera, double factor);

/// The w x h box averages of every per-pixel channel of `hi` (rgb, depth, median depth, normal,
/// feature, confidence, transmittance; the ones it has). The per-voxel and binning parts stay
/// with `hi`, which render_backward needs.
RenderResult<float> downsample_channels(const RenderResult<float>& hi, int w, int h);

/// Gradients at the render's size for render_backward: the adjoint of downsample_channels applied
/// to dL/d(the w x h maps), and the colour-concentration target with each render pixel taking
/// the photo pixel that holds its centre.
struct SupersampledGradients {
    std::vector<float> rgb, depth, normal, feature, confidence, transmittance, target_rgb;
    OutputGradients<float> view() const;  ///< pointers into the vectors (null where empty)
};
SupersampledGradients upsample_gradients(const OutputGradients<float>& low, int w, int h, int feature_dim, int W, int H);

}  // namespace langsvr::raster
