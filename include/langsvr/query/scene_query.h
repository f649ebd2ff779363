// SPDX-License-Identifier: Apache-2.0
/// @file scene_query.h
/// @brief Open-vocabulary queries of a trained scene, in 2D (a relevancy map, mask and best
/// pixel for a camera, by the LangSplat protocol) and in 3D (per-voxel relevancy computed from
/// the voxel features without rendering, a voxel mask, connected instances with world boxes).
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "langsvr/camera.h"
#include "langsvr/image.h"
#include "langsvr/language/text_encoder.h"
#include "langsvr/math.h"
#include "langsvr/render/rasterizer.h"
#include "langsvr/scene.h"

namespace langsvr::query {

/// A query and the canonical negatives, as unit vectors in the scene's embedding space.
struct QueryEmbeddings {
    int dim = 0;
    std::vector<float> query;      ///< [dim]
    std::vector<float> negatives;  ///< [num_negatives, dim]
    int num_negatives() const { return dim > 0 ? int(negatives.size() / size_t(dim)) : 0; }
};

/// Encodes `text` and the four canonical negatives ("object", "things", "stuff", "texture").
QueryEmbeddings embed_text(const TextEncoder& encoder, const std::string& text);
/// A caller's embedding (normalized here) with the encoder's negatives.
QueryEmbeddings embed_vector(const TextEncoder& encoder, const float* embedding, size_t dim);
/// A caller's embedding with the negatives stored in the scene (SceneLanguage::negatives).
/// Throws Error(unsupported) if the scene stores none.
QueryEmbeddings embed_vector(const SceneLanguage& language, const float* embedding, size_t dim);

struct SceneQueryOptions {
    std::optional<Camera> camera;  ///< if set, the 2D answer is computed for it
    float voxel_threshold = 0.5f;  ///< voxel relevancy above this joins the 3D mask
    float min_opacity = 0.1f;      ///< voxels more transparent than this across their width are ignored
    /// A masked voxel also needs its relevancy logit log(r / (1 - r)) above
    /// min + relative_threshold * (max - min) over the non-empty voxels (0 disables it). The
    /// logit scale keeps weakly related voxels apart from the object where r saturates near 1.
    float relative_threshold = 0.5f;
    /// Renders the feature channel for the 2D answer; empty: the CPU rasterizer (a caller that
    /// keeps the scene on the GPU passes its renderer, e.g. the C ABI's CUDA backend).
    std::function<void(const Camera&, raster::RenderResult<float>&)> render_features;
};

/// One connected group of masked voxels.
struct QueryInstance {
    Vec3d box_min{}, box_max{};  ///< world-space bounds of its voxels
    Vec3d center{};              ///< volume-weighted centroid of its voxel centres
    size_t voxels = 0;
    float peak_relevancy = 0;
    size_t peak_voxel = 0;
};

struct SceneQueryResult {
    // 2D (when a camera was given)
    bool has_map = false;
    int width = 0, height = 0;
    int level = 0;                   ///< LangSplat level chosen by the segmentation rule (1 s, 2 m, 3 l)
    ImageF relevancy;                ///< the chosen level's map, [H, W]
    std::vector<ImageF> level_maps;  ///< one per trained level, in the scene's level order
    ImageT<uint8_t> mask;            ///< LangSplat segmentation of the chosen level
    int best_x = -1, best_y = -1;    ///< first pixel of the localization argmax (its level may differ)
    // 3D
    std::vector<float> voxel_relevancy;  ///< [N]
    std::vector<uint8_t> voxel_mask;     ///< [N]
    std::vector<QueryInstance> instances;  ///< most voxels first (ties: highest peak first)
    std::vector<int> voxel_instance;       ///< [N] index into instances of each masked voxel, else -1
};

/// Relevancy of latent vectors z ([count, k], stride floats apart) of one level against the
/// query, through the scene's codec. For the linear (PCA) codec this is exact without decoding:
/// phi = mean + B^T z gives phi.q = mean.q + z.(Bq) and |phi|^2 = |mean|^2 + 2 z.(B mean) + |z|^2.
void latent_relevancy(const FeatureCodec& codec, const QueryEmbeddings& embeddings, const float* z, size_t count,
                      size_t stride, float* out);

/// Relevancy of a scene's stored or rendered latents (one level's block, `stride` floats apart):
/// through its feature modulation's embedding when it has one (m_f = softmax(z E1) E2), then
/// latent_relevancy through the codec. Every query path of the library goes through here.
void language_relevancy(const SceneLanguage& language, const QueryEmbeddings& embeddings, const float* z, size_t count,
                        size_t stride, float* out);

/// Answers a query over the scene. Throws Error(invalid_argument) if the scene has no language
/// model or the embedding width differs from the codec's.
SceneQueryResult query_scene(const Scene& scene, const QueryEmbeddings& embeddings, const SceneQueryOptions& options);

/// Writes the masked voxels as boxes (io/voxel_export.h) with their colour, relevancy and
/// instance index: ".ply", ".gltf" or ".glb" by the extension, one glTF node per instance
/// ("instance_0" is the best match). Error(invalid_argument) for another extension.
void write_query_voxels(const std::string& path, const Scene& scene, const SceneQueryResult& result);

/// Writes the masked voxels' centres as a binary little-endian PLY point cloud (x y z float,
/// red green blue uchar from the SH base colour, relevancy float, instance int), atomically.
void write_query_ply(const std::string& path, const Scene& scene, const SceneQueryResult& result);

}  // namespace langsvr::query
