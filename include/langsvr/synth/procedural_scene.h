// SPDX-License-Identifier: Apache-2.0
/// @file procedural_scene.h
/// @brief A procedural, labelled indoor scene with an analytic ray tracer, and a complete
///        synthetic dataset built from it (images, depth, normals, instances, language and
///        geometry features, depth priors, LERF-OVS-style evaluation labels). Needs no files.
///
/// World frame: metres, +z up, floor at z = 0. The room is the box [-2, 2] x [-2, 2] x [0, 2.5]
/// (floor, four walls, ceiling), so every ray from inside hits something: no background.
/// Shading is view-independent (albedo x (ambient + diffuse from one directional light, with
/// hard shadows cast by the objects)), no specular term: a radiance field needs no
/// view-dependent colour to fit it.
/// Everything is deterministic from SynthOptions::seed, independent of the thread count.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "langsvr/camera.h"
#include "langsvr/dataset.h"
#include "langsvr/image.h"
#include "langsvr/math.h"

namespace langsvr::synth {

struct SynthOptions {
    uint64_t seed = 1;
    int num_views = 24;           ///< training + test views (every test_every-th goes to test)
    int width = 128;
    int height = 128;
    int num_eval_views = 6;       ///< extra views with LERF-OVS-style labels
    /// Size of the evaluation views (0: width x height). The LangSplat protocol smooths with a
    /// 30x30 box, sized for ~1000-pixel images: labelled views need more pixels than training ones.
    int eval_width = 0, eval_height = 0;
    int geometry_feature_dim = 16;
    float feature_noise = 0.05f;  ///< per-component std of the Gaussian added to each 512-d row
                                  ///< before normalization (noise norm ~ 0.05 * sqrt(512) ~ 1.1,
                                  ///< i.e. cos ~ 0.66 to the clean, noise-free row)
    float inconsistent_mask_fraction = 0.15f;  ///< probability that a mask gets a wrong row
    /// Cosine between a mask's clean row and its label's text vector before the noise. Below 1,
    /// image rows share a direction no text has, like CLIP's image-text gap (~0.3). 1 (default):
    /// rows are the text vectors themselves (docs/benchmarks.md compares 0.3 on the demo).
    double image_text_similarity = 1.0;
    float depth_prior_noise = 0.01f;           ///< std (metres) of per-pixel prior noise
    int test_every = 8;           ///< view i goes to test when i % test_every == 0; 0: no test set
    double fov_x_degrees = 60.0;
    /// Cameras stand on an arc of this many degrees around the objects (360: a full ring), at
    /// two alternating heights, like a hand-held capture walking around one side of the room.
    /// 120 by default: neighbouring views overlap enough for 24 views at 128x128 to pin down the
    /// geometry (a full ring gave ~23 dB held-out, 120 degrees ~30 dB; docs/benchmarks.md).
    double camera_arc_degrees = 120.0;
    int supersample = 3;          ///< RGB uses supersample^2 rays per pixel (1: centre ray only)
    bool jitter_layout = true;    ///< move/rotate objects a little (a few cm) with the seed
};

/// One labelled thing of the scene. Its instance id is its index in ProceduralScene::objects().
struct SynthObject {
    std::string label;          ///< e.g. "red ball"; room surfaces are "floor", "wall", "ceiling"
    int instance_id = -1;
    std::string shape;          ///< "sphere", "box", "cylinder", "cone", "capsule", "table", ...
    Vec3f color{};              ///< mean albedo, linear RGB in [0,1]
    Vec3d bbox_min{}, bbox_max{};  ///< world-space axis-aligned bounds
    bool room_surface = false;  ///< floor, walls and ceiling (never in the eval labels)
    int group_id = -1;          ///< instance id of its group (the table and what stands on it);
                                ///< itself when it stands alone
    std::vector<std::string> part_labels;  ///< label of each part id (size >= 1)
};

/// One ray-surface intersection.
struct Hit {
    double t = 0;          ///< Euclidean distance from the ray origin
    Vec3d position{};
    Vec3d normal{};        ///< unit, world space, facing the side the ray came from
    int instance_id = -1;
    int part_id = 0;       ///< index into SynthObject::part_labels; each table leg has its own
};

/// Per-pixel ground truth of a view (all from the ray through the pixel centre).
struct SynthGroundTruth {
    ImageF depth;               ///< z-depth (along the camera axis) in metres, 1 channel
    ImageF normal;              ///< world-space unit normal, 3 channels, facing the camera
    ImageT<int32_t> instance;   ///< instance id per pixel, 1 channel
    ImageT<int32_t> part;       ///< part id within the instance, 1 channel

    /// What row i of the view's LanguageFeatures stands for.
    struct Mask {
        int level = 0;           ///< 0 default, 1 s, 2 m, 3 l
        std::string label;       ///< the text its (clean) row encodes
        int instance_id = -1;    ///< object (s, m, default) or group root (l)
        int part_id = -1;        ///< s level only
        int num_pixels = 0;
        bool inconsistent = false;  ///< the row deliberately encodes something else
    };
    std::vector<Mask> masks;
};

/// LERF-OVS-style label of one object in one evaluation view.
struct EvalLabel {
    std::string category;
    int instance_id = -1;
    int x0 = 0, y0 = 0, x1 = 0, y1 = 0;  ///< bbox of the visible pixels, inclusive
    /// Outer boundary of the largest 8-connected visible piece, as pixel coordinates (x, y) of
    /// boundary pixels (integer-valued), clockwise on screen; filling it like cv2.fillPoly covers
    /// that piece. The exact visible set is `mask`.
    std::vector<std::pair<float, float>> polygon;
    ImageT<uint8_t> mask;  ///< 1 where the object is visible, else 0; width x height x 1
};

struct SynthScene {
    Dataset dataset;                        ///< train/test views with depth prior, geometry and
                                            ///< language features
    std::vector<SynthGroundTruth> train_truth, test_truth;  ///< parallel to dataset.train/test
    std::vector<SynthObject> objects;       ///< every labelled thing, index = instance id
    std::vector<View> eval_views;           ///< the same per-view data as training views
    std::vector<SynthGroundTruth> eval_truth;
    std::vector<std::vector<EvalLabel>> eval_labels;  ///< per eval view, objects with >= 20 px
};

/// The scene geometry, materials and tracer. Cheap to copy; thread-safe for concurrent reads.
class ProceduralScene {
public:
    /// `seed` only matters when `jitter_layout` is on (small moves and rotations of the objects).
    explicit ProceduralScene(uint64_t seed = 1, bool jitter_layout = true);

    const std::vector<SynthObject>& objects() const { return m_objects; }
    /// Number of non-room objects (they come first: ids 0..num_objects()-1).
    int num_objects() const { return m_num_objects; }
    /// A cube containing the room (slightly padded).
    SceneBounds bounds() const;
    /// Centre of the object arrangement (what cameras look at).
    Vec3d focus() const { return m_focus; }

    /// Closest hit along origin + t * dir (dir need not be unit) with t in (1e-6, t_max).
    /// Rays starting inside an object do not hit that object; rays starting outside the room
    /// see the objects only (the room surfaces are one-sided, seen from inside).
    std::optional<Hit> trace(Vec3d origin, Vec3d dir, double t_max = 1e30) const;
    /// The same, but the scene holds only object `instance_id` (plus nothing else, no room).
    std::optional<Hit> trace_instance(int instance_id, Vec3d origin, Vec3d dir, double t_max = 1e30) const;
    /// Surface albedo (linear RGB, [0,1]) at a hit: the procedural textures.
    Vec3f albedo(const Hit& hit) const;
    /// Outgoing colour at a hit: albedo x (ambient + diffuse x shadow). View-independent.
    Vec3f shade(const Hit& hit) const;

    /// Renders RGB with supersample^2 rays per pixel (box filter). Parallel over rows.
    Image8 render_rgb(const Camera& camera, int supersample = 3) const;
    /// Depth, normal, instance and part maps from the pixel-centre rays. With only_instance >= 0
    /// the scene holds only that object; pixels that miss get depth 0, normal 0, instance -1.
    SynthGroundTruth render_truth(const Camera& camera, int only_instance = -1) const;
    /// Both at once (shares the centre rays when supersample is odd). `parallel` = false keeps it
    /// on the calling thread (for callers that parallelize over views).
    std::pair<Image8, SynthGroundTruth> render(const Camera& camera, int supersample = 3, bool parallel = true) const;

    /// Fixed directional light (unit vector towards the light) and ambient term.
    static Vec3d light_direction();
    static constexpr float ambient = 0.45f;

    /// One analytic primitive; an object is a union of primitives.
    struct Primitive {
        enum class Kind { sphere, box, frustum, capsule };
        Kind kind = Kind::sphere;
        int instance_id = -1;
        int part_id = 0;
        Vec3d a{};          ///< sphere/box centre, frustum base centre, capsule end a
        Vec3d b{};          ///< capsule end b
        Vec3d half{};       ///< box half extents in its local frame
        double r0 = 0;      ///< sphere/capsule radius, frustum radius at the base
        double r1 = 0;      ///< frustum radius at the top (0: cone)
        double height = 0;  ///< frustum height (axis +z)
        double cos_yaw = 1, sin_yaw = 0;  ///< box rotation about +z
    };
    const std::vector<Primitive>& primitives() const { return m_prims; }

private:
    std::optional<Hit> trace_objects(Vec3d o, Vec3d d, double t_max, int only_instance, bool any) const;

    std::vector<SynthObject> m_objects;
    int m_num_objects = 0;
    std::vector<Primitive> m_prims;
    std::vector<std::pair<Vec3d, double>> m_object_spheres;  ///< bounding sphere per object
    std::vector<std::pair<int, int>> m_object_prims;         ///< [first, end) into m_prims
    std::vector<int> m_materials;  ///< texture function per instance
    Vec3d m_table_centre{};        ///< the table frame, for its wood grain
    double m_table_cos = 1, m_table_sin = 0;
    Vec3d m_focus{};
};

/// Builds the full synthetic dataset: num_views inward-facing cameras at 1.2-1.8 m height on
/// an orbit of radius 1.3-1.7 m around the objects (jittered from the seed), split into
/// train/test, plus num_eval_views labelled evaluation views. Per view:
///  - image: RGB render; depth_prior = a * depth + b + depth_prior_noise * N(0,1), with per-view
///    a in [0.5, 2], b in [-0.5, 0.5] metres (an affine-ambiguous monocular estimate);
///  - geometry_features: geometry_feature_dim channels, a tanh-like squashing (Padé approximant, exact across platforms) of a fixed random projection of
///    [normal, smooth functions of the world position, a per-instance embedding];
///  - language: LangSplat layout, levels default/s/m/l (s = parts, m = objects and room
///    surfaces, l = groups, default = m), each mask's row the LexiconTextEncoder vector of its
///    label plus Gaussian noise, renormalized; with probability inconsistent_mask_fraction the
///    row encodes another label of the scene or a random direction instead. Masks need >= 4 px.
/// Throws Error(invalid_argument) on bad options.
SynthScene make_synth_scene(const SynthOptions& options = {});

/// The cameras make_synth_scene uses: first the num_views orbit views, then the eval views.
std::vector<Camera> make_synth_cameras(const SynthOptions& options, const ProceduralScene& scene);

/// Writes the dataset to `dir` in the layouts the file loaders read, so the procedural room
/// trains and evaluates through the same code paths as a real capture:
///  - `images/<name>.png`, `transforms_train.json` and `transforms_test.json` (NeRF axes, fl_x/
///    fl_y/cx/cy/w/h per frame; the room's bounds under the langsvr key "langsvr_bounds");
///  - `language_features/<name>_f.npy`, `<name>_s.npy` (LangSplat layout) and
///    `language_features/text_encoder.json` naming the lexicon encoder;
///  - `depth_priors/<name>.npy` (H, W) and `geometry_features/<name>.npy` (H, W, C) (io/view_priors.h);
///  - the labelled evaluation views: `transforms_eval.json` with their images, and LERF-OVS label
///    files `labels/<name>.json`. Each visible object is written exactly: as one label object per
///    horizontal run of its visible pixels (a two-point polygon, which fillPoly draws as that run),
///    each carrying the object's bbox, so the union of a category's polygons is its visible mask
///    and the union of its boxes its bbox.
/// Existing files are replaced (each written atomically). Throws Error(io_error) naming the file.
void write_synth_dataset(const SynthScene& scene, const std::string& dir);

/// Outer boundary (Moore neighbour tracing) of the 8-connected component of `mask` (non-zero =
/// inside) that contains the raster-first pixel of the largest component. Returns pixel
/// coordinates of boundary pixels with collinear runs merged; empty for an empty mask.
std::vector<std::pair<float, float>> trace_mask_outline(const ImageT<uint8_t>& mask);

}  // namespace langsvr::synth
