// SPDX-License-Identifier: Apache-2.0
// What both COLMAP fuzz targets do with the cameras a model file parsed into.
#pragma once

#include <initializer_list>
#include <map>

#include "fuzz_common.h"
#include "langsvr/io/colmap.h"

namespace langsvr::fuzz {

/// Converts every parsed camera to a pinhole, as the loader does; a refusal must be an allowed status.
inline void convert_cameras(const std::map<int, ColmapCamera>& cameras, const char* source,
                            std::initializer_list<Status> allowed) {
    for (const auto& entry : cameras) {
        const ColmapCamera& cam = entry.second;
        Camera pinhole;
        Distortion distortion;
        parses(source, allowed, [&] { colmap_camera_to_pinhole(cam, source, pinhole, distortion); });
        touch(size_t(cam.id) + cam.params.size());
    }
}

}  // namespace langsvr::fuzz
