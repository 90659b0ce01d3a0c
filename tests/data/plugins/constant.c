/*
 * A classifier plugin written in C against include/exohal_plugin.h: it
 * answers level ground with the confidence of its one parameter. The tests
 * build it with cc, as it is and with a wrong ABI version or size
 * (-DABI_VERSION=..., -DSTRUCT_SIZE=...), and load it.
 */
#include "exohal_plugin.h"

#include <stdlib.h>
#include <string.h>

#ifndef ABI_VERSION
#define ABI_VERSION EXOHAL_ABI_VERSION
#endif
#ifndef STRUCT_SIZE
#define STRUCT_SIZE sizeof(exohal_descriptor)
#endif

#define STR(s) { (const uint8_t *)(s), sizeof(s) - 1 }

struct constant {
    float confidence;
};

static void set_error(exohal_error_buf *error, uint8_t kind, const char *message) {
    size_t n = strlen(message);
    if (n > error->cap) n = error->cap;
    memcpy(error->ptr, message, n);
    error->len = n;
    error->kind = kind;
}

static int32_t create(const exohal_param *params, size_t count, const exohal_build_info *info,
                      exohal_handle *out, exohal_error_buf *error) {
    (void)info;
    struct constant *c = malloc(sizeof *c);
    if (!c) {
        set_error(error, EXOHAL_ERROR_OTHER, "out of memory");
        return EXOHAL_STATUS_ERROR;
    }
    c->confidence = 0.9f;
    for (size_t i = 0; i < count; i++) {
        if (params[i].name.len == 10 && memcmp(params[i].name.ptr, "confidence", 10) == 0) {
            c->confidence = (float)params[i].value.float_;
        }
    }
    *out = c;
    return EXOHAL_STATUS_OK;
}

static int32_t start(exohal_handle device, exohal_error_buf *error) {
    (void)device;
    (void)error;
    return EXOHAL_STATUS_OK;
}

static int32_t classify(exohal_handle device, const exohal_frame_view *frame,
                        exohal_classification *out, exohal_error_buf *error) {
    struct constant *c = device;
    if (frame->len == 0) {
        set_error(error, EXOHAL_ERROR_BAD_FRAME, "c constant classifier: empty frame");
        return EXOHAL_STATUS_ERROR;
    }
    float rest = (1.0f - c->confidence) / 2.0f;
    out->t_ns = frame->t_ns;
    out->terrain = 1;
    out->confidence = c->confidence;
    out->probabilities[0] = rest;
    out->probabilities[1] = c->confidence;
    out->probabilities[2] = rest;
    return EXOHAL_STATUS_OK;
}

static void destroy(exohal_handle device) { free(device); }

static const exohal_classifier_table table = {create, start, classify, start, destroy};

static const exohal_param_spec params[] = {{
    STR("confidence"),
    STR("confidence of its answer"),
    EXOHAL_KIND_CLASSIFIER,
    {EXOHAL_PARAM_FLOAT, 0, 0, 0.9, {0, 0}, 0, 0},
    0.34,
    1.0,
}};

#ifdef WILD_NAME
/* A name pointer into nothing: the host must refuse it, not read it. */
#define NAME { (const uint8_t *)0x10, 10 }
#else
#define NAME STR("c-constant")
#endif

static const exohal_descriptor descriptor = {
    ABI_VERSION,
    STRUCT_SIZE,
    NAME,
    STR("1.0.0"),
    STR("level ground, always, from C"),
    EXOHAL_KIND_CLASSIFIER,
    EXOHAL_FLAG_READS_PIXELS,
    params,
    1,
    NULL,
    &table,
    NULL,
    NULL,
};

const exohal_descriptor *exohal_plugin_descriptor(void) { return &descriptor; }
