// SPDX-License-Identifier: Apache-2.0
// Kernel-side data of the CUDA rasterizer and the launchers of raster_kernels.cu and
// raster_sort.cu. Internal to src/cuda: plain structs of device pointers and scalars, passed to
// the kernels by value. docs/cuda.md describes the buffers and the kernels.
#pragma once

#include <cuda_runtime_api.h>

#include <cstddef>
#include <cstdint>

namespace langsvr::raster::gpu_detail {

inline constexpr int kBlockThreads = 256;         ///< one thread per pixel of a 16x16 tile
inline constexpr uint32_t kVoxelMask = 0x1fffffffu;  ///< entry = octant << 29 | voxel
inline constexpr int kMaxTiles = 1 << 16;          ///< the tile id takes the key's top 16 bits

/// The camera in double precision, as the CPU reference uses it.
struct DevCamera {
    int width = 0, height = 0;
    double fx = 0, fy = 0, cx = 0, cy = 0;
    double rot[9] = {};  ///< camera-to-world, row-major (Camera::rotation)
    double pos[3] = {};
};

/// The RenderSettings fields of the forward pass, converted as the CPU converts them for T = float.
struct DevSettings {
    int sh_degree = 3;
    int samples = 1;
    float density_scale = 100.f;
    float min_alpha = 0, max_alpha = 1, early_stop = 0;
    double near_plane = 0.02;
    int use_background = 0;
    float background[3] = {0, 0, 0};
};

/// The resident scene.
struct DevScene {
    int num_voxels = 0;
    int feature_dim = 0;
    double center[3] = {};
    double extent = 1;
    const uint64_t* paths = nullptr;    ///< [N]
    const uint8_t* levels = nullptr;    ///< [N]
    const uint32_t* corners = nullptr;  ///< [N*8]
    const float4* geom = nullptr;       ///< [N] float(voxel_min), float(voxel_size)
    const float* density = nullptr;     ///< [M]
    const float* sh = nullptr;          ///< [N*48]
    const float* feature = nullptr;     ///< [N*k]
    const float* confidence = nullptr;  ///< [N]
};

/// What projection, binning and sorting produced for one camera.
struct DevFrame {
    int tiles_x = 0, tiles_y = 0;
    const int4* rect = nullptr;           ///< [N] x0, y0, x1, y1 inclusive, -1 when culled
    const float* voxel_rgb = nullptr;     ///< [N*3] (rgb channel only)
    const uint32_t* entries = nullptr;    ///< [E] sorted: octant << 29 | voxel
    const uint32_t* tile_offsets = nullptr;  ///< [tiles + 1]
};

/// The forward kernel: composites the channels and leaves, per pixel, what the backward pass
/// needs to walk the same hits back to front without a record of them.
struct ForwardArgs {
    DevScene scene;
    DevCamera cam;
    DevSettings set;
    DevFrame frame;
    uint32_t channels = 0;
    int feature_dim = 0;  ///< k composited (0 unless channel_feature)
    float* rgb = nullptr;
    float* depth = nullptr;
    float* median_depth = nullptr;
    float* normal = nullptr;
    float* feature = nullptr;
    float* confidence = nullptr;
    float* transmittance = nullptr;
    int* max_weight_bits = nullptr;  ///< [N] float bits (w >= 0), or null
    // for the backward pass
    uint32_t* pixel_hits = nullptr;     ///< [npix] hits per pixel
    uint32_t* pixel_last = nullptr;     ///< [npix] list position of the last hit (kNoHit: none)
    float* pixel_last_trans = nullptr;  ///< [npix] T in front of the last hit
    float2* pixel_dist_total = nullptr;  ///< [npix] (sum w, sum w m) over the hits, distortion only
    float dist_unit = 1;
};

inline constexpr uint32_t kNoHit = 0xffffffffu;

/// The backward kernel: per pixel, the forward pass's hits back to front with exact suffix terms;
/// each hit's T is recovered from the one behind it.
struct BackwardArgs {
    DevScene scene;
    DevCamera cam;
    DevSettings set;
    DevFrame frame;
    // dL/d(output), device pointers; null = no gradient for that output
    const float* g_rgb = nullptr;
    const float* g_depth = nullptr;
    const float* g_normal = nullptr;
    const float* g_feature = nullptr;  ///< [npix * k]
    const float* g_conf = nullptr;
    const float* g_trans = nullptr;
    const float* target_rgb = nullptr;  ///< non-null only with colour concentration
    float concentrate = 0;              ///< lambda_color_concentration / (W H)
    float dist_scale = 0;               ///< lambda_distortion / (W H); 0 = off
    float dist_unit = 1;
    int language_geometry = 1;
    // the forward pass's per-pixel results (ForwardArgs)
    const uint32_t* pixel_hits = nullptr;
    const uint32_t* pixel_last = nullptr;
    const float* pixel_last_trans = nullptr;
    const float2* pixel_dist_total = nullptr;
    // per-voxel accumulators (zeroed per call) and parameter gradients; null = not wanted
    float* acc_corner = nullptr;   ///< [N*8]
    float* acc_rgb = nullptr;      ///< [N*3]
    float* acc_normal = nullptr;   ///< [N*3]
    float* grad_feature = nullptr;  ///< [N*k]
    float* grad_conf = nullptr;     ///< [N]
    double* grad_priority = nullptr;  ///< [N]
    unsigned long long* hit_count = nullptr;  ///< [1] hits walked, summed over the pixels
    int* error_flag = nullptr;  ///< set to 1 if a pixel's hits are not the forward pass's
};

/// Per voxel after the backward kernel: normal -> corners, corners -> grid points, colour -> SH.
struct ChainArgs {
    DevScene scene;
    DevCamera cam;
    int sh_degree = 3;
    const int4* rect = nullptr;
    const uint8_t* rgb_active = nullptr;  ///< [N] bit c: colour channel c passed the clamp; null: straight through
    const float* acc_corner = nullptr;
    const float* acc_normal = nullptr;
    const float* acc_rgb = nullptr;
    float* grad_density = nullptr;
    float* grad_sh = nullptr;
};

// ---- raster_kernels.cu ----------------------------------------------------------------------
/// geom[v] = float(voxel_min(v)), float(voxel_size(v)).
void launch_voxel_geometry(const DevScene& scene, float4* geom, cudaStream_t stream);
/// Projection, culling, octant bitset, duplicate count and (want_rgb) colour per voxel.
void launch_preprocess(const DevScene& scene, const DevCamera& cam, double near_plane, int tiles_x, bool want_rgb,
                       int sh_degree, int4* rect, uint8_t* octants, uint64_t* counts, float* voxel_rgb,
                       uint8_t* rgb_active, cudaStream_t stream);
/// One (key, value) per touched tile and octant; keys = tile << 48 | path ^ repeat_octant(q).
void launch_duplicate(const DevScene& scene, const int4* rect, const uint8_t* octants, const uint64_t* counts_incl,
                      int tiles_x, uint64_t* keys, uint32_t* values, cudaStream_t stream);
/// tile_offsets[t] = first sorted index whose tile is >= t, for t = 0..tiles.
void launch_tile_offsets(const uint64_t* sorted_keys, uint32_t entries, int tiles, uint32_t* tile_offsets,
                         cudaStream_t stream);
void launch_forward(const ForwardArgs& args, int tiles, cudaStream_t stream);
void launch_backward(const BackwardArgs& args, int tiles, cudaStream_t stream);
void launch_chain(const ChainArgs& args, cudaStream_t stream);
/// cudaFuncGetAttributes of the forward kernel: fails when no kernel image fits the device.
cudaError_t probe_kernel_image();

// ---- raster_sort.cu (CUB) -------------------------------------------------------------------
size_t inclusive_sum_temp_bytes(int n);
void inclusive_sum(void* temp, size_t temp_bytes, const uint64_t* in, uint64_t* out, int n, cudaStream_t stream);
size_t sort_pairs_temp_bytes(int n, int end_bit);
/// Radix-sorts (keys, values) on bits [0, end_bit). Returns 0 if the result is in (keys0,
/// values0), 1 if it is in (keys1, values1).
int sort_pairs(void* temp, size_t temp_bytes, uint64_t* keys0, uint64_t* keys1, uint32_t* values0, uint32_t* values1,
               int n, int end_bit, cudaStream_t stream);

}  // namespace langsvr::raster::gpu_detail
