/* SPDX-License-Identifier: Apache-2.0 */
/* A consumer built with nothing but `cc pkgconfig_consumer.c $(pkg-config --cflags --libs langsvr)`:
 * trains the tiny procedural scene and saves it, for the package test's c_query run.
 *
 *     pkgconfig_consumer <out.lsvr> [iterations [views [size]]] */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <langsvr/langsvr.h>
#include <langsvr/langsvr_format.h>

static int fail(const char* what, langsvr_status s) {
    fprintf(stderr, "pkgconfig_consumer: %s: %s: %s\n", what, langsvr_status_string(s), langsvr_last_error());
    return 1;
}

int main(int argc, char** argv) {
    langsvr_context* ctx = NULL;
    langsvr_scene* scene = NULL;
    langsvr_train_options t;
    langsvr_status s;
    unsigned char magic[LANGSVR_FORMAT_MAGIC_SIZE];
    FILE* f;
    int rc = 1;

    if (argc < 2 || argc > 5) {
        fprintf(stderr, "usage: %s <out.lsvr> [iterations [views [size]]]\n", argv[0]);
        return 2;
    }
    if (langsvr_version() != LANGSVR_VERSION_NUMBER) {
        fprintf(stderr, "pkgconfig_consumer: headers %s, library %s\n", LANGSVR_VERSION_STRING,
                langsvr_version_string());
        return 1;
    }
    if ((s = langsvr_context_create(&ctx, NULL)) != LANGSVR_OK) return fail("langsvr_context_create", s);
    if ((s = langsvr_train_options_init(&t, sizeof t)) != LANGSVR_OK) {
        fail("langsvr_train_options_init", s);
        goto done;
    }
    t.iterations = argc > 2 ? atoi(argv[2]) : 100;
    t.synth_views = argc > 3 ? atoi(argv[3]) : 8;
    t.synth_width = t.synth_height = argc > 4 ? atoi(argv[4]) : 32;
    if ((s = langsvr_train(&scene, ctx, "synth", &t)) != LANGSVR_OK) {
        fail("langsvr_train", s);
        goto done;
    }
    if ((s = langsvr_scene_save(scene, argv[1])) != LANGSVR_OK) {
        fail("langsvr_scene_save", s);
        goto done;
    }
    /* The file starts with the magic of langsvr_format.h. */
    f = fopen(argv[1], "rb");
    if (!f || fread(magic, 1, sizeof magic, f) != sizeof magic ||
        memcmp(magic, LANGSVR_FORMAT_MAGIC, sizeof magic) != 0) {
        fprintf(stderr, "pkgconfig_consumer: %s does not start with the .lsvr magic\n", argv[1]);
        if (f) fclose(f);
        goto done;
    }
    fclose(f);
    printf("pkgconfig_consumer: wrote %s\n", argv[1]);
    rc = 0;
done:
    langsvr_scene_release(scene);
    langsvr_context_release(ctx);
    return rc;
}
