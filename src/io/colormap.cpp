// SPDX-License-Identifier: Apache-2.0
// False-colour images of one-channel maps, for relevancy and confidence pictures.
#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cmath>

#include "langsvr/common.h"
#include "langsvr/image.h"
#include "langsvr/util/parallel.h"

namespace langsvr {

namespace {

// Piecewise-linear stops of the map, t in [0, 1].
constexpr std::array<std::array<float, 4>, 5> kStops = {{
    {0.00f, 0.10f, 0.05f, 0.40f},  // dark blue
    {0.30f, 0.00f, 0.55f, 0.85f},  // blue-cyan
    {0.55f, 0.30f, 0.85f, 0.45f},  // green
    {0.80f, 0.98f, 0.85f, 0.15f},  // yellow
    {1.00f, 0.85f, 0.10f, 0.05f},  // red
}};

std::array<float, 3> color_at(float t) {
    t = std::clamp(t, 0.0f, 1.0f);
    for (size_t i = 1; i < kStops.size(); ++i) {
        if (t > kStops[i][0]) continue;
        const auto& a = kStops[i - 1];
        const auto& b = kStops[i];
        const float f = (t - a[0]) / (b[0] - a[0]);
        return {a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2]), a[3] + f * (b[3] - a[3])};
    }
    return {kStops.back()[1], kStops.back()[2], kStops.back()[3]};
}

uint8_t to_byte(float v) { return uint8_t(std::lround(std::clamp(v, 0.0f, 1.0f) * 255.0f)); }

}  // namespace

Image8 colorize(const ImageF& values, float lo, float hi) {
    if (values.channels != 1) throw Error(Status::invalid_argument, fmt::format("colorize: expected 1 channel, got {}", values.channels));
    Image8 out(values.width, values.height, 3);
    const float span = hi > lo ? hi - lo : 1.0f;
    // Pixels are independent: in blocks over the threads (a 1280x720 frame of the viewer).
    parallel_for(values.data.size(), [&](size_t p, int) {
        const float v = values.data[p];
        const auto c = color_at(std::isfinite(v) ? (v - lo) / span : 0.0f);
        for (int ch = 0; ch < 3; ++ch) out.data[p * 3 + ch] = to_byte(c[ch]);
    }, 16384);
    return out;
}

Image8 overlay_heat(const Image8& base, const ImageF& heat, float max_opacity) {
    if (base.channels != 3 || heat.channels != 1 || base.width != heat.width || base.height != heat.height)
        throw Error(Status::invalid_argument, fmt::format("overlay_heat: RGB {}x{}x{} and map {}x{}x{} do not match", base.width, base.height,
                                                          base.channels, heat.width, heat.height, heat.channels));
    Image8 out = base;
    parallel_for(heat.data.size(), [&](size_t p, int) {
        const float h = std::isfinite(heat.data[p]) ? std::clamp(heat.data[p], 0.0f, 1.0f) : 0.0f;
        if (h == 0.0f) return;  // no heat: the photo as it is
        const auto c = color_at(h);
        const float a = max_opacity * h;
        for (int ch = 0; ch < 3; ++ch) out.data[p * 3 + ch] = to_byte((1 - a) * (base.data[p * 3 + ch] / 255.0f) + a * c[ch]);
    }, 16384);
    return out;
}

}  // namespace langsvr
