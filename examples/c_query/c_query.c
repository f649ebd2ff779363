/* SPDX-License-Identifier: Apache-2.0 */
/* c_query: ask a langsvr scene where something is, from plain C99.
 *
 *     c_query <scene.lsvr> "<text>" [out.ppm]
 *
 * Loads the scene, prints its facts, renders its first stored camera (or a camera looking at the
 * scene from outside if it stores none) to out.ppm (default c_query.ppm), asks the text query for
 * that camera and prints the best pixel, the best 3D box and the number of instances. The 2D
 * relevancy map goes next to the image as <out>.relevancy.pgm. Binary PPM/PGM need no image
 * library. Every status is checked; a failure prints langsvr_last_error() and exits with 1. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <langsvr/langsvr.h>

/* Prints the failed call with the library's message and jumps to the clean-up. */
#define TRY(call) \
    do { \
        const langsvr_status try_status_ = (call); \
        if (try_status_ != LANGSVR_OK) { \
            fprintf(stderr, "c_query: %s failed: %s: %s\n", #call, langsvr_status_string(try_status_), \
                    langsvr_last_error()); \
            goto done; \
        } \
    } while (0)

static unsigned char to_byte(float v) {
    if (!(v > 0.0f)) return 0; /* also NaN */
    if (v >= 1.0f) return 255;
    return (unsigned char)(v * 255.0f + 0.5f);
}

/* Writes [height, width, channels] floats in [0, 1] as binary PPM (3 channels) or PGM (1). */
static int write_pnm(const char* path, const float* pixels, int32_t width, int32_t height, int channels) {
    size_t i, n = (size_t)width * (size_t)height * (size_t)channels;
    FILE* f = fopen(path, "wb");
    if (!f) {
        fprintf(stderr, "c_query: cannot write %s\n", path);
        return 0;
    }
    fprintf(f, "P%c\n%d %d\n255\n", channels == 3 ? '6' : '5', (int)width, (int)height);
    for (i = 0; i < n; ++i) fputc(to_byte(pixels[i]), f);
    if (fclose(f) != 0) {
        fprintf(stderr, "c_query: error writing %s\n", path);
        return 0;
    }
    return 1;
}

int main(int argc, char** argv) {
    const char* scene_path;
    const char* text;
    const char* image_path;
    char map_path[4096];
    size_t stem;
    langsvr_context* context = NULL;
    langsvr_scene* scene = NULL;
    langsvr_query_result* result = NULL;
    langsvr_scene_info info;
    langsvr_camera camera;
    langsvr_render_buffers buffers;
    langsvr_query_options options;
    float* rgb = NULL;
    const float* map;
    int32_t map_width = 0, map_height = 0, x = 0, y = 0, instances;
    double box_min[3], box_max[3], center[3];
    langsvr_status s;
    int exit_code = 1;

    if (argc < 3 || argc > 4) {
        fprintf(stderr, "usage: %s <scene.lsvr> \"<text>\" [out.ppm]\n", argv[0]);
        return 2;
    }
    scene_path = argv[1];
    text = argv[2];
    image_path = argc > 3 ? argv[3] : "c_query.ppm";
    stem = strlen(image_path);
    if (stem >= 4 && strcmp(image_path + stem - 4, ".ppm") == 0) stem -= 4;
    if (stem + sizeof ".relevancy.pgm" > sizeof map_path) {
        fprintf(stderr, "c_query: output path too long\n");
        return 2;
    }
    memcpy(map_path, image_path, stem);
    strcpy(map_path + stem, ".relevancy.pgm");

    if (langsvr_version() != LANGSVR_VERSION_NUMBER)
        fprintf(stderr, "c_query: warning: built with langsvr %s headers, running with library %s\n",
                LANGSVR_VERSION_STRING, langsvr_version_string());

    /* Defaults: the best backend available, all cores. */
    TRY(langsvr_context_create(&context, NULL));
    printf("langsvr %s, backend: %s\n", langsvr_version_string(), langsvr_context_backend_name(context));

    TRY(langsvr_scene_load(&scene, context, scene_path));
    memset(&info, 0, sizeof info);
    info.struct_size = sizeof info;
    TRY(langsvr_scene_get_info(scene, &info));
    printf("scene %s: %llu voxels, %llu grid points, SH degree %d%s\n", scene_path, (unsigned long long)info.num_voxels,
           (unsigned long long)info.num_grid_points, (int)info.sh_degree, info.unbounded ? ", unbounded" : "");
    printf("  bounds [%.3f %.3f %.3f] .. [%.3f %.3f %.3f], %d stored cameras\n", info.bounds_min[0], info.bounds_min[1],
           info.bounds_min[2], info.bounds_max[0], info.bounds_max[1], info.bounds_max[2], (int)info.num_cameras);
    printf("  language: %s (%d levels, %d feature channels, %d-d embeddings)\n", info.has_language ? "yes" : "no",
           (int)info.num_levels, (int)info.feature_dim, (int)info.embedding_dim);

    if (info.num_cameras > 0) {
        TRY(langsvr_scene_get_camera(scene, 0, &camera));
    } else {
        /* From outside the bounds, on the diagonal, a little above; +z is up. */
        const double target[3] = {0.5 * (info.bounds_min[0] + info.bounds_max[0]),
                                  0.5 * (info.bounds_min[1] + info.bounds_max[1]),
                                  0.5 * (info.bounds_min[2] + info.bounds_max[2])};
        const double size = info.bounds_max[0] - info.bounds_min[0];
        const double eye[3] = {target[0] + 1.2 * size, target[1] - 1.2 * size, target[2] + 0.6 * size};
        const double up[3] = {0.0, 0.0, 1.0};
        TRY(langsvr_camera_look_at(&camera, eye, target, up, 256, 192, 60.0));
    }

    rgb = (float*)malloc((size_t)camera.width * (size_t)camera.height * 3 * sizeof(float));
    if (!rgb) {
        fprintf(stderr, "c_query: out of memory\n");
        goto done;
    }
    memset(&buffers, 0, sizeof buffers);
    buffers.struct_size = sizeof buffers;
    buffers.channels = LANGSVR_CHANNEL_RGB;
    buffers.rgb = rgb;
    TRY(langsvr_render(scene, &camera, &buffers));
    if (!write_pnm(image_path, rgb, camera.width, camera.height, 3)) goto done;
    printf("rendered %dx%d -> %s\n", (int)camera.width, (int)camera.height, image_path);

    TRY(langsvr_query_options_init(&options, sizeof options));
    options.camera = &camera;
    TRY(langsvr_query_text(&result, scene, text, &options));
    printf("query \"%s\":\n", text);

    map = langsvr_query_result_relevancy_map(result, &map_width, &map_height);
    if (map && write_pnm(map_path, map, map_width, map_height, 1))
        printf("  relevancy map %dx%d -> %s\n", (int)map_width, (int)map_height, map_path);

    s = langsvr_query_result_best_pixel(result, &x, &y);
    if (s == LANGSVR_OK) {
        const double relevancy = map ? map[(size_t)y * (size_t)map_width + (size_t)x] : 0.0;
        printf("  best pixel: (%d, %d) relevancy %.3f\n", (int)x, (int)y, relevancy);
    } else {
        TRY(s);
    }

    s = langsvr_query_result_best_box(result, box_min, box_max, center);
    if (s == LANGSVR_OK)
        printf("  best box: [%.3f %.3f %.3f] .. [%.3f %.3f %.3f], centre (%.3f, %.3f, %.3f)\n", box_min[0], box_min[1],
               box_min[2], box_max[0], box_max[1], box_max[2], center[0], center[1], center[2]);
    else if (s == LANGSVR_ERROR_NOT_FOUND)
        printf("  best box: none (no voxel passed the relevancy threshold)\n");
    else
        TRY(s);

    instances = langsvr_query_result_num_instances(result);
    printf("  instances: %d\n", (int)instances);
    exit_code = 0;

done:
    /* Any order works: a result holds its scene, a scene holds its context. NULL is a no-op. */
    free(rgb);
    langsvr_query_result_release(result);
    langsvr_scene_release(scene);
    langsvr_context_release(context);
    return exit_code;
}
