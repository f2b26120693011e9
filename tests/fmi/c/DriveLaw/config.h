/* DriveLaw: a drive speed law as an FMI 3.0 co-simulation FMU with a variable of every FMI 3.0 type.
   Built on the Reference FMUs' framework (tests/fmi/reference/src); written for the bench's tests,
   sharing no code with the bench. The law (memoryless, so a CAN log can be checked frame by frame):
     err = speed_ref [rpm] - speed [rad/s] * 60 / (2 pi)
     iq  = clamp(gains[0] * err, -i_max, i_max)  [A], sent in kA;   id = gains[1] [A]
     enable = enable_req && v_dc > 0.3 kV && mode_req == CURRENT;   mode = enable ? CURRENT : STANDBY
   while not enabled iq = id = 0. */
#ifndef config_h
#define config_h

#include <stddef.h>
#include <stdbool.h>
#include <stdint.h>

#define MODEL_IDENTIFIER DriveLaw
#define INSTANTIATION_TOKEN "{5b6c3c0e-2f0e-4f55-9f3c-0d7e11a1d0a1}"

#define CO_SIMULATION

#define GET_FLOAT32
#define GET_INT8
#define GET_UINT8
#define GET_INT16
#define GET_UINT16
#define GET_INT32
#define GET_UINT32
#define GET_INT64
#define GET_UINT64
#define GET_BOOLEAN
#define GET_STRING
#define GET_BINARY
#define SET_FLOAT32
#define SET_FLOAT64
#define SET_INT16
#define SET_INT32
#define SET_INT64
#define SET_UINT64
#define SET_BOOLEAN
#define SET_STRING
#define SET_BINARY

#define FIXED_SOLVER_STEP 0.005
#define DEFAULT_STOP_TIME 1e9

#define STRING_MAX_LEN 64
#define BINARY_MAX_LEN 64

typedef enum {
    vr_time, vr_speed_ref, vr_speed, vr_v_dc, vr_torque, vr_enable_req, vr_mode_req, vr_spare, vr_tag, vr_blob,
    vr_gains, vr_i_max,
    vr_id_ref, vr_iq_ref, vr_enable, vr_mode, vr_steps, vr_t_ms, vr_err_sign, vr_vdc_volts, vr_tag_len,
    vr_blob_len, vr_echo, vr_tag_out, vr_blob_out, vr_torque_out
} ValueReference;

typedef enum { STANDBY = 1, CURRENT = 2 } DriveMode;

typedef struct {
    int16_t speed_ref;
    float speed;
    double v_dc;
    int32_t torque;
    bool enable_req;
    int64_t mode_req;
    uint64_t spare;
    char tag[STRING_MAX_LEN];
    size_t blob_size;
    char blob[BINARY_MAX_LEN];
    double gains[2];
    float i_max;
    float id_ref;
    double iq_ref;
    bool enable;
    int64_t mode;
} ModelData;

#endif
