// SPDX-License-Identifier: Apache-2.0
#include "langsvr/query/scene_query.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <numeric>

#include "langsvr/query/relevancy.h"
#include "langsvr/render/scene_render.h"
#include "langsvr/render/voxel_math.h"
#include "langsvr/util/parallel.h"
#include "scene_query_internal.h"

namespace langsvr::query {

namespace {

void normalize(std::vector<float>& v, const std::string& what) {
    double n2 = 0;
    for (float x : v) n2 += double(x) * x;
    if (!(n2 > 0) || !std::isfinite(n2)) throw Error(Status::invalid_argument, what + " has zero length or is not finite");
    const float inv = float(1.0 / std::sqrt(n2));
    for (float& x : v) x *= inv;
}

double sigmoid(double x) { return 1.0 / (1.0 + std::exp(-x)); }

}  // namespace

QueryEmbeddings embed_text(const TextEncoder& encoder, const std::string& text) {
    QueryEmbeddings e;
    e.dim = encoder.dim();
    e.query = encoder.encode(text);
    for (const char* neg : kCanonicalNegatives) {
        const std::vector<float> n = encoder.encode(neg);
        e.negatives.insert(e.negatives.end(), n.begin(), n.end());
    }
    return e;
}

QueryEmbeddings embed_vector(const TextEncoder& encoder, const float* embedding, size_t dim) {
    if (!embedding || dim != size_t(encoder.dim()))
        throw Error(Status::invalid_argument,
                    fmt::format("query embedding has {} values, the scene's embeddings have {}", embedding ? dim : 0, encoder.dim()));
    QueryEmbeddings e = embed_text(encoder, "object");  // for the negatives
    e.query.assign(embedding, embedding + dim);
    normalize(e.query, "the query embedding");
    return e;
}

QueryEmbeddings embed_vector(const SceneLanguage& language, const float* embedding, size_t dim) {
    const int width = language.codec.input_dim;
    if (language.negatives.size() != size_t(4) * size_t(width))
        throw Error(Status::unsupported, "the scene stores no canonical-negative embeddings: configure its text encoder "
                                         "(a CLIP model path or a text encoder callback) to query by embedding");
    if (!embedding || dim != size_t(width))
        throw Error(Status::invalid_argument,
                    fmt::format("query embedding has {} values, the scene's embeddings have {}", embedding ? dim : 0, width));
    QueryEmbeddings e;
    e.dim = width;
    e.query.assign(embedding, embedding + dim);
    normalize(e.query, "the query embedding");
    e.negatives = language.negatives;
    return e;
}

namespace {

/// Relevancy of latents through a nonlinear codec (the autoencoder): blocks of latents are
/// decoded with FeatureCodec::decode_batch (matrix-matrix products) into a per-thread buffer,
/// then scored by query::relevancy itself, so the result is exactly decoding followed by
/// relevancy. A block is no larger than relevancy's own task size (256), so that call runs on
/// the calling thread instead of starting threads of its own.
void decoded_relevancy(const FeatureCodec& codec, const QueryEmbeddings& e, const float* z, size_t count, size_t stride,
                       float* out) {
    constexpr size_t kBlock = 256;
    const size_t D = size_t(codec.input_dim);
    const int num_neg = e.num_negatives();
    const size_t blocks = (count + kBlock - 1) / kBlock;
    std::vector<std::vector<float>> buffers(static_cast<size_t>(num_threads()));
    parallel_for(blocks, [&](size_t b, int t) {
        std::vector<float>& x = buffers[size_t(t)];
        x.resize(kBlock * D);
        const size_t i0 = b * kBlock, n = std::min(kBlock, count - i0);
        codec.decode_batch(z + i0 * stride, n, stride, x.data());
        if (num_neg > 0) {
            relevancy(x.data(), n, codec.input_dim, e.query.data(), e.negatives.data(), num_neg, out + i0);
            return;
        }
        for (size_t i = 0; i < n; ++i) {  // no negatives: sigmoid(10 s_q), as the linear path
            const float* phi = x.data() + i * D;
            double norm2 = 0, sq = 0;
            for (size_t d = 0; d < D; ++d) {
                norm2 += double(phi[d]) * phi[d];
                sq += double(phi[d]) * e.query[d];
            }
            out[i0 + i] = float(sigmoid(10.0 * (norm2 > 0 ? sq / std::sqrt(norm2) : 0.0)));
        }
    });
}

}  // namespace

void latent_relevancy(const FeatureCodec& codec, const QueryEmbeddings& e, const float* z, size_t count, size_t stride,
                      float* out) {
    if (codec.kind == "autoencoder") {
        if (e.dim != codec.input_dim || e.query.size() != size_t(codec.input_dim))
            throw Error(Status::invalid_argument, fmt::format("query embedding is {}-d, the codec decodes to {}-d",
                                                              e.query.size(), codec.input_dim));
        return decoded_relevancy(codec, e, z, count, stride, out);
    }
    const LinearProjection p = project(codec, e);
    parallel_for(count, [&](size_t i, int) {
        const float* zi = z + i * stride;
        double zz = 0, zm = 0;
        for (int j = 0; j < p.k; ++j) {
            zz += double(zi[j]) * zi[j];
            zm += double(zi[j]) * p.Bm[j];
        }
        const double norm2 = p.mean2 + 2 * zm + zz;
        const double inv = norm2 > 1e-30 ? 1.0 / std::sqrt(norm2) : 0.0;
        double sq = 0, best_neg = -1e30;
        for (int ph = 0; ph < p.phrases; ++ph) {
            double s = p.mean_q[ph];
            for (int j = 0; j < p.k; ++j) s += double(zi[j]) * p.Bq[size_t(ph) * p.k + j];
            s *= inv;
            if (ph == 0) sq = s;
            else best_neg = std::max(best_neg, s);
        }
        // r = min over negatives of the pairwise softmax = sigmoid(10 (s_q - max s_neg)).
        out[i] = float(p.phrases > 1 ? sigmoid(10.0 * (sq - best_neg)) : sigmoid(10.0 * sq));
    },
    // Blocks of voxels per task: one at a time, the shared task counter and neighbouring
    // output writes cost more than the arithmetic (bench_query: 2 threads slower than 1).
    4096);
}

SceneQueryResult query_scene(const Scene& scene, const QueryEmbeddings& e, const SceneQueryOptions& options) {
    if (!scene.language) throw Error(Status::invalid_argument, "the scene has no language features (it was trained RGB-only)");
    const SceneLanguage& lang = *scene.language;
    if (e.dim != lang.codec.input_dim || e.query.size() != size_t(e.dim))
        throw Error(Status::invalid_argument,
                    fmt::format("query embedding is {}-d, the scene's language space is {}-d", e.dim, lang.codec.input_dim));
    const VoxelScene& vs = scene.voxels;
    const size_t n = vs.num_voxels();
    const int k = lang.codec.latent_dim, channels = vs.fields.feature_dim;
    const int levels = int(lang.levels.size());
    SceneQueryResult r;

    // 2D: render the latent maps, relevancy per level, LangSplat segmentation and localization.
    int chosen = 0;  // index into lang.levels
    if (options.camera) {
        const Camera& cam = *options.camera;
        validate_camera(cam, "query camera");
        raster::RenderResult<float> fwd;
        if (options.render_features)
            options.render_features(cam, fwd);
        else
            raster::render_forward(vs.grid, params_of(vs), cam, render_settings_for(vs), raster::channel_feature, fwd);
        if (fwd.feature.size() != size_t(cam.width) * cam.height * size_t(channels))
            throw Error(Status::internal, "query_scene: the feature render has the wrong size");
        r.has_map = true;
        r.width = cam.width;
        r.height = cam.height;
        const size_t pixels = size_t(cam.width) * cam.height;
        std::vector<float> scores(levels);
        for (int li = 0; li < levels; ++li) {
            ImageF map(cam.width, cam.height, 1);
            language_relevancy(lang, e, fwd.feature.data() + size_t(li) * k, pixels, size_t(channels), map.data.data());
            r.level_maps.push_back(std::move(map));
        }
        std::vector<Segmentation> seg;
        float best_score = -1e30f, best_loc = -1e30f;
        for (int li = 0; li < levels; ++li) {
            seg.push_back(segment(r.level_maps[li]));
            if (seg.back().score > best_score) {
                best_score = seg.back().score;
                chosen = li;
            }
            const Localization loc = localize(r.level_maps[li]);
            if (loc.score > best_loc && !loc.argmax_pixels.empty()) {
                best_loc = loc.score;
                r.best_x = loc.argmax_pixels.front().first;
                r.best_y = loc.argmax_pixels.front().second;
            }
        }
        r.level = lang.levels[chosen];
        r.relevancy = r.level_maps[chosen];
        r.mask = std::move(seg[chosen].mask);
    }

    // 3D: relevancy of every voxel's latent (the 2D protocol's level, or the best level per voxel).
    r.voxel_relevancy.assign(n, 0.0f);
    std::vector<float> level_relevancy(n);
    for (int li = 0; li < levels; ++li) {
        if (options.camera && li != chosen) continue;
        language_relevancy(lang, e, vs.fields.feature.data() + size_t(li) * k, n, size_t(channels), level_relevancy.data());
        for (size_t v = 0; v < n; ++v) r.voxel_relevancy[v] = std::max(r.voxel_relevancy[v], level_relevancy[v]);
    }
    const std::vector<float> opacity = voxel_opacity(vs);
    r.voxel_mask = voxel_mask_of(r.voxel_relevancy, opacity, options);
    std::vector<uint32_t> masked;
    for (size_t v = 0; v < n; ++v)
        if (r.voxel_mask[v]) masked.push_back(uint32_t(v));
    add_instances(vs.grid, masked, r);
    return r;
}

std::vector<float> voxel_opacity(const VoxelScene& vs) {
    const raster::RenderSettings settings = render_settings_for(vs);
    const size_t n = vs.num_voxels();
    std::vector<float> opacity(n);
    parallel_for(n, [&](size_t v, int) {
        double raw = 0;
        for (int c = 0; c < 8; ++c) raw += vs.fields.density[vs.grid.corners[v * 8 + c]];
        const double sigma = raster::exp_linear(raw / 8.0);
        opacity[v] = float(1.0 - std::exp(-settings.density_scale * vs.grid.voxel_size(v) * sigma));
    }, 4096);
    return opacity;
}

std::vector<uint8_t> voxel_mask_of(const std::vector<float>& relevancy, const std::vector<float>& opacity, const SceneQueryOptions& options) {
    const size_t n = relevancy.size();
    // The relative rule works on the relevancy logit (10 x the similarity margin over the closest
    // negative): relevancy itself saturates near 1, which would let weakly related voxels (a
    // floor patch seen through a few inconsistent masks) pass as easily as the object itself.
    double lo = 1e300, hi = -1e300;
    for (size_t v = 0; v < n; ++v) {
        if (!(opacity[v] >= options.min_opacity)) continue;
        const double l = relevancy_logit(relevancy[v]);
        lo = std::min(lo, l);
        hi = std::max(hi, l);
    }
    const double relative_floor = lo + options.relative_threshold * (hi - lo);
    std::vector<uint8_t> mask(n, 0);
    for (size_t v = 0; v < n; ++v)
        mask[v] = opacity[v] >= options.min_opacity && relevancy[v] > options.voxel_threshold &&
                  (options.relative_threshold <= 0 || relevancy_logit(relevancy[v]) > relative_floor);
    return mask;
}

void add_instances(const Grid& grid, const std::vector<uint32_t>& masked, SceneQueryResult& r,
                   std::vector<StageTime>* stages) {
    StageLaps laps(stages);
    const size_t n = grid.num_voxels();
    // Union-find over the masked voxels alone (positions in `masked`): voxels are joined when they
    // touch (faces, edges or corners), found by probing just outside each voxel in the 26
    // directions. One probe per direction: a finer neighbour group is reached through the probed
    // member, whose own probes reach the rest.
    const size_t m = masked.size();
    std::vector<uint32_t> parent(m);
    std::iota(parent.begin(), parent.end(), 0u);
    auto find = [&](uint32_t a) {
        while (parent[a] != a) a = parent[a] = parent[parent[a]];
        return a;
    };
    // The probes (26 point locations per masked voxel) run over the threads; each voxel records
    // the masked neighbours it found, and the unions then follow on one thread in voxel order.
    constexpr int kProbes = 26;
    std::vector<int64_t> neighbour(m * kProbes, -1);
    parallel_for(m, [&](size_t i, int) {
        const uint32_t v = masked[i];
        const double size = grid.voxel_size(v);
        const Vec3d c = grid.voxel_center(v);
        const double reach = 0.5 * size + 1e-6 * grid.extent;
        int k = 0;
        for (int dx = -1; dx <= 1; ++dx)
            for (int dy = -1; dy <= 1; ++dy)
                for (int dz = -1; dz <= 1; ++dz) {
                    if (!dx && !dy && !dz) continue;
                    // Searching the masked voxels alone (sorted) finds the same leaf as
                    // grid.locate, when it is masked, at a fraction of the cost.
                    neighbour[i * kProbes + size_t(k++)] =
                        grid.locate_in(masked, c + Vec3d{double(dx), double(dy), double(dz)} * reach);
                }
    }, 64);
    laps.lap("instances: neighbour probes");
    for (size_t i = 0; i < m; ++i)
        for (int k = 0; k < kProbes; ++k) {
            const int64_t j = neighbour[i * kProbes + size_t(k)];
            if (j < 0) continue;
            const uint32_t a = find(uint32_t(i)), b = find(uint32_t(j));
            if (a != b) parent[std::max(a, b)] = std::min(a, b);
        }
    laps.lap("instances: unions");
    // Labels in order of each group's first voxel.
    std::vector<int> label(m), root_label(m, -1);
    int count = 0;
    for (size_t i = 0; i < m; ++i) {
        const uint32_t root = find(uint32_t(i));
        if (root_label[root] < 0) root_label[root] = count++;
        label[i] = root_label[root];
    }
    r.instances.assign(size_t(count), QueryInstance{});
    std::vector<double> volume(size_t(count), 0.0);
    for (auto& inst : r.instances) {
        inst.box_min = {1e300, 1e300, 1e300};
        inst.box_max = {-1e300, -1e300, -1e300};
    }
    for (size_t i = 0; i < m; ++i) {
        const uint32_t v = masked[i];
        QueryInstance& inst = r.instances[size_t(label[i])];
        const double size = grid.voxel_size(v);
        const Vec3d lo = grid.voxel_min(v), hi = lo + Vec3d{size, size, size};
        inst.box_min = {std::min(inst.box_min.x, lo.x), std::min(inst.box_min.y, lo.y), std::min(inst.box_min.z, lo.z)};
        inst.box_max = {std::max(inst.box_max.x, hi.x), std::max(inst.box_max.y, hi.y), std::max(inst.box_max.z, hi.z)};
        const double w = size * size * size;
        inst.center = inst.center + grid.voxel_center(v) * w;
        volume[size_t(label[i])] += w;
        inst.voxels += 1;
        if (r.voxel_relevancy[v] > inst.peak_relevancy) {
            inst.peak_relevancy = r.voxel_relevancy[v];
            inst.peak_voxel = v;
        }
    }
    for (int i = 0; i < count; ++i) r.instances[size_t(i)].center = r.instances[size_t(i)].center * (1.0 / volume[size_t(i)]);
    // Best first, the largest group: peak relevancies saturate near 1 (0.9995 for the object and
    // for a few stray voxels alike), so ranking by the peak picked small stray groups. Ties: the
    // higher peak. voxel_instance follows the new order.
    std::vector<int> order(static_cast<size_t>(count));
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
        const QueryInstance &x = r.instances[size_t(a)], &y = r.instances[size_t(b)];
        return x.voxels != y.voxels ? x.voxels > y.voxels : x.peak_relevancy > y.peak_relevancy;
    });
    std::vector<QueryInstance> sorted(static_cast<size_t>(count));
    std::vector<int> rank(static_cast<size_t>(count));
    for (int i = 0; i < count; ++i) {
        sorted[size_t(i)] = r.instances[size_t(order[size_t(i)])];
        rank[size_t(order[size_t(i)])] = i;
    }
    r.instances = std::move(sorted);
    laps.lap("instances: boxes and order");
    r.voxel_instance.assign(n, -1);
    for (size_t i = 0; i < m; ++i) r.voxel_instance[masked[i]] = rank[size_t(label[i])];
    laps.lap("instances: voxel_instance");
}

}  // namespace langsvr::query
