// SPDX-License-Identifier: Apache-2.0
// CPU triangle rasterizer: exact integer coverage on snapped vertices, perspective-correct depth,
// a z-buffer with a deterministic tie rule, and headlight shading.
#include "langsvr/mesh/mesh_render.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include <fmt/format.h>

#include "langsvr/common.h"
#include "langsvr/util/parallel.h"

namespace langsvr {
namespace {

constexpr double kSubpixel = 256.0;          // vertices snap to 1/256 pixel
constexpr int64_t kHalfPixel = 128;          // a pixel centre is 256 x + 128 in subpixel units
constexpr double kMaxPixels = 2097152.0;     // 2^21: keeps every edge-function product below 2^61
constexpr int kBandRows = 16;                // rows per parallel work item

// A triangle that survived culling, oriented so that its snapped area is positive.
struct Setup {
    std::array<uint32_t, 3> vertex{};
    std::array<int32_t, 3> X{}, Y{};     // snapped projection, subpixel units (|X| <= 2^29)
    std::array<bool, 3> owns_zero{};      // edge i (vertex i -> i+1) owns pixel centres exactly on it
    std::array<double, 3> u{}, v{};       // unsnapped projection, pixels
    std::array<double, 3> inv_z{};
    double area = 0;                      // unsnapped edge-function area (same orientation)
    double inv_z_lo = 0, inv_z_hi = 0;
    int x0 = 0, x1 = -1, y0 = 0, y1 = -1;  // pixel bounding box, inclusive, inside the image
    Vec3d normal{};                       // unit face normal, camera space
};

int64_t floor_div(int64_t a, int64_t b) {  // b > 0
    const int64_t q = a / b;
    return (a % b != 0 && a < 0) ? q - 1 : q;
}

void validate(const TriangleMesh& mesh, const Camera& camera, const MeshRenderOptions& options, const char* fn) {
    validate_camera(camera, fn);
    if (!(options.near_plane > 0) || !std::isfinite(options.near_plane))
        throw Error(Status::invalid_argument,
                    fmt::format("{}: near_plane must be positive and finite, got {}", fn, options.near_plane));
    if (!(options.ambient >= 0) || !std::isfinite(options.ambient) || !(options.diffuse >= 0) ||
        !std::isfinite(options.diffuse))
        throw Error(Status::invalid_argument, fmt::format("{}: ambient and diffuse must be >= 0, got {} and {}", fn,
                                                          options.ambient, options.diffuse));
    if (mesh.indices.size() % 3 != 0)
        throw Error(Status::invalid_argument,
                    fmt::format("{}: {} indices is not a multiple of 3", fn, mesh.indices.size()));
    for (size_t i = 0; i < mesh.indices.size(); ++i)
        if (mesh.indices[i] >= mesh.positions.size())
            throw Error(Status::invalid_argument, fmt::format("{}: triangle {} uses vertex {} of {}", fn, i / 3,
                                                              mesh.indices[i], mesh.positions.size()));
    if (!mesh.colors.empty() && mesh.colors.size() != mesh.positions.size())
        throw Error(Status::invalid_argument,
                    fmt::format("{}: {} colours for {} vertices", fn, mesh.colors.size(), mesh.positions.size()));
}

// Projects and culls every triangle; returns the survivors in triangle order.
std::vector<Setup> setup_triangles(const TriangleMesh& mesh, const Camera& camera, double near_plane) {
    std::vector<Vec3d> cam(mesh.positions.size());
    parallel_for(cam.size(), [&](size_t i, int) { cam[i] = camera.to_camera(Vec3d(mesh.positions[i])); }, 4096);

    // Each chunk of triangles keeps its survivors in its own list; the lists are joined in order.
    const size_t n = mesh.num_triangles(), chunk = 4096;
    std::vector<std::vector<Setup>> kept_by_chunk((n + chunk - 1) / chunk);
    auto setup_one = [&](size_t t, std::vector<Setup>& kept) {
        Setup s;
        std::array<Vec3d, 3> c;
        for (int k = 0; k < 3; ++k) {
            s.vertex[size_t(k)] = mesh.indices[3 * t + size_t(k)];
            c[size_t(k)] = cam[s.vertex[size_t(k)]];
            const double z = c[size_t(k)].z;
            if (!(z >= near_plane) || !std::isfinite(z)) return;  // behind the near plane, or NaN
            const double u = camera.fx * c[size_t(k)].x / z + camera.cx;
            const double v = camera.fy * c[size_t(k)].y / z + camera.cy;
            if (!(std::abs(u) <= kMaxPixels) || !(std::abs(v) <= kMaxPixels)) return;  // also NaN
            s.u[size_t(k)] = u;
            s.v[size_t(k)] = v;
            s.inv_z[size_t(k)] = 1.0 / z;
            s.X[size_t(k)] = int32_t(std::llround(u * kSubpixel));
            s.Y[size_t(k)] = int32_t(std::llround(v * kSubpixel));
        }
        const std::array<int64_t, 3> X{s.X[0], s.X[1], s.X[2]}, Y{s.Y[0], s.Y[1], s.Y[2]};
        const int64_t area = (X[1] - X[0]) * (Y[2] - Y[0]) - (Y[1] - Y[0]) * (X[2] - X[0]);
        if (area == 0) return;
        if (area < 0) {
            // Two-sided: swap two vertices so every triangle has the same orientation.
            std::swap(s.vertex[1], s.vertex[2]);
            std::swap(c[1], c[2]);
            std::swap(s.X[1], s.X[2]);
            std::swap(s.Y[1], s.Y[2]);
            std::swap(s.u[1], s.u[2]);
            std::swap(s.v[1], s.v[2]);
            std::swap(s.inv_z[1], s.inv_z[2]);
        }
        s.area = (s.u[1] - s.u[0]) * (s.v[2] - s.v[0]) - (s.v[1] - s.v[0]) * (s.u[2] - s.u[0]);
        if (s.area == 0.0) return;
        for (int i = 0; i < 3; ++i) {
            const int j = (i + 1) % 3;
            const int64_t dx = int64_t(s.X[size_t(j)]) - s.X[size_t(i)], dy = int64_t(s.Y[size_t(j)]) - s.Y[size_t(i)];
            // Equivalent to moving the sample point by an infinitesimal (1, eta), eta << 1: of the
            // two triangles sharing an edge exactly one owns it, and of a fan exactly one its vertex.
            s.owns_zero[size_t(i)] = dy < 0 || (dy == 0 && dx > 0);
        }
        const int64_t min_x = std::min({X[0], X[1], X[2]}), max_x = std::max({X[0], X[1], X[2]});
        const int64_t min_y = std::min({Y[0], Y[1], Y[2]}), max_y = std::max({Y[0], Y[1], Y[2]});
        // Pixels whose centre 256 p + 128 lies in [min, max].
        const int64_t sub = int64_t(kSubpixel);
        s.x0 = int(std::max<int64_t>(0, -floor_div(kHalfPixel - min_x, sub)));
        s.x1 = int(std::min<int64_t>(camera.width - 1, floor_div(max_x - kHalfPixel, sub)));
        s.y0 = int(std::max<int64_t>(0, -floor_div(kHalfPixel - min_y, sub)));
        s.y1 = int(std::min<int64_t>(camera.height - 1, floor_div(max_y - kHalfPixel, sub)));
        if (s.x0 > s.x1 || s.y0 > s.y1) return;
        s.inv_z_lo = std::min({s.inv_z[0], s.inv_z[1], s.inv_z[2]});
        s.inv_z_hi = std::max({s.inv_z[0], s.inv_z[1], s.inv_z[2]});
        s.normal = normalized(cross(c[1] - c[0], c[2] - c[0]));
        kept.push_back(s);
    };
    parallel_for(kept_by_chunk.size(), [&](size_t c, int) {
        for (size_t t = c * chunk; t < std::min(n, (c + 1) * chunk); ++t) setup_one(t, kept_by_chunk[c]);
    });
    std::vector<Setup> kept;
    for (auto& list : kept_by_chunk) kept.insert(kept.end(), list.begin(), list.end());
    return kept;
}

// Exact coverage of the pixel centre (px, py) in subpixel units.
bool covers(const Setup& s, int64_t px, int64_t py) {
    for (int i = 0; i < 3; ++i) {
        const int j = (i + 1) % 3;
        const int64_t xi = s.X[size_t(i)], yi = s.Y[size_t(i)];
        const int64_t e = (s.X[size_t(j)] - xi) * (py - yi) - (s.Y[size_t(j)] - yi) * (px - xi);
        if (e < 0 || (e == 0 && !s.owns_zero[size_t(i)])) return false;
    }
    return true;
}

// Barycentric weights of vertex 0, 1, 2 at a continuous pixel position (unsnapped projection).
std::array<double, 3> barycentric(const Setup& s, double x, double y) {
    auto edge = [&](int i, int j) {
        return (s.u[size_t(j)] - s.u[size_t(i)]) * (y - s.v[size_t(i)]) -
               (s.v[size_t(j)] - s.v[size_t(i)]) * (x - s.u[size_t(i)]);
    };
    return {edge(1, 2) / s.area, edge(2, 0) / s.area, edge(0, 1) / s.area};
}

// 1/z of the triangle's plane at (x, y), clamped to the vertices' range: only pixels the snapped
// triangle covers but the unsnapped one does not (by <= 1/512 pixel) ever reach the clamp.
double inverse_depth(const Setup& s, double x, double y) {
    const std::array<double, 3> b = barycentric(s, x, y);
    const double w = b[0] * s.inv_z[0] + b[1] * s.inv_z[1] + b[2] * s.inv_z[2];
    return std::clamp(w, s.inv_z_lo, s.inv_z_hi);
}

// Lists, for each band of kBandRows rows, the triangles whose box reaches it (in triangle order).
std::vector<std::vector<uint32_t>> bin_by_band(const std::vector<Setup>& tris, int height) {
    std::vector<std::vector<uint32_t>> bands(size_t((height + kBandRows - 1) / kBandRows));
    for (size_t i = 0; i < tris.size(); ++i)
        for (int b = tris[i].y0 / kBandRows; b <= tris[i].y1 / kBandRows; ++b) bands[size_t(b)].push_back(uint32_t(i));
    return bands;
}

// Calls fn(x, y, setup_index) for every covered pixel centre, band by band in parallel; within a
// band, triangles come in triangle order, so callers that keep the first of equals are deterministic.
template <class Fn>
void rasterize(const std::vector<Setup>& tris, int height, Fn&& fn) {
    const auto bands = bin_by_band(tris, height);
    parallel_for(bands.size(), [&](size_t b, int) {
        const int band_y0 = int(b) * kBandRows, band_y1 = std::min(height - 1, band_y0 + kBandRows - 1);
        for (uint32_t i : bands[b]) {
            const Setup& s = tris[i];
            for (int y = std::max(s.y0, band_y0); y <= std::min(s.y1, band_y1); ++y) {
                const int64_t py = int64_t(kSubpixel) * y + kHalfPixel;
                for (int x = s.x0; x <= s.x1; ++x)
                    if (covers(s, int64_t(kSubpixel) * x + kHalfPixel, py)) fn(x, y, i);
            }
        }
    });
}

// Z-buffer pass: per pixel the nearest setup index (-1: none) and its z-depth.
struct DepthPass {
    std::vector<int32_t> winner;
    std::vector<double> depth;
};

DepthPass depth_pass(const std::vector<Setup>& tris, const Camera& camera) {
    const size_t w = size_t(camera.width);
    DepthPass pass;
    pass.winner.assign(w * size_t(camera.height), -1);
    pass.depth.assign(pass.winner.size(), std::numeric_limits<double>::infinity());
    rasterize(tris, camera.height, [&](int x, int y, uint32_t i) {
        const double z = 1.0 / inverse_depth(tris[i], x + 0.5, y + 0.5);
        const size_t p = size_t(y) * w + size_t(x);
        if (z < pass.depth[p]) {  // strict: the lower triangle index keeps a tie
            pass.depth[p] = z;
            pass.winner[p] = int32_t(i);
        }
    });
    return pass;
}

}  // namespace

Image8 render_mesh(const TriangleMesh& mesh, const Camera& camera, const MeshRenderOptions& options) {
    validate(mesh, camera, options, "render_mesh");
    const std::vector<Setup> tris = setup_triangles(mesh, camera, options.near_plane);
    const DepthPass pass = depth_pass(tris, camera);
    const bool colored = options.use_vertex_colors && !mesh.colors.empty();
    Image8 out(camera.width, camera.height, 3);
    parallel_for(size_t(camera.height), [&](size_t row, int) {
        const int y = int(row);
        for (int x = 0; x < camera.width; ++x) {
            const int32_t i = pass.winner[size_t(y) * size_t(camera.width) + size_t(x)];
            if (i < 0) {
                for (int k = 0; k < 3; ++k) out.at(x, y, k) = options.background[size_t(k)];
                continue;
            }
            const Setup& s = tris[size_t(i)];
            const double px = x + 0.5, py = y + 0.5;
            std::array<double, 3> rgb{double(options.flat_color[0]), double(options.flat_color[1]),
                                      double(options.flat_color[2])};
            if (colored) {
                // Perspective-correct weights: barycentrics over z, renormalized.
                std::array<double, 3> b = barycentric(s, px, py);
                double sum = 0;
                for (int k = 0; k < 3; ++k) {
                    b[size_t(k)] = std::max(0.0, b[size_t(k)]) * s.inv_z[size_t(k)];
                    sum += b[size_t(k)];
                }
                for (int c = 0; c < 3; ++c) {
                    double value = 0;
                    for (int k = 0; k < 3; ++k) value += b[size_t(k)] * mesh.colors[s.vertex[size_t(k)]][size_t(c)];
                    rgb[size_t(c)] = sum > 0 ? value / sum : 0.0;
                }
            }
            const Vec3d ray = normalized(camera.camera_direction(px, py));
            const double shade = options.ambient + options.diffuse * std::abs(dot(s.normal, ray));
            for (int c = 0; c < 3; ++c)
                out.at(x, y, c) = uint8_t(std::clamp(std::lround(rgb[size_t(c)] * shade), 0L, 255L));
        }
    });
    return out;
}

ImageF render_mesh_depth(const TriangleMesh& mesh, const Camera& camera, const MeshRenderOptions& options) {
    validate(mesh, camera, options, "render_mesh_depth");
    const DepthPass pass = depth_pass(setup_triangles(mesh, camera, options.near_plane), camera);
    ImageF out(camera.width, camera.height, 1);
    for (size_t p = 0; p < out.data.size(); ++p)
        if (pass.winner[p] >= 0) out.data[p] = float(pass.depth[p]);
    return out;
}

ImageT<int32_t> render_mesh_coverage(const TriangleMesh& mesh, const Camera& camera,
                                     const MeshRenderOptions& options) {
    validate(mesh, camera, options, "render_mesh_coverage");
    const std::vector<Setup> tris = setup_triangles(mesh, camera, options.near_plane);
    ImageT<int32_t> out(camera.width, camera.height, 1);
    rasterize(tris, camera.height, [&](int x, int y, uint32_t) { ++out.at(x, y, 0); });
    return out;
}

Image8 side_by_side(const Image8& left, const Image8& right, int gap, uint8_t fill) {
    if (left.channels != right.channels || gap < 0)
        throw Error(Status::invalid_argument,
                    fmt::format("side_by_side: images {}x{}x{} and {}x{}x{} need the same channel count (gap {})",
                                left.width, left.height, left.channels, right.width, right.height, right.channels,
                                gap));
    for (const Image8* image : {&left, &right})
        if (image->width < 0 || image->height < 0 ||
            image->data.size() != image->num_pixels() * size_t(image->channels))
            throw Error(Status::invalid_argument,
                        fmt::format("side_by_side: data size {} does not match {}x{}x{}", image->data.size(),
                                    image->width, image->height, image->channels));
    const int c = left.channels;
    Image8 out(left.width + gap + right.width, std::max(left.height, right.height), c, fill);
    auto paste = [&](const Image8& image, int x_offset) {
        if (image.width == 0 || c == 0) return;
        for (int y = 0; y < image.height; ++y)
            std::copy_n(&image.data[size_t(y) * size_t(image.width) * size_t(c)], size_t(image.width) * size_t(c),
                        &out.data[(size_t(y) * size_t(out.width) + size_t(x_offset)) * size_t(c)]);
    };
    paste(left, 0);
    paste(right, left.width + gap);
    return out;
}

}  // namespace langsvr
