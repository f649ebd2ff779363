// SPDX-License-Identifier: Apache-2.0
/// @file camera.h
/// @brief Pinhole camera: the one camera convention of the whole library.
///
/// Axes follow OpenCV/COLMAP: camera x right, y down, z forward. Pixel (px, py) covers the
/// continuous image square [px, px+1) x [py, py+1); its centre is (px + 0.5, py + 0.5). The
/// principal point (cx, cy) is in the same continuous coordinates, so a NeRF camera has cx = W/2.
/// Lens distortion is removed when images are loaded; a Camera is always an ideal pinhole.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <string>

#include "langsvr/common.h"
#include "langsvr/math.h"

namespace langsvr {

struct Camera {
    int width = 0;
    int height = 0;
    double fx = 0, fy = 0;  ///< focal lengths in pixels
    double cx = 0, cy = 0;  ///< principal point in continuous pixel coordinates
    /// Camera-to-world rotation, row-major: column j is camera axis j expressed in world space.
    std::array<double, 9> rotation{1, 0, 0, 0, 1, 0, 0, 0, 1};
    Vec3d position{};  ///< camera centre in world space

    /// Unnormalized camera-space direction through continuous pixel coordinate (u, v); z = 1.
    Vec3d camera_direction(double u, double v) const { return {(u - cx) / fx, (v - cy) / fy, 1.0}; }
    /// World-space direction (not normalized) of a camera-space vector.
    Vec3d to_world_direction(Vec3d d) const {
        const auto& R = rotation;
        return {R[0] * d.x + R[1] * d.y + R[2] * d.z, R[3] * d.x + R[4] * d.y + R[5] * d.z,
                R[6] * d.x + R[7] * d.y + R[8] * d.z};
    }
    /// Camera-space coordinates of a world point.
    Vec3d to_camera(Vec3d p) const {
        const auto& R = rotation;
        const Vec3d q = p - position;
        return {R[0] * q.x + R[3] * q.y + R[6] * q.z, R[1] * q.x + R[4] * q.y + R[7] * q.z,
                R[2] * q.x + R[5] * q.y + R[8] * q.z};
    }
    /// Viewing direction (camera +z) in world space.
    Vec3d forward() const { return {rotation[2], rotation[5], rotation[8]}; }

    /// Builds a camera at `eye` looking at `target`; `up` is the world direction that appears up.
    static Camera look_at(Vec3d eye, Vec3d target, Vec3d up, int width, int height, double fov_x_radians);
    /// The same camera at another resolution (intrinsics scaled).
    Camera resized(int new_width, int new_height) const;
};

/// Throws Error(invalid_argument) naming `what` if the camera has a bad size, non-finite or
/// non-positive focal lengths, or a rotation that is not orthonormal. Inline and free of fmt, so
/// the CUDA library (which links no core symbol) checks cameras with the same code.
inline void validate_camera(const Camera& c, const std::string& what) {
    auto bad = [&](const std::string& problem) { throw Error(Status::invalid_argument, what + ": " + problem); };
    auto num = [](const char* format, double v) {
        char buf[64];
        std::snprintf(buf, sizeof buf, format, v);
        return std::string(buf);
    };
    if (c.width <= 0 || c.height <= 0 || c.width > 65535 || c.height > 65535)
        bad("invalid image size " + std::to_string(c.width) + "x" + std::to_string(c.height));
    for (double v : {c.fx, c.fy, c.cx, c.cy})
        if (!std::isfinite(v)) bad("intrinsics are not finite");
    if (!(c.fx > 0) || !(c.fy > 0))
        bad("focal length must be positive (fx=" + num("%.6g", c.fx) + ", fy=" + num("%.6g", c.fy) + ")");
    for (double v : c.rotation)
        if (!std::isfinite(v)) bad("pose contains NaN or infinity");
    if (!std::isfinite(c.position.x) || !std::isfinite(c.position.y) || !std::isfinite(c.position.z))
        bad("pose contains NaN or infinity");
    // R^T R must be the identity and det(R) = +1 (a proper rotation, not singular or mirrored).
    const auto& R = c.rotation;
    double max_err = 0;
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) {
            double s = 0;
            for (int k = 0; k < 3; ++k) s += R[k * 3 + i] * R[k * 3 + j];
            max_err = std::max(max_err, std::abs(s - (i == j ? 1.0 : 0.0)));
        }
    const double det = R[0] * (R[4] * R[8] - R[5] * R[7]) - R[1] * (R[3] * R[8] - R[5] * R[6]) +
                       R[2] * (R[3] * R[7] - R[4] * R[6]);
    if (max_err > 1e-3 || det < 0)
        bad("camera rotation is singular or not orthonormal (|R^T R - I| = " + num("%.3g", max_err) + ", det = " +
            num("%.3g", det) + ")");
}

}  // namespace langsvr
