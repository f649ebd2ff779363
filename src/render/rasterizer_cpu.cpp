// SPDX-License-Identifier: Apache-2.0
// CPU reference rasterizer. See rasterizer.h for the algorithm; the per-element math lives in
// voxel_math.h and is shared with the CUDA backend.
#include "langsvr/render/rasterizer.h"

#include <algorithm>
#include <bit>
#include <cmath>

#include "langsvr/grid/morton.h"
#include "langsvr/render/voxel_math.h"
#include "langsvr/util/parallel.h"

namespace langsvr::raster {

namespace {

/// A pixel's primary ray in world space.
template <class T>
struct PixelRay {
    Vec3<T> origin, dir, inv_dir;
    T t_min;    ///< ray distance of the near plane
    T z_scale;  ///< ray distance -> camera z-depth
    unsigned octant;
};

template <class T>
PixelRay<T> make_ray(const Camera& cam, int px, int py, double near_plane) {
    const Vec3d dc = cam.camera_direction(px + 0.5, py + 0.5);
    const double len = norm(dc);
    const Vec3d dw = cam.to_world_direction(dc) / len;
    PixelRay<T> r;
    r.origin = Vec3<T>(cam.position);
    r.dir = Vec3<T>(dw);
    auto inv = [](double v) { return v != 0.0 ? 1.0 / v : (std::signbit(v) ? -1e300 : 1e300); };
    r.inv_dir = Vec3<T>(Vec3d{inv(dw.x), inv(dw.y), inv(dw.z)});
    r.t_min = T(near_plane * len);
    r.z_scale = T(1.0 / len);
    r.octant = direction_octant(r.dir);
    return r;
}

/// Gathers voxel v's 8 corner densities.
template <class T>
inline void corner_density(const Grid& grid, const T* density, size_t v, T g[8]) {
    const uint32_t* c = &grid.corners[v * 8];
    for (int i = 0; i < 8; ++i) g[i] = density[c[i]];
}

/// Projection, culling and binning: fills out.binned.
void bin_voxels(const Grid& grid, const Camera& cam, double near_plane, BinnedVoxels& out) {
    const size_t n = grid.num_voxels();
    const int W = cam.width, H = cam.height;
    const int tiles_x = (W + kTileSize - 1) / kTileSize, tiles_y = (H + kTileSize - 1) / kTileSize;
    out.pixel_rect.assign(n * 4, -1);
    std::vector<uint8_t> octants(n, 0);
    parallel_for(n, [&](size_t v, int) {
        const Vec3d lo = grid.voxel_min(v);
        const double s = grid.voxel_size(v);
        unsigned bits = 0;
        Vec3d q[8];
        int in_front = 0;
        for (unsigned c = 0; c < 8; ++c) {
            const Vec3d p = lo + Vec3d{double((c >> 2) & 1), double((c >> 1) & 1), double(c & 1)} * s;
            bits |= 1u << ((unsigned(p.x < cam.position.x) << 2) | (unsigned(p.y < cam.position.y) << 1) |
                           unsigned(p.z < cam.position.z));
            q[c] = cam.to_camera(p);
            in_front += q[c].z > near_plane;
        }
        if (in_front == 0) return;
        const ScreenBounds sb = clipped_screen_bounds(q, near_plane, cam.fx, cam.fy, cam.cx, cam.cy);
        const double umin = sb.umin, umax = sb.umax, vmin = sb.vmin, vmax = sb.vmax;
        // Pixel centres px + 0.5 inside [umin, umax], widened by one pixel against rounding.
        if (umax < 0 || vmax < 0 || umin > W || vmin > H) return;
        const int x0 = int(std::max(0.0, std::floor(umin - 0.5)));
        const int y0 = int(std::max(0.0, std::floor(vmin - 0.5)));
        const int x1 = int(std::min(double(W - 1), std::ceil(umax - 0.5)));
        const int y1 = int(std::min(double(H - 1), std::ceil(vmax - 0.5)));
        if (x0 > x1 || y0 > y1) return;
        int32_t* r = &out.pixel_rect[v * 4];
        r[0] = x0, r[1] = y0, r[2] = x1, r[3] = y1;
        octants[v] = uint8_t(bits);
    }, 2048);

    const size_t tiles = size_t(tiles_x) * tiles_y;
    std::vector<uint32_t> count(tiles + 1, 0);
    for (size_t v = 0; v < n; ++v) {
        const int32_t* r = &out.pixel_rect[v * 4];
        if (r[0] < 0) continue;
        const uint32_t dup = uint32_t(std::popcount(unsigned(octants[v])));
        for (int ty = r[1] / kTileSize; ty <= r[3] / kTileSize; ++ty)
            for (int tx = r[0] / kTileSize; tx <= r[2] / kTileSize; ++tx) count[size_t(ty) * tiles_x + tx] += dup;
    }
    out.tile_offsets.assign(tiles + 1, 0);
    for (size_t t = 0; t < tiles; ++t) out.tile_offsets[t + 1] = out.tile_offsets[t] + count[t];
    out.entries.resize(out.tile_offsets[tiles]);
    std::vector<uint32_t> fill(out.tile_offsets.begin(), out.tile_offsets.end() - 1);
    for (size_t v = 0; v < n; ++v) {
        const int32_t* r = &out.pixel_rect[v * 4];
        if (r[0] < 0) continue;
        for (int ty = r[1] / kTileSize; ty <= r[3] / kTileSize; ++ty)
            for (int tx = r[0] / kTileSize; tx <= r[2] / kTileSize; ++tx)
                for (uint32_t q = 0; q < 8; ++q)
                    if (octants[v] & (1u << q)) out.entries[fill[size_t(ty) * tiles_x + tx]++] = (q << 29) | uint32_t(v);
    }
    // Per tile, sort by path XOR octant mask: exact front-to-back order for each ray octant.
    parallel_for(tiles, [&](size_t t, int) {
        auto key = [&](uint32_t e) { return grid.paths[e & 0x1fffffffu] ^ repeat_octant(e >> 29); };
        std::sort(out.entries.begin() + out.tile_offsets[t], out.entries.begin() + out.tile_offsets[t + 1],
                  [&](uint32_t a, uint32_t b) { return key(a) < key(b); });
    });
}

template <class T>
using Hit = RayHit<T>;

/// The pixels of one tile with their rays, and the running transmittance of each.
template <class T>
struct TilePixels {
    int x0 = 0, y0 = 0, width = 0, height = 0;
    std::vector<PixelRay<T>> rays;
    std::vector<T> trans;
    std::vector<uint8_t> done;

    void setup(const Camera& cam, int tile_x, int tile_y, double near_plane) {
        x0 = tile_x * kTileSize;
        y0 = tile_y * kTileSize;
        width = std::min(kTileSize, cam.width - x0);
        height = std::min(kTileSize, cam.height - y0);
        rays.resize(size_t(width) * height);
        for (int y = 0; y < height; ++y)
            for (int x = 0; x < width; ++x) rays[size_t(y) * width + x] = make_ray<T>(cam, x0 + x, y0 + y, near_plane);
        trans.assign(rays.size(), T(1));
        done.assign(rays.size(), 0);
    }
};

/// Walks one tile's list front to back and calls on_hit(local_pixel, hit) for every voxel that
/// contributes to a pixel, in each pixel's front-to-back order, honouring early termination.
/// The walk is entry-major (each voxel visits the pixels of its rectangle inside the tile), which
/// on the CPU costs the covered pixels rather than the whole tile per entry; per pixel the hits
/// and their order are those of a per-pixel walk. Forward and backward both use it, so they see
/// exactly the same hits.
template <class T, class OnHit>
void walk_tile(const Grid& grid, const T* density, const BinnedVoxels& binned, size_t tile, TilePixels<T>& tp,
               const RenderSettings& s, OnHit&& on_hit) {
    const T scale = T(s.density_scale);
    const T early_stop = T(stop_transmittance(s));
    size_t active = tp.rays.size();
    for (uint32_t i = binned.tile_offsets[tile]; i < binned.tile_offsets[tile + 1] && active > 0; ++i) {
        const uint32_t e = binned.entries[i];
        const unsigned q = e >> 29;
        const uint32_t v = e & 0x1fffffffu;
        const int32_t* r = &binned.pixel_rect[size_t(v) * 4];
        const int xa = std::max(r[0], tp.x0) - tp.x0, xb = std::min(r[2], tp.x0 + tp.width - 1) - tp.x0;
        const int ya = std::max(r[1], tp.y0) - tp.y0, yb = std::min(r[3], tp.y0 + tp.height - 1) - tp.y0;
        if (xa > xb || ya > yb) continue;
        const Vec3<T> lo(grid.voxel_min(v));
        const T size = T(grid.voxel_size(v));
        const Vec3<T> hi = lo + Vec3<T>{size, size, size};
        T g[8];
        corner_density(grid, density, v, g);
        for (int y = ya; y <= yb; ++y)
            for (int x = xa; x <= xb; ++x) {
                const size_t local = size_t(y) * tp.width + x;
                const PixelRay<T>& ray = tp.rays[local];
                if (tp.done[local] || ray.octant != q) continue;
                T a, b;
                if (!ray_box(ray.origin, ray.inv_dir, lo, hi, a, b)) continue;
                a = std::max(a, ray.t_min);
                if (!(b > a)) continue;
                const T optical = voxel_optical_depth(ray.origin, ray.dir, a, b, lo, size, g, s.samples_per_voxel, scale, (T*)nullptr);
                const T alpha = std::min(T(s.max_alpha), T(1) - std::exp(-optical));
                if (alpha < T(s.min_alpha)) continue;
                on_hit(local, Hit<T>{v, a, b, optical, alpha, tp.trans[local]});
                tp.trans[local] *= T(1) - alpha;
                if (tp.trans[local] < early_stop) {
                    tp.done[local] = 1;
                    --active;
                }
            }
    }
}

/// dL/dw_i of the distortion regularizer for one ray (m_i is nondecreasing front to back):
/// 2 (m_i W_<i - WM_<i + WM_>i - m_i W_>i) + 2/3 w_i s_i.
template <class T>
void distortion_weight_gradient(const Hit<T>* hits, size_t n, T unit, std::vector<T>& out) {
    out.assign(n, T(0));
    T w_total = 0, wm_total = 0;
    for (size_t i = 0; i < n; ++i) {
        const T w = hits[i].trans * hits[i].alpha;
        const T m = T(0.5) * (distortion_distance(hits[i].a, unit) + distortion_distance(hits[i].b, unit));
        w_total += w;
        wm_total += w * m;
    }
    T w_before = 0, wm_before = 0;
    for (size_t i = 0; i < n; ++i) {
        const T w = hits[i].trans * hits[i].alpha;
        const T ca = distortion_distance(hits[i].a, unit), cb = distortion_distance(hits[i].b, unit);
        const T m = T(0.5) * (ca + cb);
        const T w_after = w_total - w_before - w, wm_after = wm_total - wm_before - w * m;
        out[i] = T(2) * (m * w_before - wm_before + wm_after - m * w_after) + T(2) / T(3) * w * (cb - ca);
        w_before += w;
        wm_before += w * m;
    }
}

}  // namespace

template <class T>
T ray_distortion(const RayHit<T>* hits, size_t n, T unit) {
    T loss = 0;
    for (size_t i = 0; i < n; ++i) {
        const T wi = hits[i].trans * hits[i].alpha;
        const T ai = distortion_distance(hits[i].a, unit), bi = distortion_distance(hits[i].b, unit);
        const T mi = T(0.5) * (ai + bi);
        loss += wi * wi * (bi - ai) / T(3);
        for (size_t j = 0; j < n; ++j) {
            const T wj = hits[j].trans * hits[j].alpha;
            const T mj = T(0.5) * (distortion_distance(hits[j].a, unit) + distortion_distance(hits[j].b, unit));
            loss += wi * wj * std::abs(mi - mj);
        }
    }
    return loss;
}

namespace {
}  // namespace

template <class T>
void render_forward(const Grid& grid, const SceneParams<T>& params, const Camera& cam, const RenderSettings& s,
                    uint32_t channels, RenderResult<T>& out) {
    validate_render_call(cam, s, channels, params.feature_dim);
    const int W = cam.width, H = cam.height, k = params.feature_dim;
    const size_t n = grid.num_voxels(), npix = size_t(W) * H;
    out.width = W;
    out.height = H;
    out.channels = channels;
    out.feature_dim = (channels & channel_feature) ? k : 0;
    auto sized = [&](std::vector<T>& buf, uint32_t ch, size_t per_pixel) { buf.assign((channels & ch) ? npix * per_pixel : 0, T(0)); };
    sized(out.rgb, channel_rgb, 3);
    sized(out.depth, channel_depth, 1);
    sized(out.median_depth, channel_median_depth, 1);
    sized(out.normal, channel_normal, 3);
    sized(out.feature, channel_feature, size_t(k));
    sized(out.confidence, channel_confidence, 1);
    out.transmittance.assign(npix, T(1));

    bin_voxels(grid, cam, s.near_plane, out.binned);

    // Colour per visible voxel, viewed from the camera centre.
    if (channels & channel_rgb) {
        out.voxel_rgb.assign(n * 3, T(0));
        out.voxel_rgb_active.assign(n * 3, 0);
        parallel_for(n, [&](size_t v, int) {
            if (out.binned.pixel_rect[v * 4] < 0) return;
            const Vec3<T> dir = normalized(Vec3<T>(grid.voxel_center(v) - cam.position));
            bool active[3];
            sh_to_rgb(s.sh_degree, dir, params.sh + v * kShCoeffStride, &out.voxel_rgb[v * 3], active);
            for (int c = 0; c < 3; ++c) out.voxel_rgb_active[v * 3 + c] = active[c];
        }, 4096);
    }

    const int tiles_x = (W + kTileSize - 1) / kTileSize, tiles_y = (H + kTileSize - 1) / kTileSize;
    const int threads = num_threads();
    std::vector<std::vector<float>> max_w(s.track_max_weight ? size_t(threads) : 0);
    out.tile_hits.assign(out.keep_hits ? size_t(tiles_x) * tiles_y : 0, TileHits<T>{});
    parallel_for(size_t(tiles_x) * tiles_y, [&](size_t tile, int thread) {
        std::vector<float>* mw = nullptr;
        if (s.track_max_weight) {
            mw = &max_w[size_t(thread)];
            if (mw->empty()) mw->assign(n, 0.0f);
        }
        TilePixels<T> tp;
        tp.setup(cam, int(tile % tiles_x), int(tile / tiles_x), s.near_plane);
        const size_t np = tp.rays.size();
        // Per-pixel accumulators of the tile; written to the outputs at the end.
        std::vector<std::vector<Hit<T>>> kept(out.keep_hits ? np : 0);
        std::vector<T> rgb((channels & channel_rgb) ? np * 3 : 0, T(0)), depth(np, T(0)), median(np, T(0)), conf(np, T(0)),
            normal((channels & channel_normal) ? np * 3 : 0, T(0)), feat((channels & channel_feature) ? np * k : 0, T(0));
        walk_tile(grid, params.density, out.binned, tile, tp, s, [&](size_t local, const Hit<T>& h) {
            const T w = h.trans * h.alpha;
            if (channels & channel_rgb)
                for (int c = 0; c < 3; ++c) rgb[local * 3 + c] += w * out.voxel_rgb[h.voxel * 3 + c];
            if (channels & channel_depth) depth[local] += w * T(0.5) * (h.a + h.b) * tp.rays[local].z_scale;
            // The one voxel whose alpha takes T from above 0.5 to 0.5 or below.
            if ((channels & channel_median_depth) && h.trans > T(0.5) && h.trans * (T(1) - h.alpha) <= T(0.5))
                median[local] = T(0.5) * (h.a + h.b) * tp.rays[local].z_scale;
            if (channels & channel_normal) {
                T g[8];
                corner_density(grid, params.density, h.voxel, g);
                const Vec3<T> n = voxel_normal(g);
                for (int c = 0; c < 3; ++c) normal[local * 3 + c] += w * n[c];
            }
            if (channels & channel_feature) {
                const T* f = params.feature + size_t(h.voxel) * k;
                for (int c = 0; c < k; ++c) feat[local * k + c] += w * f[c];
            }
            if (channels & channel_confidence) conf[local] += w * params.confidence[h.voxel];
            if (mw) (*mw)[h.voxel] = std::max((*mw)[h.voxel], float(w));
            if (out.keep_hits) kept[local].push_back(h);
        });
        if (out.keep_hits) {
            TileHits<T>& th = out.tile_hits[tile];
            th.offsets.assign(np + 1, 0);
            for (size_t l = 0; l < np; ++l) th.offsets[l + 1] = th.offsets[l] + uint32_t(kept[l].size());
            th.hits.clear();
            th.hits.reserve(th.offsets[np]);
            for (const auto& list : kept) th.hits.insert(th.hits.end(), list.begin(), list.end());
        }
        for (int y = 0; y < tp.height; ++y)
            for (int x = 0; x < tp.width; ++x) {
                const size_t local = size_t(y) * tp.width + x, pix = size_t(tp.y0 + y) * W + (tp.x0 + x);
                const T trans = tp.trans[local];
                out.transmittance[pix] = trans;
                if (channels & channel_rgb)
                    for (int c = 0; c < 3; ++c)
                        out.rgb[pix * 3 + c] = rgb[local * 3 + c] + (s.use_background ? trans * T(s.background[c]) : T(0));
                if (channels & channel_depth) out.depth[pix] = depth[local];
                if (channels & channel_median_depth) out.median_depth[pix] = median[local];
                if (channels & channel_normal)
                    for (int c = 0; c < 3; ++c) out.normal[pix * 3 + c] = normal[local * 3 + c];
                if (channels & channel_feature)
                    for (int c = 0; c < k; ++c) out.feature[pix * k + c] = feat[local * k + c];
                if (channels & channel_confidence) out.confidence[pix] = conf[local];
            }
    });
    if (s.track_max_weight) {
        out.max_weight.assign(n, 0.0f);
        for (const auto& mw : max_w)
            for (size_t v = 0; v < mw.size(); ++v) out.max_weight[v] = std::max(out.max_weight[v], mw[v]);
    }
}

template <class T>
void render_backward(const Grid& grid, const SceneParams<T>& params, const Camera& cam, const RenderSettings& s,
                     const RenderResult<T>& fwd, const OutputGradients<T>& dL, ParamGradients<T>& grads) {
    const uint32_t ch = fwd.channels;
    const int W = fwd.width, H = fwd.height, k = fwd.feature_dim;
    if (W != cam.width || H != cam.height) throw Error(Status::invalid_argument, "render_backward: camera differs from the forward pass");
    const size_t n = grid.num_voxels();
    const bool g_rgb = (ch & channel_rgb) && dL.rgb, g_depth = (ch & channel_depth) && dL.depth,
               g_normal = (ch & channel_normal) && dL.normal, g_feat = (ch & channel_feature) && dL.feature,
               g_conf = (ch & channel_confidence) && dL.confidence, g_trans = dL.transmittance != nullptr;
    const bool language_geometry = s.language_moves_geometry;

    // Per-thread accumulators, one fixed tile subset per thread (deterministic sums).
    struct Accumulator {
        std::vector<T> corner, rgb, normal, feature, confidence;
        std::vector<double> priority;
    };
    const int threads = std::max(1, num_threads());
    std::vector<Accumulator> acc(static_cast<size_t>(threads));
    const int tiles_x = (W + kTileSize - 1) / kTileSize, tiles_y = (H + kTileSize - 1) / kTileSize;
    const T scale = T(s.density_scale);

    parallel_for_static(size_t(tiles_x) * tiles_y, threads, [&](size_t tile, int thread) {
        Accumulator& a = acc[size_t(thread)];
        if (a.corner.empty()) {
            a.corner.assign(n * 8, T(0));
            if (g_rgb) a.rgb.assign(n * 3, T(0));
            if (g_normal) a.normal.assign(n * 3, T(0));
            if (g_feat) a.feature.assign(n * size_t(k), T(0));
            if (g_conf) a.confidence.assign(n, T(0));
            if (grads.priority) a.priority.assign(n, 0.0);
        }
        // Collect every pixel's hits in front-to-back order, then walk each list in reverse.
        TilePixels<T> tp;
        tp.setup(cam, int(tile % tiles_x), int(tile / tiles_x), s.near_plane);
        TileHits<T> walked;
        const TileHits<T>* th = fwd.tile_hits.empty() ? nullptr : &fwd.tile_hits[tile];
        if (!th) {
            std::vector<std::vector<Hit<T>>> lists(tp.rays.size());
            walk_tile(grid, params.density, fwd.binned, tile, tp, s,
                      [&](size_t local, const Hit<T>& h) { lists[local].push_back(h); });
            walked.offsets.assign(lists.size() + 1, 0);
            for (size_t l = 0; l < lists.size(); ++l) {
                walked.offsets[l + 1] = walked.offsets[l] + uint32_t(lists[l].size());
                walked.hits.insert(walked.hits.end(), lists[l].begin(), lists[l].end());
            }
            th = &walked;
        }
        std::vector<T> R_feat(size_t(std::max(k, 0))), dist_grad;
        const T dist_scale = T(s.lambda_distortion / (double(W) * H)), dist_unit = T(s.distortion_unit);
        const T concentrate = dL.target_rgb ? T(s.lambda_color_concentration / (double(W) * H)) : T(0);
        for (size_t local = 0; local < tp.rays.size(); ++local) {
                const Hit<T>* hits = th->hits.data() + th->offsets[local];
                const size_t num_hits = th->offsets[local + 1] - th->offsets[local];
                const PixelRay<T>& ray = tp.rays[local];
                const size_t pix = size_t(tp.y0 + int(local) / tp.width) * W + size_t(tp.x0 + int(local) % tp.width);
                // Suffix terms R_ch = what lies behind the current voxel, in the voxel's local
                // transmittance: R <- alpha v + (1 - alpha) R walking backwards. Q is the same
                // for transmittance (v = 0, background 1).
                T R_rgb[3] = {0, 0, 0};
                if (s.use_background)
                    for (int c = 0; c < 3; ++c) R_rgb[c] = T(s.background[c]);
                T R_depth = 0, R_conf = 0, R_dist = 0, Q = 1;
                if (dist_scale > T(0)) distortion_weight_gradient(hits, num_hits, dist_unit, dist_grad);
                Vec3<T> R_normal{};
                std::fill(R_feat.begin(), R_feat.end(), T(0));
                const T* gr = g_rgb ? &dL.rgb[pix * 3] : nullptr;
                const T* target = concentrate > T(0) && g_rgb ? &dL.target_rgb[pix * 3] : nullptr;
                const T* gn = g_normal ? &dL.normal[pix * 3] : nullptr;
                const T* gf = g_feat ? &dL.feature[pix * k] : nullptr;
                const T gd = g_depth ? dL.depth[pix] : T(0), gc = g_conf ? dL.confidence[pix] : T(0),
                        gt = g_trans ? dL.transmittance[pix] : T(0);
                for (size_t i = num_hits; i-- > 0;) {
                    const Hit<T>& h = hits[i];
                    const uint32_t v = h.voxel;
                    const T w = h.trans * h.alpha;
                    T g[8];
                    corner_density(grid, params.density, v, g);
                    T dL_dalpha_over_T = -gt * Q;  // dL/dalpha / T_i
                    if (gr) {
                        const T* c = &fwd.voxel_rgb[size_t(v) * 3];
                        for (int j = 0; j < 3; ++j) {
                            dL_dalpha_over_T += gr[j] * (c[j] - R_rgb[j]);
                            a.rgb[size_t(v) * 3 + j] += gr[j] * w + (target ? concentrate * w * T(2) * (c[j] - target[j]) : T(0));
                            R_rgb[j] = h.alpha * c[j] + (T(1) - h.alpha) * R_rgb[j];
                        }
                    }
                    if (g_depth) {
                        const T dv = T(0.5) * (h.a + h.b) * ray.z_scale;
                        dL_dalpha_over_T += gd * (dv - R_depth);
                        R_depth = h.alpha * dv + (T(1) - h.alpha) * R_depth;
                    }
                    if (gn) {
                        const Vec3<T> nv = voxel_normal(g);
                        for (int j = 0; j < 3; ++j) {
                            dL_dalpha_over_T += gn[j] * (nv[j] - R_normal[j]);
                            a.normal[size_t(v) * 3 + j] += gn[j] * w;
                            R_normal[j] = h.alpha * nv[j] + (T(1) - h.alpha) * R_normal[j];
                        }
                    }
                    if (gf) {
                        const T* f = params.feature + size_t(v) * k;
                        T* af = &a.feature[size_t(v) * k];
                        for (int j = 0; j < k; ++j) {
                            if (language_geometry) dL_dalpha_over_T += gf[j] * (f[j] - R_feat[j]);
                            af[j] += gf[j] * w;
                            R_feat[j] = h.alpha * f[j] + (T(1) - h.alpha) * R_feat[j];
                        }
                    }
                    if (g_conf) {
                        const T cv = params.confidence[v];
                        if (language_geometry) dL_dalpha_over_T += gc * (cv - R_conf);
                        a.confidence[v] += gc * w;
                        R_conf = h.alpha * cv + (T(1) - h.alpha) * R_conf;
                    }
                    if (dist_scale > T(0)) {
                        // The regularizer is a function of the weights w_i: a "channel" whose value
                        // at voxel i is dL/dw_i, seen with output gradient dist_scale.
                        const T gw = dist_scale * dist_grad[i];
                        dL_dalpha_over_T += gw - R_dist;
                        R_dist = h.alpha * gw + (T(1) - h.alpha) * R_dist;
                    }
                    Q = (T(1) - h.alpha) * Q;
                    const T dL_dalpha = h.trans * dL_dalpha_over_T;
                    if (grads.priority) a.priority[v] += std::abs(double(dL_dalpha * h.alpha));
                    // alpha = 1 - exp(-I) unless clamped at max_alpha.
                    if (T(1) - std::exp(-h.optical) >= T(s.max_alpha)) continue;
                    const T dL_dI = dL_dalpha * std::exp(-h.optical);
                    T dI_dg[8];
                    voxel_optical_depth(ray.origin, ray.dir, h.a, h.b, Vec3<T>(grid.voxel_min(v)), T(grid.voxel_size(v)), g,
                                        s.samples_per_voxel, scale, dI_dg);
                    for (int c = 0; c < 8; ++c) a.corner[size_t(v) * 8 + c] += dL_dI * dI_dg[c];
                }
            }
    });

    // Reduce in thread order, then chain per-voxel gradients to the parameters.
    std::vector<T> corner(n * 8, T(0)), drgb(g_rgb ? n * 3 : 0, T(0)), dnormal(g_normal ? n * 3 : 0, T(0));
    for (const Accumulator& a : acc) {
        if (a.corner.empty()) continue;
        for (size_t i = 0; i < corner.size(); ++i) corner[i] += a.corner[i];
        for (size_t i = 0; i < drgb.size(); ++i) drgb[i] += a.rgb[i];
        for (size_t i = 0; i < dnormal.size(); ++i) dnormal[i] += a.normal[i];
        if (g_feat && grads.feature)
            for (size_t i = 0; i < a.feature.size(); ++i) grads.feature[i] += a.feature[i];
        if (g_conf && grads.confidence)
            for (size_t i = 0; i < a.confidence.size(); ++i) grads.confidence[i] += a.confidence[i];
        if (grads.priority)
            for (size_t i = 0; i < a.priority.size(); ++i) grads.priority[i] += a.priority[i];
    }
    if (g_normal) {
        for (size_t v = 0; v < n; ++v) {
            const Vec3<T> dn{dnormal[v * 3], dnormal[v * 3 + 1], dnormal[v * 3 + 2]};
            if (dn.x == T(0) && dn.y == T(0) && dn.z == T(0)) continue;
            T g[8];
            corner_density(grid, params.density, v, g);
            voxel_normal_backward(g, dn, &corner[v * 8]);
        }
    }
    if (g_rgb && grads.sh) {
        parallel_for(n, [&](size_t v, int) {
            if (fwd.binned.pixel_rect[v * 4] < 0) return;
            const Vec3<T> dir = normalized(Vec3<T>(grid.voxel_center(v) - cam.position));
            bool active[3];
            for (int c = 0; c < 3; ++c) active[c] = s.color_clamp_straight_through || fwd.voxel_rgb_active[v * 3 + c] != 0;
            sh_to_rgb_backward(s.sh_degree, dir, &drgb[v * 3], active, grads.sh + v * kShCoeffStride);
        }, 4096);
    }
    if (grads.density)
        for (size_t e = 0; e < corner.size(); ++e) grads.density[grid.corners[e]] += corner[e];
}

template float ray_distortion<float>(const RayHit<float>*, size_t, float);
template double ray_distortion<double>(const RayHit<double>*, size_t, double);
template void render_forward<float>(const Grid&, const SceneParams<float>&, const Camera&, const RenderSettings&, uint32_t, RenderResult<float>&);
template void render_forward<double>(const Grid&, const SceneParams<double>&, const Camera&, const RenderSettings&, uint32_t, RenderResult<double>&);
template void render_backward<float>(const Grid&, const SceneParams<float>&, const Camera&, const RenderSettings&, const RenderResult<float>&, const OutputGradients<float>&, ParamGradients<float>&);
template void render_backward<double>(const Grid&, const SceneParams<double>&, const Camera&, const RenderSettings&, const RenderResult<double>&, const OutputGradients<double>&, ParamGradients<double>&);

}  // namespace langsvr::raster
