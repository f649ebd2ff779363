// SPDX-License-Identifier: Apache-2.0
/// @file rasterizer_cuda.h
/// @brief The rasterizer on the GPU: the same algorithm, settings, channels and gradients as the
/// CPU reference in rasterizer.h, in float, with the scene resident in device memory.
///
/// Including this header needs no CUDA header. In a build without CUDA (LANGSVR_WITH_CUDA=OFF,
/// LANGSVR_HAS_CUDA undefined) everything still links: cuda_device_available() returns false
/// with the reason, and constructing a CudaRasterizer throws Error(Status::unsupported).
///
/// Usage:
///   CudaRasterizer gpu;                       // throws Error(unsupported) without a usable GPU
///   gpu.upload(grid, params);                 // once per grid layout
///   gpu.render_forward(camera, settings, channel_rgb | channel_depth);
///   gpu.download(result);                     // RenderResult<float> layout, as the CPU fills it
///   gpu.zero_gradients();
///   gpu.render_backward(settings, dL_doutput);       // host dL/d(output), added to device grads
///   gpu.download_gradients(param_gradients);         // adds into host buffers, like the CPU
///   gpu.update_params(new_params);                   // in place, no reallocation
///
/// A trainer that keeps everything on the GPU uses device_scene(), device_outputs(),
/// device_gradients() and render_backward_device() instead of the host copies. All work runs on
/// the context's own stream (stream()); calls that return host data synchronize it. One context
/// serves one thread at a time. See docs/cuda.md for the design and the parity tolerances.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "langsvr/render/rasterizer.h"
#include "langsvr/util/stage_time.h"

namespace langsvr::raster {

/// True when this build has the CUDA backend and device `device` can run its kernels (driver
/// present, device exists, a kernel image for its architecture). Otherwise false, with the reason
/// in *reason (if given). Never throws or aborts.
bool cuda_device_available(std::string* reason = nullptr, int device = 0);

/// One line naming the device (name, compute capability, memory), or why none is usable.
std::string cuda_device_description(int device = 0);
/// Device memory in use (total minus free, from cudaMemGetInfo) in MiB: every context and
/// process on the device counts. -1 when it cannot be read (no CUDA, no such device).
double cuda_device_memory_in_use_mb(int device = 0);

/// Parameter groups render_backward computes.
enum GradientGroups : uint32_t {
    grad_density = 1u << 0,     ///< corner densities [M]
    grad_sh = 1u << 1,          ///< SH [N, 16, 3]
    grad_feature = 1u << 2,     ///< feature [N, k]
    grad_confidence = 1u << 3,  ///< confidence [N]
    grad_priority = 1u << 4,    ///< subdivision priority sum |dL/dalpha * alpha| [N] (double)
    grad_all = 0x1fu,
};

/// Device pointers of the resident scene (valid until the next upload()). The trainer may write
/// the parameter arrays directly (e.g. an Adam step on the GPU) instead of calling update_params.
struct CudaSceneView {
    size_t num_voxels = 0, num_points = 0;
    int feature_dim = 0;
    float* density = nullptr;     ///< [M]
    float* sh = nullptr;          ///< [N, 16, 3]
    float* feature = nullptr;     ///< [N, k] (null when k = 0)
    float* confidence = nullptr;  ///< [N]
    const uint64_t* paths = nullptr;    ///< [N]
    const uint8_t* levels = nullptr;    ///< [N]
    const uint32_t* corners = nullptr;  ///< [N, 8]
};

/// Device pointers of the last forward pass's outputs (valid until the next render_forward).
/// Layouts are those of RenderResult<float>; channels that were not rendered are null.
struct CudaOutputView {
    int width = 0, height = 0, feature_dim = 0;
    uint32_t channels = 0;
    const float* rgb = nullptr;            ///< [H, W, 3]
    const float* depth = nullptr;          ///< [H, W]
    const float* median_depth = nullptr;   ///< [H, W]
    const float* normal = nullptr;         ///< [H, W, 3]
    const float* feature = nullptr;        ///< [H, W, k]
    const float* confidence = nullptr;     ///< [H, W]
    const float* transmittance = nullptr;  ///< [H, W]
    const float* max_weight = nullptr;     ///< [N] if settings.track_max_weight
};

/// Device pointers of the gradient accumulators (layouts of ParamGradients<float>).
struct CudaGradientView {
    float* density = nullptr;     ///< [M]
    float* sh = nullptr;          ///< [N, 16, 3]
    float* feature = nullptr;     ///< [N, k]
    float* confidence = nullptr;  ///< [N]
    double* priority = nullptr;   ///< [N]
};

/// Sizes of the last forward and backward passes.
struct CudaFrameStats {
    int width = 0, height = 0, tiles = 0;
    size_t entries = 0;  ///< (voxel, tile, octant) list entries after duplication
    size_t hits = 0;     ///< contributing (pixel, voxel) pairs of the last backward pass (0 before)
};

/// GPU time of one stage of the passes, summed since profiling was enabled (set_profiling);
/// stages are named e.g. "forward: duplicate and sort", "backward: tile walk".
using CudaStageTime = StageTime;

/// A GPU scene and render context: device copies of one Grid and its float parameters, the
/// buffers of one frame (reused, grown as needed), and gradient accumulators.
class CudaRasterizer {
public:
    /// Selects `device` and creates the context's stream. Throws Error(unsupported) when the
    /// device cannot be used (see cuda_device_available).
    explicit CudaRasterizer(int device = 0);
    ~CudaRasterizer();
    CudaRasterizer(const CudaRasterizer&) = delete;
    CudaRasterizer& operator=(const CudaRasterizer&) = delete;
    CudaRasterizer(CudaRasterizer&&) noexcept;
    CudaRasterizer& operator=(CudaRasterizer&&) noexcept;

    /// Uploads the grid structure and all parameters, and zeroes the gradients. Null parameter
    /// pointers upload zeros (sh, confidence) or nothing (feature with feature_dim 0). The grid
    /// may hold at most 2^29 - 1 voxels.
    void upload(const Grid& grid, const SceneParams<float>& params);
    /// Overwrites parameters in place (sizes of the last upload; feature_dim must match). Null
    /// pointers leave that group unchanged.
    void update_params(const SceneParams<float>& params);

    /// Renders `channels` (rasterizer.h) for one camera. Same validation and errors as the CPU
    /// render_forward. Asynchronous except for one read-back of the list length.
    void render_forward(const Camera& camera, const RenderSettings& settings, uint32_t channels);
    /// Copies the last forward pass into `out` in the CPU layout (width, height, channels,
    /// feature_dim, images, transmittance, max_weight). With `with_binning` also binned
    /// (tile_offsets, entries sorted per tile, pixel_rect), voxel_rgb and voxel_rgb_active, for
    /// comparisons with the CPU. tile_hits stays empty.
    void download(RenderResult<float>& out, bool with_binning = false) const;

    /// Back-propagates host dL/d(output) through the last forward pass and ADDS the selected
    /// parameter gradients into the device accumulators (see zero_gradients). `settings` must
    /// equal the forward pass's in every field the forward pass uses; its backward-only fields
    /// (lambda_distortion, distortion_unit, lambda_color_concentration, language_moves_geometry,
    /// color_clamp_straight_through)
    /// apply here, as on the CPU. Output gradient buffers have the RenderResult layouts.
    void render_backward(const RenderSettings& settings, const OutputGradients<float>& dL_doutput,
                         uint32_t groups = grad_all);
    /// The same with dL/d(output) already in device memory (pointers are device pointers).
    void render_backward_device(const RenderSettings& settings, const OutputGradients<float>& dL_doutput_device,
                                uint32_t groups = grad_all);
    /// Sets every gradient accumulator to zero.
    void zero_gradients();
    /// ADDS the device accumulators into each non-null host buffer of `add_to` (sizes M, N*48,
    /// N*k, N, N), the CPU render_backward's convention.
    void download_gradients(const ParamGradients<float>& add_to) const;

    CudaSceneView device_scene();
    CudaOutputView device_outputs() const;
    CudaGradientView device_gradients();
    CudaFrameStats stats() const;
    /// Profiling for benchmarks: with it on, the passes record CUDA events between their stages
    /// (one wait per 128 events, none per pass), and stage_times() sums the GPU time per stage,
    /// read-backs to the host as stages of their own. Off by default.
    void set_profiling(bool on);
    /// Per stage, in first-seen order, since profiling was enabled or reset (waits for the GPU).
    std::vector<CudaStageTime> stage_times() const;
    void reset_stage_times();
    /// For callers that queue their own work on stream() (a trainer's losses and optimizer):
    /// begin_stages() starts a sequence, mark_stage(name) ends the stage `name` (a string that
    /// outlives the context, e.g. a literal) at this point of the stream. No-ops when profiling is off.
    void begin_stages();
    void mark_stage(const char* name);

    /// The cudaStream_t all work runs on.
    void* stream() const;
    /// Waits for all queued work; throws Error if any of it failed.
    void synchronize() const;
    int device() const;

    struct Impl;

private:
    std::unique_ptr<Impl> m;
};

}  // namespace langsvr::raster
