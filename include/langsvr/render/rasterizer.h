// SPDX-License-Identifier: Apache-2.0
/// @file rasterizer.h
/// @brief The CPU reference rasterizer of sparse voxels: forward and backward.
///
/// Algorithm (shared with the CUDA backend):
///  1. Each voxel's box is projected; voxels wholly behind the near plane or off screen are culled.
///     Its corners' octants relative to the camera centre form an octant bitset.
///  2. The voxel is listed once per touched 16x16 tile and per octant in its bitset. Each tile's
///     list is sorted by path XOR repeat_octant(q): for a ray whose direction lies in octant q this
///     is exact front-to-back order (a depth-first walk of the implicit octree that visits the near
///     child first), with no per-pixel sorting and no float depth.
///  3. Each pixel walks its tile's list, keeping entries of its own ray octant, intersects the
///     voxel box exactly, integrates K samples of the trilinear exp-linear density into
///     alpha = 1 - exp(-I), and composites the requested channels until transmittance < 1e-4.
///  4. Backward recomputes each pixel's hits and walks them in reverse with exact suffix terms
///     (no division by 1 - alpha), scattering gradients to corner densities, SH, features and
///     confidence. Per-thread accumulators over a fixed tile-to-thread assignment make the result
///     independent of timing.
/// Outputs are per pixel: RGB (+ background * T), depth (z-depth of each voxel's segment
/// midpoint, composited, not normalized by alpha), median depth (that of the voxel where T
/// crosses 0.5), outward normal (composited), k-channel feature, raw confidence (composited; the
/// sigmoid is applied by losses), final transmittance T.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "langsvr/camera.h"
#include "langsvr/grid/octree_grid.h"
#include "langsvr/render/voxel_math.h"

namespace langsvr::raster {

inline constexpr int kTileSize = 16;
inline constexpr int kShCoeffStride = 48;  ///< floats of SH per voxel: 16 coefficients x RGB

/// Bit set of rendered channels; transmittance is always produced.
enum Channels : uint32_t {
    channel_rgb = 1u << 0,
    channel_depth = 1u << 1,
    channel_normal = 1u << 2,
    channel_feature = 1u << 3,
    channel_confidence = 1u << 4,
    /// Median depth: the z-depth of the segment midpoint of the voxel where the transmittance
    /// falls to 0.5 or below (0 where it never does). Forward only: it has no gradient.
    channel_median_depth = 1u << 5,
};

struct RenderSettings {
    int sh_degree = 3;                       ///< SH degrees used for colour (0..3)
    int samples_per_voxel = 1;               ///< K midpoint samples per voxel segment (1..3)
    double density_scale = 100.0;            ///< optical depth = scale * segment length * sigma
    double near_plane = 0.02;                ///< camera-space z below which nothing is rendered
    double min_alpha = 1e-5;                 ///< voxels with smaller alpha are skipped
    double max_alpha = 0.99999;              ///< alpha is clamped here (keeps T > 0)
    double early_stop_transmittance = 1e-4;  ///< a pixel stops once T falls below this (or below kMinTransmittance)
    bool use_background = false;             ///< add T * background to RGB
    std::array<float, 3> background{0, 0, 0};
    bool track_max_weight = false;           ///< record each voxel's max blending weight
    /// Weight of the distortion regularizer (Mip-NeRF 360), applied as a gradient in
    /// render_backward only: per pixel sum_ij w_i w_j |m_i - m_j| + 1/3 sum_i w_i^2 s_i over the
    /// voxel segments, with distances contracted (see distortion_distance), divided by the pixel
    /// count. It pulls each ray's weight together and removes floaters.
    double lambda_distortion = 0;
    double distortion_unit = 1.0;            ///< world distance mapped to 1 before contraction
    /// Weight of the colour-concentration regularizer, applied as a gradient in render_backward
    /// only (needs OutputGradients::target_rgb): per pixel sum_i w_i |c_i - target|^2 with the
    /// weights w_i held fixed, divided by the pixel count. It pulls each voxel's colour towards
    /// the pixels it covers.
    double lambda_color_concentration = 0;
    /// If false, the feature and confidence gradients reach only the feature and confidence
    /// fields, not the densities (language follows the geometry instead of reshaping it).
    bool language_moves_geometry = true;
    /// The gradient of the colour clamp max(0, SH + 0.5), in render_backward only. true (the
    /// default, as SVRaster does): straight through, as if there were no clamp, so a channel that
    /// training pushed below 0 can come back. false: exact, zero where the clamp is active; such a
    /// voxel channel then never learns again from that direction (on lego at 100x100 the preset
    /// scored 24.5 dB held-out with it, 31.3 dB without: docs/benchmarks.md). Finite-difference
    /// tests use false.
    bool color_clamp_straight_through = true;
};

/// A pixel always stops once T falls below this, whatever early_stop_transmittance says: every
/// T in front of a hit stays a normal float, so the CUDA backward pass can recover each hit's T
/// from the one behind it (T_i = T_{i+1} / (1 - alpha_i)). What lies behind adds below 1e-30.
inline constexpr double kMinTransmittance = 1e-30;

/// The transmittance below which a pixel stops: max(early_stop_transmittance, kMinTransmittance).
inline double stop_transmittance(const RenderSettings& s) {
    return s.early_stop_transmittance > kMinTransmittance ? s.early_stop_transmittance : kMinTransmittance;
}

/// The argument checks of a render call, shared by the CPU and CUDA rasterizers (inline, no fmt):
/// Error(invalid_argument) for a bad camera (validate_camera), SH degree, sample count or near
/// plane, or a feature channel on a scene without features.
inline void validate_render_call(const Camera& camera, const RenderSettings& s, uint32_t channels, int feature_dim) {
    validate_camera(camera, "render camera");
    if (s.sh_degree < 0 || s.sh_degree > 3)
        throw Error(Status::invalid_argument, "render: sh_degree " + std::to_string(s.sh_degree) + " out of range 0..3");
    if (s.samples_per_voxel < 1 || s.samples_per_voxel > kMaxSamplesPerVoxel)
        throw Error(Status::invalid_argument, "render: samples_per_voxel " + std::to_string(s.samples_per_voxel) +
                                                  " out of range 1.." + std::to_string(kMaxSamplesPerVoxel));
    if (!(s.near_plane > 0)) throw Error(Status::invalid_argument, "render: near_plane must be positive");
    if ((channels & channel_feature) && feature_dim <= 0)
        throw Error(Status::invalid_argument, "render: feature channel requested but the scene has no features");
}

/// Contracted distance used by the distortion regularizer: x = t / unit, then x below 1 and
/// 2 - 1/x above, so far segments count less (Mip-NeRF 360's contraction).
template <class T>
inline T distortion_distance(T t, T unit) {
    const T x = t / unit;
    return x < T(1) ? x : T(2) - T(1) / x;
}

/// Views of the scene's parameters in the scalar type being rendered (float, or double for
/// gradient checks). Pointers for channels that are not rendered may be null.
template <class T>
struct SceneParams {
    const T* density = nullptr;     ///< [M] raw density on grid points
    const T* sh = nullptr;          ///< [N, 16, 3]
    const T* feature = nullptr;     ///< [N, feature_dim]
    int feature_dim = 0;
    const T* confidence = nullptr;  ///< [N]
};

/// What the forward pass keeps for the backward pass.
struct BinnedVoxels {
    std::vector<uint32_t> tile_offsets;  ///< [tiles + 1] ranges into entries
    std::vector<uint32_t> entries;       ///< octant << 29 | voxel, sorted front to back per octant
    std::vector<int32_t> pixel_rect;     ///< [N, 4] x0, y0, x1, y1 inclusive pixel bounds
};

/// One voxel a pixel's ray passes through with non-negligible alpha.
template <class T>
struct RayHit {
    uint32_t voxel;
    T a, b;     ///< ray segment inside the voxel (ray distance)
    T optical;  ///< optical depth I of the segment
    T alpha;    ///< 1 - exp(-I), clamped
    T trans;    ///< transmittance in front of this voxel
};

/// The hits of one tile's pixels, pixel-major: pixel p's hits are hits[offsets[p], offsets[p+1]).
template <class T>
struct TileHits {
    std::vector<uint32_t> offsets;
    std::vector<RayHit<T>> hits;
};

template <class T>
struct RenderResult {
    /// Set before render_forward to keep every pixel's hits, so render_backward need not
    /// re-walk the tiles (faster training at the cost of memory, ~24 B per hit).
    bool keep_hits = false;
    int width = 0, height = 0, feature_dim = 0;
    uint32_t channels = 0;
    std::vector<T> rgb;            ///< [H, W, 3]
    std::vector<T> depth;          ///< [H, W]
    std::vector<T> median_depth;   ///< [H, W] (channel_median_depth)
    std::vector<T> normal;         ///< [H, W, 3] world space
    std::vector<T> feature;        ///< [H, W, k]
    std::vector<T> confidence;     ///< [H, W]
    std::vector<T> transmittance;  ///< [H, W]
    std::vector<float> max_weight;  ///< [N] if settings.track_max_weight
    // Cached for backward:
    BinnedVoxels binned;
    std::vector<T> voxel_rgb;           ///< [N, 3] colour per voxel for this camera
    std::vector<uint8_t> voxel_rgb_active;  ///< [N, 3] 1 where the colour clamp let it through
    std::vector<TileHits<T>> tile_hits;     ///< [tiles] if keep_hits
};

/// dL/d(output) for each output; null pointers mean zero.
template <class T>
struct OutputGradients {
    const T* rgb = nullptr;
    const T* depth = nullptr;
    const T* normal = nullptr;
    const T* feature = nullptr;
    const T* confidence = nullptr;
    const T* transmittance = nullptr;
    const T* target_rgb = nullptr;  ///< [H, W, 3] for the colour-concentration regularizer
};

/// Parameter gradients; each non-null buffer is ADDED to. priority gets sum |dL/dalpha * alpha|
/// per voxel, the subdivision priority.
template <class T>
struct ParamGradients {
    T* density = nullptr;     ///< [M]
    T* sh = nullptr;          ///< [N, 16, 3]
    T* feature = nullptr;     ///< [N, k]
    T* confidence = nullptr;  ///< [N]
    double* priority = nullptr;  ///< [N]
};

/// Distortion regularizer of one ray's hits (front to back), the quantity whose gradient
/// render_backward applies with RenderSettings::lambda_distortion (before the 1/pixels factor).
template <class T>
T ray_distortion(const RayHit<T>* hits, size_t count, T unit);

/// Renders `channels` of the scene for one camera. Throws Error for invalid settings.
template <class T>
void render_forward(const Grid& grid, const SceneParams<T>& params, const Camera& camera,
                    const RenderSettings& settings, uint32_t channels, RenderResult<T>& out);

/// Back-propagates output gradients to parameter gradients; `forward` must be the result of
/// render_forward with the same arguments.
template <class T>
void render_backward(const Grid& grid, const SceneParams<T>& params, const Camera& camera,
                     const RenderSettings& settings, const RenderResult<T>& forward,
                     const OutputGradients<T>& dL_doutput, ParamGradients<T>& dL_dparams);

}  // namespace langsvr::raster
