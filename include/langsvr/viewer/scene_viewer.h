// SPDX-License-Identifier: Apache-2.0
/// @file scene_viewer.h
/// @brief What an interactive viewer of a trained scene needs, without any network code: frames
/// of any camera as displayable 8-bit images (RGB, depth, normal, confidence, relevancy), text
/// queries answered in 3D (cached), the best match's box drawn into the frame, and the matched
/// voxels as PLY or glTF bytes. `langsvr serve` (tools/langsvr/serve.cpp) puts an HTTP server
/// and a web page in front of it; an engine can call it directly.
///
/// Usage:
///   viewer::SceneViewer v(load_scene("room.lsvr"), {});
///   viewer::FrameRequest f{v.default_camera(640, 360), viewer::Channel::relevancy, "red ball"};
///   Image8 frame = v.render(f).image;
///
/// The relevancy view composites the 3D query's per-voxel relevancy along each ray (the numbers
/// behind the 3D answer and its box), not the LangSplat 2D map of `eval-ovs`, so that a query
/// costs one pass over the voxels and every frame after it costs one render.
///
/// Thread safety: render(), query() and export_matches() may be called from several threads at
/// once; the GPU backend serializes its renders.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "langsvr/camera.h"
#include "langsvr/image.h"
#include "langsvr/language/text_encoder.h"
#include "langsvr/query/scene_query.h"
#include "langsvr/scene.h"

namespace langsvr::viewer {

/// What a frame shows.
enum class Channel { rgb, depth, normal, confidence, relevancy };

/// "rgb", "depth", "normal", "confidence" or "relevancy"; Error(invalid_argument) otherwise.
Channel parse_channel(const std::string& name);
const char* channel_name(Channel channel);

struct ViewerOptions {
    /// "auto" (the GPU when one is usable, else the CPU), "cpu" or "cuda".
    std::string backend = "auto";
    TextEncoderSettings text;        ///< how query text is embedded (CLIP model path, ...)
    query::SceneQueryOptions query;  ///< thresholds of the 3D answer (its camera is ignored)
    size_t query_cache = 16;         ///< answers kept, most recent first (fewer for scenes above ~3.7M voxels: 512 MiB at most)
};

struct FrameRequest {
    Camera camera;
    Channel channel = Channel::rgb;
    std::string query;      ///< for the relevancy view and the box; empty: no query
    bool draw_box = true;   ///< outline the best match's world box (when there is a query)
};

struct Frame {
    Image8 image;              ///< RGB, camera.width x camera.height
    double render_ms = 0;      ///< the rasterizer's pass alone
    double total_ms = 0;       ///< including the query (if not cached) and the colouring
};

/// A text query's 3D answer.
struct QueryAnswer {
    std::string text;
    query::SceneQueryResult result;  ///< voxel_relevancy, voxel_mask, instances (no 2D map)
    float display_low = 0.5f;        ///< relevancy shown as no heat (the pairwise-softmax midpoint)
    float display_high = 1.0f;       ///< relevancy shown as full heat (the highest peak of any instance)
    double milliseconds = 0;         ///< to embed and answer it
};

/// Throws Error(invalid_argument) if the scene has no language model and is asked a query.
class SceneViewer {
public:
    /// Throws Error(unsupported) for backend "cuda" without a usable GPU, Error(invalid_argument)
    /// for an unknown backend. "auto" falls back to the CPU when the GPU cannot take the scene
    /// (backend_name() then says why).
    SceneViewer(Scene scene, ViewerOptions options);
    ~SceneViewer();
    SceneViewer(const SceneViewer&) = delete;
    SceneViewer& operator=(const SceneViewer&) = delete;

    const Scene& scene() const;
    /// "CPU, 2 threads" or the GPU's description.
    std::string backend_name() const;
    bool has_language() const;

    /// Bounds, voxel count, backend, the channels this scene can show, its cameras and a
    /// default view (target, eye, up, horizontal field of view in degrees).
    nlohmann::json info() const;
    /// The default view as a camera of the given size: the scene's first stored camera's eye
    /// looking at the centre of the foreground cube, or a view from outside the cube.
    Camera default_camera(int width, int height) const;

    Frame render(const FrameRequest& request);
    /// Embeds and answers `text` (cached by text). Error(invalid_argument) without language.
    std::shared_ptr<const QueryAnswer> query(const std::string& text);
    /// The voxels `text` matches, as a file's bytes: "ply" (boxes with colour, relevancy and
    /// instance) or "glb" (one node per instance, "instance_0" the best).
    std::vector<uint8_t> export_matches(const std::string& text, const std::string& format);

private:
    struct Impl;
    std::unique_ptr<Impl> m;
};

/// A query answer as JSON: text, matched voxel count, milliseconds and the instances (box_min,
/// box_max, center, voxels, peak_relevancy), best first.
nlohmann::json to_json(const QueryAnswer& answer);

/// Draws the 12 edges of a world-space box into `image` (RGB) as seen by `camera`, clipped at
/// the near plane, `thickness` pixels wide.
void draw_world_box(Image8& image, const Camera& camera, const Vec3d& box_min, const Vec3d& box_max,
                    const std::array<uint8_t, 3>& color, int thickness = 2);

}  // namespace langsvr::viewer
