// SPDX-License-Identifier: Apache-2.0
// The CUDA rasterizer API in a build without CUDA (LANGSVR_WITH_CUDA=OFF). This file is part of
// langsvr_core (src/**/*.cpp); with CUDA on, langsvr_cuda defines LANGSVR_HAS_CUDA and this
// translation unit is empty. Callers can test cuda_device_available() and skip.
#include "langsvr/render/rasterizer_cuda.h"
#include "langsvr/train/training_kernels_cuda.h"
#include "query_kernels.h"
#include "train_step_cuda.h"

#if !defined(LANGSVR_HAS_CUDA)

namespace langsvr::raster {

namespace {
const char* const kNoCuda = "langsvr was built without CUDA (configure with -DLANGSVR_WITH_CUDA=ON where nvcc is available)";
[[noreturn]] void no_cuda() { throw Error(Status::unsupported, std::string("CudaRasterizer: ") + kNoCuda); }
}  // namespace

bool cuda_device_available(std::string* reason, int) {
    if (reason) *reason = kNoCuda;
    return false;
}
std::string cuda_device_description(int) { return kNoCuda; }
double cuda_device_memory_in_use_mb(int) { return -1; }

struct CudaRasterizer::Impl {};

CudaRasterizer::CudaRasterizer(int) { no_cuda(); }
CudaRasterizer::~CudaRasterizer() = default;
CudaRasterizer::CudaRasterizer(CudaRasterizer&&) noexcept = default;
CudaRasterizer& CudaRasterizer::operator=(CudaRasterizer&&) noexcept = default;
void CudaRasterizer::upload(const Grid&, const SceneParams<float>&) { no_cuda(); }
void CudaRasterizer::update_params(const SceneParams<float>&) { no_cuda(); }
void CudaRasterizer::render_forward(const Camera&, const RenderSettings&, uint32_t) { no_cuda(); }
void CudaRasterizer::download(RenderResult<float>&, bool) const { no_cuda(); }
void CudaRasterizer::render_backward(const RenderSettings&, const OutputGradients<float>&, uint32_t) { no_cuda(); }
void CudaRasterizer::render_backward_device(const RenderSettings&, const OutputGradients<float>&, uint32_t) { no_cuda(); }
void CudaRasterizer::zero_gradients() { no_cuda(); }
void CudaRasterizer::download_gradients(const ParamGradients<float>&) const { no_cuda(); }
CudaSceneView CudaRasterizer::device_scene() { no_cuda(); }
CudaOutputView CudaRasterizer::device_outputs() const { no_cuda(); }
CudaGradientView CudaRasterizer::device_gradients() { no_cuda(); }
CudaFrameStats CudaRasterizer::stats() const { no_cuda(); }
void* CudaRasterizer::stream() const { no_cuda(); }
void CudaRasterizer::synchronize() const { no_cuda(); }
int CudaRasterizer::device() const { no_cuda(); }
void CudaRasterizer::set_profiling(bool) { no_cuda(); }
std::vector<CudaStageTime> CudaRasterizer::stage_times() const { no_cuda(); }
void CudaRasterizer::reset_stage_times() { no_cuda(); }
void CudaRasterizer::begin_stages() { no_cuda(); }
void CudaRasterizer::mark_stage(const char*) { no_cuda(); }

}  // namespace langsvr::raster

namespace langsvr::query::gpu_detail {

struct VoxelRelevancyGpu::Impl {};

VoxelRelevancyGpu::VoxelRelevancyGpu(int, const float*, size_t, int, const float*, const std::vector<DenseLayerView>&) {
    throw Error(Status::unsupported, std::string("CudaSceneQuery: ") + raster::kNoCuda);
}
VoxelRelevancyGpu::~VoxelRelevancyGpu() = default;
void VoxelRelevancyGpu::reset() {}
void VoxelRelevancyGpu::add_linear_level(int, const LinearProjectionView&) {}
void VoxelRelevancyGpu::add_decoded_level(int, const float*, int) {}
const float* VoxelRelevancyGpu::finish(const MaskRule&, std::vector<uint32_t>&) { return nullptr; }
double VoxelRelevancyGpu::last_device_ms() const { return 0; }
size_t VoxelRelevancyGpu::count() const { return 0; }

}  // namespace langsvr::query::gpu_detail

namespace langsvr::cuda {

namespace {
[[noreturn]] void no_cuda_kernels(const char* fn) { throw Error(Status::unsupported, std::string(fn) + ": " + raster::kNoCuda); }
}  // namespace

double mse(const float*, const float*, int, int, int, float*, double, const float*, void*) { no_cuda_kernels("cuda::mse"); }
double l1(const float*, const float*, int, int, int, float*, double, const float*, void*) { no_cuda_kernels("cuda::l1"); }
double ssim_loss(const float*, const float*, int, int, int, float*, double, void*) { no_cuda_kernels("cuda::ssim_loss"); }
void adam_step(float*, const float*, size_t, size_t, size_t, size_t, float*, float*, int64_t, const optim::AdamSettings&, void*) {
    no_cuda_kernels("cuda::adam_step");
}
void area_downsample(const float*, int, int, int, float*, int, int, void*) { no_cuda_kernels("cuda::area_downsample"); }
void area_downsample_adjoint(const float*, int, int, int, float*, int, int, void*) {
    no_cuda_kernels("cuda::area_downsample_adjoint");
}
void nearest_upsample(const float*, int, int, int, float*, int, int, void*) { no_cuda_kernels("cuda::nearest_upsample"); }

}  // namespace langsvr::cuda

namespace langsvr::cuda {

struct CudaTrainStep::Impl {};

CudaTrainStep::CudaTrainStep(int) { throw Error(Status::unsupported, std::string("the CUDA trainer: ") + raster::kNoCuda); }
CudaTrainStep::~CudaTrainStep() = default;
void CudaTrainStep::set_images(const std::vector<const float*>&, const std::vector<std::pair<int, int>>&) {}
void CudaTrainStep::set_scene(const Grid&, const std::vector<float>&, const std::vector<float>&) {}
void CudaTrainStep::set_params(const std::vector<float>&, const std::vector<float>&) {}
void CudaTrainStep::set_moments(const optim::AdamState&, const optim::AdamState&, const optim::AdamState&) {}
TrainStepResult CudaTrainStep::step(int, const Camera&, const TrainStepSettings&) { return {}; }
void CudaTrainStep::download_params(std::vector<float>&, std::vector<float>&) const {}
void CudaTrainStep::take_priority(std::vector<double>&) {}
void CudaTrainStep::download_moments(optim::AdamState&, optim::AdamState&, optim::AdamState&) const {}
void CudaTrainStep::max_weights(const std::vector<Camera>&, const raster::RenderSettings&, std::vector<float>&) {}
std::string CudaTrainStep::device_name() const { return {}; }
void CudaTrainStep::set_profiling(bool) {}
std::vector<raster::CudaStageTime> CudaTrainStep::stage_times() const { return {}; }

}  // namespace langsvr::cuda

#endif  // !LANGSVR_HAS_CUDA
