// SPDX-License-Identifier: Apache-2.0
#include "langsvr/render/supersample.h"

#include <cmath>

#include "langsvr/render/area_resample.h"
#include "langsvr/util/parallel.h"

namespace langsvr::raster {

namespace {

void average(const std::vector<float>& src, int W, int H, int C, int w, int h, std::vector<float>& dst) {
    if (src.empty()) return;
    dst.resize(size_t(w) * h * C);
    parallel_for(size_t(h), [&](size_t y, int) {
        for (int x = 0; x < w; ++x) area_average_pixel(src.data(), W, H, C, w, h, x, int(y), &dst[(y * size_t(w) + x) * C]);
    });
}

std::vector<float> adjoint(const float* g, int w, int h, int C, int W, int H) {
    if (!g) return {};
    std::vector<float> out(size_t(W) * H * C);
    parallel_for(size_t(H), [&](size_t y, int) {
        for (int x = 0; x < W; ++x) area_adjoint_pixel(g, w, h, C, W, H, x, int(y), &out[(y * size_t(W) + x) * C]);
    });
    return out;
}

const float* data_or_null(const std::vector<float>& v) { return v.empty() ? nullptr : v.data(); }

}  // namespace

Camera supersampled_camera(const Camera& camera, double factor) {
    if (!(factor >= 1.0)) throw Error(Status::invalid_argument, "supersampled_camera: the factor must be >= 1");
    if (factor == 1.0) return camera;
    return camera.resized(int(std::lround(camera.width * factor)), int(std::lround(camera.height * factor)));
}

RenderResult<float> downsample_channels(const RenderResult<float>& hi, int w, int h) {
    RenderResult<float> lo;
    lo.width = w;
    lo.height = h;
    lo.feature_dim = hi.feature_dim;
    lo.channels = hi.channels;
    const int W = hi.width, H = hi.height;
    average(hi.rgb, W, H, 3, w, h, lo.rgb);
    average(hi.depth, W, H, 1, w, h, lo.depth);
    average(hi.median_depth, W, H, 1, w, h, lo.median_depth);
    average(hi.normal, W, H, 3, w, h, lo.normal);
    if (hi.feature_dim > 0) average(hi.feature, W, H, hi.feature_dim, w, h, lo.feature);
    average(hi.confidence, W, H, 1, w, h, lo.confidence);
    average(hi.transmittance, W, H, 1, w, h, lo.transmittance);
    return lo;
}

OutputGradients<float> SupersampledGradients::view() const {
    OutputGradients<float> g;
    g.rgb = data_or_null(rgb);
    g.depth = data_or_null(depth);
    g.normal = data_or_null(normal);
    g.feature = data_or_null(feature);
    g.confidence = data_or_null(confidence);
    g.transmittance = data_or_null(transmittance);
    g.target_rgb = data_or_null(target_rgb);
    return g;
}

SupersampledGradients upsample_gradients(const OutputGradients<float>& low, int w, int h, int feature_dim, int W, int H) {
    SupersampledGradients g;
    g.rgb = adjoint(low.rgb, w, h, 3, W, H);
    g.depth = adjoint(low.depth, w, h, 1, W, H);
    g.normal = adjoint(low.normal, w, h, 3, W, H);
    if (feature_dim > 0) g.feature = adjoint(low.feature, w, h, feature_dim, W, H);
    g.confidence = adjoint(low.confidence, w, h, 1, W, H);
    g.transmittance = adjoint(low.transmittance, w, h, 1, W, H);
    if (low.target_rgb) {
        g.target_rgb.resize(size_t(W) * H * 3);
        for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x) {
                const size_t src = (size_t(area_parent(y, H, h)) * size_t(w) + size_t(area_parent(x, W, w))) * 3;
                for (int c = 0; c < 3; ++c) g.target_rgb[(size_t(y) * W + x) * 3 + c] = low.target_rgb[src + c];
            }
    }
    return g;
}

}  // namespace langsvr::raster
