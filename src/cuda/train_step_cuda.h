// SPDX-License-Identifier: Apache-2.0
// The device half of the Trainer's CUDA backend (TrainOptions::backend = "cuda"): the scene,
// its gradients and Adam moments and the training images stay in device memory, and one
// iteration (render, photometric loss, backward pass, Adam) runs there. The Trainer keeps the
// schedule, the structure changes (prune, subdivide) and checkpoints on the host, with
// downloads and uploads at those moments only. Plain C++ types, so src/train includes it
// without CUDA headers; implemented in train_step_cuda.cu, and by cuda_stub.cpp without CUDA.
// Internal to src/.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "langsvr/camera.h"
#include "langsvr/grid/octree_grid.h"
#include "langsvr/optim/adam.h"
#include "langsvr/render/rasterizer.h"
#include "langsvr/render/rasterizer_cuda.h"

namespace langsvr::cuda {

/// What one iteration does beyond rendering RGB.
struct TrainStepSettings {
    raster::RenderSettings render;
    double lambda_ssim = 0;
    double lambda_t_concentrate = 0, lambda_t_inside = 0;
    double lr_density = 0, lr_sh0 = 0, lr_shs = 0;
    bool update_shs = false;  ///< SH degrees above 0 are active
    optim::AdamSettings adam;  ///< beta1, beta2, eps (lr is set per group)
};

struct TrainStepResult {
    double mse = 0, total = 0;
};

class CudaTrainStep {
public:
    /// Error(unsupported) without a usable device.
    explicit CudaTrainStep(int device);
    ~CudaTrainStep();
    CudaTrainStep(const CudaTrainStep&) = delete;
    CudaTrainStep& operator=(const CudaTrainStep&) = delete;

    /// Uploads every training image (float RGB, H x W x 3, in view order); once.
    void set_images(const std::vector<const float*>& rgb, const std::vector<std::pair<int, int>>& sizes);
    /// Uploads the grid and its density and SH, zeroes the priority and restarts the moments
    /// (what a structure change needs). feature/confidence are not trained here.
    void set_scene(const Grid& grid, const std::vector<float>& density, const std::vector<float>& sh);
    /// Overwrites density and SH in place (same sizes as set_scene), e.g. after a checkpoint load.
    void set_params(const std::vector<float>& density, const std::vector<float>& sh);
    /// Uploads Adam moments (sizes of the groups; empty vectors restart that group).
    void set_moments(const optim::AdamState& density, const optim::AdamState& sh0, const optim::AdamState& shs);

    /// One iteration on training view `view`, rendered with `render_camera`: the view's camera,
    /// or a supersampled copy of it (render/supersample.h), whose render the losses see
    /// box-averaged to the image's size.
    TrainStepResult step(int view, const Camera& render_camera, const TrainStepSettings& settings);

    void download_params(std::vector<float>& density, std::vector<float>& sh) const;
    /// ADDS the priority accumulated since set_scene into `priority` [N] and zeroes it on the device.
    void take_priority(std::vector<double>& priority);
    void download_moments(optim::AdamState& density, optim::AdamState& sh0, optim::AdamState& shs) const;
    /// Each voxel's max blending weight over `cameras` (geometry only), into max_weight [N].
    void max_weights(const std::vector<Camera>& cameras, const raster::RenderSettings& settings, std::vector<float>& max_weight);
    /// "NVIDIA H100 ..." (cuda_device_description of the device in use).
    std::string device_name() const;
    /// GPU time per stage of the iterations (CudaRasterizer::set_profiling).
    void set_profiling(bool on);
    std::vector<raster::CudaStageTime> stage_times() const;

    struct Impl;

private:
    std::unique_ptr<Impl> m;
};

}  // namespace langsvr::cuda
