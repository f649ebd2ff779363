// SPDX-License-Identifier: Apache-2.0
#include "langsvr/train/trainer.h"

#include "../cuda/train_step_cuda.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <chrono>
#include <ctime>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <numeric>
#include <random>

#include "langsvr/loss/depth_losses.h"
#include "langsvr/loss/image_losses.h"
#include "langsvr/loss/language_losses.h"
#include "langsvr/loss/metrics.h"
#include "langsvr/query/scene_query.h"
#include "langsvr/render/supersample.h"
#include "langsvr/train/train_options_io.h"
#include "langsvr/util/parallel.h"
#include "langsvr/util/system_info.h"
#include "langsvr/langsvr_version.h"

namespace langsvr {

namespace {

using Clock = std::chrono::steady_clock;

/// Pixels more transparent than this take no part in L_d: their expected depth D / (1 - T) is
/// a ratio of two small numbers.
constexpr double kDepthPriorMinOpacity = 0.1;

std::vector<float> to_float_rgb(const Image8& image) {
    std::vector<float> out(image.data.size());
    for (size_t i = 0; i < out.size(); ++i) out[i] = image.data[i] * (1.0f / 255.0f);
    return out;
}

void validate_options(const TrainOptions& o) {
    auto bad = [](const std::string& what) { throw Error(Status::invalid_argument, "training options: " + what); };
    if (o.iterations < 1) bad(fmt::format("iterations must be >= 1 (got {})", o.iterations));
    if (o.backend != "cpu" && o.backend != "cuda") bad(fmt::format("backend '{}' is not cpu or cuda", o.backend));
    if (o.cuda_device < 0) bad(fmt::format("cuda_device must be >= 0 (got {})", o.cuda_device));
    if (!(o.supersample_max == 0.0 || (o.supersample_max >= 1.0 && o.supersample_max <= 4.0)))
        bad(fmt::format("supersample_max {} is not 0 (automatic) or in [1, 4]", o.supersample_max));
    if (!(o.supersample_from >= 0.0 && o.supersample_from <= 1.0)) bad(fmt::format("supersample_from {} is outside [0, 1]", o.supersample_from));
    if (o.init_level < 1 || o.init_level > 9) bad(fmt::format("init_level {} out of range 1..9", o.init_level));
    if (o.adapt_every < 1) bad("adapt_every must be >= 1");
    if (o.sh_degree_start < 0 || o.sh_degree_start > 3) bad("sh_degree_start out of range 0..3");
    if (o.sh_degree_max < o.sh_degree_start || o.sh_degree_max > 3) bad("sh_degree_max out of range sh_degree_start..3");
    if (!(o.subdivide_fraction >= 0 && o.subdivide_fraction <= 1)) bad("subdivide_fraction must be in [0, 1]");
    if (o.max_voxels < 1 || o.max_voxels >= (size_t(1) << 29)) bad("max_voxels must be in [1, 2^29)");
    if (o.feature_dim < 0 || o.feature_dim > 512) bad(fmt::format("feature_dim {} out of range 0..512", o.feature_dim));
    for (double lr : {o.lr_density, o.lr_sh0, o.lr_shs, o.lr_feature, o.lr_confidence, o.lr_modulation})
        if (!(lr >= 0) || !std::isfinite(lr)) bad("learning rates must be finite and >= 0");
    if (o.depth_patch < 0 || o.depth_patch == 1) bad(fmt::format("depth_patch {} must be 0 (whole image) or at least 2", o.depth_patch));
    if (!(o.lambda_pattern >= 0) || !std::isfinite(o.lambda_pattern)) bad("lambda_pattern must be finite and >= 0");
    if (!(o.lambda_depth_normal >= 0) || !std::isfinite(o.lambda_depth_normal)) bad("lambda_depth_normal must be finite and >= 0");
    if (!(o.depth_normal_from >= 0 && o.depth_normal_from <= 1)) bad("depth_normal_from must be in [0, 1]");
    if (!(o.language_stage_from >= 0 && o.language_stage_from < 1)) bad("language_stage_from must be in [0, 1)");
    if (!(o.lambda_raw_rgb >= 0) || !std::isfinite(o.lambda_raw_rgb)) bad("lambda_raw_rgb must be finite and >= 0");
    if (o.codec != "pca" && o.codec != "autoencoder") bad(fmt::format("codec '{}' must be pca or autoencoder", o.codec));
    if (o.modulation_init != "prototypes" && o.modulation_init != "random")
        bad(fmt::format("modulation_init '{}' must be prototypes or random", o.modulation_init));
}

/// "256,128" -> {256, 128}: the autoencoder's hidden widths (option codec_hidden; may be empty).
std::vector<int> parse_hidden_widths(const std::string& text) {
    std::vector<int> widths;
    size_t pos = 0;
    while (pos < text.size()) {
        const size_t comma = std::min(text.find(',', pos), text.size());
        const std::string item = text.substr(pos, comma - pos);
        char* end = nullptr;
        const long w = std::strtol(item.c_str(), &end, 10);
        if (item.empty() || *end || w < 1 || w > 65536)
            throw Error(Status::invalid_argument,
                        fmt::format("training options: codec_hidden '{}' must list widths 1..65536, comma separated", text));
        widths.push_back(int(w));
        pos = comma + 1;
    }
    return widths;
}

/// "s,m,l" -> {1, 2, 3} in the given order, no repeats.
std::vector<int> parse_language_levels(const std::string& text) {
    std::vector<int> levels;
    size_t pos = 0;
    while (pos <= text.size()) {
        const size_t comma = text.find(',', pos);
        const std::string name = text.substr(pos, comma == std::string::npos ? std::string::npos : comma - pos);
        const int level = name == "s" ? 1 : name == "m" ? 2 : name == "l" ? 3 : 0;
        if (level == 0 || std::find(levels.begin(), levels.end(), level) != levels.end())
            throw Error(Status::invalid_argument,
                        fmt::format("training options: language_levels '{}' must list distinct levels among s, m, l", text));
        levels.push_back(level);
        if (comma == std::string::npos) break;
        pos = comma + 1;
    }
    return levels;
}

}  // namespace

TrainingMemoryEstimate training_memory_estimate(int feature_channels, int threads, size_t largest_view_pixels) {
    const uint64_t F = uint64_t(std::max(feature_channels, 0)), T = uint64_t(std::max(threads, 1));
    // Per voxel: 48 SH + F feature + 1 confidence floats, each with its value, trainer gradient and
    // two Adam moments (16 B), plus the copy subdivide_voxels builds before the old one is freed.
    const uint64_t params = (48 + F + 1) * 4;
    const uint64_t grid = 8 + 1 + 8 * 4;          // Morton path, level, corner indices
    const uint64_t corners = 3 * (16 + 24);       // ~3 grid points per voxel: density, grad, Adam + lookup entry
    const uint64_t backward = T * ((8 + 3 + 3 + F + 1) * 4 + 8);  // per-thread accumulators (rasterizer_cpu.cpp)
    const uint64_t other = 8 + 4 * 4;             // subdivision priority, per-voxel colour and max weight
    // Per pixel of the largest view: the kept hits (~64 per pixel at 24 B) and ~4 copies of every
    // rendered channel (outputs, gradients, targets, modulation workspace).
    const uint64_t per_pixel = 64 * 24 + 4 * (12 + 2 * F) * 4;
    // The arrays above are not all: allocator slack, the scene encoded for a checkpoint and the
    // adapt step's temporaries add about half again. Measured: lego at 200x200, 2 threads, peak
    // RSS 910 MiB at 410k voxels against 887 MiB estimated (docs/training.md#memory).
    TrainingMemoryEstimate e;
    e.per_voxel = (grid + corners + 4 * params + (params + grid) + backward + other) * 3 / 2;
    e.fixed = uint64_t(largest_view_pixels) * per_pixel * 3 / 2;
    return e;
}

Trainer::Trainer(const Dataset& dataset, const TrainOptions& options) : m_dataset(dataset), m_options(options) {
    validate_options(options);
    if (m_options.supersample_max == 0.0) m_options.supersample_max = m_options.backend == "cuda" ? 1.5 : 1.0;
    if (dataset.train.empty()) throw Error(Status::invalid_argument, fmt::format("{}: dataset has no training views", dataset.source));
    for (const View& v : dataset.train) {
        if (v.image.width != v.camera.width || v.image.height != v.camera.height || v.image.channels != 3)
            throw Error(Status::invalid_argument,
                        fmt::format("{}: view '{}' image is {}x{}x{}, camera expects {}x{}x3", dataset.source, v.name,
                                    v.image.width, v.image.height, v.image.channels, v.camera.width, v.camera.height));
        m_train_cameras.push_back(v.camera);
    }
    SceneBounds bounds = dataset.bounds;
    bounds.radius *= options.bounds_scale;
    GridInitOptions init;
    init.init_level = options.init_level;
    init.background_levels = options.background_levels >= 0 ? options.background_levels : (dataset.unbounded ? 5 : 0);
    setup_language();
    if (options.language_stage_from > 0 && !m_language)
        throw Error(Status::invalid_argument,
                    fmt::format("{}: language_stage_from {} asks for a language stage, but the dataset has no language features "
                                "(or feature_dim is 0): the rest of the run would train nothing",
                                dataset.source, options.language_stage_from));
    init.feature_dim = m_language ? options.feature_dim * int(m_language->levels.size()) : options.feature_dim;
    m_scene = initialize_scene(bounds, m_train_cameras, init);
    check_memory_budget(init.feature_dim);
    m_scene.background = dataset.background;
    m_scene.active_sh_degree = options.sh_degree_start;
    m_state.rng_state = options.seed * 0x9E3779B97F4A7C15ull + 1;
    m_state.priority.assign(m_scene.num_voxels(), 0.0);
    if (options.backend == "cuda") setup_gpu();
}

Trainer::~Trainer() = default;

void Trainer::setup_gpu() {
    // What the GPU iteration implements: the RGB path (MSE, SSIM, the transmittance terms,
    // distortion and colour concentration inside the rasterizer's backward pass).
    const std::vector<std::string> unsupported = cuda_training_gaps(m_dataset, m_options);
    if (!unsupported.empty())
        throw Error(Status::unsupported, fmt::format("{}: the CUDA trainer trains RGB only; these options need backend=cpu: {}",
                                                     m_dataset.source, fmt::join(unsupported, ", ")));
    m_gpu = std::make_unique<cuda::CudaTrainStep>(m_options.cuda_device);
    std::vector<std::vector<float>> images;
    std::vector<const float*> pointers;
    std::vector<std::pair<int, int>> sizes;
    for (const View& v : m_dataset.train) {
        images.push_back(to_float_rgb(v.image));
        sizes.emplace_back(v.camera.width, v.camera.height);
    }
    for (const auto& img : images) pointers.push_back(img.data());
    m_gpu->set_images(pointers, sizes);
    m_device_stale = m_gpu_layout_changed = true;
}

void Trainer::set_profiling(bool on) {
    m_profiling = on;
    m_host_stages.clear();
    if (m_gpu) m_gpu->set_profiling(on);
}

std::vector<StageTime> Trainer::stage_times() const {
    std::vector<StageTime> out = m_host_stages;
    if (m_gpu)
        for (const raster::CudaStageTime& t : m_gpu->stage_times()) out.push_back({"gpu: " + t.stage, t.milliseconds, t.calls});
    return out;
}

void Trainer::add_host_time(const char* name, Clock::time_point start) {
    if (!m_profiling) return;
    add_stage_time(m_host_stages, name, std::chrono::duration<double, std::milli>(Clock::now() - start).count());
}

std::vector<std::string> cuda_training_gaps(const Dataset& dataset, const TrainOptions& options) {
    std::vector<std::string> gaps;
    // setup_language's condition: features on every training view, and feature_dim > 0.
    const bool language = options.feature_dim > 0 && !dataset.train.empty() &&
                          std::all_of(dataset.train.begin(), dataset.train.end(), [](const View& v) { return v.language.has_value(); });
    if (language) gaps.push_back("language features (set feature_dim=0)");
    if (options.lambda_depth_prior > 0) gaps.push_back("lambda_depth_prior");
    if (options.lambda_depth_normal > 0) gaps.push_back("lambda_depth_normal");
    return gaps;
}

std::string Trainer::backend_description() const {
    return m_gpu ? "CUDA: " + m_gpu->device_name() : fmt::format("CPU, {} threads", num_threads());
}

void Trainer::check_memory_budget(int feature_channels) const {
    uint64_t budget = m_options.memory_budget_bytes;
    if (budget == 0) budget = uint64_t(double(memory_info().available_bytes) * 0.9);
    if (budget == 0) return;  // available memory unknown
    size_t largest = 0;  // pixels of the largest render: supersampled ones are larger than the photo
    for (const Camera& c : m_train_cameras) {
        const Camera r = raster::supersampled_camera(c, m_options.supersample_max);
        largest = std::max(largest, size_t(r.width) * size_t(r.height));
    }
    const TrainingMemoryEstimate e = training_memory_estimate(feature_channels, num_threads(), largest);
    const size_t voxels = std::max(m_options.max_voxels, m_scene.num_voxels());
    if (e.bytes(voxels) <= budget) return;
    const size_t fits = budget > e.fixed ? size_t((budget - e.fixed) / e.per_voxel) : 0;
    const std::string where = m_options.memory_budget_bytes ? "memory_budget_bytes" : "90% of the memory available now";
    if (fits < m_scene.num_voxels())
        throw Error(Status::out_of_memory,
                    fmt::format("{}: training needs about {} already for the initial {} voxels ({} per voxel with {} threads and {} "
                                "feature channels), more than the budget of {} ({}): lower init_level, train on smaller images "
                                "(--downscale, --max-width) or with fewer threads",
                                m_dataset.source, format_bytes(e.bytes(m_scene.num_voxels())), m_scene.num_voxels(),
                                format_bytes(e.per_voxel), num_threads(), feature_channels, format_bytes(budget), where));
    throw Error(Status::out_of_memory,
                fmt::format("{}: training could grow to max_voxels = {}, which needs about {} ({} per voxel with {} threads and {} "
                            "feature channels), more than the budget of {} ({}): set max_voxels to at most {}, use fewer threads, "
                            "or raise memory_budget_bytes",
                            m_dataset.source, m_options.max_voxels, format_bytes(e.bytes(voxels)), format_bytes(e.per_voxel),
                            num_threads(), feature_channels, format_bytes(budget), where, fits));
}

void Trainer::setup_language() {
    if (m_options.feature_dim == 0) return;
    const std::vector<int> levels = parse_language_levels(m_options.language_levels);
    // Every training view must carry features for the run to distill them (a partial set would
    // silently bias the field towards the views that have them).
    size_t total_rows = 0;
    int dim = 0;
    for (const View& v : m_dataset.train) {
        if (!v.language) return;  // RGB-only data: the feature field is allocated but not trained
        const LanguageFeatures& f = *v.language;
        if (dim == 0) dim = f.dim;
        if (f.dim != dim || f.dim < 1)
            throw Error(Status::invalid_argument, fmt::format("{}: view '{}' has {}-d language features, others {}-d",
                                                             m_dataset.source, v.name, f.dim, dim));
        for (int level : levels)
            if (size_t(level) >= f.levels.size() || f.levels[level].width != v.camera.width || f.levels[level].height != v.camera.height)
                throw Error(Status::invalid_argument, fmt::format("{}: view '{}' has no {}x{} mask map for language level {}",
                                                                 m_dataset.source, v.name, v.camera.width, v.camera.height, level));
        total_rows += size_t(f.num_rows);
    }
    if (total_rows == 0) return;
    std::vector<float> rows;
    rows.reserve(total_rows * dim);
    for (const View& v : m_dataset.train) rows.insert(rows.end(), v.language->rows.begin(), v.language->rows.end());
    if (m_options.feature_dim > dim)
        throw Error(Status::invalid_argument, fmt::format("{}: feature_dim {} exceeds the {}-d language features",
                                                         m_dataset.source, m_options.feature_dim, dim));
    SceneLanguage lang;
    CodecFitReport fit;
    fit.kind = m_options.codec;
    const auto fit_start = Clock::now();
    if (m_options.codec == "autoencoder") {
        AutoencoderOptions ao;
        ao.encoder_hidden = parse_hidden_widths(m_options.codec_hidden);
        ao.decoder_hidden.assign(ao.encoder_hidden.rbegin(), ao.encoder_hidden.rend());
        ao.max_steps = m_options.codec_max_steps;
        ao.epochs = m_options.codec_epochs;
        ao.batch_size = m_options.codec_batch_size;
        ao.learning_rate = m_options.codec_lr;
        ao.heldout_fraction = m_options.codec_heldout_fraction;
        ao.seed = m_options.seed;
        AutoencoderResult r = train_autoencoder(rows.data(), total_rows, dim, m_options.feature_dim, ao);
        fit.rows = r.train_rows;
        fit.heldout_rows = r.heldout_rows;
        fit.steps = r.steps;
        fit.train_cosine = r.train_cosine;
        fit.heldout_cosine = r.heldout_cosine;
        lang.codec = autoencoder_codec(std::move(r.encoder), std::move(r.decoder));
    } else {
        lang.codec = fit_pca_codec(rows.data(), total_rows, dim, m_options.feature_dim);
        // The same figure for PCA (in-sample: it is fitted on every row): mean cosine of row and
        // decode(encode(row)) over at most 16384 evenly spaced rows.
        const size_t used = std::min<size_t>(total_rows, 16384);
        std::vector<float> z(lang.codec.latent_dim), x(dim);
        double sum = 0;
        for (size_t j = 0; j < used; ++j) {
            const float* row = rows.data() + (j * total_rows / used) * size_t(dim);
            lang.codec.encode(row, z.data());
            lang.codec.decode(z.data(), x.data());
            double xy = 0, xx = 0;
            for (int c = 0; c < dim; ++c) {
                xy += double(row[c]) * x[c];
                xx += double(row[c]) * row[c];
            }
            sum += xx > 0 ? xy / std::sqrt(xx) : 0.0;  // x is unit (or zero)
        }
        fit.rows = total_rows;
        fit.train_cosine = sum / double(used);
        fit.heldout_cosine = std::numeric_limits<double>::quiet_NaN();
    }
    fit.seconds = std::chrono::duration<double>(Clock::now() - fit_start).count();
    lang.levels = levels;
    lang.text_encoder = m_dataset.text_encoder;
    // Store the canonical negatives when the dataset's encoder is at hand (built in, or a CLIP
    // model file given), so the scene answers queries by embedding without one.
    const bool clip_at_hand = lang.text_encoder.kind == "clip" && !m_options.clip_model_path.empty();
    if (lang.text_encoder.kind == "lexicon" || clip_at_hand) {
        TextEncoderSettings text_settings;
        text_settings.clip_model_path = m_options.clip_model_path;
        const query::QueryEmbeddings e = query::embed_text(*make_text_encoder(lang.text_encoder, text_settings), "object");
        if (e.dim == dim) lang.negatives = e.negatives;
    }
    const int k = lang.codec.latent_dim;
    m_view_latents.resize(m_dataset.train.size());
    for (size_t i = 0; i < m_dataset.train.size(); ++i) {
        const LanguageFeatures& f = *m_dataset.train[i].language;
        m_view_latents[i].resize(size_t(f.num_rows) * k);
        lang.codec.encode_batch(f.rows.data(), size_t(f.num_rows), size_t(dim), m_view_latents[i].data());
    }
    if (m_options.modulation) {
        if (levels.size() != 1)
            throw Error(Status::invalid_argument,
                        fmt::format("training options: feature modulation works on one language level, language_levels is '{}' (set "
                                    "modulation=false to distil several)",
                                    m_options.language_levels));
        lang.modulation.init(k, kModulationSlots, kModulationHidden, m_options.seed);
        if (m_options.modulation_init == "prototypes") {
            std::vector<float> targets;
            for (const std::vector<float>& view : m_view_latents) targets.insert(targets.end(), view.begin(), view.end());
            lang.modulation.init_embedding_prototypes(targets.data(), targets.size() / size_t(k));
        }
        m_modulation_grad.zeros_like(lang.modulation);
        m_state.modulation.assign(FeatureModulation::kNumGroups, {});
    }
    m_language = std::move(lang);
    m_codec_fit = std::move(fit);
}

double Trainer::language_loss(size_t view_index, const float* feature, const float* confidence, std::vector<float>& dL_dfeature,
                              std::vector<float>& dL_dconfidence) {
    const View& view = m_dataset.train[view_index];
    const LanguageFeatures& f = *view.language;
    const int k = m_language->codec.latent_dim, channels = m_scene.fields.feature_dim;
    const size_t pixels = size_t(view.camera.width) * view.camera.height;
    const std::vector<float>& latents = m_view_latents[view_index];
    dL_dfeature.assign(pixels * channels, 0.0f);
    dL_dconfidence.assign(pixels, 0.0f);
    std::vector<float> target(pixels * k, 0.0f), block(pixels * k), block_grad(pixels * k);
    std::vector<uint8_t> valid(pixels);
    double total = 0;
    for (size_t li = 0; li < m_language->levels.size(); ++li) {
        const ImageT<int32_t>& index = f.levels[m_language->levels[li]];
        for (size_t p = 0; p < pixels; ++p) {
            const int32_t row = index.data[p];
            valid[p] = row >= 0 && row < f.num_rows;
            if (valid[p]) std::copy_n(latents.data() + size_t(row) * k, k, target.data() + p * k);
            std::copy_n(feature + p * channels + li * k, k, block.data() + p * k);
        }
        std::fill(block_grad.begin(), block_grad.end(), 0.0f);
        const loss::LanguageLossValues v =
            loss::language_distillation_loss(block.data(), confidence, target.data(), valid.data(), pixels, k,
                                             m_options.lambda_feature, m_options.lambda_confidence, block_grad.data(),
                                             dL_dconfidence.data());
        total += m_options.lambda_feature * v.feature + m_options.lambda_confidence * v.confidence;
        for (size_t p = 0; p < pixels; ++p) std::copy_n(block_grad.data() + p * k, k, dL_dfeature.data() + p * channels + li * k);
    }
    return total;
}

Scene Trainer::export_scene() const {
    Scene out;
    out.voxels = scene();
    out.language = m_language;
    for (const View& v : m_dataset.train) out.cameras.push_back({v.name, "train", v.camera});
    for (const View& v : m_dataset.test) out.cameras.push_back({v.name, "test", v.camera});
    out.metadata["source"] = m_dataset.source;
    out.metadata["library_version"] = LANGSVR_VERSION_STRING;
    out.metadata["iterations_done"] = m_state.iteration;
    out.metadata["training_options"] = train_options_to_json(m_options);
    const std::time_t now = std::time(nullptr);
    std::tm tm{};
    gmtime_r(&now, &tm);
    char stamp[32];
    std::strftime(stamp, sizeof stamp, "%Y-%m-%dT%H:%M:%SZ", &tm);
    out.metadata["created_utc"] = stamp;
    return out;
}

int Trainer::scaled(double iterations_in_20k) const {
    return std::max(1, int(std::lround(iterations_in_20k * m_options.iterations / 20000.0)));
}

raster::RenderSettings Trainer::render_settings() const {
    raster::RenderSettings s = m_options.render;
    const raster::RenderSettings own = render_settings_for(m_scene);
    s.sh_degree = own.sh_degree;
    s.use_background = own.use_background;
    s.background = own.background;
    return s;
}

uint32_t Trainer::next_view() {
    const size_t n = m_dataset.train.size();
    const size_t pos = size_t(m_state.iteration) % n;
    if (pos == 0 || m_state.view_order.size() != n) {
        // A new epoch: a fresh permutation from the trainer's own generator state.
        std::mt19937_64 rng(m_state.rng_state);
        m_state.view_order.resize(n);
        std::iota(m_state.view_order.begin(), m_state.view_order.end(), 0u);
        std::shuffle(m_state.view_order.begin(), m_state.view_order.end(), rng);
        m_state.rng_state = rng();
    }
    return m_state.view_order[pos];
}

double Trainer::cpu_iteration(uint32_t view_index, const raster::RenderSettings& settings, bool use_language, bool lifting, int it,
                              double& mse) {
    const View& view = m_dataset.train[view_index];
    const raster::SceneParams<float> params = params_of(m_scene);
    const bool use_depth = m_options.lambda_depth_prior > 0 && view.depth_prior.width == view.camera.width &&
                           view.depth_prior.height == view.camera.height && view.depth_prior.channels == 1;
    const bool use_depth_normal =
        m_options.lambda_depth_normal > 0 && it > int(m_options.depth_normal_from * m_options.iterations);
    const uint32_t channels = raster::channel_rgb | (use_depth ? raster::channel_depth : 0u) |
                              (use_depth_normal ? raster::channel_normal | raster::channel_median_depth : 0u) |
                              (use_language ? raster::channel_feature | raster::channel_confidence : 0u);
    const int W = view.camera.width, H = view.camera.height;
    const Camera render_camera = Trainer::render_camera(view.camera, it);
    const bool supersampled = render_camera.width != W || render_camera.height != H;
    raster::RenderResult<float> rendered;
    rendered.keep_hits = true;  // the backward pass follows at once
    raster::render_forward(m_scene.grid, params, render_camera, settings, channels, rendered);
    // The losses see photo-sized maps: the render, or its box average when supersampled.
    const raster::RenderResult<float> averaged = supersampled ? raster::downsample_channels(rendered, W, H) : raster::RenderResult<float>{};
    const raster::RenderResult<float>& fwd = supersampled ? averaged : rendered;

    // Photometric loss and its gradient.
    const size_t pixels = size_t(W) * H;
    const std::vector<float> target = to_float_rgb(view.image);
    // With feature modulation the image loss sees m_m and the language loss m_f (LangSVR);
    // otherwise both see the rasterizer's outputs directly.
    const bool modulate = use_language && !m_language->modulation.empty();
    std::vector<float> m_f, m_m;
    const float* image = fwd.rgb.data();
    const float* features = use_language ? fwd.feature.data() : nullptr;
    if (modulate) {
        m_f.resize(pixels * size_t(m_language->modulation.k));
        m_m.resize(pixels * 3);
        m_language->modulation.forward(fwd.feature.data(), fwd.rgb.data(), W, H, m_modulation_ws, m_f.data(), m_m.data());
        image = m_m.data();
        features = m_f.data();
    }
    std::vector<float> dL_drgb(fwd.rgb.size(), 0.0f);
    mse = loss::mse(image, target.data(), W, H, 3, dL_drgb.data(), 1.0);
    double total = mse;
    if (m_options.lambda_ssim > 0 && W >= 11 && H >= 11)
        total += m_options.lambda_ssim * loss::ssim_loss(image, target.data(), W, H, 3, dL_drgb.data(), m_options.lambda_ssim);
    std::vector<float> dL_dT;
    if (m_options.lambda_t_concentrate > 0 || m_options.lambda_t_inside > 0) {
        dL_dT.assign(fwd.transmittance.size(), 0.0f);
        const double inv_n = 1.0 / double(fwd.transmittance.size());
        const double lc = m_options.lambda_t_concentrate, li = m_options.lambda_t_inside;
        for (size_t p = 0; p < dL_dT.size(); ++p) {
            const double T = fwd.transmittance[p];
            total += inv_n * (lc * T * T * (1 - T) * (1 - T) + li * T * T);
            dL_dT[p] = float(inv_n * (lc * 2 * T * (1 - T) * (1 - 2 * T) + li * 2 * T));
        }
    }

    std::vector<float> dL_ddepth;
    if (use_depth) {
        // L_d on the expected depth D / (1 - T) of pixels with a positive prior and some opacity;
        // invariant to the prior's scale and shift.
        dL_ddepth.assign(fwd.depth.size(), 0.0f);
        if (dL_dT.empty()) dL_dT.assign(fwd.transmittance.size(), 0.0f);
        const double l = m_options.lambda_depth_prior;
        total += l * loss::expected_depth_correlation_loss(fwd.depth.data(), fwd.transmittance.data(), view.depth_prior.data.data(), W,
                                                           H, m_options.depth_patch, kDepthPriorMinOpacity, dL_ddepth.data(),
                                                           dL_dT.data(), l);
    }

    std::vector<float> dL_dnormal;
    if (use_depth_normal) {
        // The median depth's normals are a fixed target: only the rendered normals move.
        const std::vector<float> target_normal = loss::normals_from_depth(fwd.median_depth.data(), view.camera);
        dL_dnormal.assign(fwd.normal.size(), 0.0f);
        const double l = m_options.lambda_depth_normal;
        total += l * loss::depth_normal_loss(fwd.normal.data(), target_normal.data(), pixels, dL_dnormal.data(), l);
    }

    std::vector<float> dL_dfeature, dL_dconfidence;
    if (use_language) total += language_loss(view_index, features, fwd.confidence.data(), dL_dfeature, dL_dconfidence);
    const ImageF& geometry = view.geometry_features;
    if (use_language && m_options.lambda_pattern > 0 && geometry.width == W && geometry.height == H && geometry.channels > 0) {
        // L_p on the map L_f sees (m_f with modulation), so its gradient takes the same way back.
        const int channels = modulate ? m_language->modulation.k : m_scene.fields.feature_dim;
        total += m_options.lambda_pattern * loss::pattern_consistency_loss(features, channels, geometry.data.data(), geometry.channels,
                                                                            nullptr, W, H, dL_dfeature.data(), m_options.lambda_pattern);
    }
    if (modulate) {
        // Back through the module: dL/dm_m and dL/dm_f become dL/dm_i and dL/dm_r for the rasterizer.
        std::vector<float> dL_dm_r(fwd.feature.size(), 0.0f), dL_dm_i(fwd.rgb.size(), 0.0f);
        m_modulation_grad.set_zero();
        m_language->modulation.backward(m_modulation_ws, dL_drgb.data(), dL_dfeature.data(), dL_dm_r.data(), dL_dm_i.data(),
                                        m_modulation_grad);
        dL_drgb = std::move(dL_dm_i);
        // The rasterized image must still look like the photo on its own.
        if (m_options.lambda_raw_rgb > 0)
            total += m_options.lambda_raw_rgb *
                     loss::mse(fwd.rgb.data(), target.data(), W, H, 3, dL_drgb.data(), m_options.lambda_raw_rgb);
        dL_dfeature = std::move(dL_dm_r);
    }

    // Gradient buffers live across iterations: fresh allocations of this size (N x 48 floats of
    // SH) cost more in page faults than the zeroing itself.
    std::vector<float>& g_density = m_grad_density;
    std::vector<float>& g_sh = m_grad_sh;
    g_density.assign(m_scene.fields.density.size(), 0.0f);
    g_sh.assign(m_scene.fields.sh.size(), 0.0f);
    raster::OutputGradients<float> dL;
    dL.rgb = dL_drgb.data();
    dL.transmittance = dL_dT.empty() ? nullptr : dL_dT.data();
    dL.target_rgb = target.data();
    dL.depth = dL_ddepth.empty() ? nullptr : dL_ddepth.data();
    dL.normal = dL_dnormal.empty() ? nullptr : dL_dnormal.data();
    raster::ParamGradients<float> grads;
    grads.density = g_density.data();
    grads.sh = g_sh.data();
    if (use_language) {
        dL.feature = dL_dfeature.data();
        dL.confidence = dL_dconfidence.data();
        m_grad_feature.assign(m_scene.fields.feature.size(), 0.0f);
        m_grad_confidence.assign(m_scene.fields.confidence.size(), 0.0f);
        grads.feature = m_grad_feature.data();
        grads.confidence = m_grad_confidence.data();
    }
    grads.priority = m_state.priority.data();
    if (supersampled) {
        if (!(settings.lambda_color_concentration > 0)) dL.target_rgb = nullptr;  // not read: not upsampled
        const raster::SupersampledGradients hi =
            raster::upsample_gradients(dL, W, H, rendered.feature_dim, render_camera.width, render_camera.height);
        raster::render_backward(m_scene.grid, params, render_camera, settings, rendered, hi.view(), grads);
    } else {
        raster::render_backward(m_scene.grid, params, render_camera, settings, rendered, dL, grads);
    }

    const double lr_scale = it > int(m_options.lr_decay_at * m_options.iterations) ? 0.1 : 1.0;
    optim::AdamSettings adam;
    if (!lifting) {
        adam.lr = m_options.lr_density * lr_scale;
        optim::adam_step(m_scene.fields.density, g_density, m_state.density, adam);
        adam.lr = m_options.lr_sh0 * lr_scale;
        optim::adam_step(m_scene.fields.sh.data(), g_sh.data(), m_scene.num_voxels(), raster::kShCoeffStride, 0, 3, m_state.sh0,
                         adam);
    }
    if (!lifting && m_scene.active_sh_degree > 0) {
        adam.lr = m_options.lr_shs * lr_scale;
        optim::adam_step(m_scene.fields.sh.data(), g_sh.data(), m_scene.num_voxels(), raster::kShCoeffStride, 3,
                         raster::kShCoeffStride, m_state.shs, adam);
    }
    if (use_language) {
        adam.lr = m_options.lr_feature * lr_scale;
        optim::adam_step(m_scene.fields.feature, m_grad_feature, m_state.feature, adam);
        adam.lr = m_options.lr_confidence * lr_scale;
        optim::adam_step(m_scene.fields.confidence, m_grad_confidence, m_state.confidence, adam);
    }
    if (modulate) {
        adam.lr = m_options.lr_modulation * lr_scale;
        const auto params = m_language->modulation.groups();
        const auto grads_m = m_modulation_grad.groups();
        for (size_t g = 0; g < size_t(FeatureModulation::kNumGroups); ++g)
            optim::adam_step(*params[g], *grads_m[g], m_state.modulation[g], adam);
    }

    return total;
}

double Trainer::supersample_factor(int it) const {
    if (!(m_options.supersample_max > 1.0) || it <= int(m_options.supersample_from * m_options.iterations)) return 1.0;
    // splitmix64 of (seed, iteration): the same factor for an iteration however the run got there.
    uint64_t z = m_options.seed * 0x9E3779B97F4A7C15ull + uint64_t(it) * 0xD1B54A32D192ED03ull;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    const double u = double(z >> 11) * 0x1.0p-53;  // [0, 1)
    return 1.0 + u * (m_options.supersample_max - 1.0);
}

Camera Trainer::render_camera(const Camera& camera, int it) const {
    // The CUDA sort key holds 65536 tiles (render_forward refuses more); a supersampled render
    // of a large photo shrinks its factor to stay within them, on both backends alike.
    constexpr size_t kMaxTiles = size_t(1) << 16;
    const auto tiles = [](const Camera& c) {
        return size_t((c.width + raster::kTileSize - 1) / raster::kTileSize) * size_t((c.height + raster::kTileSize - 1) / raster::kTileSize);
    };
    for (double f = supersample_factor(it); f > 1.0; f = std::max(1.0, f - 0.01)) {
        const Camera c = raster::supersampled_camera(camera, f);
        if (tiles(c) <= kMaxTiles) return c;
    }
    return camera;
}

double Trainer::gpu_iteration(uint32_t view_index, const raster::RenderSettings& settings, int it, double& mse) {
    sync_device();
    const double lr_scale = it > int(m_options.lr_decay_at * m_options.iterations) ? 0.1 : 1.0;
    cuda::TrainStepSettings g;
    g.render = settings;
    g.lambda_ssim = m_options.lambda_ssim;
    g.lambda_t_concentrate = m_options.lambda_t_concentrate;
    g.lambda_t_inside = m_options.lambda_t_inside;
    g.lr_density = m_options.lr_density * lr_scale;
    g.lr_sh0 = m_options.lr_sh0 * lr_scale;
    g.lr_shs = m_options.lr_shs * lr_scale;
    g.update_shs = m_scene.active_sh_degree > 0;
    const cuda::TrainStepResult r = m_gpu->step(int(view_index), render_camera(m_dataset.train[view_index].camera, it), g);
    m_host_stale = true;
    mse = r.mse;
    return r.total;
}

void Trainer::sync_host(bool with_moments) const {
    // With m_device_stale the host holds the newest state (a structure change, a checkpoint load
    // or an edit through scene()): nothing on the GPU is newer.
    if (!m_gpu || m_device_stale) return;
    if (m_host_stale) {
        m_gpu->download_params(m_scene.fields.density, m_scene.fields.sh);
        m_gpu->take_priority(m_state.priority);
        m_host_stale = false;
    }
    if (with_moments) m_gpu->download_moments(m_state.density, m_state.sh0, m_state.shs);
}

void Trainer::sync_device() {
    if (!m_gpu || !m_device_stale) return;
    const auto start = Clock::now();
    if (m_gpu_layout_changed) {
        if (m_state.priority.size() != m_scene.num_voxels()) m_state.priority.assign(m_scene.num_voxels(), 0.0);
        m_gpu->set_scene(m_scene.grid, m_scene.fields.density, m_scene.fields.sh);
        m_gpu->set_moments(m_state.density, m_state.sh0, m_state.shs);
        m_gpu_layout_changed = false;
    } else {
        m_gpu->set_params(m_scene.fields.density, m_scene.fields.sh);
    }
    m_device_stale = false;
    add_host_time("host: upload to the GPU", start);
}

bool Trainer::step(TrainProgress* progress) {
    if (m_state.iteration >= m_options.iterations) return false;
    const auto start = Clock::now();
    const uint32_t view_index = next_view();
    const int it = ++m_state.iteration;
    // Two-stage mode: RGB only first, then the language fields alone on the frozen reconstruction.
    const bool two_stage = m_options.language_stage_from > 0;
    const bool lifting = two_stage && it > int(m_options.language_stage_from * m_options.iterations);
    const bool use_language = m_language.has_value() && (!two_stage || lifting);
    raster::RenderSettings settings = render_settings();
    settings.lambda_color_concentration = m_options.lambda_color_concentration;
    settings.language_moves_geometry = m_options.language_moves_geometry;
    if (it > int(m_options.distortion_from * m_options.iterations)) {
        settings.lambda_distortion = m_options.lambda_distortion;
        settings.distortion_unit = 0.5 * m_scene.inside_extent;  // the main region's radius
    }

    double mse = 0, total = 0;
    if (m_gpu) total = gpu_iteration(view_index, settings, it, mse);
    else total = cpu_iteration(view_index, settings, use_language, lifting, it, mse);
    add_host_time("host: iteration (render, losses, backward, Adam; uploads included)", start);

    TrainProgress local;
    TrainProgress& p = progress ? *progress : local;
    p.event.clear();
    const int adapt = scaled(m_options.adapt_every);
    if (!lifting && it % adapt == 0 && it <= m_options.iterations - adapt / 2) {
        const auto adapt_start = Clock::now();
        adapt_structure(&p);
        add_host_time("host: structure change", adapt_start);
    }
    if (!lifting && it % adapt == 0 && m_scene.active_sh_degree < std::min(kMaxShDegree, m_options.sh_degree_max))
        m_scene.active_sh_degree += 1;

    m_state.elapsed_seconds += std::chrono::duration<double>(Clock::now() - start).count();
    p.iteration = it;
    p.total = m_options.iterations;
    p.loss = total;
    p.psnr = mse > 0 ? -10.0 * std::log10(mse) : 100.0;
    p.voxels = m_scene.num_voxels();
    p.elapsed_seconds = m_state.elapsed_seconds;
    p.eta_seconds = m_state.elapsed_seconds / it * (m_options.iterations - it);
    if (!m_options.checkpoint_path.empty() &&
        ((m_options.checkpoint_every > 0 && it % m_options.checkpoint_every == 0) || it == m_options.iterations)) {
        const auto save_start = Clock::now();
        save_checkpoint(m_options.checkpoint_path);
        add_host_time("host: checkpoint", save_start);
        p.event += (p.event.empty() ? "" : "; ") + std::string("checkpoint saved");
    }
    return true;
}

void Trainer::adapt_structure(TrainProgress* progress) {
    const int it = m_state.iteration, total = m_options.iterations;
    const int first = scaled(m_options.adapt_every);
    auto part_start = Clock::now();
    sync_host(false);  // the GPU's parameters and priority, when it trains
    add_host_time("host: structure change: download from the GPU", part_start);
    part_start = Clock::now();
    const size_t before = m_scene.num_voxels();
    std::string event;

    // Per-voxel max blending weight over all training views (geometry only, no colour).
    raster::RenderSettings stats = render_settings();
    stats.track_max_weight = true;
    std::vector<float> max_w(before, 0.0f);
    if (m_gpu) {
        m_gpu->max_weights(m_train_cameras, stats, max_w);
    } else {
        const raster::SceneParams<float> params = params_of(m_scene);
        for (const Camera& cam : m_train_cameras) {
            raster::RenderResult<float> r;
            raster::render_forward(m_scene.grid, params, cam, stats, 0u, r);
            for (size_t v = 0; v < before; ++v) max_w[v] = std::max(max_w[v], r.max_weight[v]);
        }
    }
    add_host_time("host: structure change: max weights", part_start);
    part_start = Clock::now();

    // Which voxels to keep, and which of those to split; then one grid rebuild does both
    // (restructure_voxels: the same as pruning, then subdividing the pruned grid).
    std::vector<uint8_t> keep(before, 1);
    size_t kept = before;
    if (it <= int(m_options.prune_until * total)) {
        const double span = std::max(1.0, m_options.prune_until * total - first);
        const double f = std::clamp((it - first) / span, 0.0, 1.0);
        const double thr = m_options.prune_threshold_start + f * (m_options.prune_threshold_end - m_options.prune_threshold_start);
        size_t above = 0;
        for (size_t v = 0; v < before; ++v) above += keep[v] = max_w[v] >= thr;
        if (above == 0) {
            // Nothing has become opaque enough yet (very short runs): keep everything.
            std::fill(keep.begin(), keep.end(), uint8_t(1));
            event += "pruning skipped (no voxel above the threshold yet)";
        } else if (above < before) {
            kept = above;
            event += fmt::format("pruned {} voxels (max weight < {:.2g})", before - kept, thr);
        }
    }
    add_host_time("host: structure change: prune mask", part_start);
    part_start = Clock::now();

    std::vector<uint8_t> split;
    size_t splits = 0;
    if (it <= int(m_options.subdivide_until * total) && kept < m_options.max_voxels) {
        const std::vector<float> footprint = max_screen_footprint(m_scene.grid, m_train_cameras, stats.near_plane, &keep);
        std::vector<size_t> candidates;
        for (size_t v = 0; v < before; ++v)
            if (keep[v] && m_scene.grid.levels[v] < kMaxLevel && 0.5 * footprint[v] > m_options.subdivide_min_pixels)
                candidates.push_back(v);
        const bool split_all = m_options.subdivide_all_first && it == first;
        if (!split_all) {
            // Top subdivide_fraction of the kept voxels by priority, among the valid ones.
            const size_t want = size_t(std::ceil(m_options.subdivide_fraction * double(kept)));
            std::sort(candidates.begin(), candidates.end(),
                      [&](size_t a, size_t b) { return m_state.priority[a] > m_state.priority[b]; });
            size_t take = std::min(want, candidates.size());
            while (take > 0 && m_state.priority[candidates[take - 1]] <= 0) --take;
            candidates.resize(take);
        }
        const size_t cap = (m_options.max_voxels - kept) / 7;
        if (candidates.size() > cap) candidates.resize(cap);
        if (!candidates.empty()) {
            split.assign(before, 0);
            for (size_t v : candidates) split[v] = 1;
            splits = candidates.size();
            event += fmt::format("{}subdivided {} voxels", event.empty() ? "" : ", ", splits);
        }
    }
    add_host_time("host: structure change: subdivide choice", part_start);
    part_start = Clock::now();
    if (kept < before || splits > 0) restructure_voxels(m_scene, kept < before ? &keep : nullptr, splits ? &split : nullptr);
    add_host_time("host: structure change: grid rebuild", part_start);
    m_state.priority.assign(m_scene.num_voxels(), 0.0);
    // The parameter layout changed: restart Adam's moments (as SVRaster does).
    m_state.density.reset(0);
    m_state.sh0.reset(0);
    m_state.shs.reset(0);
    m_state.feature.reset(0);
    m_state.confidence.reset(0);
    m_device_stale = m_gpu_layout_changed = true;
    if (progress && !event.empty()) progress->event = fmt::format("{} -> {} voxels", event, m_scene.num_voxels());
}

void Trainer::run(const TrainCallback& callback) {
    TrainProgress p;
    while (step(&p)) {
        const bool report = !p.event.empty() || p.iteration % std::max(1, m_options.log_every) == 0 ||
                            p.iteration == m_options.iterations;
        if (report && callback && !callback(p)) throw Error(Status::cancelled, "training cancelled by the progress callback");
    }
}

EvalResult evaluate_views(const VoxelScene& scene, const std::vector<View>& views, const raster::RenderSettings& settings,
                          double supersample) {
    return evaluate_renders(views, [&](const Camera& camera) { return render_rgb(scene, camera, settings); }, supersample);
}

EvalResult evaluate_renders(const std::vector<View>& views, const std::function<ImageF(const Camera&)>& render,
                            double supersample) {
    if (!(supersample >= 1.0 && supersample <= 8.0))
        throw Error(Status::invalid_argument, fmt::format("evaluate: supersample {} is outside [1, 8]", supersample));
    EvalResult out;
    if (views.empty()) return out;
    const auto start = Clock::now();
    for (const View& v : views) {
        const Camera& cam = v.camera;
        const ImageF rendered =
            supersample == 1.0 ? render(cam) : resize_area(render(raster::supersampled_camera(cam, supersample)), cam.width, cam.height);
        const ImageF target = to_image_float(v.image);
        out.psnr += loss::psnr(rendered, target);
        out.ssim += loss::ssim(rendered, target);
        out.views += 1;
    }
    out.psnr /= out.views;
    out.ssim /= out.views;
    out.seconds_per_view = std::chrono::duration<double>(Clock::now() - start).count() / out.views;
    return out;
}

}  // namespace langsvr
