// SPDX-License-Identifier: Apache-2.0
/// @file camera.h
/// @brief Pinhole camera: the one camera convention of the whole library.
///
/// Axes follow OpenCV/COLMAP: camera x right, y down, z forward. Pixel (px, py) covers the
/// continuous image square [px, px+1) x [py, py+1); its centre is (px + 0.5, py + 0.5). The
/// principal point (cx, cy) is in the same continuous coordinates, so a NeRF camera has cx = W/2.
/// Lens distortion is removed when images are loaded; a Camera is always an ideal pinhole.
#pragma once

#include <array>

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
/// non-positive focal lengths, or a rotation that is not orthonormal.
void validate_camera(const Camera& camera, const std::string& what);

}  // namespace langsvr
