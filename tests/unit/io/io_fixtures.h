// SPDX-License-Identifier: Apache-2.0
// Small writers for the io tests: cameras, JSON poses, COLMAP models, 16-bit PNGs.
#pragma once

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <numbers>
#include <string>
#include <vector>

#include "langsvr/camera.h"
#include "langsvr/image.h"
#include "test_support.h"

namespace langsvr::test {

/// Deterministic, non-constant test pattern.
inline Image8 pattern_image(int w, int h, int c, int seed = 0) {
    Image8 img(w, h, c);
    for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x)
            for (int k = 0; k < c; ++k) img.at(x, y, k) = uint8_t((x * 7 + y * 13 + k * 61 + seed * 31 + x * y) % 256);
    return img;
}

/// Camera i of a ring around the origin, looking at it, world z up.
inline Camera ring_camera(int i, int n, int w, int h, double radius = 4.0, double height = 1.0) {
    const double a = 2 * std::numbers::pi * i / n;
    return Camera::look_at({radius * std::cos(a), radius * std::sin(a), height}, {0, 0, 0}, {0, 0, 1}, w, h, 0.8);
}

/// 4x4 camera-to-world matrix in OpenGL axes (what transforms.json stores).
inline nlohmann::json gl_matrix(const Camera& c) {
    const auto& R = c.rotation;
    nlohmann::json m = nlohmann::json::array();
    const double p[3] = {c.position.x, c.position.y, c.position.z};
    for (int r = 0; r < 3; ++r) m.push_back({R[r * 3 + 0], -R[r * 3 + 1], -R[r * 3 + 2], p[r]});
    m.push_back({0.0, 0.0, 0.0, 1.0});
    return m;
}

/// Pixel coordinates of a world point, and its depth.
inline std::array<double, 3> project(const Camera& c, Vec3d p) {
    const Vec3d q = c.to_camera(p);
    return {c.fx * q.x / q.z + c.cx, c.fy * q.y / q.z + c.cy, q.z};
}

/// Checks that two cameras agree (intrinsics, pose) to `tol`.
inline void check_same_camera(const Camera& a, const Camera& b, double tol = 1e-6) {
    CHECK(a.width == b.width);
    CHECK(a.height == b.height);
    CHECK(a.fx == doctest::Approx(b.fx).epsilon(tol));
    CHECK(a.fy == doctest::Approx(b.fy).epsilon(tol));
    CHECK(a.cx == doctest::Approx(b.cx).epsilon(tol));
    CHECK(a.cy == doctest::Approx(b.cy).epsilon(tol));
    for (int k = 0; k < 9; ++k) CHECK(std::abs(a.rotation[size_t(k)] - b.rotation[size_t(k)]) < tol);
    CHECK(norm(a.position - b.position) < tol * 10);
}

/// Unit quaternion (w, x, y, z) of a rotation matrix (row-major).
inline std::array<double, 4> matrix_to_quat(const std::array<double, 9>& m) {
    const double tr = m[0] + m[4] + m[8];
    std::array<double, 4> q{};
    if (tr > 0) {
        const double s = std::sqrt(tr + 1.0) * 2;
        q = {0.25 * s, (m[7] - m[5]) / s, (m[2] - m[6]) / s, (m[3] - m[1]) / s};
    } else if (m[0] > m[4] && m[0] > m[8]) {
        const double s = std::sqrt(1.0 + m[0] - m[4] - m[8]) * 2;
        q = {(m[7] - m[5]) / s, 0.25 * s, (m[1] + m[3]) / s, (m[2] + m[6]) / s};
    } else if (m[4] > m[8]) {
        const double s = std::sqrt(1.0 + m[4] - m[0] - m[8]) * 2;
        q = {(m[2] - m[6]) / s, (m[1] + m[3]) / s, 0.25 * s, (m[5] + m[7]) / s};
    } else {
        const double s = std::sqrt(1.0 + m[8] - m[0] - m[4]) * 2;
        q = {(m[3] - m[1]) / s, (m[2] + m[6]) / s, (m[5] + m[7]) / s, 0.25 * s};
    }
    return q;
}

struct TestColmapCamera {
    int id = 1;
    int model_id = 1;
    std::string model = "PINHOLE";
    uint64_t width = 0, height = 0;
    std::vector<double> params;
};

struct TestColmapImage {
    int id = 1;
    std::array<double, 4> q{1, 0, 0, 0};
    std::array<double, 3> t{0, 0, 0};
    int camera_id = 1;
    std::string name;
    int num_points = 0;
};

/// World-to-camera quaternion and translation of a camera (COLMAP's image pose).
inline TestColmapImage colmap_pose(const Camera& c, int id, int camera_id, const std::string& name) {
    const auto& R = c.rotation;  // camera-to-world
    const std::array<double, 9> Rt{R[0], R[3], R[6], R[1], R[4], R[7], R[2], R[5], R[8]};
    TestColmapImage im;
    im.id = id;
    im.camera_id = camera_id;
    im.name = name;
    im.q = matrix_to_quat(Rt);
    const Vec3d p = c.position;
    for (int r = 0; r < 3; ++r) im.t[size_t(r)] = -(Rt[size_t(r * 3)] * p.x + Rt[size_t(r * 3 + 1)] * p.y + Rt[size_t(r * 3 + 2)] * p.z);
    return im;
}

inline void write_colmap_text(const std::filesystem::path& dir, const std::vector<TestColmapCamera>& cams,
                              const std::vector<TestColmapImage>& images, int num_points3d = -1) {
    std::filesystem::create_directories(dir);
    // fmt rather than std::string operator+: GCC 12 gives false -Wrestrict warnings on the latter.
    std::string c = "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n";
    for (const auto& cam : cams) {
        c += fmt::format("{} {} {} {}", cam.id, cam.model, cam.width, cam.height);
        for (double p : cam.params) c += fmt::format(" {}", p);
        c += "\n";
    }
    write_file((dir / "cameras.txt").string(), c);
    std::string s = "# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n";
    for (const auto& im : images) {
        s += fmt::format("{} {} {} {} {} {} {} {} {} {}\n", im.id, im.q[0], im.q[1], im.q[2], im.q[3], im.t[0], im.t[1],
                         im.t[2], im.camera_id, im.name);
        for (int k = 0; k < im.num_points; ++k) s += fmt::format("{}{}.5 {}.25 -1", k ? " " : "", k, k);
        s += "\n";
    }
    write_file((dir / "images.txt").string(), s);
    if (num_points3d >= 0) {
        std::string p = "# 3D point list\n";
        for (int k = 0; k < num_points3d; ++k) p += fmt::format("{} 0 0 0 128 128 128 0.5\n", k + 1);
        write_file((dir / "points3D.txt").string(), p);
    }
}

template <class T>
void append_le(std::string& s, T v) {
    char b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));
    s.append(b, sizeof(T));
}

inline std::string colmap_cameras_bin(const std::vector<TestColmapCamera>& cams) {
    std::string s;
    append_le<uint64_t>(s, cams.size());
    for (const auto& cam : cams) {
        append_le<int32_t>(s, cam.id);
        append_le<int32_t>(s, cam.model_id);
        append_le<uint64_t>(s, cam.width);
        append_le<uint64_t>(s, cam.height);
        for (double p : cam.params) append_le<double>(s, p);
    }
    return s;
}

inline std::string colmap_images_bin(const std::vector<TestColmapImage>& images) {
    std::string s;
    append_le<uint64_t>(s, images.size());
    for (const auto& im : images) {
        append_le<int32_t>(s, im.id);
        for (double v : im.q) append_le<double>(s, v);
        for (double v : im.t) append_le<double>(s, v);
        append_le<int32_t>(s, im.camera_id);
        s += im.name;
        s.push_back('\0');
        append_le<uint64_t>(s, uint64_t(im.num_points));
        for (int k = 0; k < im.num_points; ++k) {
            append_le<double>(s, k + 0.5);
            append_le<double>(s, k + 0.25);
            append_le<int64_t>(s, -1);
        }
    }
    return s;
}

inline void write_colmap_binary(const std::filesystem::path& dir, const std::vector<TestColmapCamera>& cams,
                                const std::vector<TestColmapImage>& images) {
    std::filesystem::create_directories(dir);
    write_file((dir / "cameras.bin").string(), colmap_cameras_bin(cams));
    write_file((dir / "images.bin").string(), colmap_images_bin(images));
}

// ---- a minimal 16-bit PNG encoder (stored deflate blocks), since stb only writes 8-bit ----

inline uint32_t png_crc(const std::string& data) {
    uint32_t c = 0xFFFFFFFFu;
    for (unsigned char ch : data) {
        c ^= ch;
        for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
    }
    return c ^ 0xFFFFFFFFu;
}

inline void append_be32(std::string& s, uint32_t v) {
    for (int k = 3; k >= 0; --k) s.push_back(char((v >> (8 * k)) & 0xFF));
}

inline void png_chunk(std::string& out, const char* type, const std::string& data) {
    append_be32(out, uint32_t(data.size()));
    const std::string td = std::string(type, 4) + data;
    out += td;
    append_be32(out, png_crc(td));
}

/// Writes a 16-bit PNG: channels 1 (gray), 3 (RGB) or 4 (RGBA).
inline void write_png16(const std::string& path, int w, int h, int c, const std::vector<uint16_t>& v) {
    std::string raw;
    for (int y = 0; y < h; ++y) {
        raw.push_back('\0');  // filter: none
        for (int i = 0; i < w * c; ++i) {
            const uint16_t s = v[size_t(y) * size_t(w * c) + size_t(i)];
            raw.push_back(char(s >> 8));
            raw.push_back(char(s & 0xFF));
        }
    }
    std::string z = "\x78\x01";
    for (size_t pos = 0; pos < raw.size() || pos == 0;) {
        const size_t n = std::min<size_t>(65535, raw.size() - pos);
        z.push_back(pos + n >= raw.size() ? 1 : 0);
        z.push_back(char(n & 0xFF));
        z.push_back(char(n >> 8));
        z.push_back(char(~n & 0xFF));
        z.push_back(char((~n >> 8) & 0xFF));
        z.append(raw, pos, n);
        pos += n;
        if (n == 0) break;
    }
    uint32_t a = 1, b = 0;
    for (unsigned char ch : raw) {
        a = (a + ch) % 65521;
        b = (b + a) % 65521;
    }
    append_be32(z, (b << 16) | a);
    std::string ihdr;
    append_be32(ihdr, uint32_t(w));
    append_be32(ihdr, uint32_t(h));
    ihdr.push_back(16);
    ihdr.push_back(char(c == 1 ? 0 : c == 3 ? 2 : 6));
    ihdr.append(3, '\0');
    std::string out = "\x89PNG\r\n\x1a\n";
    png_chunk(out, "IHDR", ihdr);
    png_chunk(out, "IDAT", z);
    png_chunk(out, "IEND", "");
    write_file(path, out);
}

inline std::string read_all(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

}  // namespace langsvr::test
