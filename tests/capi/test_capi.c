/* SPDX-License-Identifier: Apache-2.0 */
/* The C ABI from C: versions, status strings, the thread-local error, NULL releases, struct_size
 * checks, backends, train/save/load round trips, cancellation, text queries and handle order.
 *
 * usage: test_capi <scratch-dir>   (temporary files go there; nothing else is written)
 * Exits 0 when every check passes; prints each failed check with its file and line. */
#define _POSIX_C_SOURCE 200809L

#include <stddef.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "langsvr/langsvr.h"

/* ---- a tiny test harness ------------------------------------------------------------------- */

static int g_failures = 0;
static int g_checks = 0;

#define CHECK(cond) \
    do { \
        ++g_checks; \
        if (!(cond)) { \
            ++g_failures; \
            fprintf(stderr, "%s:%d: CHECK(%s) failed (last error: \"%s\")\n", __FILE__, __LINE__, #cond, \
                    langsvr_last_error()); \
        } \
    } while (0)

/* Checks a status and, on a mismatch, prints both names and the message. */
#define CHECK_STATUS(expr, expected) \
    do { \
        const langsvr_status check_status_ = (expr); \
        ++g_checks; \
        if (check_status_ != (expected)) { \
            ++g_failures; \
            fprintf(stderr, "%s:%d: %s returned %s, expected %s (last error: \"%s\")\n", __FILE__, __LINE__, #expr, \
                    langsvr_status_string(check_status_), langsvr_status_string(expected), langsvr_last_error()); \
        } \
    } while (0)

#define CHECK_OK(expr) CHECK_STATUS(expr, LANGSVR_OK)

/* Stops the test: later checks need what failed here. */
#define REQUIRE(cond) \
    do { \
        const int require_ok_ = (cond) ? 1 : 0; \
        ++g_checks; \
        if (!require_ok_) { \
            fprintf(stderr, "%s:%d: REQUIRE(%s) failed (last error: \"%s\"); stopping\n", __FILE__, __LINE__, #cond, \
                    langsvr_last_error()); \
            exit(1); \
        } \
    } while (0)

static char g_dir[1024];

static void scratch_path(char* out, size_t size, const char* name) {
    snprintf(out, size, "%s/%s", g_dir, name);
}

/* ---- versions, status strings, options -------------------------------------------------------- */

static void test_version(void) {
    char expected[32];
    CHECK(langsvr_version() == LANGSVR_VERSION_NUMBER);
    CHECK(strcmp(langsvr_version_string(), LANGSVR_VERSION_STRING) == 0);
    snprintf(expected, sizeof expected, "%d.%d.%d", LANGSVR_VERSION_MAJOR, LANGSVR_VERSION_MINOR,
             LANGSVR_VERSION_PATCH);
    CHECK(strcmp(langsvr_version_string(), expected) == 0);
}

static void test_status_strings(void) {
    static const struct {
        langsvr_status status;
        const char* name;
    } names[] = {{LANGSVR_OK, "LANGSVR_OK"},
                 {LANGSVR_ERROR, "LANGSVR_ERROR"},
                 {LANGSVR_ERROR_INVALID_ARGUMENT, "LANGSVR_ERROR_INVALID_ARGUMENT"},
                 {LANGSVR_ERROR_OUT_OF_MEMORY, "LANGSVR_ERROR_OUT_OF_MEMORY"},
                 {LANGSVR_ERROR_NOT_FOUND, "LANGSVR_ERROR_NOT_FOUND"},
                 {LANGSVR_ERROR_UNSUPPORTED, "LANGSVR_ERROR_UNSUPPORTED"},
                 {LANGSVR_ERROR_VERSION, "LANGSVR_ERROR_VERSION"},
                 {LANGSVR_ERROR_IO, "LANGSVR_ERROR_IO"},
                 {LANGSVR_ERROR_FORMAT, "LANGSVR_ERROR_FORMAT"},
                 {LANGSVR_ERROR_CANCELLED, "LANGSVR_ERROR_CANCELLED"},
                 {LANGSVR_ERROR_INTERNAL, "LANGSVR_ERROR_INTERNAL"}};
    size_t i;
    for (i = 0; i < sizeof names / sizeof names[0]; ++i)
        CHECK(strcmp(langsvr_status_string(names[i].status), names[i].name) == 0);
    /* The frozen numeric values. */
    CHECK(LANGSVR_ERROR == -1 && LANGSVR_ERROR_VERSION == -6 && LANGSVR_ERROR_INTERNAL == -10);
    CHECK(strcmp(langsvr_status_string(1), "LANGSVR_UNKNOWN_STATUS") == 0);
    CHECK(strcmp(langsvr_status_string(-11), "LANGSVR_UNKNOWN_STATUS") == 0);
    CHECK(strcmp(langsvr_status_string(INT32_MIN), "LANGSVR_UNKNOWN_STATUS") == 0);
}

static void test_null_releases(void) {
    langsvr_context_release(NULL);
    langsvr_scene_release(NULL);
    langsvr_query_result_release(NULL);
    langsvr_context_retain(NULL);
    langsvr_scene_retain(NULL);
    langsvr_query_result_retain(NULL);
    CHECK(langsvr_context_backend(NULL) == -1);
    CHECK(langsvr_context_backend_name(NULL) != NULL);
    CHECK(langsvr_query_result_num_instances(NULL) == 0);
    CHECK(langsvr_query_result_relevancy_map(NULL, NULL, NULL) == NULL);
}

static void test_options_versions(void) {
    langsvr_context_options c;
    langsvr_query_options q;
    langsvr_train_options t;
    langsvr_context* ctx = NULL;
    langsvr_scene* scene = NULL;

    CHECK_STATUS(langsvr_context_options_init(&c, 0), LANGSVR_ERROR_VERSION);
    CHECK(langsvr_last_error()[0] != '\0');
    CHECK_STATUS(langsvr_query_options_init(&q, 0), LANGSVR_ERROR_VERSION);
    CHECK_STATUS(langsvr_train_options_init(&t, 0), LANGSVR_ERROR_VERSION);
    CHECK_STATUS(langsvr_context_options_init(&c, 4), LANGSVR_ERROR_VERSION);
    CHECK_STATUS(langsvr_context_options_init(NULL, sizeof c), LANGSVR_ERROR_INVALID_ARGUMENT);

    CHECK_OK(langsvr_context_options_init(&c, sizeof c));
    CHECK(c.struct_size == sizeof c && c.backend == LANGSVR_BACKEND_AUTO && c.cuda_device == -1 && c.log_fn == NULL);
    CHECK_OK(langsvr_query_options_init(&q, sizeof q));
    CHECK(q.struct_size == sizeof q && q.camera == NULL && q.voxel_threshold > 0 && q.voxel_threshold < 1);
    CHECK_OK(langsvr_train_options_init(&t, sizeof t));
    CHECK(t.struct_size == sizeof t && t.iterations > 0 && t.progress_fn == NULL && t.overrides == NULL);

    /* A struct passed with struct_size 0 is rejected by the function that reads it. */
    c.struct_size = 0;
    CHECK_STATUS(langsvr_context_create(&ctx, &c), LANGSVR_ERROR_VERSION);
    CHECK(ctx == NULL);
    t.struct_size = 0;
    CHECK_OK(langsvr_context_create(&ctx, NULL));
    CHECK_STATUS(langsvr_train(&scene, ctx, "synth", &t), LANGSVR_ERROR_VERSION);
    CHECK(scene == NULL);
    langsvr_context_release(ctx);
}

/* ---- errors ----------------------------------------------------------------------------------- */

static int g_log_errors = 0;
static char g_log_last[512];

static void count_log(void* payload, int32_t level, const char* message) {
    (void)payload;
    if (level == LANGSVR_LOG_ERROR) {
        ++g_log_errors;
        snprintf(g_log_last, sizeof g_log_last, "%s", message);
    }
}

static void test_load_errors(void) {
    langsvr_context_options o;
    langsvr_context* ctx = NULL;
    langsvr_scene* scene = NULL;
    char missing[1200], garbage[1200];
    FILE* f;
    int i;

    CHECK_OK(langsvr_context_options_init(&o, sizeof o));
    o.log_fn = count_log;
    REQUIRE(langsvr_context_create(&ctx, &o) == LANGSVR_OK);
    CHECK(strcmp(langsvr_last_error(), "") == 0);

    scratch_path(missing, sizeof missing, "no_such_scene.lsvr");
    remove(missing);
    scene = (langsvr_scene*)&o; /* must be overwritten with NULL */
    CHECK_STATUS(langsvr_scene_load(&scene, ctx, missing), LANGSVR_ERROR_IO);
    CHECK(scene == NULL);
    CHECK(strstr(langsvr_last_error(), "no_such_scene.lsvr") != NULL);
    CHECK(g_log_errors == 1 && strstr(g_log_last, "no_such_scene.lsvr") != NULL);

    /* The message stays until the next call on this thread, and a success clears it. */
    CHECK(strstr(langsvr_last_error(), "no_such_scene.lsvr") != NULL);
    CHECK_OK(langsvr_context_options_init(&o, sizeof o));
    CHECK(strcmp(langsvr_last_error(), "") == 0);

    scratch_path(garbage, sizeof garbage, "garbage.lsvr");
    f = fopen(garbage, "wb");
    REQUIRE(f != NULL);
    for (i = 0; i < 300; ++i) fputc((i * 37 + 11) & 0xff, f);
    fclose(f);
    CHECK_STATUS(langsvr_scene_load(&scene, ctx, garbage), LANGSVR_ERROR_FORMAT);
    CHECK(scene == NULL);
    CHECK(strstr(langsvr_last_error(), "garbage.lsvr") != NULL);

    /* An empty file is malformed too, not an I/O error. */
    f = fopen(garbage, "wb");
    REQUIRE(f != NULL);
    fclose(f);
    CHECK_STATUS(langsvr_scene_load(&scene, ctx, garbage), LANGSVR_ERROR_FORMAT);
    remove(garbage);

    CHECK_STATUS(langsvr_scene_load(&scene, ctx, NULL), LANGSVR_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(langsvr_scene_load(&scene, NULL, missing), LANGSVR_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(langsvr_scene_load(NULL, ctx, missing), LANGSVR_ERROR_INVALID_ARGUMENT);
    langsvr_context_release(ctx);
}

struct thread_report {
    int empty_at_start;
    int own_error_seen;
};

static void* error_thread(void* arg) {
    struct thread_report* r = (struct thread_report*)arg;
    langsvr_scene* scene = NULL;
    r->empty_at_start = strcmp(langsvr_last_error(), "") == 0;
    /* An error of this thread: a NULL context. */
    r->own_error_seen = langsvr_scene_load(&scene, NULL, "thread-b.lsvr") == LANGSVR_ERROR_INVALID_ARGUMENT &&
                        langsvr_last_error()[0] != '\0';
    return NULL;
}

static void test_thread_local_error(void) {
    langsvr_context* ctx = NULL;
    langsvr_scene* scene = NULL;
    struct thread_report report = {0, 0};
    pthread_t thread;
    char before[1024];

    REQUIRE(langsvr_context_create(&ctx, NULL) == LANGSVR_OK);
    CHECK_STATUS(langsvr_scene_load(&scene, ctx, "thread-a-missing.lsvr"), LANGSVR_ERROR_IO);
    snprintf(before, sizeof before, "%s", langsvr_last_error());
    CHECK(strstr(before, "thread-a-missing.lsvr") != NULL);

    REQUIRE(pthread_create(&thread, NULL, error_thread, &report) == 0);
    REQUIRE(pthread_join(thread, NULL) == 0);
    CHECK(report.empty_at_start);  /* thread A's error is not visible in thread B */
    CHECK(report.own_error_seen);
    CHECK(strcmp(langsvr_last_error(), before) == 0);  /* and B's error did not replace A's */
    langsvr_context_release(ctx);
}

/* ---- contexts --------------------------------------------------------------------------------- */

static void test_backends(void) {
    langsvr_context_options o;
    langsvr_context* cpu = NULL;
    langsvr_context* autoc = NULL;
    langsvr_context* cuda = NULL;
    langsvr_status cuda_status;

    CHECK_OK(langsvr_context_options_init(&o, sizeof o));
    o.backend = LANGSVR_BACKEND_CPU;
    CHECK_OK(langsvr_context_create(&cpu, &o));
    CHECK(langsvr_context_backend(cpu) == LANGSVR_BACKEND_CPU);
    CHECK(strstr(langsvr_context_backend_name(cpu), "CPU") != NULL);

    o.backend = LANGSVR_BACKEND_AUTO;
    CHECK_OK(langsvr_context_create(&autoc, &o));
    CHECK(langsvr_context_backend(autoc) != LANGSVR_BACKEND_AUTO);

    o.backend = LANGSVR_BACKEND_CUDA;
    cuda_status = langsvr_context_create(&cuda, &o);
    CHECK(cuda_status == LANGSVR_OK || cuda_status == LANGSVR_ERROR_UNSUPPORTED);
    if (cuda_status == LANGSVR_ERROR_UNSUPPORTED) {
        /* No CUDA in this build or machine: AUTO is the CPU. */
        CHECK(cuda == NULL && langsvr_last_error()[0] != '\0');
        CHECK(langsvr_context_backend(autoc) == LANGSVR_BACKEND_CPU);
    }

    o.backend = 7;
    CHECK_STATUS(langsvr_context_create(&cuda, &o), LANGSVR_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(langsvr_context_create(NULL, NULL), LANGSVR_ERROR_INVALID_ARGUMENT);

    /* Reference counting: two references, two releases. */
    langsvr_context_retain(cpu);
    langsvr_context_release(cpu);
    CHECK(langsvr_context_backend(cpu) == LANGSVR_BACKEND_CPU);
    langsvr_context_release(cpu);
    langsvr_context_release(autoc);
    langsvr_context_release(cuda);
}

/* ---- training, files, rendering, queries ------------------------------------------------------ */

static void tiny_train_options(langsvr_train_options* t) {
    langsvr_train_options_init(t, sizeof *t);
    t->iterations = 40;
    t->synth_views = 8;
    t->synth_width = 32;
    t->synth_height = 32;
    t->seed = 3;
}

static int g_progress_calls = 0;

static int32_t cancel_in_training(void* payload, const langsvr_progress* p) {
    (void)payload;
    ++g_progress_calls;
    if (p->struct_size < sizeof *p || p->stage == NULL || p->event == NULL) return 1;
    return strcmp(p->stage, "training") == 0 && p->iteration >= 2;
}

/* Cancels at the first report, whatever the stage (the procedural scene reports no "loading"). */
static int32_t cancel_at_once(void* payload, const langsvr_progress* p) {
    (void)p;
    ++*(int*)payload;
    return 1;
}

static int render_rgb(const langsvr_scene* scene, const langsvr_camera* cam, float* rgb) {
    langsvr_render_buffers b;
    memset(&b, 0, sizeof b);
    b.struct_size = sizeof b;
    b.channels = LANGSVR_CHANNEL_RGB;
    b.rgb = rgb;
    return langsvr_render(scene, cam, &b);
}

/* A CLIP model file is loaded when the context is created: a bad one fails there, naming it. */
static void test_clip_model_path(void) {
    langsvr_context_options o;
    langsvr_context* ctx = NULL;
    char path[1100];
    FILE* f;

    CHECK_OK(langsvr_context_options_init(&o, sizeof o));
    o.clip_model_path = "/nonexistent/clip_text.safetensors";
    CHECK(langsvr_context_create(&ctx, &o) != LANGSVR_OK);
    CHECK(ctx == NULL);
    CHECK(strstr(langsvr_last_error(), "/nonexistent/clip_text.safetensors") != NULL);

    snprintf(path, sizeof path, "%s/not_a_model.safetensors", g_dir);
    f = fopen(path, "wb");
    REQUIRE(f != NULL);
    fputs("this is not a safetensors file", f);
    fclose(f);
    o.clip_model_path = path;
    CHECK_STATUS(langsvr_context_create(&ctx, &o), LANGSVR_ERROR_FORMAT);
    CHECK(strstr(langsvr_last_error(), "not_a_model.safetensors") != NULL);
    remove(path);
}

static void test_cancel(langsvr_context* ctx) {
    langsvr_train_options t;
    langsvr_scene* scene = NULL;
    int calls = 0;

    tiny_train_options(&t);
    t.progress_fn = cancel_in_training;
    t.progress_every = 1;
    CHECK_STATUS(langsvr_train(&scene, ctx, "synth", &t), LANGSVR_ERROR_CANCELLED);
    CHECK(scene == NULL);
    CHECK(g_progress_calls >= 2);
    CHECK(strstr(langsvr_last_error(), "cancel") != NULL);

    t.progress_fn = cancel_at_once;
    t.progress_payload = &calls;
    t.progress_every = 1000; /* more than the iterations: only the first report comes */
    CHECK_STATUS(langsvr_train(&scene, ctx, "synth", &t), LANGSVR_ERROR_CANCELLED);
    CHECK(scene == NULL && calls == 1);
}

/* Surface meshes of a trained scene: arrays of consistent sizes, the query's per-vertex answer,
 * saving by extension, argument errors. */
static void test_mesh(const langsvr_scene* scene, const langsvr_query_result* query) {
    langsvr_mesh_options o;
    langsvr_mesh* mesh = NULL;
    langsvr_mesh* labelled = NULL;
    uint64_t vertices = 0, count = 0, triangles = 0, k;
    const float* positions;
    const uint32_t* tri;
    const int32_t* labels;
    const float* relevancy;
    langsvr_camera cam;
    char path[1200];
    int ok = 1;

    CHECK_OK(langsvr_mesh_options_init(&o, sizeof o));
    CHECK(o.min_alpha == 0.5f && o.cameras == NULL && o.query == NULL);
    REQUIRE(langsvr_mesh_extract(&mesh, scene, &o) == LANGSVR_OK);
    positions = langsvr_mesh_positions(mesh, &vertices);
    tri = langsvr_mesh_triangles(mesh, &triangles);
    CHECK(vertices > 0 && triangles > 0 && positions != NULL && tri != NULL);
    for (k = 0; k < triangles * 3; ++k) ok &= tri[k] < vertices;
    for (k = 0; k < vertices * 3; ++k) ok &= isfinite(positions[k]);
    CHECK(ok);
    CHECK(langsvr_mesh_normals(mesh, &count) != NULL && count == vertices);
    CHECK(langsvr_mesh_colors(mesh, &count) != NULL && count == vertices);
    CHECK(langsvr_mesh_relevancy(mesh, &count) == NULL && count == 0); /* no query */
    CHECK(langsvr_mesh_labels(mesh, &count) == NULL && count == 0);
    scratch_path(path, sizeof path, "capi_mesh.glb");
    CHECK_OK(langsvr_mesh_save(mesh, path));
    remove(path);
    scratch_path(path, sizeof path, "capi_mesh.obj");
    CHECK_STATUS(langsvr_mesh_save(mesh, path), LANGSVR_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(langsvr_last_error(), "capi_mesh.obj") != NULL);

    /* With the query: relevancy in (0, 1) and labels in [-1, instances) on every vertex; the
     * same surface as without. Explicit cameras work as the stored ones do. */
    REQUIRE(langsvr_scene_get_camera(scene, 0, &cam) == LANGSVR_OK);
    o.query = query;
    REQUIRE(langsvr_mesh_extract(&labelled, scene, &o) == LANGSVR_OK);
    CHECK(langsvr_mesh_positions(labelled, &count) != NULL && count == vertices);
    relevancy = langsvr_mesh_relevancy(labelled, &count);
    CHECK(relevancy != NULL && count == vertices);
    labels = langsvr_mesh_labels(labelled, &count);
    CHECK(labels != NULL && count == vertices);
    ok = 1;
    for (k = 0; relevancy && labels && k < vertices; ++k)
        ok &= relevancy[k] > 0.0f && relevancy[k] < 1.0f && labels[k] >= -1 && labels[k] < langsvr_query_result_num_instances(query);
    CHECK(ok);
    scratch_path(path, sizeof path, "capi_mesh.ply");
    CHECK_OK(langsvr_mesh_save(labelled, path));
    remove(path);
    langsvr_mesh_release(labelled);
    o.query = NULL;
    o.cameras = &cam;
    o.num_cameras = 1;
    CHECK_OK(langsvr_mesh_extract(&labelled, scene, &o));
    langsvr_mesh_release(labelled);

    /* Argument errors leave *out NULL. */
    labelled = mesh;
    o.cameras = NULL;
    CHECK_STATUS(langsvr_mesh_extract(&labelled, scene, &o), LANGSVR_ERROR_INVALID_ARGUMENT); /* 1 camera, NULL */
    CHECK(labelled == NULL);
    o.num_cameras = 0;
    o.band = -1.0f;
    CHECK_STATUS(langsvr_mesh_extract(&labelled, scene, &o), LANGSVR_ERROR_INVALID_ARGUMENT);
    o.band = 0.0f;
    cam.fx = -1.0;
    o.cameras = &cam;
    o.num_cameras = 1;
    CHECK_STATUS(langsvr_mesh_extract(&labelled, scene, &o), LANGSVR_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(langsvr_last_error(), "cameras[0]") != NULL && strstr(langsvr_last_error(), "focal length") != NULL);
    CHECK_STATUS(langsvr_mesh_extract(&labelled, NULL, NULL), LANGSVR_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(langsvr_mesh_save(NULL, "x.glb"), LANGSVR_ERROR_INVALID_ARGUMENT);
    langsvr_mesh_release(NULL);
    langsvr_mesh_release(mesh);
}

/* ---- the CUDA backend -------------------------------------------------------------------------- */

static float max_abs_difference(const float* a, const float* b, size_t n) {
    float worst = 0.0f;
    size_t k;
    for (k = 0; k < n; ++k) {
        const float d = fabsf(a[k] - b[k]);
        if (!(d <= worst)) worst = d; /* NaN counts as the worst */
    }
    return worst;
}

/* Renders every channel the C ABI offers into one buffer per channel (caller frees b->*). */
static int render_all(const langsvr_scene* scene, const langsvr_camera* cam, int feature_dim, langsvr_render_buffers* b) {
    const size_t pixels = (size_t)cam->width * (size_t)cam->height;
    memset(b, 0, sizeof *b);
    b->struct_size = sizeof *b;
    b->channels = LANGSVR_CHANNEL_RGB | LANGSVR_CHANNEL_DEPTH | LANGSVR_CHANNEL_NORMAL | LANGSVR_CHANNEL_FEATURE |
                  LANGSVR_CHANNEL_CONFIDENCE | LANGSVR_CHANNEL_ALPHA | LANGSVR_CHANNEL_MEDIAN_DEPTH;
    b->rgb = (float*)calloc(pixels * 3, sizeof(float));
    b->depth = (float*)calloc(pixels, sizeof(float));
    b->normal = (float*)calloc(pixels * 3, sizeof(float));
    b->feature = (float*)calloc(pixels * (size_t)feature_dim, sizeof(float));
    b->confidence = (float*)calloc(pixels, sizeof(float));
    b->alpha = (float*)calloc(pixels, sizeof(float));
    b->median_depth = (float*)calloc(pixels, sizeof(float));
    if (!b->rgb || !b->depth || !b->normal || !b->feature || !b->confidence || !b->alpha || !b->median_depth) return -1;
    return langsvr_render(scene, cam, b);
}

static void free_buffers(langsvr_render_buffers* b) {
    free(b->rgb);
    free(b->depth);
    free(b->normal);
    free(b->feature);
    free(b->confidence);
    free(b->alpha);
    free(b->median_depth);
}

/* LANGSVR_BACKEND_CUDA against the CPU on one scene: every render channel within 1e-4 (the
 * issue's forward tolerance; the GPU build rounds like the CPU, docs/cuda.md), the 3D and 2D
 * text answers alike, RGB training on the GPU, and a clear failure for what the GPU trainer
 * lacks. Skipped, saying so, without a usable GPU; LANGSVR_TEST_REQUIRE_CUDA=1 makes that a
 * failure (the GPU machine's runs). */
static void test_cuda_backend(void) {
    langsvr_context_options o;
    langsvr_context* cuda = NULL;
    langsvr_context* cpu = NULL;
    langsvr_train_options t;
    langsvr_scene* trained = NULL;
    langsvr_scene* on_gpu = NULL;
    langsvr_scene* rgb_only = NULL;
    langsvr_scene_info info;
    langsvr_camera cam;
    langsvr_render_buffers bc, bg;
    langsvr_query_options q;
    langsvr_query_result* rc = NULL;
    langsvr_query_result* rg = NULL;
    const char* require = getenv("LANGSVR_TEST_REQUIRE_CUDA");
    char path[1200];
    size_t pixels;
    uint64_t nc = 0, ng = 0, k;
    int32_t w, h, same = 1;
    const float *mc, *mg;
    const uint8_t *vc, *vg;

    CHECK_OK(langsvr_context_options_init(&o, sizeof o));
    o.backend = LANGSVR_BACKEND_CUDA;
    if (langsvr_context_create(&cuda, &o) != LANGSVR_OK) {
        printf("capi: CUDA backend tests skipped: %s\n", langsvr_last_error());
        CHECK(!(require && strcmp(require, "1") == 0));
        return;
    }
    CHECK(langsvr_context_backend(cuda) == LANGSVR_BACKEND_CUDA);
    CHECK(strstr(langsvr_context_backend_name(cuda), "CUDA") != NULL);
    o.backend = LANGSVR_BACKEND_CPU;
    REQUIRE(langsvr_context_create(&cpu, &o) == LANGSVR_OK);

    /* One scene with language, trained on the CPU, loaded into the CUDA context. */
    tiny_train_options(&t);
    t.iterations = 120;
    REQUIRE(langsvr_train(&trained, cpu, "synth", &t) == LANGSVR_OK);
    scratch_path(path, sizeof path, "capi_cuda.lsvr");
    CHECK_OK(langsvr_scene_save(trained, path));
    REQUIRE(langsvr_scene_load(&on_gpu, cuda, path) == LANGSVR_OK);
    remove(path);
    memset(&info, 0, sizeof info);
    info.struct_size = sizeof info;
    CHECK_OK(langsvr_scene_get_info(trained, &info));
    REQUIRE(langsvr_scene_get_camera(trained, 0, &cam) == LANGSVR_OK);
    pixels = (size_t)cam.width * (size_t)cam.height;

    CHECK_OK(render_all(trained, &cam, info.feature_dim, &bc));
    CHECK_OK(render_all(on_gpu, &cam, info.feature_dim, &bg));
    CHECK(max_abs_difference(bc.rgb, bg.rgb, pixels * 3) <= 1e-4f);
    CHECK(max_abs_difference(bc.depth, bg.depth, pixels) <= 1e-4f);
    CHECK(max_abs_difference(bc.normal, bg.normal, pixels * 3) <= 1e-4f);
    CHECK(max_abs_difference(bc.feature, bg.feature, pixels * (size_t)info.feature_dim) <= 1e-4f);
    CHECK(max_abs_difference(bc.confidence, bg.confidence, pixels) <= 1e-4f);
    CHECK(max_abs_difference(bc.alpha, bg.alpha, pixels) <= 1e-4f);
    CHECK(max_abs_difference(bc.median_depth, bg.median_depth, pixels) <= 1e-4f);
    free_buffers(&bc);
    free_buffers(&bg);

    /* The 3D answer (the GPU query) and the 2D one (its feature render on the GPU). */
    CHECK_OK(langsvr_query_options_init(&q, sizeof q));
    REQUIRE(langsvr_query_text(&rc, trained, "red ball", &q) == LANGSVR_OK);
    REQUIRE(langsvr_query_text(&rg, on_gpu, "red ball", &q) == LANGSVR_OK);
    mc = langsvr_query_result_voxel_relevancy(rc, &nc);
    mg = langsvr_query_result_voxel_relevancy(rg, &ng);
    REQUIRE(mc && mg && nc == ng && nc == info.num_voxels);
    CHECK(max_abs_difference(mc, mg, (size_t)nc) <= 1e-5f);
    vc = langsvr_query_result_voxel_mask(rc, &nc);
    vg = langsvr_query_result_voxel_mask(rg, &ng);
    REQUIRE(vc && vg && nc == ng);
    for (k = 0; k < nc; ++k) same &= vc[k] == vg[k];
    CHECK(same);
    CHECK(langsvr_query_result_num_instances(rc) == langsvr_query_result_num_instances(rg));
    langsvr_query_result_release(rc);
    langsvr_query_result_release(rg);
    q.camera = &cam;
    REQUIRE(langsvr_query_text(&rc, trained, "red ball", &q) == LANGSVR_OK);
    REQUIRE(langsvr_query_text(&rg, on_gpu, "red ball", &q) == LANGSVR_OK);
    mc = langsvr_query_result_relevancy_map(rc, &w, &h);
    mg = langsvr_query_result_relevancy_map(rg, &w, &h);
    REQUIRE(mc && mg);
    CHECK(max_abs_difference(mc, mg, pixels) <= 1e-4f);
    langsvr_query_result_release(rc);
    langsvr_query_result_release(rg);

    /* Training on the GPU: RGB only. Language asks for the CPU trainer, and a context told to use
     * CUDA says so instead of falling back. */
    tiny_train_options(&t);
    t.feature_dim = 0;
    CHECK_OK(langsvr_train(&rgb_only, cuda, "synth", &t));
    memset(&info, 0, sizeof info);
    info.struct_size = sizeof info;
    CHECK_OK(langsvr_scene_get_info(rgb_only, &info));
    CHECK(info.num_voxels > 0 && info.has_language == 0);
    langsvr_scene_release(rgb_only);
    rgb_only = NULL;
    tiny_train_options(&t);
    CHECK_STATUS(langsvr_train(&rgb_only, cuda, "synth", &t), LANGSVR_ERROR_UNSUPPORTED);
    CHECK(rgb_only == NULL && strstr(langsvr_last_error(), "feature_dim") != NULL);

    langsvr_scene_release(on_gpu);
    langsvr_scene_release(trained);
    langsvr_context_release(cuda);
    langsvr_context_release(cpu);
}

static void test_round_trip_and_query(void) {
    langsvr_context* ctx = NULL;
    langsvr_train_options t;
    langsvr_scene* scene = NULL;
    langsvr_scene* loaded = NULL;
    langsvr_scene_info a, b;
    langsvr_camera cam, cam2;
    langsvr_query_options q;
    langsvr_query_result* result = NULL;
    langsvr_query_result* plain = NULL;
    langsvr_render_buffers rb;
    char path[1200];
    float *rgb1, *rgb2, *alpha, *median;
    const float* map;
    const uint8_t* mask;
    const float* voxel_rel;
    const uint8_t* voxel_mask;
    uint64_t count = 0, mask_count = 0;
    int32_t w = -1, h = -1, x = -1, y = -1, n, i;
    size_t pixels, k;
    double bmin[3], bmax[3], center[3];
    int in_range = 1;

    REQUIRE(langsvr_context_create(&ctx, NULL) == LANGSVR_OK);
    tiny_train_options(&t);
    t.iterations = 200; /* enough for opaque surfaces, so test_mesh gets a non-empty mesh */
    REQUIRE(langsvr_train(&scene, ctx, "synth", &t) == LANGSVR_OK);
    REQUIRE(scene != NULL);
    CHECK(strcmp(langsvr_last_error(), "") == 0);

    memset(&a, 0, sizeof a);
    CHECK_STATUS(langsvr_scene_get_info(scene, &a), LANGSVR_ERROR_VERSION); /* struct_size 0 */
    a.struct_size = sizeof a;
    CHECK_OK(langsvr_scene_get_info(scene, &a));
    CHECK(a.num_voxels > 0 && a.num_grid_points > 0);
    CHECK(a.has_language == 1 && a.feature_dim > 0 && a.embedding_dim > 0 && a.num_levels >= 1);
    CHECK(a.bounds_min[0] < a.bounds_max[0] && a.bounds_min[1] < a.bounds_max[1] && a.bounds_min[2] < a.bounds_max[2]);
    CHECK(a.num_cameras >= 1);

    /* Save, load back, compare facts and a render byte for byte. */
    scratch_path(path, sizeof path, "capi_round_trip.lsvr");
    CHECK_OK(langsvr_scene_save(scene, path));
    REQUIRE(langsvr_scene_load(&loaded, ctx, path) == LANGSVR_OK);
    memset(&b, 0, sizeof b);
    b.struct_size = sizeof b;
    CHECK_OK(langsvr_scene_get_info(loaded, &b));
    CHECK(memcmp(&a, &b, sizeof a) == 0);

    REQUIRE(langsvr_scene_get_camera(scene, 0, &cam) == LANGSVR_OK);
    CHECK_OK(langsvr_scene_get_camera(loaded, 0, &cam2));
    CHECK(memcmp(&cam, &cam2, sizeof cam) == 0);
    CHECK_STATUS(langsvr_scene_get_camera(scene, a.num_cameras, &cam2), LANGSVR_ERROR_NOT_FOUND);
    CHECK_STATUS(langsvr_scene_get_camera(scene, -1, &cam2), LANGSVR_ERROR_NOT_FOUND);
    pixels = (size_t)cam.width * (size_t)cam.height;
    rgb1 = (float*)calloc(pixels * 3, sizeof(float));
    rgb2 = (float*)calloc(pixels * 3, sizeof(float));
    REQUIRE(rgb1 && rgb2);
    CHECK_OK(render_rgb(scene, &cam, rgb1));
    CHECK_OK(render_rgb(loaded, &cam, rgb2));
    CHECK(memcmp(rgb1, rgb2, pixels * 3 * sizeof(float)) == 0);
    for (k = 0; k < pixels * 3; ++k) in_range &= rgb1[k] >= 0.0f && rgb1[k] <= 1.0f;
    CHECK(in_range);

    /* Median depth: positive exactly where the opacity reaches 0.5. A caller of the first, shorter
     * layout cannot ask for it (its struct has no median_depth buffer). */
    alpha = (float*)calloc(pixels, sizeof(float));
    median = (float*)calloc(pixels, sizeof(float));
    REQUIRE(alpha && median);
    memset(&rb, 0, sizeof rb);
    rb.struct_size = sizeof rb;
    rb.channels = LANGSVR_CHANNEL_ALPHA | LANGSVR_CHANNEL_MEDIAN_DEPTH;
    rb.alpha = alpha;
    rb.median_depth = median;
    CHECK_OK(langsvr_render(scene, &cam, &rb));
    in_range = 1;
    for (k = 0; k < pixels; ++k) in_range &= (median[k] > 0.0f) == (alpha[k] >= 0.5f);
    CHECK(in_range);
    rb.struct_size = (uint32_t)offsetof(langsvr_render_buffers, median_depth);
    CHECK_STATUS(langsvr_render(scene, &cam, &rb), LANGSVR_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(langsvr_last_error(), "median_depth") != NULL);
    free(alpha);
    free(median);

    /* Supersampling: 2x is the 2x2 block average of the render at twice the size (depth and alpha:
     * the channels the C ABI copies out unchanged); 0 is the scene's own factor, 1 for a scene
     * trained on the CPU; factors outside [1, 4] are refused. */
    {
        langsvr_camera big = cam;
        float *hi_depth, *hi_alpha, *ss_depth, *ss_alpha, *plain_depth;
        int32_t px, py;
        float worst = 0.0f;
        big.width *= 2;
        big.height *= 2;
        big.fx *= 2;
        big.fy *= 2;
        big.cx *= 2;
        big.cy *= 2;
        hi_depth = (float*)calloc(pixels * 4, sizeof(float));
        hi_alpha = (float*)calloc(pixels * 4, sizeof(float));
        ss_depth = (float*)calloc(pixels, sizeof(float));
        ss_alpha = (float*)calloc(pixels, sizeof(float));
        plain_depth = (float*)calloc(pixels, sizeof(float));
        REQUIRE(hi_depth && hi_alpha && ss_depth && ss_alpha && plain_depth);
        memset(&rb, 0, sizeof rb);
        rb.struct_size = sizeof rb;
        rb.channels = LANGSVR_CHANNEL_DEPTH | LANGSVR_CHANNEL_ALPHA;
        rb.depth = hi_depth;
        rb.alpha = hi_alpha;
        rb.supersample = 1.0f;
        CHECK_OK(langsvr_render(scene, &big, &rb));
        rb.depth = ss_depth;
        rb.alpha = ss_alpha;
        rb.supersample = 2.0f;
        CHECK_OK(langsvr_render(scene, &cam, &rb));
        for (py = 0; py < cam.height; ++py)
            for (px = 0; px < cam.width; ++px) {
                const size_t W2 = (size_t)big.width, o = (size_t)py * (size_t)cam.width + (size_t)px;
                const size_t i = (size_t)(2 * py) * W2 + (size_t)(2 * px);
                const float d = 0.25f * (hi_depth[i] + hi_depth[i + 1] + hi_depth[i + W2] + hi_depth[i + W2 + 1]);
                const float al = 0.25f * (hi_alpha[i] + hi_alpha[i + 1] + hi_alpha[i + W2] + hi_alpha[i + W2 + 1]);
                if (fabsf(d - ss_depth[o]) > worst) worst = fabsf(d - ss_depth[o]);
                if (fabsf(al - ss_alpha[o]) > worst) worst = fabsf(al - ss_alpha[o]);
            }
        CHECK(worst <= 1e-5f);
        rb.channels = LANGSVR_CHANNEL_DEPTH;
        rb.depth = plain_depth;
        rb.supersample = 0.0f;
        CHECK_OK(langsvr_render(scene, &cam, &rb));
        rb.depth = ss_depth;
        rb.supersample = 1.0f;
        CHECK_OK(langsvr_render(scene, &cam, &rb));
        CHECK(memcmp(plain_depth, ss_depth, pixels * sizeof(float)) == 0);
        rb.supersample = 0.5f;
        CHECK_STATUS(langsvr_render(scene, &cam, &rb), LANGSVR_ERROR_INVALID_ARGUMENT);
        CHECK(strstr(langsvr_last_error(), "supersample") != NULL);
        rb.supersample = 5.0f;
        CHECK_STATUS(langsvr_render(scene, &cam, &rb), LANGSVR_ERROR_INVALID_ARGUMENT);
        free(hi_depth);
        free(hi_alpha);
        free(ss_depth);
        free(ss_alpha);
        free(plain_depth);
    }

    /* Render argument checks. */
    memset(&rb, 0, sizeof rb);
    rb.struct_size = sizeof rb;
    rb.channels = LANGSVR_CHANNEL_RGB; /* but no buffer */
    CHECK_STATUS(langsvr_render(scene, &cam, &rb), LANGSVR_ERROR_INVALID_ARGUMENT);
    rb.struct_size = 0;
    rb.rgb = rgb1;
    CHECK_STATUS(langsvr_render(scene, &cam, &rb), LANGSVR_ERROR_VERSION);
    langsvr_scene_release(loaded);
    remove(path);
    /* The scene holds its context: the caller's reference may go first. */
    langsvr_context_release(ctx);
    ctx = NULL;

    /* A text query with a camera: 2D maps of the camera's size with values in (0, 1). */
    CHECK_OK(langsvr_query_options_init(&q, sizeof q));
    q.camera = &cam;
    REQUIRE(langsvr_query_text(&result, scene, "red ball", &q) == LANGSVR_OK);
    map = langsvr_query_result_relevancy_map(result, &w, &h);
    REQUIRE(map != NULL);
    CHECK(w == cam.width && h == cam.height);
    in_range = 1;
    for (k = 0; k < pixels; ++k) in_range &= map[k] > 0.0f && map[k] < 1.0f && !isnan(map[k]);
    CHECK(in_range);
    mask = langsvr_query_result_mask(result, &w, &h);
    REQUIRE(mask != NULL);
    CHECK(w == cam.width && h == cam.height);
    in_range = 1;
    for (k = 0; k < pixels; ++k) in_range &= mask[k] <= 1;
    CHECK(in_range);
    CHECK_OK(langsvr_query_result_best_pixel(result, &x, &y));
    CHECK(x >= 0 && x < cam.width && y >= 0 && y < cam.height);
    voxel_rel = langsvr_query_result_voxel_relevancy(result, &count);
    voxel_mask = langsvr_query_result_voxel_mask(result, &mask_count);
    CHECK(voxel_rel != NULL && voxel_mask != NULL && count == a.num_voxels && mask_count == a.num_voxels);

    /* Without a camera there is no 2D answer. */
    REQUIRE(langsvr_query_text(&plain, scene, "red ball", NULL) == LANGSVR_OK);
    CHECK(langsvr_query_result_relevancy_map(plain, &w, &h) == NULL && w == 0 && h == 0);
    CHECK(langsvr_query_result_mask(plain, NULL, NULL) == NULL);
    CHECK_STATUS(langsvr_query_result_best_pixel(plain, &x, &y), LANGSVR_ERROR_NOT_FOUND);
    langsvr_query_result_release(plain);
    CHECK_STATUS(langsvr_query_text(&plain, NULL, "red ball", NULL), LANGSVR_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(langsvr_query_text(&plain, scene, NULL, NULL), LANGSVR_ERROR_INVALID_ARGUMENT);
    q.voxel_threshold = 2.0f;
    CHECK_STATUS(langsvr_query_text(&plain, scene, "red ball", &q), LANGSVR_ERROR_INVALID_ARGUMENT);
    CHECK(plain == NULL);

    test_mesh(scene, result);

    /* Release the scene before the result: the result keeps the scene (and its context) alive
     * and is still readable. */
    langsvr_scene_release(scene);
    scene = NULL;
    map = langsvr_query_result_relevancy_map(result, &w, &h);
    CHECK(map != NULL && w == cam.width && h == cam.height);
    in_range = 1;
    for (k = 0; map && k < pixels; ++k) in_range &= map[k] > 0.0f && map[k] < 1.0f;
    CHECK(in_range);
    n = langsvr_query_result_num_instances(result);
    CHECK(n >= 0);
    for (i = 0; i < n; ++i) {
        uint64_t voxels = 0;
        float peak = 0;
        CHECK_OK(langsvr_query_result_instance(result, i, bmin, bmax, center, &voxels, &peak));
        CHECK(voxels > 0 && bmin[0] <= center[0] && center[0] <= bmax[0] && peak > 0);
    }
    CHECK_STATUS(langsvr_query_result_instance(result, n, bmin, bmax, center, NULL, NULL), LANGSVR_ERROR_NOT_FOUND);
    CHECK_STATUS(langsvr_query_result_best_box(result, bmin, bmax, center),
                 n > 0 ? LANGSVR_OK : LANGSVR_ERROR_NOT_FOUND);
    if (n > 0) {
        scratch_path(path, sizeof path, "capi_query.ply");
        CHECK_OK(langsvr_query_result_save_ply(result, path));
        remove(path);
        scratch_path(path, sizeof path, "capi_query.glb");
        CHECK_OK(langsvr_query_result_save_voxels(result, path));
        {
            FILE* f = fopen(path, "rb");
            char magic[4] = {0};
            CHECK(f != NULL && fread(magic, 1, 4, f) == 4 && memcmp(magic, "glTF", 4) == 0);
            if (f) fclose(f);
        }
        remove(path);
        scratch_path(path, sizeof path, "capi_query.obj");
        CHECK_STATUS(langsvr_query_result_save_voxels(result, path), LANGSVR_ERROR_INVALID_ARGUMENT);
    }
    CHECK_STATUS(langsvr_query_result_save_voxels(NULL, path), LANGSVR_ERROR_INVALID_ARGUMENT);
    langsvr_query_result_release(result);
    free(rgb1);
    free(rgb2);
}

int main(int argc, char** argv) {
    langsvr_context* ctx = NULL;

    snprintf(g_dir, sizeof g_dir, "%s", argc > 1 ? argv[1] : ".");
    test_version();
    test_status_strings();
    test_null_releases();
    test_options_versions();
    test_load_errors();
    test_thread_local_error();
    test_backends();
    test_clip_model_path();

    REQUIRE(langsvr_context_create(&ctx, NULL) == LANGSVR_OK);
    test_cancel(ctx);
    langsvr_context_release(ctx);
    /* Here the handles go in the reverse order: context, then scene, then the query result. */
    test_round_trip_and_query();
    test_cuda_backend();

    printf("capi: %d checks, %d failed\n", g_checks, g_failures);
    return g_failures == 0 ? 0 : 1;
}
