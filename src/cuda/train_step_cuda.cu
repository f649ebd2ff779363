// SPDX-License-Identifier: Apache-2.0
// One training iteration on the GPU (train_step_cuda.h), step for step as Trainer::step's RGB
// path: render RGB, MSE + lambda_ssim SSIM (+ the transmittance regularizers), backward into
// density, SH and the subdivision priority, then Adam on the density, SH degree 0 and the
// higher SH degrees.
#include <cuda_runtime_api.h>

#include <algorithm>
#include <string>

#include "cuda_check.h"
#include "block_reduce.cuh"
#include "device_buffer.h"
#include "langsvr/render/rasterizer_cuda.h"
#include "langsvr/train/training_kernels_cuda.h"
#include "train_step_cuda.h"

namespace langsvr::cuda {

using raster::gpu_detail::DeviceBuffer;

namespace {

constexpr int kThreads = 256;
unsigned blocks_for(size_t n) { return unsigned((n + kThreads - 1) / kThreads); }

/// The transmittance regularizers of Trainer::step: per pixel (lc T^2 (1-T)^2 + li T^2) / n,
/// their gradient written into dT, their sum added into *total.
__global__ void transmittance_loss_kernel(const float* __restrict__ T, size_t n, double lc, double li, float* __restrict__ dT,
                                          double* total) {
    const size_t i = size_t(blockIdx.x) * blockDim.x + threadIdx.x;
    double v = 0;
    if (i < n) {
        const double inv_n = 1.0 / double(n), t = T[i];
        v = inv_n * (lc * t * t * (1 - t) * (1 - t) + li * t * t);
        dT[i] = float(inv_n * (lc * 2 * t * (1 - t) * (1 - 2 * t) + li * 2 * t));
    }
    gpu_reduce::block_sum_into<kThreads>(v, total);
}

__global__ void max_into_kernel(const float* __restrict__ w, size_t n, float* __restrict__ out) {
    const size_t i = size_t(blockIdx.x) * blockDim.x + threadIdx.x;
    if (i < n) out[i] = fmaxf(out[i], w[i]);
}

}  // namespace

struct CudaTrainStep::Impl {
    raster::CudaRasterizer raster;
    std::vector<DeviceBuffer<float>> images;
    std::vector<std::pair<int, int>> sizes;
    size_t num_voxels = 0, num_points = 0;
    DeviceBuffer<float> dL_drgb, dL_dT;
    DeviceBuffer<float> low_rgb, low_T, hi_dL_drgb, hi_dL_dT, hi_target;  ///< supersampled iterations
    DeviceBuffer<double> scalar;
    DeviceBuffer<float> m_density, v_density, m_sh0, v_sh0, m_shs, v_shs, max_w;
    int64_t step_density = 0, step_sh0 = 0, step_shs = 0;
    explicit Impl(int device) : raster(device) {}
    cudaStream_t stream() const { return static_cast<cudaStream_t>(raster.stream()); }
};

CudaTrainStep::CudaTrainStep(int device) : m(std::make_unique<Impl>(device)) {}
CudaTrainStep::~CudaTrainStep() = default;

void CudaTrainStep::set_images(const std::vector<const float*>& rgb, const std::vector<std::pair<int, int>>& sizes) {
    if (rgb.size() != sizes.size()) throw Error(Status::internal, "CudaTrainStep::set_images: sizes disagree");
    m->images.clear();
    m->images.resize(rgb.size());
    for (size_t i = 0; i < rgb.size(); ++i)
        m->images[i].upload(rgb[i], size_t(sizes[i].first) * size_t(sizes[i].second) * 3, m->stream());
    m->sizes = sizes;
    LANGSVR_CUDA_CHECK(cudaStreamSynchronize(m->stream()));
}

void CudaTrainStep::set_scene(const Grid& grid, const std::vector<float>& density, const std::vector<float>& sh) {
    raster::SceneParams<float> p{};
    p.density = density.data();
    p.sh = sh.data();
    m->raster.upload(grid, p);
    m->num_voxels = grid.num_voxels();
    m->num_points = grid.num_points();
    set_moments({}, {}, {});
}

void CudaTrainStep::set_params(const std::vector<float>& density, const std::vector<float>& sh) {
    if (density.size() != m->num_points || sh.size() != m->num_voxels * raster::kShCoeffStride)
        throw Error(Status::internal, "CudaTrainStep::set_params: sizes differ from the uploaded scene");
    raster::SceneParams<float> p{};
    p.density = density.data();
    p.sh = sh.data();
    m->raster.update_params(p);
}

void CudaTrainStep::set_moments(const optim::AdamState& density, const optim::AdamState& sh0, const optim::AdamState& shs) {
    const cudaStream_t s = m->stream();
    auto load = [&](const optim::AdamState& st, size_t size, DeviceBuffer<float>& mm, DeviceBuffer<float>& vv, int64_t& step) {
        if (st.m.size() == size && st.v.size() == size && st.step > 0) {
            mm.upload(st.m.data(), size, s);
            vv.upload(st.v.data(), size, s);
            step = st.step;
        } else {
            mm.resize(size);
            vv.resize(size);
            mm.zero(s);
            vv.zero(s);
            step = 0;
        }
    };
    load(density, m->num_points, m->m_density, m->v_density, m->step_density);
    load(sh0, m->num_voxels * 3, m->m_sh0, m->v_sh0, m->step_sh0);
    load(shs, m->num_voxels * (raster::kShCoeffStride - 3), m->m_shs, m->v_shs, m->step_shs);
    LANGSVR_CUDA_CHECK(cudaStreamSynchronize(s));
}

TrainStepResult CudaTrainStep::step(int view, const Camera& render_camera, const TrainStepSettings& st) {
    if (view < 0 || size_t(view) >= m->images.size()) throw Error(Status::internal, "CudaTrainStep::step: no such view");
    const auto [W, H] = m->sizes[size_t(view)];
    if (render_camera.width < W || render_camera.height < H)
        throw Error(Status::internal, "CudaTrainStep::step: the render is smaller than the image");
    const cudaStream_t s = m->stream();
    raster::CudaRasterizer& r = m->raster;
    const bool t_losses = st.lambda_t_concentrate > 0 || st.lambda_t_inside > 0;
    // Supersampled (a render camera larger than the image): the losses see the render's box
    // average, as in Trainer's CPU iteration (render/supersample.h).
    const int RW = render_camera.width, RH = render_camera.height;
    const bool supersampled = RW != W || RH != H;
    r.render_forward(render_camera, st.render, raster::channel_rgb);
    const raster::CudaOutputView out = r.device_outputs();
    const size_t pixels = size_t(W) * size_t(H), render_pixels = size_t(RW) * size_t(RH);
    const float* rgb = out.rgb;
    const float* trans = out.transmittance;
    if (supersampled) {
        m->low_rgb.resize(pixels * 3);
        cuda::area_downsample(out.rgb, RW, RH, 3, m->low_rgb.data(), W, H, s);
        rgb = m->low_rgb.data();
        if (t_losses) {
            m->low_T.resize(pixels);
            cuda::area_downsample(out.transmittance, RW, RH, 1, m->low_T.data(), W, H, s);
            trans = m->low_T.data();
        }
    }
    m->dL_drgb.resize(pixels * 3);
    m->dL_drgb.zero(s);
    const float* target = m->images[size_t(view)].data();
    TrainStepResult result;
    result.mse = cuda::mse(rgb, target, W, H, 3, m->dL_drgb.data(), 1.0, nullptr, s);
    result.total = result.mse;
    if (st.lambda_ssim > 0 && W >= 11 && H >= 11)
        result.total += st.lambda_ssim * cuda::ssim_loss(rgb, target, W, H, 3, m->dL_drgb.data(), st.lambda_ssim, s);
    if (t_losses) {
        m->dL_dT.resize(pixels);
        m->scalar.resize(1);
        m->scalar.zero(s);
        transmittance_loss_kernel<<<blocks_for(pixels), kThreads, 0, s>>>(trans, pixels, st.lambda_t_concentrate,
                                                                          st.lambda_t_inside, m->dL_dT.data(), m->scalar.data());
        LANGSVR_CUDA_CHECK_LAUNCH("transmittance_loss_kernel", s);
        double t_total = 0;
        m->scalar.download(&t_total, 1, s);
        LANGSVR_CUDA_CHECK(cudaStreamSynchronize(s));
        result.total += t_total;
    }
    r.mark_stage("step: losses (with their read-backs of the loss values)");
    // Density and SH gradients restart every iteration; the priority accumulates until the next
    // structure change (take_priority), as on the CPU.
    const raster::CudaGradientView g = r.device_gradients();
    LANGSVR_CUDA_CHECK(cudaMemsetAsync(g.density, 0, m->num_points * sizeof(float), s));
    LANGSVR_CUDA_CHECK(cudaMemsetAsync(g.sh, 0, m->num_voxels * raster::kShCoeffStride * sizeof(float), s));
    r.mark_stage("step: zero gradients");
    raster::OutputGradients<float> dL;
    dL.rgb = m->dL_drgb.data();
    dL.transmittance = t_losses ? m->dL_dT.data() : nullptr;
    dL.target_rgb = target;
    if (supersampled) {
        m->hi_dL_drgb.resize(render_pixels * 3);
        cuda::area_downsample_adjoint(m->dL_drgb.data(), W, H, 3, m->hi_dL_drgb.data(), RW, RH, s);
        dL.rgb = m->hi_dL_drgb.data();
        if (t_losses) {
            m->hi_dL_dT.resize(render_pixels);
            cuda::area_downsample_adjoint(m->dL_dT.data(), W, H, 1, m->hi_dL_dT.data(), RW, RH, s);
            dL.transmittance = m->hi_dL_dT.data();
        }
        dL.target_rgb = nullptr;  // read by colour concentration only
        if (st.render.lambda_color_concentration > 0) {
            m->hi_target.resize(render_pixels * 3);
            cuda::nearest_upsample(target, W, H, 3, m->hi_target.data(), RW, RH, s);
            dL.target_rgb = m->hi_target.data();
        }
    }
    r.render_backward_device(st.render, dL, raster::grad_density | raster::grad_sh | raster::grad_priority);

    const raster::CudaSceneView scene = r.device_scene();
    r.begin_stages();
    optim::AdamSettings adam = st.adam;
    adam.lr = st.lr_density;
    cuda::adam_step(scene.density, g.density, m->num_points, 1, 0, 1, m->m_density.data(), m->v_density.data(), ++m->step_density, adam, s);
    adam.lr = st.lr_sh0;
    cuda::adam_step(scene.sh, g.sh, m->num_voxels, raster::kShCoeffStride, 0, 3, m->m_sh0.data(), m->v_sh0.data(), ++m->step_sh0, adam, s);
    if (st.update_shs) {
        adam.lr = st.lr_shs;
        cuda::adam_step(scene.sh, g.sh, m->num_voxels, raster::kShCoeffStride, 3, raster::kShCoeffStride, m->m_shs.data(), m->v_shs.data(),
                        ++m->step_shs, adam, s);
    }
    r.mark_stage("step: adam");
    return result;
}

void CudaTrainStep::download_params(std::vector<float>& density, std::vector<float>& sh) const {
    raster::CudaSceneView scene = m->raster.device_scene();
    density.resize(m->num_points);
    sh.resize(m->num_voxels * raster::kShCoeffStride);
    LANGSVR_CUDA_CHECK(cudaMemcpyAsync(density.data(), scene.density, density.size() * sizeof(float), cudaMemcpyDeviceToHost, m->stream()));
    LANGSVR_CUDA_CHECK(cudaMemcpyAsync(sh.data(), scene.sh, sh.size() * sizeof(float), cudaMemcpyDeviceToHost, m->stream()));
    LANGSVR_CUDA_CHECK(cudaStreamSynchronize(m->stream()));
}

void CudaTrainStep::take_priority(std::vector<double>& priority) {
    const raster::CudaGradientView g = m->raster.device_gradients();
    std::vector<double> device(m->num_voxels);
    LANGSVR_CUDA_CHECK(cudaMemcpyAsync(device.data(), g.priority, device.size() * sizeof(double), cudaMemcpyDeviceToHost, m->stream()));
    LANGSVR_CUDA_CHECK(cudaMemsetAsync(g.priority, 0, device.size() * sizeof(double), m->stream()));
    LANGSVR_CUDA_CHECK(cudaStreamSynchronize(m->stream()));
    priority.resize(m->num_voxels, 0.0);
    for (size_t v = 0; v < device.size(); ++v) priority[v] += device[v];
}

void CudaTrainStep::download_moments(optim::AdamState& density, optim::AdamState& sh0, optim::AdamState& shs) const {
    const cudaStream_t s = m->stream();
    auto get = [&](optim::AdamState& st, size_t size, const DeviceBuffer<float>& mm, const DeviceBuffer<float>& vv, int64_t step) {
        if (step == 0) {
            st.reset(0);
            return;
        }
        st.m.resize(size);
        st.v.resize(size);
        mm.download(st.m.data(), size, s);
        vv.download(st.v.data(), size, s);
        st.step = step;
    };
    get(density, m->num_points, m->m_density, m->v_density, m->step_density);
    get(sh0, m->num_voxels * 3, m->m_sh0, m->v_sh0, m->step_sh0);
    get(shs, m->num_voxels * (raster::kShCoeffStride - 3), m->m_shs, m->v_shs, m->step_shs);
    LANGSVR_CUDA_CHECK(cudaStreamSynchronize(s));
}

void CudaTrainStep::max_weights(const std::vector<Camera>& cameras, const raster::RenderSettings& settings, std::vector<float>& max_weight) {
    raster::RenderSettings stats = settings;
    stats.track_max_weight = true;
    const cudaStream_t s = m->stream();
    m->max_w.resize(m->num_voxels);
    m->max_w.zero(s);
    max_weight.assign(m->num_voxels, 0.0f);
    if (m->num_voxels == 0) return;
    for (const Camera& cam : cameras) {
        m->raster.render_forward(cam, stats, 0u);
        max_into_kernel<<<blocks_for(m->num_voxels), kThreads, 0, s>>>(m->raster.device_outputs().max_weight, m->num_voxels, m->max_w.data());
        LANGSVR_CUDA_CHECK_LAUNCH("max_into_kernel", s);
    }
    m->max_w.download(max_weight.data(), m->num_voxels, s);
    LANGSVR_CUDA_CHECK(cudaStreamSynchronize(s));
}

std::string CudaTrainStep::device_name() const { return raster::cuda_device_description(m->raster.device()); }
void CudaTrainStep::set_profiling(bool on) { m->raster.set_profiling(on); }
std::vector<raster::CudaStageTime> CudaTrainStep::stage_times() const { return m->raster.stage_times(); }

}  // namespace langsvr::cuda
