// SPDX-License-Identifier: Apache-2.0
// The pieces of query_scene's 3D answer that the CPU path and the CUDA path (scene_query_cuda.h)
// share, so both give the same mask rule, instances and order. Internal to src/query and src/cuda.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "langsvr/query/scene_query.h"
#include "langsvr/util/stage_time.h"

namespace langsvr::query {

/// Per-phrase projections of the linear codec: Bq, mean.q (and B mean, |mean|^2 once).
struct LinearProjection {
    int k = 0, phrases = 0;
    std::vector<double> Bq;      ///< [phrases, k]; phrase 0 is the query
    std::vector<double> mean_q;  ///< [phrases]
    std::vector<double> Bm;      ///< [k]
    double mean2 = 0;
};

inline LinearProjection project(const FeatureCodec& codec, const QueryEmbeddings& e) {
    LinearProjection p;
    p.k = codec.latent_dim;
    p.phrases = 1 + e.num_negatives();
    p.Bq.assign(size_t(p.phrases) * p.k, 0.0);
    p.mean_q.assign(p.phrases, 0.0);
    p.Bm.assign(p.k, 0.0);
    const int D = codec.input_dim;
    auto phrase = [&](int i) { return i == 0 ? e.query.data() : e.negatives.data() + size_t(i - 1) * D; };
    for (int i = 0; i < p.phrases; ++i) {
        const float* q = phrase(i);
        for (int d = 0; d < D; ++d) p.mean_q[i] += double(codec.mean[d]) * q[d];
        for (int j = 0; j < p.k; ++j) {
            const float* b = codec.basis.data() + size_t(j) * D;
            double acc = 0;
            for (int d = 0; d < D; ++d) acc += double(b[d]) * q[d];
            p.Bq[size_t(i) * p.k + j] = acc;
        }
    }
    for (int d = 0; d < D; ++d) p.mean2 += double(codec.mean[d]) * codec.mean[d];
    for (int j = 0; j < p.k; ++j) {
        const float* b = codec.basis.data() + size_t(j) * D;
        for (int d = 0; d < D; ++d) p.Bm[j] += double(b[d]) * codec.mean[d];
    }
    return p;
}

/// Each voxel's opacity across its width, 1 - exp(-scale * size * sigma(mean corner density)):
/// the min_opacity test of the 3D mask.
std::vector<float> voxel_opacity(const VoxelScene& vs);

/// log(r / (1 - r)), r clamped to [1e-7, 1 - 1e-7]: the scale of the relative threshold.
inline double relevancy_logit(float r) {
    const double p = std::clamp(double(r), 1e-7, 1.0 - 1e-7);
    return std::log(p / (1.0 - p));
}

/// The 3D mask: opaque enough, above the absolute threshold, and (if relative_threshold > 0)
/// with a logit above min + relative_threshold * (max - min) over the opaque voxels.
std::vector<uint8_t> voxel_mask_of(const std::vector<float>& relevancy, const std::vector<float>& opacity,
                                   const SceneQueryOptions& options);

/// From the masked voxels (ascending indices) and r.voxel_relevancy: r.instances (26-connected
/// groups with boxes, centroids and peaks, best first) and r.voxel_instance.
/// With `stages`, the wall time of its parts (probes, unions, boxes and order, voxel_instance)
/// is added there (CudaSceneQuery::last_host_stages).
void add_instances(const Grid& grid, const std::vector<uint32_t>& masked, SceneQueryResult& r,
                   std::vector<StageTime>* stages = nullptr);

}  // namespace langsvr::query
