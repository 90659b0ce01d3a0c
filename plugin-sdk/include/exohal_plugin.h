/*
 * exohal plugin C ABI, version 1: the same types as exohal_plugin::abi
 * (plugin-sdk/src/abi.rs), for plugins written in C or C++. A test of the
 * workspace compiles this header and compares every size and offset with
 * the Rust definitions.
 *
 * A library exports one function:
 *
 *     const exohal_descriptor *exohal_plugin_descriptor(void);
 *
 * Rules: strings are UTF-8 with a length, no NUL needed; memory is freed by
 * the side that allocated it; nothing may unwind or longjmp across the
 * boundary; a device handle is used by one thread at a time.
 */
#ifndef EXOHAL_PLUGIN_H
#define EXOHAL_PLUGIN_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define EXOHAL_ABI_VERSION 1u

#define EXOHAL_KIND_CAMERA 1u
#define EXOHAL_KIND_CLASSIFIER 2u
#define EXOHAL_KIND_IMU 4u
#define EXOHAL_KIND_MOTOR 8u

#define EXOHAL_FLAG_READS_PIXELS 1u
#define EXOHAL_FLAG_HARDWARE 2u

#define EXOHAL_PARAM_BOOL 1
#define EXOHAL_PARAM_INT 2
#define EXOHAL_PARAM_FLOAT 3
#define EXOHAL_PARAM_STRING 4
#define EXOHAL_PARAM_FLOATS 5

#define EXOHAL_STATUS_OK 0
#define EXOHAL_STATUS_NONE 1
#define EXOHAL_STATUS_ERROR 2
#define EXOHAL_STATUS_PANIC 3

#define EXOHAL_ERROR_TIMEOUT 0
#define EXOHAL_ERROR_BAD_FRAME 1
#define EXOHAL_ERROR_BUSY 2
#define EXOHAL_ERROR_DISCONNECTED 3
#define EXOHAL_ERROR_CONFIG 4
#define EXOHAL_ERROR_DEVICE_FAULT 5
#define EXOHAL_ERROR_UNSUPPORTED 6
#define EXOHAL_ERROR_OTHER 7

#define EXOHAL_NO_LEG 255
#define EXOHAL_NO_TERRAIN 255
#define EXOHAL_PIXEL_RGB8 0
#define EXOHAL_PIXEL_JPEG 1
#define EXOHAL_MOTOR_RELEASE 0
#define EXOHAL_MOTOR_VELOCITY 1

typedef struct exohal_str {
    const uint8_t *ptr;
    size_t len;
} exohal_str;

typedef struct exohal_param_value {
    uint8_t ty;
    uint8_t boolean;
    int64_t integer;
    double float_;
    exohal_str string;
    const double *floats;
    size_t float_count;
} exohal_param_value;

typedef struct exohal_param_spec {
    exohal_str name;
    exohal_str doc;
    uint32_t kinds;
    exohal_param_value default_;
    double min;
    double max;
} exohal_param_spec;

typedef struct exohal_param {
    exohal_str name;
    exohal_param_value value;
} exohal_param;

typedef struct exohal_error_buf {
    uint8_t kind;
    size_t len;
    size_t cap;
    uint8_t *ptr;
} exohal_error_buf;

typedef struct exohal_host_services {
    const void *ctx;
    uint64_t (*now_ns)(const void *ctx);
    uint8_t (*body_hip)(const void *ctx, uint8_t leg, double *out);
} exohal_host_services;

typedef struct exohal_build_info {
    exohal_str section;
    uint8_t leg;
    uint8_t pixels_needed;
    uint64_t seed;
    const exohal_host_services *host;
} exohal_build_info;

typedef struct exohal_frame_view {
    uint64_t t_ns;
    uint32_t width;
    uint32_t height;
    uint8_t format;
    uint8_t truth;
    const uint8_t *data;
    size_t len;
} exohal_frame_view;

typedef struct exohal_classification {
    uint64_t t_ns;
    uint8_t terrain;
    float confidence;
    float probabilities[3];
} exohal_classification;

typedef struct exohal_imu_sample {
    uint64_t t_ns;
    double hip_flexion_rad;
    double hip_velocity_rad_s;
    uint8_t calibration[4];
} exohal_imu_sample;

typedef struct exohal_motor_command {
    uint8_t kind;
    double velocity_rad_s;
} exohal_motor_command;

typedef struct exohal_motor_state {
    uint64_t t_ns;
    double position_rad;
    double velocity_rad_s;
    double current_a;
    double temperature_c;
    uint8_t fault;
} exohal_motor_state;

typedef void *exohal_handle;
typedef int32_t (*exohal_create_fn)(const exohal_param *params, size_t count,
                                    const exohal_build_info *info, exohal_handle *out,
                                    exohal_error_buf *error);
typedef int32_t (*exohal_lifecycle_fn)(exohal_handle device, exohal_error_buf *error);
typedef void (*exohal_destroy_fn)(exohal_handle device);

typedef struct exohal_camera_table {
    exohal_create_fn create;
    exohal_lifecycle_fn start;
    int32_t (*read)(exohal_handle device, exohal_frame_view *out, exohal_error_buf *error);
    exohal_lifecycle_fn stop;
    exohal_destroy_fn destroy;
} exohal_camera_table;

typedef struct exohal_classifier_table {
    exohal_create_fn create;
    exohal_lifecycle_fn start;
    int32_t (*classify)(exohal_handle device, const exohal_frame_view *frame,
                        exohal_classification *out, exohal_error_buf *error);
    exohal_lifecycle_fn stop;
    exohal_destroy_fn destroy;
} exohal_classifier_table;

typedef struct exohal_imu_table {
    exohal_create_fn create;
    exohal_lifecycle_fn start;
    int32_t (*read)(exohal_handle device, exohal_imu_sample *out, exohal_error_buf *error);
    exohal_lifecycle_fn stop;
    exohal_destroy_fn destroy;
} exohal_imu_table;

typedef struct exohal_motor_table {
    exohal_create_fn create;
    exohal_lifecycle_fn start;
    int32_t (*write)(exohal_handle device, exohal_motor_command command,
                     exohal_error_buf *error);
    int32_t (*read)(exohal_handle device, exohal_motor_state *out, exohal_error_buf *error);
    exohal_lifecycle_fn stop;
    exohal_destroy_fn destroy;
} exohal_motor_table;

typedef struct exohal_descriptor {
    uint32_t abi_version;
    uint32_t struct_size;
    exohal_str name;
    exohal_str version;
    exohal_str summary;
    uint32_t kinds;
    uint32_t flags;
    const exohal_param_spec *params;
    size_t param_count;
    const exohal_camera_table *camera;
    const exohal_classifier_table *classifier;
    const exohal_imu_table *imu;
    const exohal_motor_table *motor;
} exohal_descriptor;

const exohal_descriptor *exohal_plugin_descriptor(void);

#ifdef __cplusplus
}
#endif

#endif
