/* Prints the size of every type of exohal_plugin.h and the offset of every
 * field, one per line ("type size N", "type.field N"), for the layout test. */
#include "exohal_plugin.h"

#include <stdio.h>

#define SIZE(t) printf(#t " size %zu\n", sizeof(t))
#define AT(t, f) printf(#t "." #f " %zu\n", offsetof(t, f))

int main(void) {
    SIZE(exohal_str);
    SIZE(exohal_param_value);
    AT(exohal_param_value, integer);
    AT(exohal_param_value, float_);
    AT(exohal_param_value, string);
    AT(exohal_param_value, floats);
    AT(exohal_param_value, float_count);
    SIZE(exohal_param_spec);
    AT(exohal_param_spec, doc);
    AT(exohal_param_spec, kinds);
    AT(exohal_param_spec, default_);
    AT(exohal_param_spec, min);
    AT(exohal_param_spec, max);
    SIZE(exohal_param);
    AT(exohal_param, value);
    SIZE(exohal_error_buf);
    AT(exohal_error_buf, len);
    AT(exohal_error_buf, cap);
    AT(exohal_error_buf, ptr);
    SIZE(exohal_host_services);
    AT(exohal_host_services, now_ns);
    AT(exohal_host_services, body_hip);
    SIZE(exohal_build_info);
    AT(exohal_build_info, leg);
    AT(exohal_build_info, pixels_needed);
    AT(exohal_build_info, seed);
    AT(exohal_build_info, host);
    SIZE(exohal_frame_view);
    AT(exohal_frame_view, width);
    AT(exohal_frame_view, height);
    AT(exohal_frame_view, format);
    AT(exohal_frame_view, truth);
    AT(exohal_frame_view, data);
    AT(exohal_frame_view, len);
    SIZE(exohal_classification);
    AT(exohal_classification, terrain);
    AT(exohal_classification, confidence);
    AT(exohal_classification, probabilities);
    SIZE(exohal_imu_sample);
    AT(exohal_imu_sample, hip_flexion_rad);
    AT(exohal_imu_sample, hip_velocity_rad_s);
    AT(exohal_imu_sample, calibration);
    SIZE(exohal_motor_command);
    AT(exohal_motor_command, velocity_rad_s);
    SIZE(exohal_motor_state);
    AT(exohal_motor_state, position_rad);
    AT(exohal_motor_state, velocity_rad_s);
    AT(exohal_motor_state, current_a);
    AT(exohal_motor_state, temperature_c);
    AT(exohal_motor_state, fault);
    SIZE(exohal_camera_table);
    AT(exohal_camera_table, read);
    AT(exohal_camera_table, destroy);
    SIZE(exohal_classifier_table);
    AT(exohal_classifier_table, classify);
    AT(exohal_classifier_table, destroy);
    SIZE(exohal_imu_table);
    AT(exohal_imu_table, read);
    AT(exohal_imu_table, destroy);
    SIZE(exohal_motor_table);
    AT(exohal_motor_table, write);
    AT(exohal_motor_table, read);
    AT(exohal_motor_table, destroy);
    SIZE(exohal_descriptor);
    AT(exohal_descriptor, struct_size);
    AT(exohal_descriptor, name);
    AT(exohal_descriptor, version);
    AT(exohal_descriptor, summary);
    AT(exohal_descriptor, kinds);
    AT(exohal_descriptor, flags);
    AT(exohal_descriptor, params);
    AT(exohal_descriptor, param_count);
    AT(exohal_descriptor, camera);
    AT(exohal_descriptor, classifier);
    AT(exohal_descriptor, imu);
    AT(exohal_descriptor, motor);
    return 0;
}
