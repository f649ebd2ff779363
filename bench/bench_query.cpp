// SPDX-License-Identifier: Apache-2.0
// bench_query: times the 3D text query (query::query_scene without a camera: per-voxel
// relevancy, the voxel mask, 26-connected instances) over an in-memory scene of ~1M voxels with
// a language field and known "object" clusters; checks the clusters come back as the instances;
// prints a table, writes JSON.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include "bench_common.h"
#include "langsvr/grid/morton.h"
#include "langsvr/language/autoencoder.h"
#include "langsvr/language/feature_codec.h"
#include "langsvr/query/scene_query_cuda.h"
#include "langsvr/render/rasterizer_cuda.h"
#include "langsvr/language/text_encoder.h"
#include "langsvr/query/relevancy.h"
#include "langsvr/query/scene_query.h"
#include "langsvr/render/voxel_math.h"
#include "langsvr/scene.h"
#include "langsvr/util/parallel.h"

using namespace langsvr;
using namespace langsvr::bench;

namespace {

constexpr const char* kUsage = R"(bench_query: time the 3D text query over an in-memory ~1M-voxel scene

usage: bench_query [options]

  --voxels N         voxels in the scene (default 1000000, at least 4096)
  --seed S           scene seed (default 1)
  --solid F          share of background voxels that pass the opacity test (default 0.4)
  --repeats N        timed queries per case, after one untimed warm-up (default 10)
  --text TEXT        the query (default "red ball"; the scene's object clusters encode it)
  --codec KIND       pca (default) or autoencoder (LangSVR's, trained on the same rows first)
  --threads N        CPU threads (sets LANGSVR_NUM_THREADS)
  --json PATH        result file (default bench_query.json), written atomically
)";

constexpr int kLatent = 32;           // codec k
constexpr double kVoxelSize = 0.01;   // 1 cm leaves
constexpr float kObjectDensity = 3.0f;  // raw corner density of cluster voxels (opacity ~0.95)
constexpr double kLatentNoise = 0.25;  // norm of the random part of every latent (label part ~1)
constexpr double kTargetMs = 300.0;    // the issue's budget on 2 cores
constexpr double kGpuTargetMs = 5.0;   // the issue's budget on the H100
const char* const kDistractor = "blue mug";
const char* const kBackgroundLabels[] = {"wall",  "floor", "ceiling", "table", "chair", "window",
                                         "door",  "sofa",  "lamp",    "shelf", "rug",   "curtain"};

struct Cluster {
    std::string text;
    bool is_query = false;
    int cx = 0, cy = 0, cz = 0, radius = 0;  // in voxel units of the dense block
    std::vector<size_t> voxels;
    Vec3d box_min{1e300, 1e300, 1e300}, box_max{-1e300, -1e300, -1e300};
};

struct Stats {
    std::vector<double> ms;
    double median() const {
        std::vector<double> s = ms;
        std::sort(s.begin(), s.end());
        const size_t n = s.size();
        return n == 0 ? 0 : n % 2 ? s[n / 2] : 0.5 * (s[n / 2 - 1] + s[n / 2]);
    }
    double min() const { return ms.empty() ? 0 : *std::min_element(ms.begin(), ms.end()); }
    double mean() const { return ms.empty() ? 0 : std::accumulate(ms.begin(), ms.end(), 0.0) / double(ms.size()); }
    nlohmann::json to_json() const {
        return {{"runs", ms.size()}, {"median_ms", median()}, {"min_ms", min()}, {"mean_ms", mean()}, {"runs_ms", ms}};
    }
};

std::vector<float> unit_gaussian(std::mt19937_64& rng, int dim) {
    std::normal_distribution<double> g(0, 1);
    std::vector<float> v(dim);
    double n2 = 0;
    for (float& x : v) {
        x = float(g(rng));
        n2 += double(x) * x;
    }
    for (float& x : v) x = float(x / std::sqrt(n2));
    return v;
}

/// The raw (pre-activation) voxel density at which a voxel of `size` has opacity `min_opacity`.
double raw_density_threshold(double density_scale, double size, double min_opacity) {
    const double sigma = -std::log(1.0 - min_opacity) / (density_scale * size);
    // exp_linear: d > 1.1 ? d : exp(d / 1.1 - 0.9046898201960321)
    return sigma > 1.1 ? sigma : 1.1 * (std::log(sigma) + 0.9046898201960321);
}

struct BuiltScene {
    Scene scene;
    std::vector<Cluster> clusters;
    std::vector<int> cluster_of;  // [N] cluster index or -1
    int side = 0, level = 0;
    size_t solid = 0;
};

/// A dense block of `count` leaves of one level (x fastest, then y, then z, inside a cube of side
/// `side`), random point densities with a `solid_share` chance of passing the opacity test,
/// background latents encoding a random room label plus random noise, and spherical clusters whose
/// latents encode `text` (three) or a distractor (two).
BuiltScene build_scene(size_t count, uint64_t seed, double solid_share, const std::string& text, const std::string& codec) {
    BuiltScene b;
    int side = 1;
    while (size_t(side) * side * side < count) ++side;
    int level = 1;
    while ((1 << level) < side) ++level;
    b.side = side;
    b.level = level;
    const size_t full_layers = count / (size_t(side) * side);  // z layers that are complete
    const int radius = std::max(1, int(std::lround(side * 0.06)));
    if (full_layers < size_t(2 * radius + 3) || side < 2 * radius + 3)
        throw Error(Status::invalid_argument, fmt::format("--voxels {} is too small for the object clusters", count));

    std::mt19937_64 rng(seed);
    VoxelScene& vs = b.scene.voxels;
    vs.grid.center = {0, 0, 0};
    vs.grid.extent = kVoxelSize * double(1 << level);
    {
        std::vector<uint64_t> paths(count);
        for (size_t i = 0; i < count; ++i)
            paths[i] = path_from_ijk(uint32_t(i % side), uint32_t(i / side % side), uint32_t(i / (size_t(side) * side)), level);
        vs.grid.assign(std::move(paths), std::vector<uint8_t>(count, uint8_t(level)));
    }
    vs.inside_center = vs.grid.center;
    vs.inside_extent = vs.grid.extent;
    vs.background = -1.0f;
    vs.active_sh_degree = 0;

    // The language model: lexicon space, one level (m), a codec fitted on noisy label rows
    // (the scene's labels, as a trained scene's codec is fitted on its views' features) and
    // random unit rows.
    SceneLanguage lang;
    lang.levels = {2};
    lang.text_encoder = {"lexicon", "", 512, 0};
    const std::unique_ptr<TextEncoder> encoder = make_text_encoder(lang.text_encoder, {});
    const int dim = encoder->dim();
    std::vector<std::string> labels = {text, kDistractor};
    for (const char* l : kBackgroundLabels) labels.emplace_back(l);
    std::vector<std::vector<float>> label_vec;
    for (const std::string& l : labels) label_vec.push_back(encoder->encode(l));
    {
        std::vector<float> rows;
        std::normal_distribution<double> noise(0, 0.02);
        for (const auto& v : label_vec)
            for (int copy = 0; copy < 150; ++copy) {
                std::vector<float> r = v;
                double n2 = 0;
                for (float& x : r) {
                    x += float(noise(rng));
                    n2 += double(x) * x;
                }
                for (float& x : r) x = float(x / std::sqrt(n2));
                rows.insert(rows.end(), r.begin(), r.end());
            }
        for (int i = 0; i < 2000; ++i) {
            const std::vector<float> r = unit_gaussian(rng, dim);
            rows.insert(rows.end(), r.begin(), r.end());
        }
        const size_t count_rows = rows.size() / size_t(dim);
        if (codec == "autoencoder") {
            AutoencoderOptions ao;
            ao.seed = seed;
            AutoencoderResult r = train_autoencoder(rows.data(), count_rows, dim, kLatent, ao);
            lang.codec = autoencoder_codec(std::move(r.encoder), std::move(r.decoder));
        } else {
            lang.codec = fit_pca_codec(rows.data(), count_rows, dim, kLatent);
        }
    }
    for (const char* neg : query::kCanonicalNegatives) {
        const std::vector<float> n = encoder->encode(neg);
        lang.negatives.insert(lang.negatives.end(), n.begin(), n.end());
    }
    const int k = lang.codec.latent_dim;
    reset_fields(vs, k * int(lang.levels.size()));
    std::vector<std::vector<float>> label_z(labels.size(), std::vector<float>(k));
    for (size_t l = 0; l < labels.size(); ++l) lang.codec.encode(label_vec[l].data(), label_z[l].data());

    // Clusters: 3 of the query text, 2 of the distractor, spheres apart by at least 3 voxels.
    const int n_query = 3, n_distractor = 2;
    std::uniform_int_distribution<int> pos_xy(radius + 1, side - radius - 2);
    std::uniform_int_distribution<int> pos_z(radius + 1, int(full_layers) - radius - 2);
    for (int c = 0; c < n_query + n_distractor; ++c) {
        Cluster cl;
        cl.text = c < n_query ? text : kDistractor;
        cl.is_query = c < n_query;
        cl.radius = radius;
        for (int attempt = 0;; ++attempt) {
            if (attempt > 10000) throw Error(Status::invalid_argument, "no room for the object clusters");
            cl.cx = pos_xy(rng), cl.cy = pos_xy(rng), cl.cz = pos_z(rng);
            bool apart = true;
            for (const Cluster& o : b.clusters) {
                const int d = std::max({std::abs(cl.cx - o.cx), std::abs(cl.cy - o.cy), std::abs(cl.cz - o.cz)});
                apart = apart && d > 2 * radius + 3;
            }
            if (apart) break;
        }
        b.clusters.push_back(cl);
    }

    // Per voxel: its cluster (by integer coordinates), its latent.
    const size_t n = vs.num_voxels();
    b.cluster_of.assign(n, -1);
    const Vec3d smin = vs.grid.scene_min();
    std::normal_distribution<double> g(0, kLatentNoise / std::sqrt(double(k)));
    std::uniform_int_distribution<size_t> pick_bg(2, labels.size() - 1);
    for (size_t v = 0; v < n; ++v) {
        const Vec3d lo = vs.grid.voxel_min(v);
        const int ix = int(std::lround((lo.x - smin.x) / kVoxelSize)), iy = int(std::lround((lo.y - smin.y) / kVoxelSize)),
                  iz = int(std::lround((lo.z - smin.z) / kVoxelSize));
        for (size_t c = 0; c < b.clusters.size(); ++c) {
            Cluster& cl = b.clusters[c];
            const int dx = ix - cl.cx, dy = iy - cl.cy, dz = iz - cl.cz;
            if (dx * dx + dy * dy + dz * dz > cl.radius * cl.radius) continue;
            b.cluster_of[v] = int(c);
            cl.voxels.push_back(v);
            const Vec3d hi = lo + Vec3d{kVoxelSize, kVoxelSize, kVoxelSize};
            cl.box_min = {std::min(cl.box_min.x, lo.x), std::min(cl.box_min.y, lo.y), std::min(cl.box_min.z, lo.z)};
            cl.box_max = {std::max(cl.box_max.x, hi.x), std::max(cl.box_max.y, hi.y), std::max(cl.box_max.z, hi.z)};
        }
        const std::vector<float>& base = b.cluster_of[v] >= 0 ? label_z[b.clusters[b.cluster_of[v]].is_query ? 0 : 1] : label_z[pick_bg(rng)];
        float* z = vs.fields.feature.data() + v * size_t(vs.fields.feature_dim);
        for (int j = 0; j < k; ++j) z[j] = base[j] + float(g(rng));
    }

    // Densities on the shared points: a voxel's raw density is the mean of 8 iid N(mu, 2) corner
    // values, i.e. N(mu, 2 / sqrt 8); mu puts the opacity threshold at the requested share.
    const raster::RenderSettings settings = render_settings_for(vs);
    const double thr = raw_density_threshold(settings.density_scale, kVoxelSize, 0.1);
    const double sd = 2.0, voxel_sd = sd / std::sqrt(8.0);
    // Inverse normal CDF of 1 - solid_share by bisection on erfc.
    double lo_z = -8, hi_z = 8;
    for (int it = 0; it < 100; ++it) {
        const double mid = 0.5 * (lo_z + hi_z);
        (0.5 * std::erfc(mid / std::sqrt(2.0)) > solid_share ? lo_z : hi_z) = mid;
    }
    const double mu = thr - 0.5 * (lo_z + hi_z) * voxel_sd;
    std::normal_distribution<double> dens(mu, sd);
    for (float& d : vs.fields.density) d = float(dens(rng));
    for (const Cluster& cl : b.clusters)
        for (size_t v : cl.voxels)
            for (int c = 0; c < 8; ++c) vs.fields.density[vs.grid.corners[v * 8 + c]] = kObjectDensity;
    for (size_t v = 0; v < n; ++v) {
        double raw = 0;
        for (int c = 0; c < 8; ++c) raw += vs.fields.density[vs.grid.corners[v * 8 + c]];
        const double sigma = raster::exp_linear(raw / 8.0);
        b.solid += 1.0 - std::exp(-settings.density_scale * vs.grid.voxel_size(v) * sigma) >= 0.1;
    }
    b.scene.language = std::move(lang);
    b.scene.metadata = {{"source", "bench_query synthetic block"}};
    return b;
}

int run(int argc, char** argv) {
    const cli::Args args(argc, argv, 1, {.values = {"voxels", "seed", "solid", "repeats", "text", "threads", "json", "codec"}});
    if (args.help()) {
        std::fputs(kUsage, stdout);
        return 0;
    }
    const size_t voxels = size_t(args.get_int("voxels", 1000000, 4096, 50000000));
    const uint64_t seed = uint64_t(args.get_int("seed", 1, 0));
    const double solid_share = args.get_double("solid", 0.4, true);
    if (!(solid_share < 1.0)) throw cli::UsageError("--solid must be in (0, 1)");
    const int repeats = int(args.get_int("repeats", 10, 1));
    const std::string text = args.get("text", "red ball");
    const std::string codec = args.get("codec", "pca");
    if (codec != "pca" && codec != "autoencoder") throw cli::UsageError("--codec must be pca or autoencoder, got '" + codec + "'");
    const std::string json_path = args.get("json", "bench_query.json");
    args.get_int("threads", 0, 1);  // validated; applied before parsing
    const int threads = num_threads();
    require_output_folder(json_path);

    fmt::print("building a {}-voxel scene (seed {}) ...\n", voxels, seed);
    std::fflush(stdout);
    const auto build_start = Clock::now();
    const BuiltScene built = build_scene(voxels, seed, solid_share, text, codec);
    const Scene& scene = built.scene;
    scene.check_invariants();
    const double build_s = std::chrono::duration<double>(Clock::now() - build_start).count();
    const size_t n = scene.voxels.num_voxels();
    size_t query_cluster_voxels = 0;
    for (const Cluster& c : built.clusters)
        if (c.is_query) query_cluster_voxels += c.voxels.size();
    fmt::print("  {} voxels at level {} ({} per side, {:.0f} mm), {} solid ({:.1f}%), {} points; built in {:.1f} s\n", n,
               built.level, built.side, kVoxelSize * 1000, built.solid, 100.0 * built.solid / n, scene.voxels.grid.num_points(),
               build_s);
    for (const Cluster& c : built.clusters)
        fmt::print("  cluster \"{}\" at ({}, {}, {}) radius {}: {} voxels\n", c.text, c.cx, c.cy, c.cz, c.radius, c.voxels.size());

    const std::unique_ptr<TextEncoder> encoder = make_text_encoder(scene.language->text_encoder, {});
    const query::SceneQueryOptions options;  // no camera: the 3D answer only
    const query::QueryEmbeddings emb = query::embed_text(*encoder, text);

    // Warm-up (pages in the fields), which is also the answer that is checked.
    const query::SceneQueryResult answer = query::query_scene(scene, emb, options);

    fmt::print("timing {} queries per case on {} threads ...\n", repeats, threads);
    std::fflush(stdout);
    size_t sink = 0;
    std::vector<float> rel(n);
    // The cases take turns within each repeat, so that a busy spell of the shared machine hits
    // all of them alike. "latent relevancy only" is the per-voxel relevancy pass alone (the
    // public latent_relevancy over the one level): it shows how the query time splits between
    // that pass and the serial mask + instance steps.
    Stats embed, query_only, embed_query, relevancy_only;
    auto timed = [](Stats& s, auto&& fn) {
        const auto start = Clock::now();
        fn();
        s.ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - start).count());
    };
    for (int rep = 0; rep < repeats; ++rep) {
        timed(query_only, [&] { sink += query::query_scene(scene, emb, options).instances.size(); });
        timed(embed_query, [&] {
            const query::QueryEmbeddings e = query::embed_text(*encoder, text);
            sink += query::query_scene(scene, e, options).instances.size();
        });
        timed(relevancy_only, [&] {
            query::language_relevancy(*scene.language, emb, scene.voxels.fields.feature.data(), n,
                                    size_t(scene.voxels.fields.feature_dim), rel.data());
            sink += rel[0] > 2;
        });
        timed(embed, [&] { sink += query::embed_text(*encoder, text).query.size(); });
    }

    // Check: the query clusters, and nothing else, are the instances; the latent relevancy
    // matches decoding + the reference relevancy on a sample of voxels.
    std::vector<std::string> problems;
    size_t matched = 0, matched_outside = 0;
    for (size_t v = 0; v < n; ++v) {
        if (!answer.voxel_mask[v]) continue;
        ++matched;
        const int c = built.cluster_of[v];
        if (c < 0 || !built.clusters[c].is_query) ++matched_outside;
    }
    size_t query_clusters = 0;
    for (const Cluster& c : built.clusters) {
        if (!c.is_query) continue;
        ++query_clusters;
        size_t masked = 0;
        for (size_t v : c.voxels) masked += answer.voxel_mask[v];
        if (masked != c.voxels.size())
            problems.push_back(fmt::format("cluster at ({}, {}, {}): {} of {} voxels masked", c.cx, c.cy, c.cz, masked, c.voxels.size()));
        const double tol = 1e-9 * scene.voxels.grid.extent;
        auto same = [&](const Vec3d& a, const Vec3d& b) {
            return std::abs(a.x - b.x) <= tol && std::abs(a.y - b.y) <= tol && std::abs(a.z - b.z) <= tol;
        };
        const bool found = std::any_of(answer.instances.begin(), answer.instances.end(), [&](const query::QueryInstance& i) {
            return i.voxels == c.voxels.size() && same(i.box_min, c.box_min) && same(i.box_max, c.box_max);
        });
        if (!found) problems.push_back(fmt::format("cluster at ({}, {}, {}) is not an instance", c.cx, c.cy, c.cz));
    }
    if (answer.instances.size() != query_clusters)
        problems.push_back(fmt::format("{} instances, expected {}", answer.instances.size(), query_clusters));
    if (matched_outside) problems.push_back(fmt::format("{} masked voxels outside the query clusters", matched_outside));
    double max_rel_err = 0;
    {
        const FeatureCodec& codec = scene.language->codec;
        std::mt19937_64 rng(seed ^ 0x9e3779b97f4a7c15ULL);
        std::uniform_int_distribution<size_t> pick(0, n - 1);
        const size_t samples = 2000;
        std::vector<size_t> idx(samples);
        for (size_t& i : idx) i = pick(rng);
        for (const Cluster& c : built.clusters) idx.push_back(c.voxels[c.voxels.size() / 2]);
        std::vector<float> decoded(idx.size() * size_t(codec.input_dim)), ref(idx.size());
        for (size_t s = 0; s < idx.size(); ++s)
            codec.decode(scene.voxels.fields.feature.data() + idx[s] * size_t(scene.voxels.fields.feature_dim),
                         decoded.data() + s * size_t(codec.input_dim));
        query::relevancy(decoded.data(), idx.size(), codec.input_dim, emb.query.data(), emb.negatives.data(),
                         emb.num_negatives(), ref.data());
        for (size_t s = 0; s < idx.size(); ++s)
            max_rel_err = std::max(max_rel_err, double(std::abs(ref[s] - answer.voxel_relevancy[idx[s]])));
        if (!(max_rel_err <= 1e-4)) problems.push_back(fmt::format("voxel relevancy differs from decode + relevancy by {:.2e}", max_rel_err));
    }
    // Separation: lowest relevancy inside the query clusters, highest among other solid voxels.
    float min_in = 1, max_out = 0;
    for (size_t v = 0; v < n; ++v) {
        const int c = built.cluster_of[v];
        if (c >= 0 && built.clusters[c].is_query) min_in = std::min(min_in, answer.voxel_relevancy[v]);
        else max_out = std::max(max_out, answer.voxel_relevancy[v]);
    }
    // The GPU path (query/scene_query_cuda.h) where a GPU is usable: its answer must be the CPU's.
    nlohmann::json gpu_json = nullptr;
    std::vector<std::pair<std::string, std::string>> gpu_rows;
    std::string gpu_reason;
    if (raster::cuda_device_available(&gpu_reason)) {
        const auto upload_start = Clock::now();
        const query::CudaSceneQuery gpu(scene);
        const double upload_ms = std::chrono::duration<double, std::milli>(Clock::now() - upload_start).count();
        const query::SceneQueryResult g = gpu.query(emb, options);  // warm-up and the checked answer
        Stats gpu_query, gpu_device;
        std::vector<StageTime> host_stages;  // summed over the repeats
        for (int rep = 0; rep < repeats; ++rep) {
            timed(gpu_query, [&] { sink += gpu.query(emb, options).instances.size(); });
            gpu_device.ms.push_back(gpu.last_device_ms());
            for (const StageTime& st : gpu.last_host_stages()) add_stage_time(host_stages, st.stage, st.milliseconds);
        }
        nlohmann::json stages_json = nlohmann::json::array();
        std::string stages_row;
        for (const StageTime& st : host_stages) {
            const double mean = st.milliseconds / double(std::max<size_t>(st.calls, 1));
            stages_json.push_back({{"stage", st.stage}, {"mean_ms", mean}});
            stages_row += fmt::format("{}{}: {:.2f}", stages_row.empty() ? "" : "; ", st.stage, mean);
        }
        double max_diff = 0;
        size_t mask_differs = 0;
        for (size_t v = 0; v < n; ++v) {
            max_diff = std::max(max_diff, double(std::abs(g.voxel_relevancy[v] - answer.voxel_relevancy[v])));
            mask_differs += g.voxel_mask[v] != answer.voxel_mask[v];
        }
        bool same_instances = g.instances.size() == answer.instances.size();
        for (size_t i = 0; same_instances && i < g.instances.size(); ++i)
            same_instances = g.instances[i].voxels == answer.instances[i].voxels && g.instances[i].peak_voxel == answer.instances[i].peak_voxel;
        if (!(max_diff <= 1e-5)) problems.push_back(fmt::format("GPU voxel relevancy differs from the CPU's by {:.2e}", max_diff));
        if (mask_differs) problems.push_back(fmt::format("GPU mask differs from the CPU's in {} voxels", mask_differs));
        if (!same_instances) problems.push_back("GPU instances differ from the CPU's");
        gpu_json = {{"device", raster::cuda_device_description()},
                    {"upload_ms", upload_ms},
                    {"query_only", gpu_query.to_json()},
                    {"device_only", gpu_device.to_json()},
                    {"host_stages_mean_ms", stages_json},
                    {"max_relevancy_difference_to_cpu", max_diff},
                    {"mask_voxels_differing", mask_differs},
                    {"same_instances", same_instances},
                    {"target_ms", kGpuTargetMs},
                    {"query_only_median_within_target", gpu_query.median() <= kGpuTargetMs}};
        gpu_rows = {{"GPU", raster::cuda_device_description()},
                    {"GPU query only (CudaSceneQuery)", fmt::format("{:.2f} ms median, {:.2f} ms min", gpu_query.median(), gpu_query.min())},
                    {"GPU device work alone", fmt::format("{:.2f} ms median", gpu_device.median())},
                    {"GPU query parts, host (mean ms)", stages_row},
                    {"GPU upload (once)", fmt::format("{:.1f} ms", upload_ms)},
                    {"GPU target", fmt::format("<= {:.0f} ms: median {}", kGpuTargetMs, gpu_query.median() <= kGpuTargetMs ? "within" : "OVER")},
                    {"GPU vs CPU", fmt::format("relevancy max diff {:.1e}, {} mask voxels differ, instances {}", max_diff, mask_differs,
                                               same_instances ? "equal" : "DIFFER")}};
    } else {
        gpu_rows = {{"GPU", "not timed: " + gpu_reason}};
    }

    const bool pass = problems.empty();
    for (const std::string& p : problems) fmt::print("  check: {}\n", p);

    const double peak_mb = peak_rss_mb();
    nlohmann::json clusters = nlohmann::json::array();
    for (const Cluster& c : built.clusters)
        clusters.push_back({{"text", c.text}, {"query", c.is_query}, {"center_ijk", {c.cx, c.cy, c.cz}}, {"radius", c.radius},
                            {"voxels", c.voxels.size()}});
    nlohmann::json instances = nlohmann::json::array();
    for (const query::QueryInstance& i : answer.instances)
        instances.push_back({{"voxels", i.voxels},
                             {"box_min", {i.box_min.x, i.box_min.y, i.box_min.z}},
                             {"box_max", {i.box_max.x, i.box_max.y, i.box_max.z}},
                             {"peak_relevancy", i.peak_relevancy}});
    nlohmann::json j = {
        {"program", "bench_query"},
        {"scene",
         {{"voxels", n},
          {"requested_voxels", voxels},
          {"level", built.level},
          {"side", built.side},
          {"voxel_size", kVoxelSize},
          {"points", scene.voxels.grid.num_points()},
          {"solid_voxels", built.solid},
          {"solid_share_requested", solid_share},
          {"latent_dim", scene.language->codec.latent_dim},
          {"codec", scene.language->codec.kind},
          {"levels", scene.language->levels},
          {"text_encoder", "lexicon"},
          {"clusters", clusters},
          {"seed", seed},
          {"build_seconds", build_s}}},
        {"text", text},
        {"repeats", repeats},
        {"results",
         {{"query_only", query_only.to_json()},
          {"embed_and_query", embed_query.to_json()},
          {"embed_only", embed.to_json()},
          {"latent_relevancy_only", relevancy_only.to_json()}}},
        {"target_ms", kTargetMs},
        {"query_only_median_within_target", query_only.median() <= kTargetMs},
        {"answer",
         {{"matched_voxels", matched},
          {"expected_matched_voxels", query_cluster_voxels},
          {"instances", answer.instances.size()},
          {"expected_instances", query_clusters},
          {"instance_list", instances},
          {"min_relevancy_in_clusters", min_in},
          {"max_relevancy_elsewhere", max_out},
          {"max_relevancy_error", max_rel_err}}},
        {"gpu", gpu_json},
        {"check", {{"pass", pass}, {"problems", problems}}},
        {"peak_rss_mb", peak_mb >= 0 ? nlohmann::json(peak_mb) : nlohmann::json(nullptr)},
    };
    j.update(provenance(argc, argv, threads));

    auto ms = [](const Stats& s) { return fmt::format("{:.2f} ms median, {:.2f} ms min, {:.2f} ms mean", s.median(), s.min(), s.mean()); };
    std::vector<std::pair<std::string, std::string>> rows = {
        {"scene", fmt::format("{} voxels (level {}, {} per side), {} solid ({:.1f}%)", n, built.level, built.side, built.solid,
                              100.0 * built.solid / n)},
        {"query", fmt::format("\"{}\" (lexicon encoder, {} codec, k = {}, 1 level), no camera", text, scene.language->codec.kind,
                              scene.language->codec.latent_dim)},
        {"query only", ms(query_only)},
        {"embed + query", ms(embed_query)},
        {"embed only", ms(embed)},
        {"latent relevancy only", ms(relevancy_only)},
        {"target", fmt::format("query only <= {:.0f} ms (the issue's budget, 2 cores): median {} on {} thread{}", kTargetMs,
                                query_only.median() <= kTargetMs ? "within" : "OVER", threads, threads == 1 ? "" : "s")},
        {"matched voxels", fmt::format("{} (expected {})", matched, query_cluster_voxels)},
        {"instances found", fmt::format("{} (expected {})", answer.instances.size(), query_clusters)},
        {"relevancy in / out", fmt::format("min {:.4f} in clusters, max {:.4f} elsewhere", min_in, max_out)},
        {"check", pass ? "PASS" : "FAIL"},
        {"repeats", fmt::format("{} per case (+1 warm-up)", repeats)},
        {"peak memory", peak_mb >= 0 ? fmt::format("{:.0f} MB", peak_mb) : "n/a"},
        {"threads", fmt::format("{}", threads)},
        {"machine", fmt::format("{} (nproc {})", cpu_model(), available_cpus())},
        {"git commit", LANGSVR_GIT_COMMIT},
        {"date (UTC)", j["date_utc"].get<std::string>()},
    };
    rows.insert(rows.begin() + 7, gpu_rows.begin(), gpu_rows.end());
    fmt::print("\n");
    print_table(rows);
    write_json_atomic(json_path, j);
    fmt::print("\nresults written to {}\n", json_path);
    if (sink == size_t(-1)) fmt::print(" ");
    return pass ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) { return run_bench_main("bench_query", kUsage, argc, argv, run); }
