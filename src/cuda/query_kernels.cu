// SPDX-License-Identifier: Apache-2.0
// The GPU half of the 3D text query (query_kernels.h). The arithmetic follows the CPU paths of
// src/query/scene_query.cpp: the linear codec's exact latent-space shortcut in double precision,
// the autoencoder's decoder as fp32 matrix products followed by cosine relevancy against the
// canonical negatives, the maximum over levels, and the mask rule on the relevancy logit.
#include <cuda_runtime_api.h>

#include <algorithm>
#include <cstring>
#include <string>

#include "cuda_check.h"
#include "device_buffer.h"
#include "langsvr/render/rasterizer_cuda.h"
#include "query_kernels.h"

namespace langsvr::query::gpu_detail {

using raster::gpu_detail::DeviceBuffer;

namespace {

constexpr int kMaxPhrases = 8;       // the query and up to 7 negatives (4 are used)
constexpr int kTile = 16;            // matrix-product tile
constexpr size_t kDecodeRows = 1 << 16;  // rows decoded per chunk (bounds the scratch memory)
constexpr double kRelevancyScale = 10.0;  // as query/relevancy.h

__device__ double sigmoid_d(double x) { return 1.0 / (1.0 + exp(-x)); }

/// r = sigmoid(10 (s_q - max s_neg)), or sigmoid(10 s_q) without negatives; best = max(best, r).
__device__ void keep_max(float* best, size_t i, double sq, double best_neg, int phrases) {
    const float r = float(phrases > 1 ? sigmoid_d(kRelevancyScale * (sq - best_neg)) : sigmoid_d(kRelevancyScale * sq));
    best[i] = fmaxf(best[i], r);
}

__global__ void linear_relevancy_kernel(const float* __restrict__ latents, int channels, int offset, size_t count, int k,
                                        int phrases, const double* __restrict__ Bq, const double* __restrict__ mean_q,
                                        const double* __restrict__ Bm, double mean2, float* __restrict__ best) {
    extern __shared__ double shared[];
    double* sBq = shared;                                   // [phrases, k]
    double* sBm = sBq + size_t(phrases) * k;                // [k]
    double* sMq = sBm + k;                                  // [phrases]
    for (int t = threadIdx.x; t < phrases * k; t += blockDim.x) sBq[t] = Bq[t];
    for (int t = threadIdx.x; t < k; t += blockDim.x) sBm[t] = Bm[t];
    for (int t = threadIdx.x; t < phrases; t += blockDim.x) sMq[t] = mean_q[t];
    __syncthreads();
    const size_t i = size_t(blockIdx.x) * blockDim.x + threadIdx.x;
    if (i >= count) return;
    const float* zi = latents + i * size_t(channels) + offset;
    double zz = 0, zm = 0;
    for (int j = 0; j < k; ++j) {
        const double z = zi[j];
        zz += z * z;
        zm += z * sBm[j];
    }
    const double norm2 = mean2 + 2 * zm + zz;
    const double inv = norm2 > 1e-30 ? 1.0 / sqrt(norm2) : 0.0;
    double sq = 0, best_neg = -1e30;
    for (int ph = 0; ph < phrases; ++ph) {
        double s = sMq[ph];
        for (int j = 0; j < k; ++j) s += double(zi[j]) * sBq[size_t(ph) * k + j];
        s *= inv;
        if (ph == 0) sq = s;
        else best_neg = fmax(best_neg, s);
    }
    keep_max(best, i, sq, best_neg, phrases);
}

/// y[r, o] = act(sum_i x[r, i] w[o, i] + b[o]) for rows x `x_stride` floats apart; tiled.
__global__ void dense_layer_kernel(const float* __restrict__ x, size_t x_stride, size_t rows, int in, int out,
                                   const float* __restrict__ w, const float* __restrict__ b, bool relu, float* __restrict__ y) {
    __shared__ float sx[kTile][kTile + 1];
    __shared__ float sw[kTile][kTile + 1];
    const size_t row = size_t(blockIdx.y) * kTile + threadIdx.y;
    const int col = blockIdx.x * kTile + threadIdx.x;
    float acc = 0;
    for (int t = 0; t < in; t += kTile) {
        const int xi = t + threadIdx.x;
        sx[threadIdx.y][threadIdx.x] = (row < rows && xi < in) ? x[row * x_stride + xi] : 0.0f;
        const int wo = blockIdx.x * kTile + threadIdx.y;
        sw[threadIdx.y][threadIdx.x] = (wo < out && xi < in) ? w[size_t(wo) * in + xi] : 0.0f;
        __syncthreads();
        for (int j = 0; j < kTile; ++j) acc += sx[threadIdx.y][j] * sw[threadIdx.x][j];
        __syncthreads();
    }
    if (row < rows && col < out) {
        const float v = acc + b[col];
        y[row * size_t(out) + col] = relu ? fmaxf(v, 0.0f) : v;
    }
}

/// One warp per decoded row: cosines with the phrases, relevancy, maximum into best.
__global__ void decoded_relevancy_kernel(const float* __restrict__ phi, size_t rows, int dim, const float* __restrict__ phrases,
                                         int num_phrases, size_t first, float* __restrict__ best) {
    const size_t row = (size_t(blockIdx.x) * blockDim.x + threadIdx.x) / 32;
    const int lane = threadIdx.x % 32;
    if (row >= rows) return;
    const float* f = phi + row * size_t(dim);
    double norm2 = 0, dots[kMaxPhrases] = {};
    for (int d = lane; d < dim; d += 32) {
        const double v = f[d];
        norm2 += v * v;
        for (int p = 0; p < num_phrases; ++p) dots[p] += v * double(phrases[size_t(p) * dim + d]);
    }
    for (int o = 16; o > 0; o /= 2) {
        norm2 += __shfl_down_sync(0xffffffffu, norm2, o);
        for (int p = 0; p < num_phrases; ++p) dots[p] += __shfl_down_sync(0xffffffffu, dots[p], o);
    }
    if (lane != 0) return;
    const double inv = norm2 > 0.0 ? 1.0 / sqrt(norm2) : 0.0;
    double best_neg = -1e300;
    for (int p = 1; p < num_phrases; ++p) best_neg = fmax(best_neg, dots[p]);
    keep_max(best, first + row, dots[0] * inv, best_neg * inv, num_phrases);
}

/// Smallest and largest relevancy of the voxels that pass the opacity test. Relevancies are
/// non-negative, so their float bits order like unsigned integers.
__global__ void relevancy_range_kernel(const float* __restrict__ best, const float* __restrict__ opacity, size_t count,
                                       float min_opacity, unsigned* range) {
    const size_t i = size_t(blockIdx.x) * blockDim.x + threadIdx.x;
    if (i >= count || !(opacity[i] >= min_opacity)) return;
    const unsigned bits = __float_as_uint(best[i]);
    atomicMin(&range[0], bits);
    atomicMax(&range[1], bits);
}

__device__ double logit_d(float r) {
    const double p = fmin(fmax(double(r), 1e-7), 1.0 - 1e-7);
    return log(p / (1.0 - p));
}

__global__ void mask_kernel(const float* __restrict__ best, const float* __restrict__ opacity, size_t count, MaskRule rule,
                            const unsigned* __restrict__ range, uint32_t* __restrict__ masked, unsigned* __restrict__ masked_count) {
    const size_t i = size_t(blockIdx.x) * blockDim.x + threadIdx.x;
    if (i >= count) return;
    const float r = best[i];
    if (!(opacity[i] >= rule.min_opacity) || !(r > rule.voxel_threshold)) return;
    if (rule.relative_threshold > 0) {
        const double lo = logit_d(__uint_as_float(range[0])), hi = logit_d(__uint_as_float(range[1]));
        if (!(logit_d(r) > lo + double(rule.relative_threshold) * (hi - lo))) return;
    }
    masked[atomicAdd(masked_count, 1u)] = uint32_t(i);
}

unsigned blocks_for(size_t n, unsigned threads) { return unsigned((n + threads - 1) / threads); }

}  // namespace

struct VoxelRelevancyGpu::Impl {
    int device = 0;
    cudaStream_t stream = nullptr;
    cudaEvent_t start = nullptr, stop = nullptr;
    size_t count = 0;
    int channels = 0;
    DeviceBuffer<float> latents, opacity, best;
    struct Layer {
        int in = 0, out = 0;
        DeviceBuffer<float> weight, bias;
    };
    std::vector<Layer> decoder;
    DeviceBuffer<float> scratch[2], phrases;
    DeviceBuffer<double> projection;
    DeviceBuffer<unsigned> range, masked_count;
    DeviceBuffer<uint32_t> masked;
    float* pinned = nullptr;  // page-locked staging for the relevancy download

    void activate() const { LANGSVR_CUDA_CHECK(cudaSetDevice(device)); }
    ~Impl() {
        // Queued copies into `pinned` must finish before it is freed (a query may have thrown).
        (void)cudaSetDevice(device);
        if (stream) (void)cudaStreamSynchronize(stream);
        if (pinned) (void)cudaFreeHost(pinned);
        if (start) (void)cudaEventDestroy(start);
        if (stop) (void)cudaEventDestroy(stop);
        if (stream) (void)cudaStreamDestroy(stream);
    }
};

VoxelRelevancyGpu::VoxelRelevancyGpu(int device, const float* latents, size_t count, int channels, const float* opacity,
                                     const std::vector<DenseLayerView>& decoder)
    : m(std::make_unique<Impl>()) {
    std::string why;
    if (!raster::cuda_device_available(&why, device))
        throw Error(Status::unsupported, "CudaSceneQuery: no usable CUDA device: " + why);
    m->device = device;
    m->activate();
    LANGSVR_CUDA_CHECK(cudaStreamCreateWithFlags(&m->stream, cudaStreamNonBlocking));
    LANGSVR_CUDA_CHECK(cudaEventCreate(&m->start));
    LANGSVR_CUDA_CHECK(cudaEventCreate(&m->stop));
    m->count = count;
    m->channels = channels;
    m->latents.upload(latents, count * size_t(channels), m->stream);
    m->opacity.upload(opacity, count, m->stream);
    m->best.resize(count);
    m->masked.resize(std::max<size_t>(count, 1));
    m->range.resize(2);
    m->masked_count.resize(1);
    size_t widest = 0;
    for (const DenseLayerView& l : decoder) {
        Impl::Layer layer;
        layer.in = l.in;
        layer.out = l.out;
        layer.weight.upload(l.weight, size_t(l.in) * l.out, m->stream);
        layer.bias.upload(l.bias, size_t(l.out), m->stream);
        widest = std::max(widest, size_t(l.out));
        m->decoder.push_back(std::move(layer));
    }
    if (!decoder.empty())
        for (auto& s : m->scratch) s.resize(std::min(kDecodeRows, std::max<size_t>(count, 1)) * widest);
    LANGSVR_CUDA_CHECK(cudaMallocHost(reinterpret_cast<void**>(&m->pinned), std::max<size_t>(count, 1) * sizeof(float)));
    // Both events recorded once, so last_device_ms() is defined (0) before the first query.
    LANGSVR_CUDA_CHECK(cudaEventRecord(m->start, m->stream));
    LANGSVR_CUDA_CHECK(cudaEventRecord(m->stop, m->stream));
    LANGSVR_CUDA_CHECK(cudaStreamSynchronize(m->stream));
}

VoxelRelevancyGpu::~VoxelRelevancyGpu() = default;

void VoxelRelevancyGpu::reset() {
    m->activate();
    LANGSVR_CUDA_CHECK(cudaEventRecord(m->start, m->stream));
    m->best.zero(m->stream);
}

void VoxelRelevancyGpu::add_linear_level(int offset, const LinearProjectionView& p) {
    m->activate();
    if (p.phrases < 1 || p.phrases > kMaxPhrases) throw Error(Status::invalid_argument, "CudaSceneQuery: 1 to 8 phrases");
    // One upload of the projections: Bq, Bm, mean_q.
    std::vector<double> packed(size_t(p.phrases) * p.k + p.k + p.phrases);
    std::memcpy(packed.data(), p.Bq, sizeof(double) * size_t(p.phrases) * p.k);
    std::memcpy(packed.data() + size_t(p.phrases) * p.k, p.Bm, sizeof(double) * p.k);
    std::memcpy(packed.data() + size_t(p.phrases) * p.k + p.k, p.mean_q, sizeof(double) * p.phrases);
    if (m->count == 0) return;
    m->projection.upload(packed.data(), packed.size(), m->stream);
    const double* base = m->projection.data();
    const unsigned threads = 256;
    linear_relevancy_kernel<<<blocks_for(m->count, threads), threads, packed.size() * sizeof(double), m->stream>>>(
        m->latents.data(), m->channels, offset, m->count, p.k, p.phrases, base, base + size_t(p.phrases) * p.k + p.k,
        base + size_t(p.phrases) * p.k, p.mean2, m->best.data());
    LANGSVR_CUDA_CHECK_LAUNCH("linear_relevancy_kernel", m->stream);
    // The packed vector is freed on return: wait for the upload it feeds.
    LANGSVR_CUDA_CHECK(cudaStreamSynchronize(m->stream));
}

void VoxelRelevancyGpu::add_decoded_level(int offset, const float* phrases, int num_phrases) {
    m->activate();
    if (m->decoder.empty()) throw Error(Status::internal, "CudaSceneQuery: no decoder was uploaded");
    if (num_phrases < 1 || num_phrases > kMaxPhrases) throw Error(Status::invalid_argument, "CudaSceneQuery: 1 to 8 phrases");
    if (m->count == 0) return;
    const int dim = m->decoder.back().out;
    m->phrases.upload(phrases, size_t(num_phrases) * dim, m->stream);
    for (size_t first = 0; first < m->count; first += kDecodeRows) {
        const size_t rows = std::min(kDecodeRows, m->count - first);
        const float* x = m->latents.data() + first * size_t(m->channels) + offset;
        size_t stride = size_t(m->channels);
        for (size_t l = 0; l < m->decoder.size(); ++l) {
            const Impl::Layer& layer = m->decoder[l];
            float* y = m->scratch[l % 2].data();
            const dim3 block(kTile, kTile), grid(unsigned((layer.out + kTile - 1) / kTile), unsigned((rows + kTile - 1) / kTile));
            dense_layer_kernel<<<grid, block, 0, m->stream>>>(x, stride, rows, layer.in, layer.out, layer.weight.data(),
                                                              layer.bias.data(), l + 1 < m->decoder.size(), y);
            LANGSVR_CUDA_CHECK_LAUNCH("dense_layer_kernel", m->stream);
            x = y;
            stride = size_t(layer.out);
        }
        const unsigned threads = 256;
        decoded_relevancy_kernel<<<blocks_for(rows * 32, threads), threads, 0, m->stream>>>(x, rows, dim, m->phrases.data(),
                                                                                            num_phrases, first, m->best.data());
        LANGSVR_CUDA_CHECK_LAUNCH("decoded_relevancy_kernel", m->stream);
    }
    LANGSVR_CUDA_CHECK(cudaStreamSynchronize(m->stream));  // the caller's phrases stay valid until here
}

const float* VoxelRelevancyGpu::finish(const MaskRule& rule, std::vector<uint32_t>& masked) {
    m->activate();
    masked.clear();
    if (m->count == 0) {
        LANGSVR_CUDA_CHECK(cudaEventRecord(m->stop, m->stream));
        LANGSVR_CUDA_CHECK(cudaStreamSynchronize(m->stream));
        return m->pinned;
    }
    const unsigned init[2] = {0xffffffffu, 0u};
    m->range.upload(init, 2, m->stream);
    m->masked_count.zero(m->stream);
    const unsigned threads = 256;
    relevancy_range_kernel<<<blocks_for(m->count, threads), threads, 0, m->stream>>>(m->best.data(), m->opacity.data(), m->count,
                                                                                    rule.min_opacity, m->range.data());
    LANGSVR_CUDA_CHECK_LAUNCH("relevancy_range_kernel", m->stream);
    mask_kernel<<<blocks_for(m->count, threads), threads, 0, m->stream>>>(m->best.data(), m->opacity.data(), m->count, rule,
                                                                         m->range.data(), m->masked.data(), m->masked_count.data());
    LANGSVR_CUDA_CHECK_LAUNCH("mask_kernel", m->stream);
    LANGSVR_CUDA_CHECK(cudaEventRecord(m->stop, m->stream));
    unsigned n_masked = 0;
    m->masked_count.download(&n_masked, 1, m->stream);
    m->best.download(m->pinned, m->count, m->stream);
    LANGSVR_CUDA_CHECK(cudaStreamSynchronize(m->stream));
    masked.resize(n_masked);
    m->masked.download(masked.data(), n_masked, m->stream);
    LANGSVR_CUDA_CHECK(cudaStreamSynchronize(m->stream));
    std::sort(masked.begin(), masked.end());  // appended in any order
    return m->pinned;
}

size_t VoxelRelevancyGpu::count() const { return m->count; }

double VoxelRelevancyGpu::last_device_ms() const {
    float ms = 0;
    LANGSVR_CUDA_CHECK(cudaEventElapsedTime(&ms, m->start, m->stop));
    return double(ms);
}

}  // namespace langsvr::query::gpu_detail
