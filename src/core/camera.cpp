// SPDX-License-Identifier: Apache-2.0
#include "langsvr/camera.h"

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

}  // namespace langsvr
