// SPDX-License-Identifier: Apache-2.0
// Training a scene from a dataset.
#include <fmt/format.h>
#include <fmt/ranges.h>

#include <filesystem>
#include <string_view>

#include "capi_internal.h"
#include "langsvr/train/data_source.h"
#include "langsvr/train/train_options_io.h"
#include "langsvr/train/trainer.h"
#include "langsvr/util/files.h"

using namespace langsvr;

namespace {

constexpr size_t kTrainOptionsV1 = sizeof(langsvr_train_options);

langsvr_train_options default_train_options_c() {
    langsvr_train_options o{};
    o.struct_size = sizeof o;
    o.iterations = 20000;
    o.seed = 1;
    o.feature_dim = -1;
    o.downscale = 1;
    o.synth_views = 24;
    o.synth_width = 128;
    o.synth_height = 128;
    o.progress_every = 100;
    return o;
}

/// Calls the caller's progress function; a non-zero return cancels.
struct ProgressBridge {
    langsvr_progress_fn fn = nullptr;
    void* payload = nullptr;
    bool report(const char* stage, const TrainProgress& p) const {
        if (!fn) return true;
        langsvr_progress c{};
        c.struct_size = sizeof c;
        c.stage = stage;
        c.iteration = p.iteration;
        c.total = p.total;
        c.loss = p.loss;
        c.psnr = p.psnr;
        c.voxels = p.voxels;
        c.elapsed_seconds = p.elapsed_seconds;
        c.eta_seconds = p.eta_seconds;
        c.event = p.event.c_str();
        return fn(payload, &c) == 0;
    }
};

}  // namespace

extern "C" {

LANGSVR_API langsvr_status langsvr_train_options_init(langsvr_train_options* options, uint32_t struct_size) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(options, "options is NULL");
    capi::init_versioned(options, struct_size, kTrainOptionsV1, default_train_options_c(), "langsvr_train_options_init");
    return LANGSVR_OK;
    LANGSVR_API_END(nullptr)
}

LANGSVR_API langsvr_status langsvr_train(langsvr_scene** out, langsvr_context* context, const char* dataset_utf8,
                                         const langsvr_train_options* options) {
    LANGSVR_API_BEGIN
    LANGSVR_CHECK_ARG(out, "out is NULL");
    *out = nullptr;
    LANGSVR_CHECK_ARG(context, "context is NULL");
    LANGSVR_CHECK_ARG(dataset_utf8, "dataset is NULL");
    langsvr_train_options o = default_train_options_c();
    if (options) capi::copy_versioned(options, options->struct_size, kTrainOptionsV1, o, "langsvr_train_options");
    LANGSVR_CHECK_ARG(o.iterations >= 1, "iterations must be >= 1");
    LANGSVR_CHECK_ARG(o.downscale >= 1 && o.max_width >= 0, "downscale must be >= 1 and max_width >= 0");
    LANGSVR_CHECK_ARG(o.synth_views >= 2 && o.synth_width >= 8 && o.synth_height >= 8, "the procedural scene needs >= 2 views of >= 8x8 pixels");
    LANGSVR_CHECK_ARG(o.feature_dim >= -1 && o.feature_dim <= 512, "feature_dim must be -1 (automatic) or 0..512");
    LANGSVR_CHECK_ARG(o.num_overrides == 0 || o.overrides, "overrides is NULL but num_overrides > 0");
    const ProgressBridge bridge{o.progress_fn, o.progress_payload};

    DataSourceOptions dso;
    dso.files.downscale = o.downscale;
    dso.files.max_width = o.max_width;
    dso.synth_views = o.synth_views;
    dso.synth_width = o.synth_width;
    dso.synth_height = o.synth_height;
    bool cancelled = false;
    const Dataset data = open_dataset(dataset_utf8, dso, [&](size_t done, size_t total) {
        TrainProgress p;
        p.iteration = int(done);
        p.total = int(total);
        if (!cancelled && !bridge.report("loading", p)) cancelled = true;
    });
    if (cancelled) return capi::fail(LANGSVR_ERROR_CANCELLED, "langsvr_train: cancelled by the progress callback while loading", context);

    TrainOptions t = default_train_options(data, o.iterations);
    t.seed = o.seed;
    if (o.feature_dim >= 0) t.feature_dim = o.feature_dim;
    if (o.checkpoint_path) {
        t.checkpoint_path = o.checkpoint_path;
        t.checkpoint_every = o.checkpoint_every;
        remove_stale_temp_files(t.checkpoint_path);  // left by a run killed while writing it
    }
    t.log_every = std::max(1, o.progress_every);
    if (context->backend == LANGSVR_BACKEND_CUDA) {
        t.backend = "cuda";
        t.cuda_device = context->cuda_device;
    }
    // Overrides come last, so they win over the struct's fields (a changed "iterations" keeps
    // the preset's learning rates of o.iterations).
    bool backend_overridden = false;
    for (uint32_t i = 0; i < o.num_overrides; ++i) {
        LANGSVR_CHECK_ARG(o.overrides[i], fmt::format("overrides[{}] is NULL", i));
        set_train_option(t, o.overrides[i]);
        backend_overridden |= std::string_view(o.overrides[i]).starts_with("backend=");
    }
    // The CUDA trainer trains the RGB path only. A context that chose the GPU by itself (AUTO)
    // trains anything else on the CPU and says so; one told to use CUDA fails in the Trainer,
    // naming the options.
    if (t.backend == "cuda" && !context->backend_asked && !backend_overridden) {
        const std::vector<std::string> gaps = cuda_training_gaps(data, t);
        if (!gaps.empty()) {
            t.backend = "cpu";
            if (context->log_fn) {
                const std::string msg = fmt::format("langsvr_train: training on the CPU: the CUDA trainer does not train {}",
                                                    fmt::join(gaps, ", "));
                context->log_fn(context->log_payload, LANGSVR_LOG_WARNING, msg.c_str());
            }
        }
    }
    Trainer trainer(data, t);
    if (o.resume && o.checkpoint_path && std::filesystem::exists(o.checkpoint_path)) trainer.load_checkpoint(o.checkpoint_path);
    trainer.run([&](const TrainProgress& p) { return bridge.report("training", p); });

    auto s = std::make_unique<langsvr_scene>();
    s->scene = trainer.export_scene();
    langsvr_context_retain(context);
    s->context = context;
    *out = s.release();
    return LANGSVR_OK;
    LANGSVR_API_END(context)
}

}  // extern "C"
