// SPDX-License-Identifier: Apache-2.0
/// @file trainer.h
/// @brief Training a sparse-voxel scene from posed images (the SVRaster schedule, scalable).
///
/// Schedule (defaults are SVRaster's 20k-iteration schedule; every milestone scales with
/// `iterations / 20000`, so short CPU runs keep the same shape):
///  - one random training view per iteration, epoch-shuffled, deterministic for the seed;
///  - loss: MSE + 0.02 (1 - SSIM), plus optional transmittance regularizers;
///  - Adam (beta 0.1, 0.99; eps 1e-15) on three groups: corner density (lr 0.025), SH DC (0.01)
///    and higher SH (0.00025); all learning rates x0.1 at 95% of the run;
///  - every `adapt_every` iterations from then on: prune voxels whose max blending weight over
///    all training views is below a threshold rising linearly 1e-4 -> 0.05 (until 90%), then
///    subdivide the top 5% by accumulated |dL/dalpha * alpha| among voxels whose children would
///    still cover more than `subdivide_min_pixels` pixels in some view (until 75%, at most
///    `max_voxels`); Adam moments and the priority are reset at every adapt step (as SVRaster does);
///  - SH degree starts at `sh_degree_start` and grows by one every `adapt_every` iterations.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include "langsvr/dataset.h"
#include "langsvr/grid/voxel_scene.h"
#include "langsvr/optim/adam.h"
#include "langsvr/render/rasterizer.h"
#include "langsvr/render/scene_render.h"
#include "langsvr/scene.h"
#include "langsvr/util/stage_time.h"

namespace langsvr {

namespace cuda {
class CudaTrainStep;
}

struct TrainOptions {
    int iterations = 20000;
    /// "cpu" or "cuda": where the iterations run. The CUDA trainer keeps the scene, gradients,
    /// Adam moments and training images on the GPU and trains the RGB path (no language, depth
    /// prior or depth-normal terms: Error(unsupported) at construction); docs/cuda.md#training.
    std::string backend = "cpu";
    int cuda_device = 0;  ///< the GPU of backend "cuda"
    uint64_t seed = 1;
    // Initialization
    int init_level = 6;            ///< inside block of (2^init_level)^3 voxels
    int background_levels = -1;    ///< -1: 5 for unbounded datasets, 0 for bounded
    double bounds_scale = 1.0;     ///< scales the dataset's suggested bounds
    /// Language latent channels per LangSplat level (k; LangSVR uses 32). 0: RGB only. With k > 0
    /// and language features on the training views, the feature and confidence fields are
    /// distilled jointly with the image (L_f and L_c of language_losses.h).
    int feature_dim = 0;
    std::string language_levels = "m";  ///< levels to distill, comma separated: any of s, m, l
    double lambda_feature = 0.1;        ///< weight of L_f
    double lambda_confidence = 1.0;     ///< weight of L_c
    double lr_feature = 0.01;
    double lr_confidence = 0.01;
    /// LangSVR's feature modulation (language/feature_modulation.h) with language on: the image
    /// loss sees m_m = alpha * m_i + beta from a small conv net over (m_f, m_i), and L_f sees
    /// m_f = softmax(m_r E1) E2 instead of the rendered latent m_r. Needs a single language level.
    /// Off by default: at these settings it slows the language fit (docs/language.md).
    bool modulation = false;
    double lr_modulation = 0.01;  ///< Adam rate of all its parameter groups
    /// How the module's softmax embedding starts: "prototypes" (E2 = farthest-point samples of
    /// the encoded training targets, E1 their sharpened transpose: m_f starts as a soft
    /// nearest-target lookup, FeatureModulation::init_embedding_prototypes) or "random" (small
    /// random E1, E2: a near-uniform softmax whose m_f barely depends on m_r at first).
    std::string modulation_init = "prototypes";
    /// With modulation: weight of an extra MSE on the rasterized image m_i itself. Without it
    /// the module's shift can paint the image from the features and nothing holds m_i (and the
    /// geometry) to the photos (docs/benchmarks.md, language ablation). 0: m_m alone, as in LangSVR.
    double lambda_raw_rgb = 1.0;
    /// The 512 -> k feature codec fitted to the training rows before the scene
    /// (docs/language.md): "pca" (uncentred PCA) or "autoencoder" (language/autoencoder.h:
    /// six linear layers each way, trained with Adam; seeded by `seed`).
    std::string codec = "pca";
    /// Autoencoder only: the encoder's hidden widths between 512 and k (the decoder mirrors them),
    /// the cap on Adam steps and the epochs, batch size, learning rate and held-out share of rows
    /// (AutoencoderOptions).
    std::string codec_hidden = "256,256,128,128,64";
    int codec_max_steps = 600;
    int codec_epochs = 100;
    int codec_batch_size = 256;
    double codec_lr = 1e-3;
    double codec_heldout_fraction = 0.1;
    /// CLIP text model file (docs/clip.md) for datasets whose features are CLIP's: the scene then
    /// stores the canonical negatives, so it answers queries by embedding without the model.
    std::string clip_model_path;
    /// Let L_f and L_c move the densities too. Off by default: with noisy, partly inconsistent
    /// 2D masks it cost 4.3 dB held-out PSNR on the procedural room (docs/benchmarks.md).
    bool language_moves_geometry = false;
    /// 0 (LangSVR): language is distilled jointly with RGB from the first iteration, in one stage.
    /// In (0, 1): the two-stage baseline of "features lifted after reconstruction": RGB only
    /// until this fraction of the run, then only the language fields (feature, confidence,
    /// modulation) train, on frozen geometry and colour (no density or SH steps, no structure
    /// changes).
    double language_stage_from = 0;
    // Learning rates (Adam)
    double lr_density = 0.025;
    double lr_sh0 = 0.01;
    double lr_shs = 0.00025;
    double lr_decay_at = 0.95;     ///< fraction of the run where all rates drop x0.1
    /// Supersampled training (SVRaster's ss): after supersample_from of the run each iteration
    /// renders its view at a factor drawn uniformly from [1, supersample_max], and the losses
    /// see the render box-averaged back to the photo's size (render/supersample.h). 1: off;
    /// 0 (default): 1.5 with backend "cuda" (lego-400 +1.7 dB held-out, docs/benchmarks.md), 1 on
    /// the CPU (where it would cost ~1.6x the time). The Trainer's options() hold the value used.
    double supersample_max = 0.0;
    double supersample_from = 0.05;
    // Loss weights
    double lambda_ssim = 0.02;
    double lambda_t_concentrate = 0;  ///< mean(T^2 (1-T)^2): pushes pixels to fully on/off (objects on a background)
    double lambda_t_inside = 0;       ///< mean(T^2): no see-through pixels (enclosed or real scenes)
    double lambda_distortion = 0.1;   ///< Mip-NeRF 360 distortion (gradient only), from distortion_from
    double distortion_from = 0.5;     ///< fraction of the run
    double lambda_color_concentration = 0.01;  ///< pulls voxel colours towards the pixels they cover
    /// Weight of the depth-correlation loss 1 - Pearson(expected depth D / (1 - T), prior) on views
    /// that carry a depth prior, over pixels with opacity >= 0.1 (loss::expected_depth_correlation_loss;
    /// LangSVR's L_d uses 0.01); 0 turns it off.
    double lambda_depth_prior = 0;
    /// > 0: the depth correlation is computed per depth_patch x depth_patch tile and averaged
    /// (loss::patch_depth_correlation_loss); 0: over the whole image.
    int depth_patch = 0;
    /// Weight of the pattern-consistency loss L_p (LangSVR uses 1) on views that carry geometry
    /// features: the neighbour similarities of the language features (m_f with modulation) are
    /// pulled towards those of the geometry features (loss::pattern_consistency_loss). 0: off.
    double lambda_pattern = 0;
    /// Weight of the depth-normal consistency regularizer (SVRaster's normal / median-depth term,
    /// 0.001 in its mesh configs): rendered normals are pulled towards the normals of the rendered
    /// median depth (loss::depth_normal_loss), from depth_normal_from on. 0: off.
    double lambda_depth_normal = 0;
    double depth_normal_from = 0.15;  ///< fraction of the run (SVRaster: 3k of 20k)
    // Adaptive structure
    int adapt_every = 1000;        ///< in the 20k schedule; scaled
    double prune_until = 0.9;      ///< fraction of the run
    double subdivide_until = 0.75;
    double prune_threshold_start = 1e-4, prune_threshold_end = 0.05;
    double subdivide_fraction = 0.05;
    double subdivide_min_pixels = 1.0;  ///< children must cover more pixels than this in some view
    bool subdivide_all_first = false;   ///< at the first adapt step split every voxel that may be split (size, max_voxels)
    size_t max_voxels = 10'000'000;
    /// Memory the run may use, in bytes: the trainer refuses to start (Error out_of_memory) when
    /// training_memory_estimate() at max_voxels exceeds it, rather than running out of memory
    /// hours later. 0: 90% of the memory available when the trainer is made (util/system_info.h;
    /// no check where that is unknown). A huge value turns the check off.
    uint64_t memory_budget_bytes = 0;
    int sh_degree_start = 3;
    int sh_degree_max = 3;         ///< cap (view-independent scenes need 0 or 1; fewer parameters to overfit)
    raster::RenderSettings render;  ///< background and sampling; sh_degree is driven by the schedule
    // Output
    int log_every = 100;
    std::string checkpoint_path;   ///< empty: no checkpoints
    int checkpoint_every = 0;      ///< iterations between checkpoints (0: only at the end)
};

/// What the progress callback sees.
struct TrainProgress {
    int iteration = 0, total = 0;
    double loss = 0, psnr = 0;     ///< of the current view (PSNR from its MSE)
    size_t voxels = 0;
    double elapsed_seconds = 0, eta_seconds = 0;
    std::string event;             ///< non-empty for structure changes, checkpoints, resume
};
/// Return false to cancel (the trainer stops with Error(cancelled) after saving nothing).
using TrainCallback = std::function<bool(const TrainProgress&)>;

/// Optimizer state and schedule position: everything a killed run needs to resume exactly.
struct TrainState {
    int iteration = 0;
    std::vector<uint32_t> view_order;   ///< current epoch's permutation
    uint64_t rng_state = 0;
    optim::AdamState density, sh0, shs, feature, confidence;
    std::vector<optim::AdamState> modulation;  ///< one per FeatureModulation group, or empty
    std::vector<double> priority;       ///< [N] accumulated subdivision priority
    double elapsed_seconds = 0;
};

/// What a CPU training run holds in memory beyond the dataset, as a function of the voxel count
/// N: N x per_voxel + fixed. An estimate from the sizes of the arrays the trainer and the CPU
/// rasterizer keep (grid, corner densities, parameters, their gradients and Adam moments, the
/// per-thread gradient accumulators of the backward pass, the copy a subdivision makes) and the
/// per-pixel buffers of the largest view; docs/training.md#memory says how close it comes.
struct TrainingMemoryEstimate {
    uint64_t per_voxel = 0;
    uint64_t fixed = 0;
    uint64_t bytes(size_t voxels) const { return per_voxel * voxels + fixed; }
};
/// `feature_channels` is the trained feature width (levels x k, 0 for RGB only), `threads` the
/// CPU threads, `largest_view_pixels` the biggest training image.
TrainingMemoryEstimate training_memory_estimate(int feature_channels, int threads, size_t largest_view_pixels);

class Trainer {
public:
    /// Initializes the grid from the dataset's bounds and training cameras. Throws Error on bad
    /// options or an empty dataset, and Error(out_of_memory) when the run could outgrow
    /// memory_budget_bytes. The dataset must outlive the trainer.
    Trainer(const Dataset& dataset, const TrainOptions& options);

    /// Runs until `options.iterations`, reporting every log_every iterations and at events.
    void run(const TrainCallback& callback = {});
    /// One iteration; returns false when training is complete.
    bool step(TrainProgress* progress = nullptr);

    ~Trainer();
    Trainer(const Trainer&) = delete;
    Trainer& operator=(const Trainer&) = delete;

    /// The scene being trained. With the CUDA backend the GPU holds the newest parameters: both
    /// accessors download them first (a copy of density and SH). The non-const one also takes the
    /// Adam moments, and uploads the whole scene (any change to it, the grid included) before the
    /// next iteration: read through the const one (std::as_const) where nothing changes.
    const VoxelScene& scene() const {
        sync_host(false);
        return m_scene;
    }
    VoxelScene& scene() {
        sync_host(true);
        m_device_stale = m_gpu_layout_changed = m_gpu != nullptr;
        return m_scene;
    }
    /// Optimizer state and schedule position (with the CUDA backend downloaded first).
    const TrainState& state() const {
        sync_host(true);
        return m_state;
    }
    /// Where training time goes, for benchmarks: with profiling on, the host wall time of each
    /// iteration's parts (the iteration, structure changes and their parts, uploads, checkpoints)
    /// and with the CUDA backend the GPU time of each stage. Stages named "host: ..." are host wall
    /// time, "gpu: ..." GPU time from CUDA events. Adds no synchronization per iteration (the GPU
    /// timer waits once per 128 events). Off by default.
    void set_profiling(bool on);
    std::vector<StageTime> stage_times() const;

    /// "CPU, N threads" or "CUDA: <device>".
    std::string backend_description() const;
    const TrainOptions& options() const { return m_options; }
    raster::RenderSettings render_settings() const;
    /// The language model being trained (codec fitted to the training rows, levels, text
    /// encoder), or nothing for an RGB-only run.
    const std::optional<SceneLanguage>& language() const { return m_language; }
    /// How the codec fit went (kind, rows, seconds, reconstruction cosines); nullopt without language.
    const std::optional<CodecFitReport>& codec_fit() const { return m_codec_fit; }
    /// The scene with its language model, the dataset's cameras and metadata (source, training
    /// options, iterations done, library version, creation time), ready for write_scene_file.
    Scene export_scene() const;

    /// Writes a checkpoint (scene + TrainState) atomically.
    void save_checkpoint(const std::string& path) const;
    /// Restores a checkpoint written by save_checkpoint for the same dataset and options.
    /// Throws Error(format_error) naming the file if it is corrupt, Error(invalid_argument) if it
    /// was written for another dataset or other options.
    void load_checkpoint(const std::string& path);

private:
    int scaled(double iterations_in_20k) const;
    void setup_language();
    /// Throws Error(out_of_memory) when training_memory_estimate at max_voxels exceeds the budget.
    void check_memory_budget(int feature_channels) const;
    /// Adds the language terms of one view to the loss; returns their weighted sum.
    /// `feature` is [pixels, levels x k]: the rendered latents, or m_f with modulation.
    double language_loss(size_t view_index, const float* feature, const float* confidence, std::vector<float>& dL_dfeature,
                         std::vector<float>& dL_dconfidence);
    void adapt_structure(TrainProgress* progress);
    uint32_t next_view();
    /// The supersampling factor of iteration it (1 when off): a hash of the seed and the
    /// iteration, so resumed runs draw the same factors.
    double supersample_factor(int it) const;
    /// The camera iteration it renders `camera` with: supersampled by supersample_factor(it),
    /// less where the render would exceed the CUDA rasterizer's tile limit.
    Camera render_camera(const Camera& camera, int it) const;
    /// One iteration's losses, backward pass and Adam steps; return the loss, set mse.
    double cpu_iteration(uint32_t view_index, const raster::RenderSettings& settings, bool use_language, bool lifting, int it,
                         double& mse);
    double gpu_iteration(uint32_t view_index, const raster::RenderSettings& settings, int it, double& mse);
    void setup_gpu();
    /// CUDA backend: copy the GPU's parameters and priority (and with_moments the Adam moments)
    /// into m_scene / m_state; upload m_scene (and m_state's moments) when they changed here.
    void sync_host(bool with_moments) const;
    void sync_device();
    /// Adds the time since `start` to host stage `name` (profiling only).
    void add_host_time(const char* name, std::chrono::steady_clock::time_point start);

    const Dataset& m_dataset;
    TrainOptions m_options;
    // mutable: with the CUDA backend the device holds the newest parameters, moments and
    // priority, and const accessors (scene(), save_checkpoint) refresh these copies first.
    mutable VoxelScene m_scene;
    mutable TrainState m_state;
    std::vector<Camera> m_train_cameras;
    std::vector<float> m_grad_density, m_grad_sh, m_grad_feature, m_grad_confidence;  ///< reused every step
    std::optional<SceneLanguage> m_language;
    std::optional<CodecFitReport> m_codec_fit;
    FeatureModulation m_modulation_grad;           ///< gradients, same shape as m_language->modulation
    FeatureModulation::Workspace m_modulation_ws;  ///< reused every step
    /// Per training view: its feature rows encoded to the latent, [rows, k].
    std::vector<std::vector<float>> m_view_latents;
    std::unique_ptr<cuda::CudaTrainStep> m_gpu;  ///< the CUDA backend, or null
    mutable bool m_host_stale = false;  ///< the GPU holds newer parameters than m_scene
    bool m_device_stale = false;        ///< m_scene changed on the host: upload before the next iteration
    bool m_gpu_layout_changed = false;  ///< ... with a new grid (set_scene rather than set_params)
    bool m_profiling = false;
    std::vector<StageTime> m_host_stages;
};

/// Why the CUDA trainer cannot train `options` on `dataset` (the options it lacks, named), or
/// empty when it can: the RGB path only, no language features, depth prior or depth-normal term.
std::vector<std::string> cuda_training_gaps(const Dataset& dataset, const TrainOptions& options);

/// Reads only the scene stored in a training checkpoint (for rendering and evaluation).
VoxelScene read_checkpoint_scene(const std::string& path);

/// PSNR/SSIM over the dataset's held-out views.
struct EvalResult {
    double psnr = 0, ssim = 0;
    int views = 0;
    double seconds_per_view = 0;
};
/// `supersample` > 1 renders each view at that multiple of its size and area-averages the render
/// back to it before comparing (SVRaster's test protocol uses 1.5); 1 compares the render itself.
EvalResult evaluate_views(const VoxelScene& scene, const std::vector<View>& views, const raster::RenderSettings& settings,
                          double supersample = 1.0);
/// The same metrics for images made by `render` (a camera -> RGB in [0,1]), e.g. GPU renders.
EvalResult evaluate_renders(const std::vector<View>& views, const std::function<ImageF(const Camera&)>& render,
                            double supersample = 1.0);

}  // namespace langsvr
