// SPDX-License-Identifier: Apache-2.0
// The CPU mesh rasterizer: exact coverage (no gaps or double hits), analytic depth, z-order,
// shading, culling, and side_by_side.
#include <doctest/doctest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

#include "langsvr/mesh/mesh_render.h"
#include "langsvr/synth/random.h"
#include "test_support.h"

using namespace langsvr;

namespace {

Vec3d random_direction(synth::Rng& rng) {
    for (;;) {
        const Vec3d d{rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)};
        const double n = norm(d);
        if (n > 0.1 && n <= 1.0) return d / n;
    }
}

// A camera at a random position looking roughly at `target`.
Camera random_camera(synth::Rng& rng, Vec3d target, double distance, int w, int h) {
    const Vec3d eye = target + random_direction(rng) * distance;
    const Vec3d aim = target + Vec3d{rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1)};
    return Camera::look_at(eye, aim, random_direction(rng), w, h, rng.uniform(0.6, 1.4));
}

// Screen position (continuous pixel coordinates) of a world point in front of the camera.
std::array<double, 2> project(const Camera& c, Vec3d p) {
    const Vec3d q = c.to_camera(p);
    return {c.fx * q.x / q.z + c.cx, c.fy * q.y / q.z + c.cy};
}

// Distance from point p to segment ab in the image plane.
double segment_distance(std::array<double, 2> p, std::array<double, 2> a, std::array<double, 2> b) {
    const double dx = b[0] - a[0], dy = b[1] - a[1];
    const double t = std::clamp(((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy), 0.0, 1.0);
    return std::hypot(p[0] - a[0] - t * dx, p[1] - a[1] - t * dy);
}

// A quad p0 +- a e1 +- b e2 as two triangles (winding flipped at random: rendering is two-sided).
TriangleMesh quad(Vec3d p0, Vec3d e1, Vec3d e2, double a, double b, synth::Rng& rng) {
    TriangleMesh m;
    for (auto [s, t] : {std::pair{-1, -1}, std::pair{1, -1}, std::pair{1, 1}, std::pair{-1, 1}})
        m.positions.push_back(Vec3f(p0 + e1 * (s * a) + e2 * (t * b)));
    const bool diagonal02 = rng.uniform() < 0.5;
    std::vector<uint32_t> idx = diagonal02 ? std::vector<uint32_t>{0, 1, 2, 0, 2, 3}
                                           : std::vector<uint32_t>{0, 1, 3, 1, 2, 3};
    if (rng.uniform() < 0.5) std::swap(idx[1], idx[2]);
    if (rng.uniform() < 0.5) std::swap(idx[4], idx[5]);
    m.indices = idx;
    return m;
}

// Ray through the pixel position (u, v) against an axis-aligned box: entry z-depth, or -1.
double box_entry_depth(const Camera& c, double u, double v, Vec3d lo, Vec3d hi) {
    const Vec3d d = c.to_world_direction(c.camera_direction(u, v));  // camera z = 1: t is z-depth
    double t0 = 0, t1 = 1e30;
    for (int k = 0; k < 3; ++k) {
        const double inv = 1.0 / d[k];
        double a = (lo[k] - c.position[k]) * inv, b = (hi[k] - c.position[k]) * inv;
        if (a > b) std::swap(a, b);
        t0 = std::max(t0, a);
        t1 = std::min(t1, b);
    }
    return t0 < t1 ? t0 : -1.0;
}

TriangleMesh box_mesh(Vec3d lo, Vec3d hi) {
    TriangleMesh m;
    for (int i = 0; i < 8; ++i)
        m.positions.push_back(Vec3f(Vec3d{i & 1 ? hi.x : lo.x, i & 2 ? hi.y : lo.y, i & 4 ? hi.z : lo.z}));
    // Two triangles per face, outward counter-clockwise.
    m.indices = {0, 2, 1, 1, 2, 3, 4, 5, 6, 5, 7, 6, 0, 1, 4, 1, 5, 4,
                 2, 6, 3, 3, 6, 7, 0, 4, 2, 2, 4, 6, 1, 3, 5, 3, 7, 5};
    return m;
}

}  // namespace

TEST_CASE("render_mesh_depth of a slanted quad: exact coverage and the analytic plane depth") {
    for (uint64_t seed : {1u, 2u, 3u, 4u, 5u, 6u}) {
        synth::Rng rng(seed);
        const int w = 64 + rng.index(40), h = 48 + rng.index(40);
        const Camera cam = random_camera(rng, {0, 0, 0}, rng.uniform(1.5, 4.0), w, h);
        // A plane through a point ahead of the camera, tilted up to ~60 degrees from facing it.
        const Vec3d p0 = cam.position + cam.forward() * rng.uniform(1.0, 3.0);
        const Vec3d n = normalized(-cam.forward() + random_direction(rng) * 0.9);
        const Vec3d e1 = normalized(cross(n, random_direction(rng))), e2 = cross(n, e1);
        double a = 0, b = 0;
        TriangleMesh mesh;
        for (;;) {  // corners all well in front of the camera
            a = rng.uniform(0.2, 2.5);
            b = rng.uniform(0.2, 2.5);
            mesh = quad(p0, e1, e2, a, b, rng);
            bool ok = true;
            for (const Vec3f& p : mesh.positions) ok = ok && cam.to_camera(Vec3d(p)).z > 0.05;
            if (ok) break;
        }
        const ImageF depth = render_mesh_depth(mesh, cam);
        const ImageT<int32_t> coverage = render_mesh_coverage(mesh, cam);
        std::array<std::array<double, 2>, 4> corners;
        for (int k = 0; k < 4; ++k) corners[size_t(k)] = project(cam, Vec3d(mesh.positions[size_t(k)]));
        const Vec3d q0 = Vec3d(mesh.positions[0]);  // the float corners define the rendered plane
        const Vec3d plane_n = normalized(cross(Vec3d(mesh.positions[1]) - q0, Vec3d(mesh.positions[3]) - q0));
        int covered = 0, wrong_coverage = 0, wrong_depth = 0, counts_not_01 = 0;
        double max_rel = 0;
        for (int y = 0; y < h; ++y)
            for (int x = 0; x < w; ++x) {
                const int count = coverage.at(x, y, 0);
                counts_not_01 += count != 0 && count != 1;
                CHECK((count == 1) == (depth.at(x, y, 0) > 0));
                const std::array<double, 2> px{x + 0.5, y + 0.5};
                double edge = 1e30;
                for (int k = 0; k < 4; ++k)
                    edge = std::min(edge, segment_distance(px, corners[size_t(k)], corners[size_t((k + 1) % 4)]));
                if (edge < 0.01) continue;  // too close to the outline to call
                const Vec3d d = cam.to_world_direction(cam.camera_direction(px[0], px[1]));
                const double t = dot(q0 - cam.position, plane_n) / dot(d, plane_n);
                const Vec3d hit = cam.position + d * t;
                const bool inside = t > 0 && std::abs(dot(hit - p0, e1)) < a && std::abs(dot(hit - p0, e2)) < b;
                wrong_coverage += inside != (count == 1);
                if (!inside) continue;
                ++covered;
                const double rel = std::abs(depth.at(x, y, 0) - t) / t;
                max_rel = std::max(max_rel, rel);
                wrong_depth += rel > 5e-6;  // float corners: the quad is planar to ~1e-7
            }
        INFO("seed " << seed << " max relative depth error " << max_rel);
        CHECK(covered > 20);
        CHECK(counts_not_01 == 0);
        CHECK(wrong_coverage == 0);
        CHECK(wrong_depth == 0);
    }
}

TEST_CASE("a closed box covers every pixel of its silhouette exactly twice and shows its entry depth") {
    for (uint64_t seed : {11u, 12u, 13u, 14u, 15u}) {
        synth::Rng rng(seed);
        // Float-representable corners, so the mesh is exactly the analytic box.
        auto f = [](double v) { return double(float(v)); };
        const Vec3d lo{f(rng.uniform(-1, -0.2)), f(rng.uniform(-1, -0.2)), f(rng.uniform(-1, -0.2))};
        const Vec3d hi{f(rng.uniform(0.2, 1)), f(rng.uniform(0.2, 1)), f(rng.uniform(0.2, 1))};
        const Camera cam = random_camera(rng, {0, 0, 0}, rng.uniform(2.5, 4.0), 80, 60);
        const TriangleMesh mesh = box_mesh(lo, hi);
        const ImageT<int32_t> coverage = render_mesh_coverage(mesh, cam);
        const ImageF depth = render_mesh_depth(mesh, cam);
        int odd = 0, wrong = 0, wrong_depth = 0, inside = 0;
        for (int y = 0; y < cam.height; ++y)
            for (int x = 0; x < cam.width; ++x) {
                const int count = coverage.at(x, y, 0);
                odd += count != 0 && count != 2;  // front and back face, never a gap or a double hit
                // Decide only where nearby rays agree: the silhouette is ambiguous to ~1/512 pixel.
                const double t = box_entry_depth(cam, x + 0.5, y + 0.5, lo, hi);
                bool clear = true;
                double spread = 0;  // how much the entry depth changes over 0.02 pixel
                for (auto [du, dv] :
                     {std::pair{0.02, 0.0}, std::pair{-0.02, 0.0}, std::pair{0.0, 0.02}, std::pair{0.0, -0.02}}) {
                    const double t_near = box_entry_depth(cam, x + 0.5 + du, y + 0.5 + dv, lo, hi);
                    clear = clear && ((t_near > 0) == (t > 0));
                    spread = std::max(spread, std::abs(t_near - t));
                }
                if (!clear) continue;
                wrong += (t > 0) != (count == 2);
                if (t > 0) {
                    ++inside;
                    // Next to an edge between two faces, vertex snapping (<= 1/512 pixel) may give a
                    // pixel to the other face's plane: allow that much depth change, 0.1 x spread.
                    wrong_depth += std::abs(depth.at(x, y, 0) - t) > 1e-6 * t + 0.1 * spread;
                } else {
                    wrong_depth += depth.at(x, y, 0) != 0.f;
                }
            }
        INFO("seed " << seed);
        CHECK(inside > 30);
        CHECK(odd == 0);
        CHECK(wrong == 0);
        CHECK(wrong_depth == 0);
    }
}

TEST_CASE("a triangulated grid with vertices and edges on pixel centres covers each pixel once") {
    // Camera at the origin looking down +z; a plane at z = 2 gridded every 5 pixels, vertices on
    // pixel centres, so many centres lie exactly on edges and vertices (the tie rule decides).
    Camera cam;
    cam.width = cam.height = 64;
    cam.fx = cam.fy = 64;
    cam.cx = cam.cy = 32;
    for (uint64_t seed : {21u, 22u, 23u, 24u}) {
        synth::Rng rng(seed);
        // Interior vertices off the pixel centres; +-1 pixel on a 5-pixel grid keeps every cell convex.
        const bool jitter = seed % 2 == 0;
        const int n = 13;                   // vertices per side: u = 0.5 + 5 i, up to 60.5
        TriangleMesh mesh;
        for (int j = 0; j < n; ++j)
            for (int i = 0; i < n; ++i) {
                double u = 0.5 + 5 * i, v = 0.5 + 5 * j;
                if (jitter && i > 0 && j > 0 && i < n - 1 && j < n - 1) {
                    u += rng.uniform(-1, 1);
                    v += rng.uniform(-1, 1);
                }
                const double z = 2.0;
                mesh.positions.push_back(Vec3f(Vec3d{(u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z}));
            }
        for (int j = 0; j + 1 < n; ++j)
            for (int i = 0; i + 1 < n; ++i) {
                const uint32_t a = uint32_t(j * n + i), b = a + 1, c = a + uint32_t(n), d = c + 1;
                std::vector<uint32_t> tri = rng.uniform() < 0.5 ? std::vector<uint32_t>{a, b, d, a, d, c}
                                                                : std::vector<uint32_t>{a, b, c, b, d, c};
                if (rng.uniform() < 0.5) std::swap(tri[0], tri[1]);
                mesh.indices.insert(mesh.indices.end(), tri.begin(), tri.end());
            }
        const ImageT<int32_t> coverage = render_mesh_coverage(mesh, cam);
        int wrong_inside = 0, wrong_outside = 0, wrong_boundary = 0;
        for (int y = 0; y < 64; ++y)
            for (int x = 0; x < 64; ++x) {
                const int count = coverage.at(x, y, 0);
                const bool boundary = x == 0 || y == 0 || x == 60 || y == 60;
                if (x > 60 || y > 60) wrong_outside += count != 0;
                else if (boundary) wrong_boundary += count > 1;
                else wrong_inside += count != 1;
            }
        INFO("seed " << seed);
        CHECK(wrong_inside == 0);
        CHECK(wrong_outside == 0);
        CHECK(wrong_boundary == 0);
        // The outline's centres go to one side only: of two opposite boundary lines, one is drawn.
        CHECK((coverage.at(30, 0, 0) == 1) != (coverage.at(30, 60, 0) == 1));
        CHECK((coverage.at(0, 30, 0) == 1) != (coverage.at(60, 30, 0) == 1));
    }
}

TEST_CASE("render_mesh: nearest surface wins, headlight shading, flat colour, background") {
    Camera cam;
    cam.width = 40;
    cam.height = 30;
    cam.fx = cam.fy = 40;
    cam.cx = 20;
    cam.cy = 15;
    synth::Rng rng(31);
    // A near red square in the middle, a far green one behind covering more; both face the camera.
    TriangleMesh far_quad = quad({0, 0, 3}, {1, 0, 0}, {0, 1, 0}, 1.5, 0.9, rng);
    TriangleMesh near_quad = quad({0, 0, 2}, {1, 0, 0}, {0, 1, 0}, 0.3, 0.3, rng);
    for (bool near_first : {false, true}) {
        TriangleMesh mesh = near_first ? near_quad : far_quad;
        const TriangleMesh& second = near_first ? far_quad : near_quad;
        const std::array<uint8_t, 3> first_color = near_first ? std::array<uint8_t, 3>{200, 0, 0}
                                                              : std::array<uint8_t, 3>{0, 200, 0};
        mesh.colors.assign(4, first_color);
        for (const Vec3f& p : second.positions) mesh.positions.push_back(p);
        for (uint32_t i : second.indices) mesh.indices.push_back(i + 4);
        mesh.colors.resize(8, near_first ? std::array<uint8_t, 3>{0, 200, 0} : std::array<uint8_t, 3>{200, 0, 0});

        MeshRenderOptions options;
        options.background = {10, 20, 30};
        const Image8 image = render_mesh(mesh, cam, options);
        REQUIRE(image.channels == 3);
        // Centre pixel (20, 15): centre ray (0.5 / 40, 0.5 / 40, 1) against the face normal (0, 0, 1).
        const double cos = 1.0 / std::sqrt(1.0 + 2 * (0.5 / 40) * (0.5 / 40));
        const double shade = options.ambient + options.diffuse * cos;
        CHECK(image.at(20, 15, 0) == std::lround(200 * shade));
        CHECK(image.at(20, 15, 1) == 0);
        // (3, 15): only the far quad; the ray leans more, so the shade is lower.
        const double u = 3.5 - 20, v = 0.5;
        const double cos_far = 1.0 / std::sqrt(1.0 + (u * u + v * v) / (40.0 * 40.0));
        CHECK(image.at(3, 15, 1) == std::lround(200 * (options.ambient + options.diffuse * cos_far)));
        CHECK(image.at(3, 15, 0) == 0);
        // Corner: nothing, the background.
        CHECK(image.at(0, 0, 0) == 10);
        CHECK(image.at(0, 0, 1) == 20);
        CHECK(image.at(0, 0, 2) == 30);
        // Without colours: the flat grey, same shading.
        options.use_vertex_colors = false;
        const Image8 grey = render_mesh(mesh, cam, options);
        CHECK(grey.at(20, 15, 0) == std::lround(190 * shade));
        CHECK(grey.at(20, 15, 2) == std::lround(190 * shade));
        // The depth map agrees with the z-order.
        const ImageF depth = render_mesh_depth(mesh, cam);
        CHECK(depth.at(20, 15, 0) == doctest::Approx(2.0).epsilon(1e-6));
        CHECK(depth.at(3, 15, 0) == doctest::Approx(3.0).epsilon(1e-6));
        CHECK(depth.at(0, 0, 0) == 0.f);
    }
}

TEST_CASE("render_mesh interpolates vertex colours perspective-correctly") {
    // A floor-like quad receding in depth, black at the near edge and white at the far edge: the
    // colour at a pixel is the fraction of the way along the plane, not along the screen.
    Camera cam;
    cam.width = cam.height = 32;
    cam.fx = cam.fy = 32;
    cam.cx = cam.cy = 16;
    TriangleMesh mesh;
    mesh.positions = {{-1, 1, 1}, {1, 1, 1}, {1, 1, 5}, {-1, 1, 5}};  // y = 1 plane, z from 1 to 5
    mesh.indices = {0, 1, 2, 0, 2, 3};
    mesh.colors = {{0, 0, 0}, {0, 0, 0}, {250, 250, 250}, {250, 250, 250}};
    MeshRenderOptions options;
    options.ambient = 1.0f;  // no shading: the colour itself
    options.diffuse = 0.0f;
    const Image8 image = render_mesh(mesh, cam, options);
    for (int y = 17; y < 32; ++y) {
        // Pixel row y sees the plane y = 1 at z = fy / (y + 0.5 - cy).
        const double z = cam.fy / (y + 0.5 - cam.cy);
        if (z <= 1.0 || z >= 5.0) continue;
        const double expected = 250.0 * (z - 1.0) / 4.0;
        CHECK(std::abs(image.at(16, y, 0) - expected) <= 0.51);
    }
}

TEST_CASE("triangles reaching behind the near plane are culled whole") {
    Camera cam;
    cam.width = cam.height = 20;
    cam.fx = cam.fy = 20;
    cam.cx = cam.cy = 10;
    TriangleMesh mesh;
    mesh.positions = {{-1, -1, 2}, {1, -1, 2}, {0, 1, -0.5f}};
    mesh.indices = {0, 1, 2};
    const ImageT<int32_t> coverage = render_mesh_coverage(mesh, cam);
    CHECK(std::all_of(coverage.data.begin(), coverage.data.end(), [](int32_t c) { return c == 0; }));
    mesh.positions[2].z = 2.0f;
    const ImageT<int32_t> visible = render_mesh_coverage(mesh, cam);
    CHECK(std::count(visible.data.begin(), visible.data.end(), 1) > 50);
    MeshRenderOptions options;
    options.near_plane = 2.5;  // now every vertex is too close
    const ImageF depth = render_mesh_depth(mesh, cam, options);
    CHECK(std::all_of(depth.data.begin(), depth.data.end(), [](float d) { return d == 0.f; }));
}

TEST_CASE("mesh render argument errors") {
    Camera cam;
    cam.width = cam.height = 8;
    cam.fx = cam.fy = 8;
    cam.cx = cam.cy = 4;
    TriangleMesh mesh;
    mesh.positions = {{0, 0, 1}, {1, 0, 1}, {0, 1, 1}};
    mesh.indices = {0, 1, 3};
    LANGSVR_CHECK_ERROR_CONTAINS(render_mesh(mesh, cam), "uses vertex 3 of 3");
    mesh.indices = {0, 1};
    LANGSVR_CHECK_ERROR_CONTAINS(render_mesh_depth(mesh, cam), "multiple of 3");
    mesh.indices = {0, 1, 2};
    mesh.colors = {{1, 2, 3}};
    LANGSVR_CHECK_ERROR_CONTAINS(render_mesh(mesh, cam), "1 colours for 3 vertices");
    mesh.colors.clear();
    MeshRenderOptions options;
    options.near_plane = 0;
    LANGSVR_CHECK_ERROR_CONTAINS(render_mesh_coverage(mesh, cam, options), "near_plane");
    Camera bad = cam;
    bad.fx = -1;
    LANGSVR_CHECK_ERROR_CONTAINS(render_mesh(mesh, bad), "render_mesh");
    // An empty mesh renders the background.
    const Image8 empty = render_mesh(TriangleMesh{}, cam);
    CHECK(std::all_of(empty.data.begin(), empty.data.end(), [](uint8_t v) { return v == 0; }));
}

TEST_CASE("side_by_side places two images next to each other") {
    Image8 left(3, 2, 3), right(2, 4, 3);
    for (size_t i = 0; i < left.data.size(); ++i) left.data[i] = uint8_t(i + 1);
    for (size_t i = 0; i < right.data.size(); ++i) right.data[i] = uint8_t(100 + i);
    const Image8 out = side_by_side(left, right, 1, 7);
    CHECK(out.width == 6);
    CHECK(out.height == 4);
    CHECK(out.channels == 3);
    for (int y = 0; y < 4; ++y)
        for (int x = 0; x < 6; ++x)
            for (int c = 0; c < 3; ++c) {
                int expected = 7;
                if (x < 3 && y < 2) expected = left.at(x, y, c);
                if (x >= 4) expected = right.at(x - 4, y, c);
                CHECK(out.at(x, y, c) == expected);
            }
    LANGSVR_CHECK_ERROR_CONTAINS(side_by_side(left, Image8(2, 2, 1)), "same channel count");
    LANGSVR_CHECK_ERROR_CONTAINS(side_by_side(left, right, -1), "gap -1");
}
