// SPDX-License-Identifier: Apache-2.0
// The kernels of the CUDA rasterizer. They mirror src/render/rasterizer_cpu.cpp step by step and
// call the same per-element math (voxel_math.h); every expression that the CPU evaluates is
// written here in the same order, so that with --fmad=false the forward pass rounds exactly like
// the CPU (docs/cuda.md). The backward pass recovers each hit's T by division and the distortion's
// sums in front by subtraction, so its gradients agree to float rounding, not bit for bit.
// Float only; the double parts (projection, rays) are double on the CPU too.
#include <cuda_runtime.h>

#include <string>

#include "cuda_check.h"
#include "langsvr/grid/morton.h"
#include "langsvr/math.h"
#include "langsvr/render/rasterizer.h"
#include "langsvr/render/voxel_math.h"
#include "raster_kernels.h"

namespace langsvr::raster::gpu_detail {

namespace {

constexpr int kB = kBlockThreads;  // threads per block = pixels per tile
constexpr int kT = 16;             // tile side (raster::kTileSize)
static_assert(kT * kT == kB, "one thread per pixel of a tile");
constexpr int kScalars = 15;  // per-hit gradient scalars reduced per warp: 8 corners, 3 rgb, 3 normal, conf

__host__ __device__ constexpr unsigned div_up(unsigned a, unsigned b) { return (a + b - 1) / b; }

// ---- geometry, identical to Grid::voxel_min / voxel_size / voxel_center (double) -------------

__device__ __forceinline__ Vec3d voxel_min_d(const DevScene& S, uint32_t v, double& size) {
    uint32_t i, j, k;
    const int level = S.levels[v];
    ijk_from_path(S.paths[v], level, i, j, k);
    size = S.extent / double(uint64_t(1) << level);
    const Vec3d scene_min = Vec3d{S.center[0], S.center[1], S.center[2]} - Vec3d{S.extent, S.extent, S.extent} * 0.5;
    return scene_min + Vec3d{i * size, j * size, k * size};
}

__device__ __forceinline__ Vec3d cam_pos(const DevCamera& C) { return Vec3d{C.pos[0], C.pos[1], C.pos[2]}; }

/// Camera::to_camera.
__device__ __forceinline__ Vec3d to_camera(const DevCamera& C, Vec3d p) {
    const double* R = C.rot;
    const Vec3d q = p - cam_pos(C);
    return {R[0] * q.x + R[3] * q.y + R[6] * q.z, R[1] * q.x + R[4] * q.y + R[7] * q.z,
            R[2] * q.x + R[5] * q.y + R[8] * q.z};
}

/// normalized(Vec3<float>(grid.voxel_center(v) - cam.position)): the direction SH colour uses.
__device__ __forceinline__ Vec3f view_direction(const DevScene& S, const DevCamera& C, uint32_t v) {
    double s;
    const Vec3d lo = voxel_min_d(S, v, s);
    const Vec3d center = lo + Vec3d{1, 1, 1} * (0.5 * s);
    return normalized(Vec3f(center - cam_pos(C)));
}

// std::max / std::min semantics (the first argument wins ties and NaN comparisons).
__device__ __forceinline__ double std_max(double a, double b) { return (a < b) ? b : a; }
__device__ __forceinline__ double std_min(double a, double b) { return (b < a) ? b : a; }

/// The pixel's ray, exactly as make_ray<float> in rasterizer_cpu.cpp.
struct PixelRay {
    Vec3f origin, dir, inv_dir;
    float t_min, z_scale;
    unsigned octant;
};

__device__ __forceinline__ double safe_inverse(double v) {
    return v != 0.0 ? 1.0 / v : (__double_as_longlong(v) < 0 ? -1e300 : 1e300);
}

__device__ PixelRay make_ray(const DevCamera& C, int px, int py, double near_plane) {
    const double u = px + 0.5, w = py + 0.5;
    const Vec3d dc{(u - C.cx) / C.fx, (w - C.cy) / C.fy, 1.0};
    const double len = norm(dc);
    const double* R = C.rot;
    const Vec3d dw = Vec3d{R[0] * dc.x + R[1] * dc.y + R[2] * dc.z, R[3] * dc.x + R[4] * dc.y + R[5] * dc.z,
                           R[6] * dc.x + R[7] * dc.y + R[8] * dc.z} /
                     len;
    PixelRay r;
    r.origin = Vec3f(cam_pos(C));
    r.dir = Vec3f(dw);
    r.inv_dir = Vec3f(Vec3d{safe_inverse(dw.x), safe_inverse(dw.y), safe_inverse(dw.z)});
    r.t_min = float(near_plane * len);
    r.z_scale = float(1.0 / len);
    r.octant = direction_octant(r.dir);
    return r;
}

/// distortion_distance<float> of rasterizer.h.
__device__ __forceinline__ float distortion_distance_f(float t, float unit) {
    const float x = t / unit;
    return x < 1.f ? x : 2.f - 1.f / x;
}

// ---- per-voxel kernels ------------------------------------------------------------------------

__global__ void geometry_kernel(const DevScene S, float4* geom) {
    const uint32_t v = blockIdx.x * blockDim.x + threadIdx.x;
    if (v >= uint32_t(S.num_voxels)) return;
    double s;
    const Vec3d lo = voxel_min_d(S, v, s);
    geom[v] = make_float4(float(lo.x), float(lo.y), float(lo.z), float(s));
}

/// bin_voxels' first loop (projection, culling, octant bitset, pixel rectangle) plus the voxel
/// colour of render_forward, one thread per voxel.
__global__ void preprocess_kernel(const DevScene S, const DevCamera C, double near_plane, int tiles_x, int want_rgb,
                                  int sh_degree, int4* rect, uint8_t* octants, uint64_t* counts, float* voxel_rgb,
                                  uint8_t* rgb_active) {
    const uint32_t v = blockIdx.x * blockDim.x + threadIdx.x;
    if (v >= uint32_t(S.num_voxels)) return;
    double s;
    const Vec3d lo = voxel_min_d(S, v, s);
    const Vec3d cp = cam_pos(C);
    unsigned bits = 0;
    Vec3d q[8];
    int in_front = 0;
    for (unsigned c = 0; c < 8; ++c) {
        const Vec3d p = lo + Vec3d{double((c >> 2) & 1), double((c >> 1) & 1), double(c & 1)} * s;
        bits |= 1u << ((unsigned(p.x < cp.x) << 2) | (unsigned(p.y < cp.y) << 1) | unsigned(p.z < cp.z));
        q[c] = to_camera(C, p);
        in_front += q[c].z > near_plane;
    }
    int4 r = make_int4(-1, -1, -1, -1);
    bool visible = in_front > 0;
    if (visible) {
        const ScreenBounds sb = clipped_screen_bounds(q, near_plane, C.fx, C.fy, C.cx, C.cy);
        const double umin = sb.umin, umax = sb.umax, vmin = sb.vmin, vmax = sb.vmax;
        const int W = C.width, H = C.height;
        if (umax < 0 || vmax < 0 || umin > W || vmin > H) {
            visible = false;
        } else {
            const int x0 = int(std_max(0.0, floor(umin - 0.5)));
            const int y0 = int(std_max(0.0, floor(vmin - 0.5)));
            const int x1 = int(std_min(double(W - 1), ceil(umax - 0.5)));
            const int y1 = int(std_min(double(H - 1), ceil(vmax - 0.5)));
            if (x0 > x1 || y0 > y1)
                visible = false;
            else
                r = make_int4(x0, y0, x1, y1);
        }
    }
    rect[v] = r;
    octants[v] = visible ? uint8_t(bits) : uint8_t(0);
    counts[v] = visible ? uint64_t(r.w / kT - r.y / kT + 1) * uint64_t(r.z / kT - r.x / kT + 1) * uint64_t(__popc(bits))
                        : uint64_t(0);
    if (want_rgb) {
        float rgb[3] = {0.f, 0.f, 0.f};
        uint8_t act = 0;
        if (visible) {
            bool active[3];
            sh_to_rgb(sh_degree, view_direction(S, C, v), S.sh + size_t(v) * kShCoeffStride, rgb, active);
            act = uint8_t(unsigned(active[0]) | (unsigned(active[1]) << 1) | (unsigned(active[2]) << 2));
        }
        for (int c = 0; c < 3; ++c) voxel_rgb[size_t(v) * 3 + c] = rgb[c];
        rgb_active[v] = act;
    }
}

__global__ void duplicate_kernel(int n, const uint64_t* paths, const int4* rect, const uint8_t* octants,
                                 const uint64_t* incl, int tiles_x, uint64_t* keys, uint32_t* values) {
    const uint32_t v = blockIdx.x * blockDim.x + threadIdx.x;
    if (v >= uint32_t(n)) return;
    const int4 r = rect[v];
    if (r.x < 0) return;
    uint64_t off = v ? incl[v - 1] : 0;
    const unsigned bits = octants[v];
    const uint64_t path = paths[v];
    for (int ty = r.y / kT; ty <= r.w / kT; ++ty)
        for (int tx = r.x / kT; tx <= r.z / kT; ++tx) {
            const uint64_t tile = uint64_t(ty) * uint64_t(tiles_x) + uint64_t(tx);
            for (unsigned q = 0; q < 8; ++q)
                if (bits & (1u << q)) {
                    keys[off] = (tile << 48) | (path ^ repeat_octant(q));
                    values[off] = (q << 29) | v;
                    ++off;
                }
        }
}

__global__ void tile_offsets_kernel(const uint64_t* keys, uint32_t n, int tiles, uint32_t* offsets) {
    const int t = int(blockIdx.x * blockDim.x + threadIdx.x);
    if (t > tiles) return;
    if (t == tiles) {
        offsets[t] = n;
        return;
    }
    const uint64_t target = uint64_t(t) << 48;
    uint32_t lo = 0, hi = n;  // first index whose key is >= target
    while (lo < hi) {
        const uint32_t mid = lo + (hi - lo) / 2;
        if (keys[mid] < target)
            lo = mid + 1;
        else
            hi = mid;
    }
    offsets[t] = lo;
}

// ---- the tile kernels ---------------------------------------------------------------------------
//
// One block per 16x16 tile, one thread per pixel. Each warp owns an 8x4 block of the tile's
// pixels and walks the tile's sorted list on its own, 32 entries at a time: the entries whose
// pixel rectangle and octant can touch its pixels are staged in the warp's shared batch (in list
// order), the others skipped. Warps never wait for each other inside the walk, and a warp whose
// pixels are all done stops.

constexpr int kWarps = kB / 32;
constexpr int kMicroW = 8, kMicroH = 4;  // a warp's pixels
static_assert(kWarps * kMicroW * kMicroH == kT * kT && kT % kMicroW == 0, "the warps' 8x4 blocks tile the tile");

/// The pixel of thread t within its tile: warp w covers the 8x4 block (w % 2, w / 2), lane l
/// its pixel (l % 8, l / 8).
__device__ __forceinline__ void thread_pixel(int t, int& lx, int& ly) {
    const int w = t >> 5, l = t & 31;
    lx = (w % (kT / kMicroW)) * kMicroW + (l % kMicroW);
    ly = (w / (kT / kMicroW)) * kMicroH + (l / kMicroW);
}

/// One warp's staged entries (the [c][slot] layouts keep stores conflict-free; every lane then
/// reads the same slot, a broadcast).
struct WarpBatch {
    uint32_t entry[32];
    uint32_t pos[32];   ///< the entry's position in the sorted list
    uint32_t rect[32];  ///< the entry's pixel rectangle in tile coordinates: xa | xb<<8 | ya<<16 | yb<<24
    float4 geom[32];
    float g[8][32];
    float rgb[3][32];
    float nrm[3][32];
    float conf[32];
};

/// What a warp needs to choose its entries.
struct WarpView {
    int tx0, ty0;      ///< the tile's first pixel
    int px0, py0;      ///< the warp's first pixel
    unsigned octants;  ///< bit q: some pixel of the warp has ray octant q
};

/// Stages the list entries [first, first + count), count <= 32, that can touch the warp's pixels
/// (octant and rectangle) into wb, in list order, and returns how many. Warp-wide: every lane
/// calls it with the same arguments.
__device__ __forceinline__ int stage_entries(WarpBatch& wb, uint32_t first, int count, int lane, const WarpView& w,
                                             const DevScene& S, const DevFrame& F, bool need_rgb, bool need_normal,
                                             bool need_conf) {
    bool pass = false;
    uint32_t e = 0;
    int4 r = make_int4(0, 0, -1, -1);
    if (lane < count) {
        e = F.entries[first + uint32_t(lane)];
        r = F.rect[e & kVoxelMask];
        pass = ((w.octants >> (e >> 29)) & 1u) != 0 && r.x <= w.px0 + kMicroW - 1 && r.z >= w.px0 &&
               r.y <= w.py0 + kMicroH - 1 && r.w >= w.py0;
    }
    __syncwarp();  // the lanes are done reading the previous batch
    const unsigned staged = __ballot_sync(0xffffffffu, pass);
    if (pass) {
        const int slot = __popc(staged & ((1u << lane) - 1u));
        const uint32_t v = e & kVoxelMask;
        wb.entry[slot] = e;
        wb.pos[slot] = first + uint32_t(lane);
        const int xa = max(r.x - w.tx0, 0), xb = min(r.z - w.tx0, kT - 1);
        const int ya = max(r.y - w.ty0, 0), yb = min(r.w - w.ty0, kT - 1);
        wb.rect[slot] = uint32_t(xa) | (uint32_t(xb) << 8) | (uint32_t(ya) << 16) | (uint32_t(yb) << 24);
        wb.geom[slot] = S.geom[v];
        float g[8];
        const uint32_t* cr = S.corners + size_t(v) * 8;
        for (int c = 0; c < 8; ++c) {
            g[c] = S.density[cr[c]];
            wb.g[c][slot] = g[c];
        }
        if (need_rgb)
            for (int c = 0; c < 3; ++c) wb.rgb[c][slot] = F.voxel_rgb[size_t(v) * 3 + c];
        if (need_normal) {
            const Vec3f n = voxel_normal(g);
            wb.nrm[0][slot] = n.x;
            wb.nrm[1][slot] = n.y;
            wb.nrm[2][slot] = n.z;
        }
        if (need_conf) wb.conf[slot] = S.confidence[v];
    }
    __syncwarp();
    return __popc(staged);
}

/// The warp's pixel block and the octants of its pixels' rays (shared word `octants` of the
/// warp, reset here).
__device__ __forceinline__ WarpView warp_view(unsigned& octants, int tile, int tiles_x, int tid, bool inside,
                                              unsigned ray_octant) {
    WarpView w;
    w.tx0 = (tile % tiles_x) * kT;
    w.ty0 = (tile / tiles_x) * kT;
    int lx0, ly0;
    thread_pixel(tid & ~31, lx0, ly0);
    w.px0 = w.tx0 + lx0;
    w.py0 = w.ty0 + ly0;
    if ((tid & 31) == 0) octants = 0;
    __syncwarp();
    if (inside) atomicOr(&octants, 1u << ray_octant);
    __syncwarp();
    w.octants = octants;
    return w;
}

__device__ __forceinline__ bool in_rect(uint32_t r, int lx, int ly) {
    return lx >= int(r & 0xffu) && lx <= int((r >> 8) & 0xffu) && ly >= int((r >> 16) & 0xffu) && ly <= int(r >> 24);
}

/// Whether staged slot j is a hit of this pixel, as walk_tile decides it (octant, rectangle, a
/// non-empty segment past the near plane, alpha >= min_alpha), with the segment [a, b], optical
/// depth and alpha; dI_dg (or null) receives the optical depth's corner gradient. The forward
/// and backward kernels both call it, so they see exactly the same hits.
__device__ __forceinline__ bool entry_hit(const WarpBatch& wb, int j, const PixelRay& ray, int lx, int ly,
                                          const DevSettings& set, float& a, float& b, float& optical, float& alpha,
                                          float* dI_dg) {
    if ((wb.entry[j] >> 29) != ray.octant) return false;
    if (!in_rect(wb.rect[j], lx, ly)) return false;
    const float4 gm = wb.geom[j];
    const Vec3f lo{gm.x, gm.y, gm.z};
    const float size = gm.w;
    const Vec3f hi = lo + Vec3f{size, size, size};
    if (!ray_box(ray.origin, ray.inv_dir, lo, hi, a, b)) return false;
    a = a < ray.t_min ? ray.t_min : a;
    if (!(b > a)) return false;
    float g[8];
    for (int c = 0; c < 8; ++c) g[c] = wb.g[c][j];
    optical = voxel_optical_depth(ray.origin, ray.dir, a, b, lo, size, g, set.samples, set.density_scale, dI_dg);
    const float opaque = 1.f - expf(-optical);
    alpha = opaque < set.max_alpha ? opaque : set.max_alpha;
    return !(alpha < set.min_alpha);
}

/// Forward. Per pixel it is walk_tile of the CPU: the tile's sorted entries of the pixel's octant
/// whose rectangle covers the pixel, in list order, until T < stop_transmittance.
__global__ void __launch_bounds__(kB) forward_kernel(const ForwardArgs A) {
    __shared__ WarpBatch s_batch[kWarps];
    __shared__ unsigned s_octants[kWarps];
    extern __shared__ float s_feat[];  // with features: [k][kB] accumulators

    const int tid = int(threadIdx.x), lane = tid & 31;
    const int tile = int(blockIdx.x);
    int lx, ly;
    thread_pixel(tid, lx, ly);
    const int px = (tile % A.frame.tiles_x) * kT + lx, py = (tile / A.frame.tiles_x) * kT + ly;
    const bool inside = px < A.cam.width && py < A.cam.height;
    const size_t pix = inside ? size_t(py) * size_t(A.cam.width) + size_t(px) : 0;
    const PixelRay ray = make_ray(A.cam, inside ? px : 0, inside ? py : 0, A.set.near_plane);
    WarpBatch& wb = s_batch[tid >> 5];
    const WarpView view = warp_view(s_octants[tid >> 5], tile, A.frame.tiles_x, tid, inside, ray.octant);

    const bool c_rgb = (A.channels & channel_rgb) != 0;
    const bool c_depth = (A.channels & channel_depth) != 0;
    const bool c_median = (A.channels & channel_median_depth) != 0;
    const bool c_normal = (A.channels & channel_normal) != 0;
    const bool c_conf = (A.channels & channel_confidence) != 0;
    const bool c_dist = A.pixel_dist_total != nullptr;
    const int k = A.feature_dim;
    const float unit = A.dist_unit;
    float* my_feat = s_feat + tid;
    for (int c = 0; c < k; ++c) my_feat[c * kB] = 0.f;

    float T = 1.f;
    bool done = !inside;
    uint32_t nhits = 0, last = kNoHit;
    float last_trans = 0.f;
    float acc_rgb[3] = {0.f, 0.f, 0.f}, acc_n[3] = {0.f, 0.f, 0.f}, acc_depth = 0.f, acc_conf = 0.f, median = 0.f;
    float w_sum = 0.f, wm_sum = 0.f;

    const uint32_t begin = A.frame.tile_offsets[tile], end = A.frame.tile_offsets[tile + 1];
    for (uint32_t base = begin; base < end; base += 32) {
        if (__ballot_sync(0xffffffffu, !done) == 0) break;
        const int n = stage_entries(wb, base, int(min(end - base, 32u)), lane, view, A.scene, A.frame, c_rgb, c_normal, c_conf);
        for (int j = 0; j < n && !done; ++j) {
            float a, b, optical, alpha;
            if (!entry_hit(wb, j, ray, lx, ly, A.set, a, b, optical, alpha, (float*)nullptr)) continue;
            const float w = T * alpha;
            const uint32_t v = wb.entry[j] & kVoxelMask;
            if (c_rgb)
                for (int c = 0; c < 3; ++c) acc_rgb[c] += w * wb.rgb[c][j];
            if (c_depth) acc_depth += w * 0.5f * (a + b) * ray.z_scale;
            if (c_median && T > 0.5f && T * (1.f - alpha) <= 0.5f) median = 0.5f * (a + b) * ray.z_scale;
            if (c_normal)
                for (int c = 0; c < 3; ++c) acc_n[c] += w * wb.nrm[c][j];
            if (k) {
                const float* f = A.scene.feature + size_t(v) * size_t(k);
                for (int c = 0; c < k; ++c) my_feat[c * kB] += w * f[c];
            }
            if (c_conf) acc_conf += w * wb.conf[j];
            if (c_dist) {
                const float m = 0.5f * (distortion_distance_f(a, unit) + distortion_distance_f(b, unit));
                w_sum += w;
                wm_sum += w * m;
            }
            if (A.max_weight_bits) atomicMax(A.max_weight_bits + v, __float_as_int(w));
            ++nhits;
            last = wb.pos[j];
            last_trans = T;
            T *= 1.f - alpha;
            if (T < A.set.early_stop) done = true;
        }
    }
    if (!inside) return;
    A.transmittance[pix] = T;
    if (c_rgb)
        for (int c = 0; c < 3; ++c) A.rgb[pix * 3 + c] = acc_rgb[c] + (A.set.use_background ? T * A.set.background[c] : 0.f);
    if (c_depth) A.depth[pix] = acc_depth;
    if (c_median) A.median_depth[pix] = median;
    if (c_normal)
        for (int c = 0; c < 3; ++c) A.normal[pix * 3 + c] = acc_n[c];
    for (int c = 0; c < k; ++c) A.feature[pix * size_t(k) + c] = my_feat[c * kB];
    if (c_conf) A.confidence[pix] = acc_conf;
    A.pixel_hits[pix] = nhits;
    A.pixel_last[pix] = last;
    A.pixel_last_trans[pix] = last_trans;
    if (c_dist) A.pixel_dist_total[pix] = make_float2(w_sum, wm_sum);
}

/// Per-warp staging of one entry's per-pixel gradient terms (stride kB + 1: lane q reading row q
/// of the same pixel hits distinct banks).
struct ReduceShared {
    float val[kScalars][kB + 1];
    float w[kB];
    double prio[kB];
};

__device__ __forceinline__ float* scalar_target(const BackwardArgs& A, int q, uint32_t v) {
    if (q < 8) return A.acc_corner ? A.acc_corner + size_t(v) * 8 + q : nullptr;
    if (q < 11) return A.acc_rgb ? A.acc_rgb + size_t(v) * 3 + (q - 8) : nullptr;
    if (q < 14) return A.acc_normal ? A.acc_normal + size_t(v) * 3 + (q - 11) : nullptr;
    return A.grad_conf ? A.grad_conf + v : nullptr;
}

/// Backward. Each warp walks the tile's list back to front, 32 entries at a time, from the last
/// hit of any of its pixels; each thread tests every staged entry as the forward pass did
/// (entry_hit) from its own last hit on, until it has seen as many hits as the forward pass
/// counted. A hit's T comes from the one behind it, T_i = T_{i+1} / (1 - alpha_i), starting from
/// the forward pass's T in front of the last hit; the per-hit math is then the CPU's reverse walk
/// with exact suffix terms R, Q. The per-voxel sums are reduced over the warp (every lane hitting
/// an entry hits the same voxel) and added with one atomic per quantity.
__global__ void __launch_bounds__(kB) backward_kernel(const BackwardArgs A) {
    __shared__ WarpBatch s_batch[kWarps];
    __shared__ ReduceShared sr;
    __shared__ unsigned s_octants[kWarps];
    __shared__ uint32_t s_top[kWarps];
    __shared__ unsigned long long s_hits;
    extern __shared__ float s_rfeat[];  // [k][kB] suffix terms of the features

    const int tid = int(threadIdx.x), lane = tid & 31, warp = tid >> 5;
    const int tile = int(blockIdx.x);
    int lx, ly;
    thread_pixel(tid, lx, ly);
    const int tx0 = (tile % A.frame.tiles_x) * kT, ty0 = (tile / A.frame.tiles_x) * kT;
    const int px = tx0 + lx, py = ty0 + ly;
    const int W = A.cam.width;
    const bool inside = px < W && py < A.cam.height;
    const size_t pix = inside ? size_t(py) * size_t(W) + size_t(px) : 0;
    const PixelRay ray = make_ray(A.cam, inside ? px : 0, inside ? py : 0, A.set.near_plane);
    WarpBatch& wb = s_batch[warp];
    const WarpView view = warp_view(s_octants[warp], tile, A.frame.tiles_x, tid, inside, ray.octant);
    const int k = A.scene.feature_dim;
    const bool g_rgb = A.g_rgb != nullptr, g_depth = A.g_depth != nullptr, g_normal = A.g_normal != nullptr,
               g_feat = A.g_feature != nullptr, g_conf = A.g_conf != nullptr;
    const bool lang = A.language_geometry != 0;
    const bool dist = A.dist_scale > 0.f;
    const float max_alpha = A.set.max_alpha;

    // This pixel's hits: `remaining` of them at list positions <= last.
    uint32_t remaining = 0, last = kNoHit;
    float trans_behind = 0.f;  // T in front of the hit processed last (behind the next one)
    if (inside) {
        remaining = A.pixel_hits[pix];
        last = A.pixel_last[pix];
        trans_behind = A.pixel_last_trans[pix];
    }
    const uint32_t my_hits = remaining;

    float gr[3] = {0.f, 0.f, 0.f}, gn[3] = {0.f, 0.f, 0.f}, tgt[3] = {0.f, 0.f, 0.f};
    float gd = 0.f, gc = 0.f, gt = 0.f;
    const bool has_target = A.target_rgb != nullptr;
    float2 dist_total = make_float2(0.f, 0.f);
    if (inside) {
        for (int c = 0; c < 3; ++c) {
            if (g_rgb) gr[c] = A.g_rgb[pix * 3 + c];
            if (g_normal) gn[c] = A.g_normal[pix * 3 + c];
            if (has_target) tgt[c] = A.target_rgb[pix * 3 + c];
        }
        if (g_depth) gd = A.g_depth[pix];
        if (g_conf) gc = A.g_conf[pix];
        if (A.g_trans) gt = A.g_trans[pix];
        if (dist) dist_total = A.pixel_dist_total[pix];
    }
    float R_rgb[3] = {0.f, 0.f, 0.f};
    if (A.set.use_background)
        for (int c = 0; c < 3; ++c) R_rgb[c] = A.set.background[c];
    float R_n[3] = {0.f, 0.f, 0.f};
    float R_depth = 0.f, R_conf = 0.f, R_dist = 0.f, Q = 1.f;
    float w_behind = 0.f, wm_behind = 0.f;  // distortion: sum w and sum w m of the hits behind
    float* my_rf = s_rfeat + tid;
    if (g_feat)
        for (int c = 0; c < k; ++c) my_rf[c * kB] = 0.f;

    if (tid == 0) s_hits = 0;
    if (lane == 0) s_top[warp] = 0;
    __syncwarp();
    if (remaining > 0) atomicMax(&s_top[warp], last + 1);
    __syncwarp();
    const uint32_t begin = A.frame.tile_offsets[tile];
    uint32_t top = s_top[warp];  // one past the last list position any pixel of the warp uses
    const int wbase = tid & ~31;

    while (top > begin) {
        if (__ballot_sync(0xffffffffu, remaining > 0) == 0) break;
        const uint32_t lo_i = top - begin > 32u ? top - 32u : begin;
        const int n = stage_entries(wb, lo_i, int(top - lo_i), lane, view, A.scene, A.frame, g_rgb, g_normal, g_conf);
        for (int j = n - 1; j >= 0; --j) {  // warp-uniform: every lane reaches the warp votes
            const uint32_t pos = wb.pos[j];
            float a = 0.f, b = 0.f, optical = 0.f, alpha = 0.f;
            float dI_dg[8];
            const bool hit = remaining > 0 && pos <= last &&
                             entry_hit(wb, j, ray, lx, ly, A.set, a, b, optical, alpha, dI_dg);
            const uint32_t v = wb.entry[j] & kVoxelMask;
            float vals[kScalars];
            for (int q = 0; q < kScalars; ++q) vals[q] = 0.f;
            float w = 0.f;
            double prio = 0.0;
            if (hit) {
                // T in front of this hit: stored for the last one, else the forward pass's
                // T_{i+1} = T_i (1 - alpha_i) undone (T_{i+1} >= kMinTransmittance > 0 here).
                const float trans = pos == last ? trans_behind : trans_behind / (1.f - alpha);
                trans_behind = trans;
                w = trans * alpha;
                float dl = -gt * Q;  // dL/dalpha / T
                if (g_rgb)
                    for (int c = 0; c < 3; ++c) {
                        const float col = wb.rgb[c][j];
                        dl += gr[c] * (col - R_rgb[c]);
                        vals[8 + c] = gr[c] * w + (has_target ? A.concentrate * w * 2.f * (col - tgt[c]) : 0.f);
                        R_rgb[c] = alpha * col + (1.f - alpha) * R_rgb[c];
                    }
                if (g_depth) {
                    const float dv = 0.5f * (a + b) * ray.z_scale;
                    dl += gd * (dv - R_depth);
                    R_depth = alpha * dv + (1.f - alpha) * R_depth;
                }
                if (g_normal)
                    for (int c = 0; c < 3; ++c) {
                        const float nv = wb.nrm[c][j];
                        dl += gn[c] * (nv - R_n[c]);
                        vals[11 + c] = gn[c] * w;
                        R_n[c] = alpha * nv + (1.f - alpha) * R_n[c];
                    }
                if (g_feat) {
                    const float* f = A.scene.feature + size_t(v) * size_t(k);
                    const float* gf = A.g_feature + pix * size_t(k);
                    for (int c = 0; c < k; ++c) {
                        const float fc = f[c], rf = my_rf[c * kB];
                        if (lang) dl += gf[c] * (fc - rf);
                        my_rf[c * kB] = alpha * fc + (1.f - alpha) * rf;
                    }
                }
                if (g_conf) {
                    const float cv = wb.conf[j];
                    if (lang) dl += gc * (cv - R_conf);
                    vals[14] = gc * w;
                    R_conf = alpha * cv + (1.f - alpha) * R_conf;
                }
                if (dist) {
                    // distortion_weight_gradient of the CPU; the sums in front are the forward
                    // pass's totals less those behind and this hit.
                    const float ca = distortion_distance_f(a, A.dist_unit), cb = distortion_distance_f(b, A.dist_unit);
                    const float m = 0.5f * (ca + cb);
                    const float w_front = dist_total.x - w_behind - w, wm_front = dist_total.y - wm_behind - w * m;
                    const float dw = 2.f * (m * w_front - wm_front + wm_behind - m * w_behind) + 2.f / 3.f * w * (cb - ca);
                    const float gw = A.dist_scale * dw;
                    dl += gw - R_dist;
                    R_dist = alpha * gw + (1.f - alpha) * R_dist;
                    w_behind += w;
                    wm_behind += w * m;
                }
                Q = (1.f - alpha) * Q;
                const float dL_dalpha = trans * dl;
                prio = fabs(double(dL_dalpha * alpha));
                // alpha = 1 - exp(-I) unless clamped at max_alpha.
                const float transmit = expf(-optical);
                if (A.acc_corner && !(1.f - transmit >= max_alpha)) {
                    const float dL_dI = dL_dalpha * transmit;
                    for (int c = 0; c < 8; ++c) vals[c] = dL_dI * dI_dg[c];
                }
                --remaining;
            }
            const unsigned mask = __ballot_sync(0xffffffffu, hit);
            if (mask == 0) continue;
            if (hit) {
                for (int q = 0; q < kScalars; ++q) sr.val[q][tid] = vals[q];
                sr.w[tid] = w;
                sr.prio[tid] = prio;
            }
            __syncwarp();
            if (lane < kScalars) {
                float* dst = scalar_target(A, lane, v);
                if (dst) {
                    float s = 0.f;
                    for (unsigned mm = mask; mm; mm &= mm - 1) s += sr.val[lane][wbase + __ffs(int(mm)) - 1];
                    if (s != 0.f) atomicAdd(dst, s);
                }
            } else if (lane == kScalars && A.grad_priority) {
                double s = 0.0;
                for (unsigned mm = mask; mm; mm &= mm - 1) s += sr.prio[wbase + __ffs(int(mm)) - 1];
                if (s != 0.0) atomicAdd(A.grad_priority + v, s);
            }
            if (A.grad_feature)
                for (int c = lane; c < k; c += 32) {
                    float s = 0.f;
                    for (unsigned mm = mask; mm; mm &= mm - 1) {
                        const int t = wbase + __ffs(int(mm)) - 1;
                        int tlx, tly;
                        thread_pixel(t, tlx, tly);
                        const size_t tp = size_t(ty0 + tly) * size_t(W) + size_t(tx0 + tlx);
                        s += A.g_feature[tp * size_t(k) + c] * sr.w[t];
                    }
                    if (s != 0.f) atomicAdd(A.grad_feature + size_t(v) * size_t(k) + c, s);
                }
            __syncwarp();
        }
        top = lo_i;
    }
    // The forward pass's hits, all found, and the front one's T back at 1 (up to the rounding of
    // the divisions): otherwise the scene changed between the passes.
    if (inside && my_hits > 0 && (remaining != 0 || !(fabsf(trans_behind - 1.f) <= 1e-2f))) atomicExch(A.error_flag, 1);
    __syncthreads();  // s_hits was reset before any thread adds to it
    if (my_hits > 0) atomicAdd(&s_hits, (unsigned long long)(my_hits - remaining));
    __syncthreads();
    if (tid == 0 && s_hits > 0) atomicAdd(A.hit_count, s_hits);
}

/// Per voxel: the summed normal gradient through the normalization into the corners, the corners
/// into the shared grid points, the colour gradient through SH (render_backward's last steps).
__global__ void chain_kernel(const ChainArgs A) {
    const uint32_t v = blockIdx.x * blockDim.x + threadIdx.x;
    if (v >= uint32_t(A.scene.num_voxels)) return;
    if (A.grad_density && A.acc_corner) {
        float corner[8];
        for (int c = 0; c < 8; ++c) corner[c] = A.acc_corner[size_t(v) * 8 + c];
        if (A.acc_normal) {
            const Vec3f dn{A.acc_normal[size_t(v) * 3], A.acc_normal[size_t(v) * 3 + 1], A.acc_normal[size_t(v) * 3 + 2]};
            if (!(dn.x == 0.f && dn.y == 0.f && dn.z == 0.f)) {
                float g[8];
                for (int c = 0; c < 8; ++c) g[c] = A.scene.density[A.scene.corners[size_t(v) * 8 + c]];
                voxel_normal_backward(g, dn, corner);
            }
        }
        for (int c = 0; c < 8; ++c)
            if (corner[c] != 0.f) atomicAdd(A.grad_density + A.scene.corners[size_t(v) * 8 + c], corner[c]);
    }
    if (A.grad_sh && A.acc_rgb && A.rect[v].x >= 0) {
        const float d[3] = {A.acc_rgb[size_t(v) * 3], A.acc_rgb[size_t(v) * 3 + 1], A.acc_rgb[size_t(v) * 3 + 2]};
        if (d[0] == 0.f && d[1] == 0.f && d[2] == 0.f) return;
        const unsigned bits = A.rgb_active ? A.rgb_active[v] : 7u;  // null: straight through the clamp
        const bool active[3] = {(bits & 1u) != 0, (bits & 2u) != 0, (bits & 4u) != 0};
        sh_to_rgb_backward(A.sh_degree, view_direction(A.scene, A.cam, v), d, active, A.grad_sh + size_t(v) * kShCoeffStride);
    }
}

/// Shared memory beyond the static part: opt in above 48 KiB, fail clearly above the device limit.
void prepare_dynamic_smem(const void* kernel, const char* name, size_t dynamic_bytes, const char* what) {
    cudaFuncAttributes attr{};
    LANGSVR_CUDA_CHECK(cudaFuncGetAttributes(&attr, kernel));
    int device = 0, optin = 0;
    LANGSVR_CUDA_CHECK(cudaGetDevice(&device));
    LANGSVR_CUDA_CHECK(cudaDeviceGetAttribute(&optin, cudaDevAttrMaxSharedMemoryPerBlockOptin, device));
    const size_t total = attr.sharedSizeBytes + dynamic_bytes;
    if (total > size_t(optin))
        throw Error(Status::unsupported, std::string("CUDA backend: ") + name + " needs " + std::to_string(total) +
                                             " bytes of shared memory per block for " + what + "; device " +
                                             std::to_string(device) + " allows " + std::to_string(optin));
    if (total > 48 * 1024)
        LANGSVR_CUDA_CHECK(cudaFuncSetAttribute(kernel, cudaFuncAttributeMaxDynamicSharedMemorySize, int(dynamic_bytes)));
}

}  // namespace

void launch_voxel_geometry(const DevScene& scene, float4* geom, cudaStream_t stream) {
    if (scene.num_voxels <= 0) return;
    geometry_kernel<<<div_up(unsigned(scene.num_voxels), 256), 256, 0, stream>>>(scene, geom);
    LANGSVR_CUDA_CHECK_LAUNCH("geometry_kernel", stream);
}

void launch_preprocess(const DevScene& scene, const DevCamera& cam, double near_plane, int tiles_x, bool want_rgb,
                       int sh_degree, int4* rect, uint8_t* octants, uint64_t* counts, float* voxel_rgb,
                       uint8_t* rgb_active, cudaStream_t stream) {
    if (scene.num_voxels <= 0) return;
    preprocess_kernel<<<div_up(unsigned(scene.num_voxels), 128), 128, 0, stream>>>(
        scene, cam, near_plane, tiles_x, want_rgb ? 1 : 0, sh_degree, rect, octants, counts, voxel_rgb, rgb_active);
    LANGSVR_CUDA_CHECK_LAUNCH("preprocess_kernel", stream);
}

void launch_duplicate(const DevScene& scene, const int4* rect, const uint8_t* octants, const uint64_t* counts_incl,
                      int tiles_x, uint64_t* keys, uint32_t* values, cudaStream_t stream) {
    if (scene.num_voxels <= 0) return;
    duplicate_kernel<<<div_up(unsigned(scene.num_voxels), 256), 256, 0, stream>>>(
        scene.num_voxels, scene.paths, rect, octants, counts_incl, tiles_x, keys, values);
    LANGSVR_CUDA_CHECK_LAUNCH("duplicate_kernel", stream);
}

void launch_tile_offsets(const uint64_t* sorted_keys, uint32_t entries, int tiles, uint32_t* tile_offsets,
                         cudaStream_t stream) {
    tile_offsets_kernel<<<div_up(unsigned(tiles) + 1, 256), 256, 0, stream>>>(sorted_keys, entries, tiles, tile_offsets);
    LANGSVR_CUDA_CHECK_LAUNCH("tile_offsets_kernel", stream);
}

void launch_forward(const ForwardArgs& args, int tiles, cudaStream_t stream) {
    if (tiles <= 0) return;
    const size_t dyn = size_t(args.feature_dim) * kB * sizeof(float);
    prepare_dynamic_smem(reinterpret_cast<const void*>(&forward_kernel), "forward_kernel", dyn,
                         ("feature_dim " + std::to_string(args.feature_dim)).c_str());
    forward_kernel<<<unsigned(tiles), kB, dyn, stream>>>(args);
    LANGSVR_CUDA_CHECK_LAUNCH("forward_kernel", stream);
}

void launch_backward(const BackwardArgs& args, int tiles, cudaStream_t stream) {
    if (tiles <= 0) return;
    const size_t dyn = args.g_feature ? size_t(args.scene.feature_dim) * kB * sizeof(float) : 0;
    prepare_dynamic_smem(reinterpret_cast<const void*>(&backward_kernel), "backward_kernel", dyn,
                         ("feature_dim " + std::to_string(args.scene.feature_dim)).c_str());
    backward_kernel<<<unsigned(tiles), kB, dyn, stream>>>(args);
    LANGSVR_CUDA_CHECK_LAUNCH("backward_kernel", stream);
}

void launch_chain(const ChainArgs& args, cudaStream_t stream) {
    if (args.scene.num_voxels <= 0) return;
    chain_kernel<<<div_up(unsigned(args.scene.num_voxels), 128), 128, 0, stream>>>(args);
    LANGSVR_CUDA_CHECK_LAUNCH("chain_kernel", stream);
}

cudaError_t probe_kernel_image() {
    cudaFuncAttributes attr{};
    return cudaFuncGetAttributes(&attr, reinterpret_cast<const void*>(&forward_kernel));
}

}  // namespace langsvr::raster::gpu_detail
