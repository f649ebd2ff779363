/* SPDX-License-Identifier: Apache-2.0 */
/**
 * @file langsvr.h
 * @brief The stable C99 ABI of langsvr: language-grounded sparse-voxel scenes.
 *
 * Conventions (docs/api-stability.md, docs/error-handling.md, docs/threading.md):
 *  - Every function that can fail returns a langsvr_status: LANGSVR_OK (0) or a negative code.
 *    On failure, langsvr_last_error() holds a message for the calling thread (never NULL; valid
 *    until the next langsvr call on that thread). No exception or abort crosses this ABI.
 *  - Functions that create an object return it through their first parameter, `out`. Objects
 *    returned through `**out` carry one reference owned by the caller; release it with the
 *    matching _release (NULL is a no-op).
 *    A scene retains its context and a query result retains its scene, so handles may be
 *    released in any order.
 *  - Option structs start with `uint32_t struct_size` (set it to sizeof of your struct, or use the
 *    *_init functions). NULL options mean defaults. Fields are only ever appended.
 *  - Pointers returned by getters are borrowed: valid while the owning handle is alive.
 *  - Caller buffers are borrowed for the duration of the call.
 *  - Cameras use OpenCV axes (x right, y down, z forward); pixel (0,0)'s centre is at (0.5, 0.5).
 *  - Thread safety: a loaded scene may be rendered and queried from any number of threads at
 *    once; training blocks the calling thread; a context may be shared by threads.
 */
#ifndef LANGSVR_H
#define LANGSVR_H

#include <stddef.h>
#include <stdint.h>

#include "langsvr/langsvr_version.h"

#if defined(_WIN32)
#if defined(LANGSVR_BUILDING_LIBRARY)
#define LANGSVR_API __declspec(dllexport)
#else
#define LANGSVR_API __declspec(dllimport)
#endif
#else
#define LANGSVR_API __attribute__((visibility("default")))
#endif

#ifdef __cplusplus
extern "C" {
#endif

/* ---- status codes ------------------------------------------------------------------------ */

/** 0 on success, a negative code otherwise. The values are frozen; new codes are appended. */
typedef int32_t langsvr_status;
#define LANGSVR_OK 0
#define LANGSVR_ERROR (-1)                  /**< anything else; see langsvr_last_error() */
#define LANGSVR_ERROR_INVALID_ARGUMENT (-2) /**< a NULL handle, a bad value or option */
#define LANGSVR_ERROR_OUT_OF_MEMORY (-3)    /**< an allocation failed */
#define LANGSVR_ERROR_NOT_FOUND (-4)        /**< no match, no such camera or instance index */
#define LANGSVR_ERROR_UNSUPPORTED (-5)      /**< not in this build (e.g. CUDA), or not configured */
#define LANGSVR_ERROR_VERSION (-6)          /**< bad struct_size, or a file of another major version */
#define LANGSVR_ERROR_IO (-7)               /**< a file could not be read or written */
#define LANGSVR_ERROR_FORMAT (-8)           /**< a file is malformed or corrupt */
#define LANGSVR_ERROR_CANCELLED (-9)        /**< a progress callback asked to stop */
#define LANGSVR_ERROR_INTERNAL (-10)        /**< a bug: please report it with the message */

/** Message of the last failure on this thread ("" if none). Never NULL. */
LANGSVR_API const char* langsvr_last_error(void);
/** Name of a status code ("LANGSVR_ERROR_IO"); "LANGSVR_UNKNOWN_STATUS" for others. Never NULL. */
LANGSVR_API const char* langsvr_status_string(langsvr_status status);
/** LANGSVR_VERSION_NUMBER of the library at run time (compare with the header's). */
LANGSVR_API uint32_t langsvr_version(void);
/** "0.1.0". */
LANGSVR_API const char* langsvr_version_string(void);

/* ---- context --------------------------------------------------------------------------------- */

typedef struct langsvr_context langsvr_context;
typedef struct langsvr_scene langsvr_scene;
typedef struct langsvr_query_result langsvr_query_result;
typedef struct langsvr_mesh langsvr_mesh;

#define LANGSVR_BACKEND_AUTO 0 /**< the GPU when one is built in and usable, else the CPU */
#define LANGSVR_BACKEND_CPU 1
#define LANGSVR_BACKEND_CUDA 2

#define LANGSVR_LOG_ERROR 0
#define LANGSVR_LOG_WARNING 1
#define LANGSVR_LOG_INFO 2

/** A caller-supplied text encoder: writes the unit embedding of `text_utf8` into out[dim].
 *  Returns 0 on success, non-zero on failure. Called from the thread that queries. */
typedef int32_t (*langsvr_encode_text_fn)(void* payload, const char* text_utf8, float* out, size_t dim);

typedef struct langsvr_context_options {
    uint32_t struct_size;   /**< sizeof(langsvr_context_options) */
    int32_t backend;        /**< LANGSVR_BACKEND_* (default AUTO) */
    /** CPU threads; 0: LANGSVR_NUM_THREADS or all cores. Process-wide and fixed by the first
     *  context created (or the first work done): later contexts asking for another count keep
     *  the fixed one and send a warning to their log. */
    int32_t num_threads;
    int32_t cuda_device;    /**< the GPU of the CUDA backend; -1: device 0 */
    /** Receives the messages of failed calls on this context and its scenes (scene load and
     *  save, rendering, queries, training) and informational messages; may be NULL. Called from
     *  the thread that made the call. */
    void (*log_fn)(void* payload, int32_t level, const char* message);
    void* log_payload;
    /** Path of a CLIP text model file (safetensors written by scripts/convert_clip_weights.py,
     *  see docs/clip.md) for scenes whose features are CLIP's; may be NULL. Loaded once by
     *  langsvr_context_create, which fails (IO or FORMAT error naming the file) if it is bad. */
    const char* clip_model_path;
    /** Optional text encoder, used for every scene whose features are not the built-in lexicon
     *  encoder's (CLIP scenes, or scenes naming no encoder); may be NULL. */
    langsvr_encode_text_fn encode_text;
    void* encode_text_payload;
    int32_t encode_text_dim; /**< output width of encode_text (512 for CLIP ViT-B/16) */
} langsvr_context_options;

/** Fills `options` with defaults; `struct_size` is the caller's sizeof(langsvr_context_options). */
LANGSVR_API langsvr_status langsvr_context_options_init(langsvr_context_options* options, uint32_t struct_size);
/** Creates a context. `options` may be NULL (defaults). Fails with UNSUPPORTED if CUDA is asked
 *  for and this build or machine has none. Thread safety: any thread. */
LANGSVR_API langsvr_status langsvr_context_create(langsvr_context** out, const langsvr_context_options* options);
LANGSVR_API void langsvr_context_retain(langsvr_context* context);
LANGSVR_API void langsvr_context_release(langsvr_context* context);
/** The backend the context uses (LANGSVR_BACKEND_CPU or _CUDA), never AUTO; -1 for NULL. */
LANGSVR_API int32_t langsvr_context_backend(const langsvr_context* context);
/** Human-readable description of the backend ("CPU, 16 threads"). Borrowed. */
LANGSVR_API const char* langsvr_context_backend_name(const langsvr_context* context);

/* ---- cameras --------------------------------------------------------------------------------- */

/** An ideal pinhole camera. A plain value type whose layout is frozen (it has no struct_size):
 *  lens models or clipping planes, if ever needed, will come as a new struct and new functions. */
typedef struct langsvr_camera {
    int32_t width, height;
    double fx, fy, cx, cy;       /**< pinhole intrinsics in pixels */
    double rotation[9];          /**< camera-to-world rotation, row-major (column j = camera axis j) */
    double position[3];          /**< camera centre in world space */
} langsvr_camera;

/** A camera at `eye` looking at `target` with `up` roughly up, horizontal field of view in degrees. */
LANGSVR_API langsvr_status langsvr_camera_look_at(langsvr_camera* out, const double eye[3], const double target[3],
                                                  const double up[3], int32_t width, int32_t height, double fov_x_degrees);

/* ---- scenes ---------------------------------------------------------------------------------- */

/** Loads a `.lsvr` file. Errors: IO (cannot read), FORMAT (corrupt/truncated), VERSION (another
 *  major version). The scene retains `context`. */
LANGSVR_API langsvr_status langsvr_scene_load(langsvr_scene** out, langsvr_context* context, const char* path_utf8);
/** Writes a `.lsvr` file atomically (temporary file, then rename): an existing file at `path`
 *  is replaced only by a complete new one. */
LANGSVR_API langsvr_status langsvr_scene_save(const langsvr_scene* scene, const char* path_utf8);
LANGSVR_API void langsvr_scene_retain(langsvr_scene* scene);
LANGSVR_API void langsvr_scene_release(langsvr_scene* scene);

typedef struct langsvr_scene_info {
    uint32_t struct_size;       /**< sizeof(langsvr_scene_info), set by the caller */
    uint64_t num_voxels;
    uint64_t num_grid_points;
    double bounds_min[3];       /**< the main (foreground) region, world space */
    double bounds_max[3];
    int32_t unbounded;          /**< 1 if background shells surround the main region */
    int32_t sh_degree;          /**< active spherical-harmonics degree */
    int32_t feature_dim;        /**< language channels per voxel (levels x latent), 0 if none */
    int32_t has_language;       /**< 1 if text queries can be answered (given an encoder) */
    int32_t embedding_dim;      /**< width of query embeddings (512), 0 without language */
    int32_t num_levels;         /**< LangSplat levels trained (1..3), 0 without language */
    int32_t num_cameras;        /**< cameras stored in the file */
    float background;           /**< constant background grey level, < 0 for none */
} langsvr_scene_info;

LANGSVR_API langsvr_status langsvr_scene_get_info(const langsvr_scene* scene, langsvr_scene_info* out);
/** Camera `index` (< num_cameras) stored in the scene, e.g. its training views. NOT_FOUND if out of range. */
LANGSVR_API langsvr_status langsvr_scene_get_camera(const langsvr_scene* scene, int32_t index, langsvr_camera* out);

/* ---- rendering ------------------------------------------------------------------------------- */

#define LANGSVR_CHANNEL_RGB (1u << 0)
#define LANGSVR_CHANNEL_DEPTH (1u << 1)
#define LANGSVR_CHANNEL_NORMAL (1u << 2)
#define LANGSVR_CHANNEL_FEATURE (1u << 3)
#define LANGSVR_CHANNEL_CONFIDENCE (1u << 4)
#define LANGSVR_CHANNEL_ALPHA (1u << 5)
#define LANGSVR_CHANNEL_MEDIAN_DEPTH (1u << 6) /**< needs the median_depth field of langsvr_render_buffers */

/** Caller-owned output images, row-major, top row first. A buffer is required for every
 *  requested channel and ignored otherwise. */
typedef struct langsvr_render_buffers {
    uint32_t struct_size;   /**< sizeof(langsvr_render_buffers) */
    uint32_t channels;      /**< LANGSVR_CHANNEL_* bits */
    float* rgb;             /**< [height, width, 3], linear [0,1] (background included) */
    float* depth;           /**< [height, width] composited z-depth (0 where empty) */
    float* normal;          /**< [height, width, 3] world-space, composited */
    float* feature;         /**< [height, width, feature_dim] latent features */
    float* confidence;      /**< [height, width] sigmoid of the composited confidence, in (0,1) */
    float* alpha;           /**< [height, width] opacity 1 - transmittance */
    /** [height, width] z-depth of the voxel where the transmittance falls to 0.5 (0 where it
     *  never does). Appended to the first layout: a caller built with the shorter struct still works
     *  but cannot ask for this channel. */
    float* median_depth;
    /** Anti-aliasing: render at this multiple of the camera's size (in [1, 4]) and box-average
     *  every channel down to it. 0 (what zeroed or shorter structs give): the scene's own, the
     *  training's factor for scenes trained supersampled (the CUDA trainer's default, 1.5;
     *  they look best rendered so), else 1. Appended after median_depth. */
    float supersample;
} langsvr_render_buffers;

/** Renders `camera` into `buffers`. Thread safety: concurrent calls on one scene are safe. */
LANGSVR_API langsvr_status langsvr_render(const langsvr_scene* scene, const langsvr_camera* camera,
                                          const langsvr_render_buffers* buffers);

/* ---- queries --------------------------------------------------------------------------------- */

typedef struct langsvr_query_options {
    uint32_t struct_size;         /**< sizeof(langsvr_query_options) */
    /** If non-NULL, a 2D relevancy map and mask are computed for this camera. */
    const langsvr_camera* camera;
    /** Per-voxel relevancy above which a voxel may belong to the 3D answer (default 0.5: more
     *  similar to the query than to the closest canonical negative). */
    float voxel_threshold;
    /** Voxels that are nearly empty are left out of 3D answers: the minimum opacity across the
     *  voxel's width at its mean density (default 0.1). */
    float min_opacity;
    /** Relative threshold: a voxel also needs its relevancy logit log(r / (1 - r)) above
     *  min + relative_threshold * (max - min), over the non-empty voxels (default 0.5; 0 turns it
     *  off). On the logit scale weakly related voxels stay apart from the object itself. */
    float relative_threshold;
} langsvr_query_options;

LANGSVR_API langsvr_status langsvr_query_options_init(langsvr_query_options* options, uint32_t struct_size);

/** Relevancy of `text_utf8` over the scene: the text is encoded with the scene's text encoder
 *  (the built-in lexicon encoder for procedural scenes; otherwise the context's encode_text
 *  callback if it has one; otherwise, for CLIP scenes, the native CLIP encoder with the context's
 *  clip_model_path). UNSUPPORTED with a message naming what to configure if no encoder applies. */
LANGSVR_API langsvr_status langsvr_query_text(langsvr_query_result** out, const langsvr_scene* scene, const char* text_utf8,
                                              const langsvr_query_options* options);
/** The same for a caller-supplied embedding of embedding_dim floats (normalized here). The
 *  canonical negatives come from the scene's text encoder (stored negatives, the built-in
 *  lexicon, CLIP or the context's callback): UNSUPPORTED if none of them is available. */
LANGSVR_API langsvr_status langsvr_query_embedding(langsvr_query_result** out, const langsvr_scene* scene,
                                                   const float* embedding, size_t embedding_dim,
                                                   const langsvr_query_options* options);
LANGSVR_API void langsvr_query_result_retain(langsvr_query_result* result);
LANGSVR_API void langsvr_query_result_release(langsvr_query_result* result);

/** 2D relevancy [height, width] in (0,1) for the options' camera, or NULL if none was given. */
LANGSVR_API const float* langsvr_query_result_relevancy_map(const langsvr_query_result* result, int32_t* width,
                                                            int32_t* height);
/** 2D mask [height, width] (1 = the query's object) by the LangSplat protocol, or NULL. */
LANGSVR_API const uint8_t* langsvr_query_result_mask(const langsvr_query_result* result, int32_t* width, int32_t* height);
/** Pixel of the best match in the 2D map (LangSplat localization), or NOT_FOUND without a map. */
LANGSVR_API langsvr_status langsvr_query_result_best_pixel(const langsvr_query_result* result, int32_t* x, int32_t* y);
/** Per-voxel relevancy [num_voxels], computed from the voxel features without rendering. */
LANGSVR_API const float* langsvr_query_result_voxel_relevancy(const langsvr_query_result* result, uint64_t* count);
/** Per-voxel 3D mask [num_voxels]: 1 where the voxel is not empty and its relevancy passes both
 *  thresholds of the options. */
LANGSVR_API const uint8_t* langsvr_query_result_voxel_mask(const langsvr_query_result* result, uint64_t* count);
/** World-space box of the best match: instance 0, the largest connected group of masked voxels.
 *  NOT_FOUND if no voxel passed the threshold. center may be NULL. */
LANGSVR_API langsvr_status langsvr_query_result_best_box(const langsvr_query_result* result, double box_min[3],
                                                         double box_max[3], double center[3]);
/** Number of connected groups of masked voxels (instances). */
LANGSVR_API int32_t langsvr_query_result_num_instances(const langsvr_query_result* result);
/** Box, centroid, voxel count and peak relevancy of instance `index`; instances come most voxels
 *  first (ties: highest peak first), so instance 0 is the best match. */
LANGSVR_API langsvr_status langsvr_query_result_instance(const langsvr_query_result* result, int32_t index, double box_min[3],
                                                         double box_max[3], double center[3], uint64_t* voxel_count,
                                                         float* peak_relevancy);
/** Writes the masked voxels' centres (with colour and relevancy) as a binary PLY point cloud, atomically. */
LANGSVR_API langsvr_status langsvr_query_result_save_ply(const langsvr_query_result* result, const char* path_utf8);
/** Writes the masked voxels as a mesh of boxes, atomically: ".ply" (binary PLY with colour,
 *  relevancy and instance properties), ".gltf" (embedded buffer) or ".glb", chosen by the
 *  extension. In glTF every instance is its own node ("instance_0" holds the best match), with
 *  vertex colours and the custom attributes _RELEVANCY and _LABEL. INVALID_ARGUMENT for another
 *  extension. */
LANGSVR_API langsvr_status langsvr_query_result_save_voxels(const langsvr_query_result* result, const char* path_utf8);

/* ---- meshes ---------------------------------------------------------------------------------- */

/** How langsvr_mesh_extract builds a scene's surface: the median depth of every camera fused
 *  into a truncated signed distance at the grid points, then marching cubes in each voxel. */
typedef struct langsvr_mesh_options {
    uint32_t struct_size;          /**< sizeof(langsvr_mesh_options) */
    const langsvr_camera* cameras; /**< views to fuse; NULL: the cameras stored in the scene */
    int32_t num_cameras;
    float band;                    /**< TSDF truncation in world units; 0 (default): 3 x the largest voxel at each grid point */
    float min_alpha;               /**< pixels less opaque than this are not fused (default 0.5) */
    int32_t all_voxels;            /**< 1: also mesh the background shells of unbounded scenes (default 0) */
    /** If non-NULL (a result for the same scene), every vertex carries the query's relevancy and
     *  the index of the query instance its voxel belongs to (-1: none), and saved files split the
     *  mesh into one part per instance ("instance_0" is the best match) plus "rest". */
    const langsvr_query_result* query;
} langsvr_mesh_options;

LANGSVR_API langsvr_status langsvr_mesh_options_init(langsvr_mesh_options* options, uint32_t struct_size);
/** Extracts the surface of `scene`. INVALID_ARGUMENT for no cameras (none given and none
 *  stored), an invalid camera, out-of-range options or a query of another scene. */
LANGSVR_API langsvr_status langsvr_mesh_extract(langsvr_mesh** out, const langsvr_scene* scene,
                                                const langsvr_mesh_options* options);
LANGSVR_API void langsvr_mesh_retain(langsvr_mesh* mesh);
LANGSVR_API void langsvr_mesh_release(langsvr_mesh* mesh);
/** Vertex positions [count, 3] in world space; *count receives the vertex count. */
LANGSVR_API const float* langsvr_mesh_positions(const langsvr_mesh* mesh, uint64_t* count);
/** Unit vertex normals [count, 3], pointing to the free space the cameras look from. */
LANGSVR_API const float* langsvr_mesh_normals(const langsvr_mesh* mesh, uint64_t* count);
/** 8-bit vertex colours [count, 3], the base colour of each vertex's voxel. */
LANGSVR_API const uint8_t* langsvr_mesh_colors(const langsvr_mesh* mesh, uint64_t* count);
/** Triangle vertex indices [count, 3], counter-clockwise seen from the normals' side. */
LANGSVR_API const uint32_t* langsvr_mesh_triangles(const langsvr_mesh* mesh, uint64_t* count);
/** Per-vertex query relevancy [count], or NULL (and *count 0) for a mesh made without a query. */
LANGSVR_API const float* langsvr_mesh_relevancy(const langsvr_mesh* mesh, uint64_t* count);
/** Per-vertex query instance index [count] (-1: none), or NULL without a query. */
LANGSVR_API const int32_t* langsvr_mesh_labels(const langsvr_mesh* mesh, uint64_t* count);
/** Writes the mesh atomically: ".ply" (binary, with relevancy and label properties when the
 *  mesh has them), ".gltf" (embedded buffer) or ".glb" (one node per query instance plus
 *  "rest", or one node "scene"; custom attributes _RELEVANCY and _LABEL). INVALID_ARGUMENT for
 *  another extension, IO for a folder that cannot be written. */
LANGSVR_API langsvr_status langsvr_mesh_save(const langsvr_mesh* mesh, const char* path_utf8);

/* ---- training -------------------------------------------------------------------------------- */

typedef struct langsvr_progress {
    uint32_t struct_size;
    const char* stage;       /**< "loading" (images of datasets on disk) or "training" */
    int32_t iteration, total;
    double loss, psnr;       /**< of the current training view */
    uint64_t voxels;
    double elapsed_seconds, eta_seconds;
    const char* event;       /**< structure changes, checkpoints; "" otherwise */
} langsvr_progress;

/** Return 0 to go on, non-zero to cancel (the call then fails with LANGSVR_ERROR_CANCELLED). */
typedef int32_t (*langsvr_progress_fn)(void* payload, const langsvr_progress* progress);

typedef struct langsvr_train_options {
    uint32_t struct_size;          /**< sizeof(langsvr_train_options) */
    int32_t iterations;            /**< default 20000 */
    uint64_t seed;                 /**< default 1 */
    int32_t feature_dim;           /**< language latent per level; -1 (default): 32 if the data has language features */
    int32_t max_width;             /**< downscale images to at most this width; 0: as stored */
    int32_t downscale;             /**< integer image downscale; default 1 */
    int32_t synth_views, synth_width, synth_height; /**< size of the procedural scene ("synth") */
    const char* checkpoint_path;   /**< resumable checkpoint file, or NULL */
    int32_t checkpoint_every;      /**< iterations between checkpoints (0: only at the end) */
    int32_t resume;                /**< 1: resume from checkpoint_path if it exists */
    /** "name=value" overrides of the dataset preset's training options (names in docs/training.md). */
    const char* const* overrides;
    uint32_t num_overrides;
    langsvr_progress_fn progress_fn; /**< may be NULL */
    void* progress_payload;
    int32_t progress_every;        /**< iterations between progress calls (default 100) */
} langsvr_train_options;

LANGSVR_API langsvr_status langsvr_train_options_init(langsvr_train_options* options, uint32_t struct_size);
/** Trains a scene from `dataset_utf8`: "synth" / "synth:SEED" (the built-in procedural scene),
 *  a NeRF transforms*.json file or folder, or a COLMAP model folder. Blocks until done. */
LANGSVR_API langsvr_status langsvr_train(langsvr_scene** out, langsvr_context* context, const char* dataset_utf8,
                                         const langsvr_train_options* options);

#ifdef __cplusplus
}
#endif

#endif /* LANGSVR_H */
