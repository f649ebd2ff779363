// SPDX-License-Identifier: Apache-2.0
// The 3D text query on the GPU (query/scene_query_cuda.h) against query_scene on fresh random
// scenes: the linear (PCA) and the autoencoder codec, one and two levels, with and without the
// relative threshold. Voxel relevancy agrees within 1e-6 (PCA, both in double) or 2e-5
// (autoencoder: fp32 products summed in another order); masks and instances are equal except
// for voxels whose relevancy lies within that tolerance of a threshold. Without a GPU each case
// logs "SKIPPED" with the reason.
#include <doctest/doctest.h>

#include <random>

#include "cuda_test_util.h"
#include "langsvr/language/autoencoder.h"
#include "langsvr/query/scene_query.h"
#include "langsvr/query/scene_query_cuda.h"
#include "query/scene_query_internal.h"

using namespace langsvr;
using namespace langsvr::test::cuda;

namespace {

std::vector<float> unit_rows(std::mt19937_64& rng, size_t rows, int dim) {
    std::normal_distribution<double> g(0, 1);
    std::vector<float> v(rows * size_t(dim));
    for (size_t r = 0; r < rows; ++r) {
        double n2 = 0;
        for (int d = 0; d < dim; ++d) n2 += std::pow(v[r * dim + d] = float(g(rng)), 2);
        for (int d = 0; d < dim; ++d) v[r * dim + d] = float(v[r * dim + d] / std::sqrt(n2));
    }
    return v;
}

Mlp random_mlp(std::mt19937_64& rng, const std::vector<int>& widths) {
    Mlp m;
    for (size_t l = 0; l + 1 < widths.size(); ++l) {
        DenseLayer layer;
        layer.in = widths[l];
        layer.out = widths[l + 1];
        std::normal_distribution<double> g(0, std::sqrt(2.0 / layer.in));
        layer.weight.resize(size_t(layer.in) * layer.out);
        for (float& w : layer.weight) w = float(g(rng));
        layer.bias.resize(size_t(layer.out));
        for (float& b : layer.bias) b = float(0.1 * g(rng));
        m.layers.push_back(std::move(layer));
    }
    return m;
}

/// A random mixed-level grid with random densities and latents, and a language model of `levels`
/// levels through a random PCA codec or a random 6-layer autoencoder; 4 negatives.
Scene random_language_scene(std::mt19937_64& rng, const std::string& codec, int levels, int dim, int k) {
    Scene s;
    s.voxels.grid = test::random_grid(rng, 4);
    const test::RandomParams p = test::random_params(rng, s.voxels.grid, k * levels, -2.0, 3.0);
    reset_fields(s.voxels, k * levels);
    s.voxels.fields.density.assign(p.density.begin(), p.density.end());
    s.voxels.fields.feature.assign(p.feature.begin(), p.feature.end());
    for (float& f : s.voxels.fields.feature) f *= 0.6f;
    SceneLanguage lang;
    if (codec == "pca") {
        const std::vector<float> rows = unit_rows(rng, 300, dim);
        lang.codec = fit_pca_codec(rows.data(), 300, dim, k);
    } else {
        lang.codec = autoencoder_codec(random_mlp(rng, {dim, 64, 48, 32, 32, 24, k}), random_mlp(rng, {k, 24, 32, 32, 48, 64, dim}));
    }
    for (int l = 0; l < levels; ++l) lang.levels.push_back(l + 1);
    lang.text_encoder = {"lexicon", "", dim, 0};
    s.language = std::move(lang);
    s.check_invariants();
    return s;
}

query::QueryEmbeddings random_embeddings(std::mt19937_64& rng, int dim) {
    query::QueryEmbeddings e;
    e.dim = dim;
    e.query = unit_rows(rng, 1, dim);
    e.negatives = unit_rows(rng, 4, dim);
    return e;
}

}  // namespace

TEST_CASE("CUDA query: voxel relevancy, mask and instances equal query_scene's on random scenes") {
    if (!gpu_or_skip()) return;
    std::mt19937_64 rng(4242);
    struct Case {
        const char* codec;
        int levels;
        float relative;
        double tolerance;
    };
    for (const Case& c : {Case{"pca", 1, 0.5f, 1e-6}, Case{"pca", 2, 0.0f, 1e-6}, Case{"autoencoder", 1, 0.5f, 2e-5},
                          Case{"autoencoder", 2, 0.3f, 2e-5}}) {
        for (int trial = 0; trial < 2; ++trial) {
            const Scene scene = random_language_scene(rng, c.codec, c.levels, 40, 8);
            const query::QueryEmbeddings e = random_embeddings(rng, 40);
            query::SceneQueryOptions o;
            o.relative_threshold = c.relative;
            // The threshold at the 70th percentile of the scene's own relevancies, so that the
            // mask holds voxels whatever the random codec gives (0.45 masked nothing for some).
            {
                query::SceneQueryOptions probe;
                probe.voxel_threshold = 0;
                probe.relative_threshold = 0;
                std::vector<float> r = query::query_scene(scene, e, probe).voxel_relevancy;
                std::nth_element(r.begin(), r.begin() + long(r.size() * 7 / 10), r.end());
                o.voxel_threshold = r[r.size() * 7 / 10];
            }
            const query::SceneQueryResult cpu = query::query_scene(scene, e, o);
            const query::CudaSceneQuery gpu_query(scene);
            const query::SceneQueryResult gpu = gpu_query.query(e, o);
            INFO(c.codec << " levels " << c.levels << " relative " << c.relative << " trial " << trial << ", "
                 << scene.voxels.num_voxels() << " voxels");
            REQUIRE(gpu.voxel_relevancy.size() == cpu.voxel_relevancy.size());
            // Voxels that may legitimately differ: relevancy within the tolerance of the absolute
            // threshold, or logit within its image (~tolerance / (r (1 - r))) of the relative floor,
            // which itself moves with the extreme relevancies.
            const std::vector<float> opacity = query::voxel_opacity(scene.voxels);
            double lo = 1e300, hi = -1e300;
            for (size_t v = 0; v < opacity.size(); ++v)
                if (opacity[v] >= o.min_opacity) {
                    lo = std::min(lo, query::relevancy_logit(cpu.voxel_relevancy[v]));
                    hi = std::max(hi, query::relevancy_logit(cpu.voxel_relevancy[v]));
                }
            const double floor = lo + o.relative_threshold * (hi - lo);
            double worst = 0;
            size_t near_threshold = 0, differing = 0, masked = 0;
            for (size_t v = 0; v < cpu.voxel_relevancy.size(); ++v) {
                const float r = cpu.voxel_relevancy[v];
                worst = std::max(worst, double(std::abs(gpu.voxel_relevancy[v] - r)));
                differing += gpu.voxel_mask[v] != cpu.voxel_mask[v];
                masked += cpu.voxel_mask[v];
                const double logit_tol = 3 * c.tolerance / std::max(1e-6, double(r) * (1 - r));
                near_threshold += std::abs(r - o.voxel_threshold) < c.tolerance ||
                                  (o.relative_threshold > 0 && std::abs(query::relevancy_logit(r) - floor) < logit_tol);
            }
            MESSAGE(c.codec << " x" << c.levels << ": max |relevancy difference| " << worst << ", " << masked << " masked, "
                    << differing << " differ, " << cpu.instances.size() << " instances");
            CHECK(worst <= c.tolerance);
            CHECK(masked > 0);
            CHECK(differing <= near_threshold);
            if (differing == 0) {
                CHECK(gpu.instances.size() == cpu.instances.size());
                for (size_t i = 0; i < std::min(gpu.instances.size(), cpu.instances.size()); ++i) {
                    CHECK(gpu.instances[i].voxels == cpu.instances[i].voxels);
                    CHECK(gpu.instances[i].box_min.x == cpu.instances[i].box_min.x);
                    CHECK(gpu.instances[i].box_max.z == cpu.instances[i].box_max.z);
                }
                CHECK(gpu.voxel_instance == cpu.voxel_instance);
            }
            CHECK(gpu_query.last_device_ms() > 0);
            const std::vector<StageTime> stages = gpu_query.last_host_stages();
            CHECK(stages.size() == 7);  // queue, wait and download, mask array, 4 parts of the instances
            for (const StageTime& st : stages) CHECK(st.calls == 1);
        }
    }
}

TEST_CASE("CUDA query: refused inputs") {
    if (!gpu_or_skip()) return;
    std::mt19937_64 rng(4343);
    Scene scene = random_language_scene(rng, "pca", 1, 40, 8);
    const query::CudaSceneQuery q(scene);
    query::SceneQueryOptions with_camera;
    with_camera.camera = Camera::look_at({0, -3, 0}, {0, 0, 0}, {0, 0, 1}, 16, 16, 0.8);
    LANGSVR_CHECK_ERROR_CONTAINS(q.query(random_embeddings(rng, 40), with_camera), "3D only");
    LANGSVR_CHECK_ERROR_CONTAINS(q.query(random_embeddings(rng, 16), {}), "16-d");
    Scene rgb_only = scene;
    rgb_only.language.reset();
    LANGSVR_CHECK_ERROR_CONTAINS(query::CudaSceneQuery{rgb_only}, "no language");
}
