/* SPDX-License-Identifier: Apache-2.0 */
/* Compile-only: the public C headers under strict C99 (-std=c99 -Wall -Wextra -pedantic -Werror).
 * The function below is never called; it uses the API the way a C program does, so a header that
 * needs C++, a newer C, a compiler extension or that has a const mistake fails the build. */
#include "langsvr/langsvr.h"
#include "langsvr/langsvr_format.h"
#include "langsvr/langsvr_version.h"

#include <string.h>

/* The version macros are integer constant expressions. */
typedef char langsvr_c99_version_is_constant[LANGSVR_VERSION_NUMBER >= 0 ? 1 : -1];
/* Option structs start with their size; status codes are fixed-width. */
typedef char langsvr_c99_struct_size_first[offsetof(langsvr_train_options, struct_size) == 0 ? 1 : -1];
typedef char langsvr_c99_status_is_32_bits[sizeof(langsvr_status) == 4 ? 1 : -1];

static int32_t c99_progress(void* payload, const langsvr_progress* progress) {
    (void)payload;
    return progress->iteration > progress->total;
}

static int32_t c99_encode(void* payload, const char* text_utf8, float* out, size_t dim) {
    (void)payload;
    (void)text_utf8;
    memset(out, 0, dim * sizeof *out);
    return 0;
}

static void c99_log(void* payload, int32_t level, const char* message) {
    (void)payload;
    (void)level;
    (void)message;
}

int langsvr_c99_usage(const char* path);
int langsvr_c99_usage(const char* path) {
    langsvr_context_options copts;
    langsvr_query_options qopts;
    langsvr_train_options topts;
    langsvr_context* ctx = NULL;
    langsvr_scene* scene = NULL;
    langsvr_query_result* result = NULL;
    langsvr_scene_info info;
    langsvr_camera camera;
    langsvr_render_buffers buffers;
    LangsvrFileHeader header;
    const double eye[3] = {0, -2, 1}, target[3] = {0, 0, 0}, up[3] = {0, 0, 1};
    double box_min[3], box_max[3], center[3];
    float rgb[4 * 4 * 3], peak = 0;
    const float* map;
    const uint8_t* mask;
    int32_t w = 0, h = 0, x = 0, y = 0;
    uint64_t count = 0;
    langsvr_status s;

    memset(&header, 0, sizeof header);
    memcpy(header.magic, LANGSVR_FORMAT_MAGIC, LANGSVR_FORMAT_MAGIC_SIZE);
    header.version_major = LANGSVR_FORMAT_VERSION_MAJOR;

    s = langsvr_context_options_init(&copts, sizeof copts);
    copts.backend = LANGSVR_BACKEND_CPU;
    copts.log_fn = c99_log;
    copts.encode_text = c99_encode;
    s = langsvr_context_create(&ctx, &copts);
    s = langsvr_scene_load(&scene, ctx, path);
    info.struct_size = sizeof info;
    s = langsvr_scene_get_info(scene, &info);
    s = langsvr_camera_look_at(&camera, eye, target, up, 4, 4, 60.0);
    memset(&buffers, 0, sizeof buffers);
    buffers.struct_size = sizeof buffers;
    buffers.channels = LANGSVR_CHANNEL_RGB;
    buffers.rgb = rgb;
    s = langsvr_render(scene, &camera, &buffers);
    s = langsvr_query_options_init(&qopts, sizeof qopts);
    qopts.camera = &camera;
    s = langsvr_query_text(&result, scene, "red ball", &qopts);
    map = langsvr_query_result_relevancy_map(result, &w, &h);
    mask = langsvr_query_result_mask(result, &w, &h);
    s = langsvr_query_result_best_pixel(result, &x, &y);
    s = langsvr_query_result_best_box(result, box_min, box_max, center);
    s = langsvr_query_result_instance(result, 0, box_min, box_max, NULL, &count, &peak);
    (void)langsvr_query_result_voxel_relevancy(result, &count);
    (void)langsvr_query_result_voxel_mask(result, &count);
    s = langsvr_query_result_num_instances(result) > 0 ? langsvr_query_result_save_ply(result, path) : LANGSVR_OK;
    s = langsvr_train_options_init(&topts, sizeof topts);
    topts.progress_fn = c99_progress;
    langsvr_query_result_release(result);
    langsvr_scene_release(scene);
    scene = NULL;
    s = langsvr_train(&scene, ctx, "synth", &topts);
    s = langsvr_scene_save(scene, path);
    langsvr_scene_release(scene);
    langsvr_context_release(ctx);
    return s == LANGSVR_OK && map && mask && langsvr_last_error()[0] == '\0' &&
           langsvr_status_string(s)[0] != '\0' && langsvr_version() != 0 && langsvr_version_string() != NULL;
}
