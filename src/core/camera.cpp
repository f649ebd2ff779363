// SPDX-License-Identifier: Apache-2.0
#include "langsvr/camera.h"

#include <fmt/format.h>

#include <cmath>

namespace langsvr {

Camera Camera::look_at(Vec3d eye, Vec3d target, Vec3d up, int width, int height, double fov_x_radians) {
    Camera cam;
    cam.width = width;
    cam.height = height;
    cam.fx = cam.fy = 0.5 * width / std::tan(0.5 * fov_x_radians);
    cam.cx = 0.5 * width;
    cam.cy = 0.5 * height;
    const Vec3d z = normalized(target - eye);
    Vec3d x = normalized(cross(z, up));  // camera right
    if (norm(x) == 0.0) x = normalized(cross(z, Vec3d{1, 0, 0}));
    const Vec3d y = cross(z, x);  // camera down
    cam.rotation = {x.x, y.x, z.x, x.y, y.y, z.y, x.z, y.z, z.z};
    cam.position = eye;
    return cam;
}

Camera Camera::resized(int new_width, int new_height) const {
    Camera cam = *this;
    const double sx = double(new_width) / width, sy = double(new_height) / height;
    cam.width = new_width;
    cam.height = new_height;
    cam.fx *= sx;
    cam.fy *= sy;
    cam.cx *= sx;
    cam.cy *= sy;
    return cam;
}

void validate_camera(const Camera& c, const std::string& what) {
    if (c.width <= 0 || c.height <= 0 || c.width > 65535 || c.height > 65535)
        throw Error(Status::invalid_argument, fmt::format("{}: invalid image size {}x{}", what, c.width, c.height));
    for (double v : {c.fx, c.fy, c.cx, c.cy})
        if (!std::isfinite(v))
            throw Error(Status::invalid_argument, fmt::format("{}: intrinsics are not finite", what));
    if (!(c.fx > 0) || !(c.fy > 0))
        throw Error(Status::invalid_argument, fmt::format("{}: focal length must be positive (fx={}, fy={})", what, c.fx, c.fy));
    for (double v : c.rotation)
        if (!std::isfinite(v)) throw Error(Status::invalid_argument, fmt::format("{}: pose contains NaN or infinity", what));
    if (!std::isfinite(c.position.x) || !std::isfinite(c.position.y) || !std::isfinite(c.position.z))
        throw Error(Status::invalid_argument, fmt::format("{}: pose contains NaN or infinity", what));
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
        throw Error(Status::invalid_argument,
                    fmt::format("{}: camera rotation is singular or not orthonormal (|R^T R - I| = {:.3g}, det = {:.3g})",
                                what, max_err, det));
}

}  // namespace langsvr
