// SPDX-License-Identifier: Apache-2.0
// make_synth_scene: cameras, per-view priors and features, evaluation labels.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <mutex>

#include "langsvr/common.h"
#include "langsvr/synth/lexicon_encoder.h"
#include "langsvr/synth/procedural_scene.h"
#include "langsvr/synth/random.h"
#include "langsvr/util/parallel.h"

namespace langsvr::synth {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr int kMinMaskPixels = 4;    // smaller masks would be dropped by SAM's clean-up
constexpr int kMinEvalPixels = 20;   // objects with fewer visible pixels get no eval label
constexpr int kPosFunctions = 8;     // smooth position functions in the geometry features
constexpr int kInstanceEmbed = 8;    // per-instance embedding size in the geometry features

void validate(const SynthOptions& o) {
    auto bad = [](const std::string& m) { throw Error(Status::invalid_argument, "make_synth_scene: " + m); };
    if (o.num_views < 1) bad(fmt::format("num_views must be >= 1 (got {})", o.num_views));
    if (o.num_eval_views < 0) bad(fmt::format("num_eval_views must be >= 0 (got {})", o.num_eval_views));
    if (!(o.image_text_similarity > 0 && o.image_text_similarity <= 1))
        bad(fmt::format("image_text_similarity must be in (0, 1] (got {})", o.image_text_similarity));
    if (o.eval_width < 0 || o.eval_height < 0 || o.eval_width > 8192 || o.eval_height > 8192)
        bad(fmt::format("evaluation view size {}x{} not in [0, 8192]", o.eval_width, o.eval_height));
    if (o.width < 8 || o.height < 8 || o.width > 8192 || o.height > 8192)
        bad(fmt::format("image size {}x{} not in [8, 8192]", o.width, o.height));
    if (o.geometry_feature_dim < 0 || o.geometry_feature_dim > 1024)
        bad(fmt::format("geometry_feature_dim {} not in [0, 1024]", o.geometry_feature_dim));
    if (!(o.feature_noise >= 0) || !std::isfinite(o.feature_noise)) bad("feature_noise must be finite and >= 0");
    if (!(o.inconsistent_mask_fraction >= 0 && o.inconsistent_mask_fraction <= 1))
        bad("inconsistent_mask_fraction must be in [0, 1]");
    if (!(o.depth_prior_noise >= 0) || !std::isfinite(o.depth_prior_noise)) bad("depth_prior_noise must be finite and >= 0");
    if (o.test_every < 0) bad(fmt::format("test_every must be >= 0 (got {})", o.test_every));
    if (!(o.fov_x_degrees > 10 && o.fov_x_degrees < 150)) bad("fov_x_degrees must be in (10, 150)");
    if (!(o.camera_arc_degrees > 0 && o.camera_arc_degrees <= 360)) bad("camera_arc_degrees must be in (0, 360]");
    if (o.supersample < 1 || o.supersample > 8) bad(fmt::format("supersample {} not in [1, 8]", o.supersample));
}

// The fixed random projection behind the geometry features (same for every view: the features
// of a surface point do not depend on the camera, like a foundation model's would roughly).
struct GeometryProjection {
    int dim = 0;
    std::vector<Vec3d> freq;    // kPosFunctions wave vectors
    std::vector<double> phase;  // kPosFunctions phases
    std::vector<float> embed;   // [num_instances, kInstanceEmbed]
    std::vector<float> weight;  // [dim, inputs]
    std::vector<float> bias;    // [dim]
    static constexpr int inputs = 3 + kPosFunctions + kInstanceEmbed;
};

GeometryProjection make_projection(uint64_t seed, int dim, int num_instances) {
    GeometryProjection g;
    g.dim = dim;
    Rng rng(derive_seed(seed, "geometry_features"));
    for (int j = 0; j < kPosFunctions; ++j) {
        const Vec3d dir = normalized(Vec3d{rng.gaussian(), rng.gaussian(), rng.gaussian()});
        g.freq.push_back(dir * rng.uniform(1.5, 4.0));  // rad/m: smooth at the scale of objects
        g.phase.push_back(rng.uniform(0, 2 * kPi));
    }
    for (int i = 0; i < num_instances * kInstanceEmbed; ++i) g.embed.push_back(float(rng.gaussian()));
    const double wscale = 1.6 / std::sqrt(double(GeometryProjection::inputs));
    for (int i = 0; i < dim * GeometryProjection::inputs; ++i) g.weight.push_back(float(wscale * rng.gaussian()));
    for (int i = 0; i < dim; ++i) g.bias.push_back(float(0.2 * rng.gaussian()));
    return g;
}

// Smooth tanh-like squashing (Pade approximant, exact value and slope at |x| = 3): libm's tanhf
// dominated the whole build.
inline float soft_tanh(float x) {
    if (x >= 3.0f) return 1.0f;
    if (x <= -3.0f) return -1.0f;
    const float x2 = x * x;
    return std::clamp(x * (27.0f + x2) / (27.0f + 9.0f * x2), -1.0f, 1.0f);  // rounding may pass 1
}

ImageF geometry_features(const GeometryProjection& g, const Camera& cam, const SynthGroundTruth& t) {
    const int w = cam.width, h = cam.height;
    ImageF out(w, h, g.dim, 0.0f);
    if (g.dim == 0) return out;
    for (int y = 0; y < h; ++y) {
        float in[GeometryProjection::inputs];
        for (int x = 0; x < w; ++x) {
            const int id = t.instance.at(x, y, 0);
            if (id < 0) continue;
            const Vec3d p = cam.position + cam.to_world_direction(cam.camera_direction(x + 0.5, y + 0.5)) * double(t.depth.at(x, y, 0));
            for (int c = 0; c < 3; ++c) in[c] = t.normal.at(x, y, c);
            for (int j = 0; j < kPosFunctions; ++j) in[3 + j] = float(std::sin(dot(g.freq[size_t(j)], p) + g.phase[size_t(j)]));
            for (int j = 0; j < kInstanceEmbed; ++j) in[3 + kPosFunctions + j] = g.embed[size_t(id) * kInstanceEmbed + size_t(j)];
            for (int c = 0; c < g.dim; ++c) {
                const float* wr = &g.weight[size_t(c) * GeometryProjection::inputs];
                float s = g.bias[size_t(c)];
                for (int k = 0; k < GeometryProjection::inputs; ++k) s += wr[k] * in[k];
                out.at(x, y, c) = soft_tanh(s);
            }
        }
    }
    return out;
}

ImageF depth_prior(const SynthGroundTruth& t, float noise, uint64_t seed) {
    // Affine-ambiguous like a monocular estimator: unknown per-view scale and shift, plus noise.
    Rng rng(seed);
    const double a = rng.uniform(0.5, 2.0), b = rng.uniform(-0.5, 0.5);
    ImageF out(t.depth.width, t.depth.height, 1);
    for (size_t i = 0; i < out.data.size(); ++i)
        out.data[i] = float(a * t.depth.data[i] + b + noise * rng.gaussian());
    return out;
}

// Views are built concurrently; encoding is pure, so sharing the cache keeps results identical.
class EncoderCache {
public:
    explicit EncoderCache(const LexiconTextEncoder& e) : m_enc(e) {}
    std::vector<float> get(const std::string& text) {
        {
            std::lock_guard<std::mutex> lock(m_mutex);
            const auto it = m_cache.find(text);
            if (it != m_cache.end()) return it->second;
        }
        auto v = m_enc.encode(text);
        std::lock_guard<std::mutex> lock(m_mutex);
        return m_cache.emplace(text, std::move(v)).first->second;
    }
    int dim() const { return m_enc.dim(); }

private:
    const LexiconTextEncoder& m_enc;
    std::map<std::string, std::vector<float>> m_cache;
    std::mutex m_mutex;
};

// LangSplat-layout features for one view; fills truth.masks (one entry per row).
LanguageFeatures language_features(const ProceduralScene& scene, SynthGroundTruth& truth, const SynthOptions& opt,
                                   const std::vector<std::string>& vocabulary, EncoderCache& enc, uint64_t seed) {
    const auto& objs = scene.objects();
    const int w = truth.instance.width, h = truth.instance.height, dim = enc.dim();
    Rng rng(seed);
    LanguageFeatures lf;
    lf.dim = dim;
    lf.levels.assign(4, ImageT<int32_t>(w, h, 1, -1));
    truth.masks.clear();

    // Mask keys per level: s = (instance, part), m = instance, l = group.
    auto key_of = [&](int level, int id, int part) -> int64_t {
        if (level == 1) return int64_t(id) * 1024 + part;
        if (level == 2) return id;
        return objs[size_t(id)].group_id;
    };
    struct MaskRows {
        std::vector<int64_t> keys;
        std::map<int64_t, int> local;  // key -> local mask index
    };
    MaskRows lv[4];
    for (int level = 1; level <= 3; ++level) {
        std::map<int64_t, int> counts;
        for (int y = 0; y < h; ++y)
            for (int x = 0; x < w; ++x) {
                const int id = truth.instance.at(x, y, 0);
                if (id >= 0) ++counts[key_of(level, id, truth.part.at(x, y, 0))];
            }
        for (const auto& [k, n] : counts)
            if (n >= kMinMaskPixels) {
                lv[level].local[k] = int(lv[level].keys.size());
                lv[level].keys.push_back(k);
                SynthGroundTruth::Mask m;
                m.level = level;
                m.num_pixels = n;
                if (level == 1) {
                    m.instance_id = int(k / 1024);
                    m.part_id = int(k % 1024);
                    m.label = objs[size_t(m.instance_id)].part_labels[size_t(m.part_id)];
                } else {
                    m.instance_id = int(k);
                }
                truth.masks.push_back(m);
            }
    }
    // Group labels name the members visible in the view (instance order).
    for (auto& m : truth.masks) {
        if (m.level == 2) m.label = objs[size_t(m.instance_id)].label;
        if (m.level != 3) continue;
        for (const auto& mm : truth.masks)
            if (mm.level == 2 && objs[size_t(mm.instance_id)].group_id == m.instance_id)
                m.label += (m.label.empty() ? "" : ", ") + objs[size_t(mm.instance_id)].label;
        if (m.label.empty()) m.label = objs[size_t(m.instance_id)].label;  // members all tiny
    }

    // Rows: clean label vector (or a deliberately wrong one), the image direction, Gaussian
    // noise, normalized. The image direction is a fixed unit vector from a salted lexicon, so no
    // text query can produce it.
    const std::vector<float> image_direction = LexiconTextEncoder(dim, 0x696d616765ull).word_vector("image");
    std::vector<std::vector<float>> rows;
    for (auto& m : truth.masks) {
        std::vector<double> v(static_cast<size_t>(dim));
        m.inconsistent = rng.uniform() < opt.inconsistent_mask_fraction;
        if (!m.inconsistent) {
            const auto e = enc.get(m.label);
            for (int i = 0; i < dim; ++i) v[size_t(i)] = e[size_t(i)];
        } else if (rng.uniform() < 0.5) {
            std::string other = m.label;
            for (int tries = 0; tries < 64 && other == m.label; ++tries) other = vocabulary[size_t(rng.index(int(vocabulary.size())))];
            const auto e = enc.get(other);
            for (int i = 0; i < dim; ++i) v[size_t(i)] = e[size_t(i)];
        } else {
            double sq = 0;
            for (auto& x : v) {
                x = rng.gaussian();
                sq += x * x;
            }
            for (auto& x : v) x /= std::sqrt(sq);
        }
        // The modality gap: image features share a direction no text has, so a mask's row sits
        // at cosine image_text_similarity from its label's text vector (before noise), as CLIP's
        // image and text embeddings do (~0.3), instead of matching it exactly.
        const double a = opt.image_text_similarity, b = std::sqrt(std::max(0.0, 1.0 - a * a));
        double sq = 0;
        for (size_t i = 0; i < v.size(); ++i) {
            v[i] = a * v[i] + b * image_direction[i] + opt.feature_noise * rng.gaussian();
            sq += v[i] * v[i];
        }
        std::vector<float> r(static_cast<size_t>(dim));
        const double inv = 1.0 / std::sqrt(sq);
        for (int i = 0; i < dim; ++i) r[size_t(i)] = float(v[size_t(i)] * inv);
        rows.push_back(std::move(r));
    }

    // Default level = the m masks with the very same rows (the same crops seen again).
    std::vector<size_t> order;  // source mask of each output row: default, s, m, l
    std::vector<SynthGroundTruth::Mask> out_masks;
    for (int level : {2, 1, 2, 3})
        for (size_t i = 0; i < truth.masks.size(); ++i)
            if (truth.masks[i].level == level) {
                order.push_back(i);
                out_masks.push_back(truth.masks[i]);
                if (order.size() <= lv[2].keys.size()) out_masks.back().level = 0;
            }
    lf.num_rows = int(order.size());
    lf.rows.reserve(size_t(lf.num_rows) * size_t(dim));
    for (size_t i : order) lf.rows.insert(lf.rows.end(), rows[i].begin(), rows[i].end());
    const int offset[4] = {0, int(lv[2].keys.size()), int(lv[2].keys.size() + lv[1].keys.size()),
                           int(2 * lv[2].keys.size() + lv[1].keys.size())};
    for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) {
            const int id = truth.instance.at(x, y, 0);
            if (id < 0) continue;
            const int part = truth.part.at(x, y, 0);
            for (int level = 0; level < 4; ++level) {
                const int src = level == 0 ? 2 : level;
                const auto it = lv[src].local.find(key_of(src, id, part));
                if (it != lv[src].local.end()) lf.levels[size_t(level)].at(x, y, 0) = offset[level] + it->second;
            }
        }
    truth.masks = std::move(out_masks);
    return lf;
}

std::vector<EvalLabel> eval_labels(const ProceduralScene& scene, const SynthGroundTruth& t) {
    std::vector<EvalLabel> labels;
    const int w = t.instance.width, h = t.instance.height;
    for (int id = 0; id < scene.num_objects(); ++id) {
        EvalLabel l;
        l.category = scene.objects()[size_t(id)].label;
        l.instance_id = id;
        l.mask = ImageT<uint8_t>(w, h, 1, 0);
        int count = 0;
        l.x0 = w;
        l.y0 = h;
        l.x1 = -1;
        l.y1 = -1;
        for (int y = 0; y < h; ++y)
            for (int x = 0; x < w; ++x)
                if (t.instance.at(x, y, 0) == id) {
                    l.mask.at(x, y, 0) = 1;
                    ++count;
                    l.x0 = std::min(l.x0, x);
                    l.y0 = std::min(l.y0, y);
                    l.x1 = std::max(l.x1, x);
                    l.y1 = std::max(l.y1, y);
                }
        if (count < kMinEvalPixels) continue;
        l.polygon = trace_mask_outline(l.mask);
        labels.push_back(std::move(l));
    }
    return labels;
}

}  // namespace

std::vector<Camera> make_synth_cameras(const SynthOptions& opt, const ProceduralScene& scene) {
    validate(opt);
    Rng rng(derive_seed(opt.seed, "cameras"));
    const double phase = rng.uniform(0, 2 * kPi);
    const Vec3d focus = scene.focus();
    const double fov = opt.fov_x_degrees * kPi / 180.0;
    std::vector<Camera> cams;
    const double arc = opt.camera_arc_degrees * kPi / 180.0;
    const bool full_ring = opt.camera_arc_degrees >= 360.0;
    int index = 0;
    int image_width = opt.width, image_height = opt.height;
    auto make = [&](double azimuth) {
        // Alternate a lower and a higher ring on partial arcs: vertical parallax for triangulation.
        const bool high = (index++ % 2) == 1;
        const double radius = rng.uniform(1.3, 1.7);
        const double height = full_ring ? rng.uniform(1.2, 1.8) : (high ? rng.uniform(1.65, 1.9) : rng.uniform(1.1, 1.35));
        const Vec3d target = focus + Vec3d{rng.uniform(-0.15, 0.15), rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1)};
        Vec3d eye{focus.x + radius * std::cos(azimuth), focus.y + radius * std::sin(azimuth), height};
        eye.x = std::clamp(eye.x, -1.8, 1.8);  // stay clear of the walls
        eye.y = std::clamp(eye.y, -1.8, 1.8);
        cams.push_back(Camera::look_at(eye, target, {0, 0, 1}, image_width, image_height, fov));
    };
    // A full ring spaces views evenly around; a partial arc spans its ends.
    const double step = full_ring ? arc / opt.num_views : arc / std::max(1, opt.num_views - 1);
    for (int i = 0; i < opt.num_views; ++i) make(phase + step * (i + rng.uniform(-0.3, 0.3)));
    // Evaluation views sit between training azimuths (new viewpoints), inside the arc.
    if (opt.eval_width > 0) image_width = opt.eval_width;
    if (opt.eval_height > 0) image_height = opt.eval_height;
    for (int k = 0; k < opt.num_eval_views; ++k) {
        const double f = (k + 0.5 + rng.uniform(-0.2, 0.2)) / std::max(opt.num_eval_views, 1);
        make(phase + (full_ring ? 2 * kPi * f + kPi / std::max(opt.num_views, 1) : arc * f));
    }
    return cams;
}

SynthScene make_synth_scene(const SynthOptions& opt) {
    validate(opt);
    const ProceduralScene scene(opt.seed, opt.jitter_layout);
    const auto cams = make_synth_cameras(opt, scene);
    const LexiconTextEncoder encoder(512);
    EncoderCache enc(encoder);
    const auto& objs = scene.objects();
    std::vector<std::string> vocabulary;
    for (const auto& o : objs) {
        vocabulary.push_back(o.label);
        for (const auto& p : o.part_labels) vocabulary.push_back(p);
    }
    std::sort(vocabulary.begin(), vocabulary.end());
    vocabulary.erase(std::unique(vocabulary.begin(), vocabulary.end()), vocabulary.end());
    const GeometryProjection proj = make_projection(opt.seed, opt.geometry_feature_dim, int(objs.size()));

    SynthScene out;
    out.objects = objs;
    out.dataset.source = fmt::format("synth:{}", opt.seed);
    out.dataset.bounds = scene.bounds();
    out.dataset.unbounded = false;
    out.dataset.background = -1.0f;
    out.dataset.text_encoder = {"lexicon", "", 512, 0};  // the encoder the language rows come from

    // Views are built concurrently, each from its own seeded streams, rendering single-threaded
    // inside: the result does not depend on the thread count or the scheduling.
    const int total = opt.num_views + opt.num_eval_views;
    std::vector<View> views(static_cast<size_t>(total));
    std::vector<SynthGroundTruth> truths(static_cast<size_t>(total));
    parallel_for(size_t(total), [&](size_t i, int) {
        const int index = int(i);
        View& v = views[i];
        SynthGroundTruth& truth = truths[i];
        v.name = index < opt.num_views ? fmt::format("synth_{:05d}", index) : fmt::format("eval_{:05d}", index - opt.num_views);
        v.camera = cams[i];
        auto [rgb, t] = scene.render(v.camera, opt.supersample, false);
        v.image = std::move(rgb);
        truth = std::move(t);
        v.depth_prior = depth_prior(truth, opt.depth_prior_noise, derive_seed(opt.seed, "depth_prior", uint64_t(index)));
        if (opt.geometry_feature_dim > 0) v.geometry_features = geometry_features(proj, v.camera, truth);
        v.language = language_features(scene, truth, opt, vocabulary, enc, derive_seed(opt.seed, "language", uint64_t(index)));
    });
    for (int i = 0; i < opt.num_views; ++i) {
        // Every test_every-th view (0, n, 2n, ...) is held out, as the file loaders do; a single
        // view always trains.
        const bool test = opt.test_every > 0 && opt.num_views > 1 && i % opt.test_every == 0;
        (test ? out.dataset.test : out.dataset.train).push_back(std::move(views[size_t(i)]));
        (test ? out.test_truth : out.train_truth).push_back(std::move(truths[size_t(i)]));
    }
    for (int k = 0; k < opt.num_eval_views; ++k) {
        const size_t i = size_t(opt.num_views + k);
        out.eval_views.push_back(std::move(views[i]));
        out.eval_labels.push_back(eval_labels(scene, truths[i]));
        out.eval_truth.push_back(std::move(truths[i]));
    }
    return out;
}

}  // namespace langsvr::synth
