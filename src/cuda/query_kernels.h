// SPDX-License-Identifier: Apache-2.0
// The GPU half of the 3D text query (query/scene_query_cuda.h): per-voxel relevancy of the
// scene's latents, the voxel mask and the list of masked voxels, on device memory. Plain C++
// types only, so the core's CudaSceneQuery (src/query/scene_query_cuda.cpp) includes it without
// CUDA headers; implemented in query_kernels.cu, and by cuda_stub.cpp (throwing) without CUDA.
// Internal to src/.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

namespace langsvr::query::gpu_detail {

/// One dense layer of a decoder, host pointers: weight [out, in] row-major, bias [out].
struct DenseLayerView {
    int in = 0, out = 0;
    const float* weight = nullptr;
    const float* bias = nullptr;
};

/// The linear codec's per-phrase projections (LinearProjection in scene_query_internal.h).
struct LinearProjectionView {
    int k = 0, phrases = 0;
    const double* Bq = nullptr;      ///< [phrases, k]
    const double* mean_q = nullptr;  ///< [phrases]
    const double* Bm = nullptr;      ///< [k]
    double mean2 = 0;
};

struct MaskRule {
    float min_opacity = 0, voxel_threshold = 0, relative_threshold = 0;
};

class VoxelRelevancyGpu {
public:
    /// Uploads `count` voxels' latents (rows of `channels` floats) and opacities, and the
    /// decoder (empty for the linear codec). Error(unsupported) without a usable device.
    VoxelRelevancyGpu(int device, const float* latents, size_t count, int channels, const float* opacity,
                      const std::vector<DenseLayerView>& decoder);
    ~VoxelRelevancyGpu();
    VoxelRelevancyGpu(const VoxelRelevancyGpu&) = delete;
    VoxelRelevancyGpu& operator=(const VoxelRelevancyGpu&) = delete;

    /// Sets every voxel's relevancy to 0 (then each level's pass keeps the maximum).
    void reset();
    /// Relevancy of the latents at channel `offset` through the linear codec, max-ed in.
    void add_linear_level(int offset, const LinearProjectionView& p);
    /// Relevancy of the latents at channel `offset` decoded by the uploaded MLP, against
    /// `phrases` unit phrase embeddings (host, [phrases, output width]; phrase 0 the query), max-ed in.
    void add_decoded_level(int offset, const float* phrases, int num_phrases);
    /// The mask of query_scene (opacity, absolute and relative thresholds) and its voxels:
    /// downloads the masked voxels, ascending, into `masked`, and returns the relevancy [count]
    /// in pinned host memory, valid until the next finish(). Synchronizes.
    const float* finish(const MaskRule& rule, std::vector<uint32_t>& masked);
    /// Voxels uploaded.
    size_t count() const;
    /// Milliseconds from reset() to the end of finish()'s device work for the last query, by
    /// events: the relevancy passes and the mask, and the small uploads between them (0 before
    /// the first query).
    double last_device_ms() const;

    struct Impl;

private:
    std::unique_ptr<Impl> m;
};

}  // namespace langsvr::query::gpu_detail
