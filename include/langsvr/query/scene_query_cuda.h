// SPDX-License-Identifier: Apache-2.0
/// @file scene_query_cuda.h
/// @brief The 3D text query (query_scene without a camera) on the GPU: the scene's latents and
/// voxel opacities stay in device memory, and each query computes every voxel's relevancy and
/// the mask there. Only the masked voxels' instances (connected groups, boxes, order) are
/// computed on the host, with query_scene's own code, so the answers agree.
///
/// Usage:
///   query::CudaSceneQuery gpu(scene);      // Error(unsupported) without a usable GPU
///   query::SceneQueryResult r = gpu.query(query::embed_text(*encoder, "red ball"), {});
///
/// Including this header needs no CUDA header; in a build without CUDA the constructor throws
/// Error(unsupported). One object serves one thread at a time. docs/language.md#gpu-query gives
/// the parity tolerances and docs/benchmarks.md the timings.
#pragma once

#include <memory>
#include <vector>

#include "langsvr/query/scene_query.h"
#include "langsvr/util/stage_time.h"

namespace langsvr::query {

class CudaSceneQuery {
public:
    /// Uploads the scene's latents (every level), voxel opacities and codec. The scene must
    /// outlive this object and keep its grid and fields unchanged (its grid finds neighbours).
    /// Error(invalid_argument) without language; Error(unsupported) without a usable GPU or for a
    /// scene with feature modulation (query_scene answers those on the CPU).
    explicit CudaSceneQuery(const Scene& scene, int device = 0);
    ~CudaSceneQuery();
    CudaSceneQuery(const CudaSceneQuery&) = delete;
    CudaSceneQuery& operator=(const CudaSceneQuery&) = delete;

    /// query_scene(scene, embeddings, options)'s 3D answer (voxel_relevancy, voxel_mask,
    /// instances, voxel_instance). options.camera must be unset (Error(invalid_argument)): the
    /// 2D protocol stays with query_scene.
    SceneQueryResult query(const QueryEmbeddings& embeddings, const SceneQueryOptions& options) const;
    /// Device milliseconds (relevancy passes and mask, by CUDA events) of the last query.
    double last_device_ms() const;
    /// Host wall time of the last query's parts, in order (for benchmarks): the relevancy passes
    /// (each level's pass is waited for), the mask kernels with the downloads and the relevancy
    /// copy, the mask array, and the instances' four parts.
    std::vector<StageTime> last_host_stages() const;

private:
    struct Impl;
    std::unique_ptr<Impl> m;
};

}  // namespace langsvr::query
