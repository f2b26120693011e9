/* DriveLaw: see config.h for the law. */
#include <math.h>
#include <string.h>
#include "config.h"
#include "model.h"

#define PI 3.14159265358979323846

Status setStartValues(ModelInstance *comp) {
    M(speed_ref) = 0; M(speed) = 0.0f; M(v_dc) = 0.0; M(torque) = 0;
    M(enable_req) = false; M(mode_req) = STANDBY; M(spare) = 7;
    strncpy(M(tag), "none", STRING_MAX_LEN);
    M(blob_size) = 0;
    M(gains)[0] = 2.0; M(gains)[1] = 0.0;
    M(i_max) = 1500.0f;
    comp->isDirtyValues = true;
    return OK;
}

Status calculateValues(ModelInstance *comp) {
    double err = (double)M(speed_ref) - (double)M(speed) * 60.0 / (2.0 * PI);
    double iq = M(gains)[0] * err;
    double lim = (double)M(i_max);
    if (iq > lim) iq = lim;
    if (iq < -lim) iq = -lim;
    M(enable) = M(enable_req) && M(v_dc) > 0.3 && M(mode_req) == CURRENT;
    M(mode) = M(enable) ? CURRENT : STANDBY;
    M(iq_ref) = M(enable) ? iq / 1000.0 : 0.0;          /* kA */
    M(id_ref) = M(enable) ? (float)M(gains)[1] : 0.0f;
    comp->isDirtyValues = false;
    return OK;
}

#define GET(T, CASES) \
Status get##T(ModelInstance* comp, ValueReference vr, VALUE_T values[], size_t nValues, size_t* index) { \
    calculateValues(comp); \
    switch (vr) { CASES \
    default: logError(comp, "Get " #T " is not allowed for value reference %u.", vr); return Error; } \
    return OK; }
#define ONE(VR, X) case VR: ASSERT_NVALUES(1); values[(*index)++] = (X); break;

#define VALUE_T float
GET(Float32, ONE(vr_speed, M(speed)) ONE(vr_i_max, M(i_max)) ONE(vr_id_ref, M(id_ref)))
#undef VALUE_T
#define VALUE_T int8_t
GET(Int8, ONE(vr_err_sign, (int8_t)((M(speed_ref) > M(speed) * 60.0 / (2.0 * PI)) - (M(speed_ref) < M(speed) * 60.0 / (2.0 * PI)))))
#undef VALUE_T
#define VALUE_T uint8_t
GET(UInt8, ONE(vr_tag_len, (uint8_t)strlen(M(tag))))
#undef VALUE_T
#define VALUE_T int16_t
GET(Int16, ONE(vr_speed_ref, M(speed_ref)) ONE(vr_echo, M(speed_ref)))
#undef VALUE_T
#define VALUE_T uint16_t
GET(UInt16, ONE(vr_vdc_volts, (uint16_t)lround(M(v_dc) * 1000.0)))
#undef VALUE_T
#define VALUE_T int32_t
GET(Int32, ONE(vr_torque, M(torque)) ONE(vr_torque_out, M(torque)))
#undef VALUE_T
#define VALUE_T uint32_t
GET(UInt32, ONE(vr_steps, (uint32_t)lround(comp->time / FIXED_SOLVER_STEP)))
#undef VALUE_T
#define VALUE_T int64_t
GET(Int64, ONE(vr_t_ms, (int64_t)llround(comp->time * 1000.0)) ONE(vr_mode_req, M(mode_req)) ONE(vr_mode, M(mode)))
#undef VALUE_T
#define VALUE_T uint64_t
GET(UInt64, ONE(vr_spare, M(spare)) ONE(vr_blob_len, (uint64_t)M(blob_size)))
#undef VALUE_T
#define VALUE_T bool
GET(Boolean, ONE(vr_enable_req, M(enable_req)) ONE(vr_enable, M(enable)))
#undef VALUE_T

Status getFloat64(ModelInstance* comp, ValueReference vr, double values[], size_t nValues, size_t* index) {
    calculateValues(comp);
    switch (vr) {
    ONE(vr_time, comp->time)
    ONE(vr_v_dc, M(v_dc))
    ONE(vr_iq_ref, M(iq_ref))
    case vr_gains:
        ASSERT_NVALUES(2);
        values[(*index)++] = M(gains)[0];
        values[(*index)++] = M(gains)[1];
        break;
    default: logError(comp, "Get Float64 is not allowed for value reference %u.", vr); return Error;
    }
    return OK;
}

Status getString(ModelInstance* comp, ValueReference vr, const char* values[], size_t nValues, size_t* index) {
    switch (vr) {
    ONE(vr_tag, M(tag))
    ONE(vr_tag_out, M(tag))
    default: logError(comp, "Get String is not allowed for value reference %u.", vr); return Error;
    }
    return OK;
}

Status getBinary(ModelInstance* comp, ValueReference vr, size_t sizes[], const char* values[], size_t nValues, size_t* index) {
    switch (vr) {
    case vr_blob: case vr_blob_out:
        ASSERT_NVALUES(1);
        values[*index] = M(blob);
        sizes[(*index)++] = M(blob_size);
        break;
    default: logError(comp, "Get Binary is not allowed for value reference %u.", vr); return Error;
    }
    return OK;
}

#define SET(T, CASES) \
Status set##T(ModelInstance* comp, ValueReference vr, const VALUE_T values[], size_t nValues, size_t* index) { \
    switch (vr) { CASES \
    default: logError(comp, "Set " #T " is not allowed for value reference %u.", vr); return Error; } \
    comp->isDirtyValues = true; return OK; }
#define PUT(VR, X) case VR: ASSERT_NVALUES(1); (X) = values[(*index)++]; break;

#define VALUE_T float
SET(Float32, PUT(vr_speed, M(speed)) PUT(vr_i_max, M(i_max)))
#undef VALUE_T
#define VALUE_T int16_t
SET(Int16, PUT(vr_speed_ref, M(speed_ref)))
#undef VALUE_T
#define VALUE_T int32_t
SET(Int32, PUT(vr_torque, M(torque)))
#undef VALUE_T
#define VALUE_T int64_t
SET(Int64, PUT(vr_mode_req, M(mode_req)))
#undef VALUE_T
#define VALUE_T uint64_t
SET(UInt64, PUT(vr_spare, M(spare)))
#undef VALUE_T
#define VALUE_T bool
SET(Boolean, PUT(vr_enable_req, M(enable_req)))
#undef VALUE_T

Status setFloat64(ModelInstance* comp, ValueReference vr, const double values[], size_t nValues, size_t* index) {
    switch (vr) {
    PUT(vr_v_dc, M(v_dc))
    case vr_gains:
        if (comp->state != Instantiated && comp->state != InitializationMode) {
            logError(comp, "gains is a fixed parameter: set it before initialization.");
            return Error;
        }
        ASSERT_NVALUES(2);
        M(gains)[0] = values[(*index)++];
        M(gains)[1] = values[(*index)++];
        break;
    default: logError(comp, "Set Float64 is not allowed for value reference %u.", vr); return Error;
    }
    comp->isDirtyValues = true;
    return OK;
}

Status setString(ModelInstance* comp, ValueReference vr, const char* const values[], size_t nValues, size_t* index) {
    switch (vr) {
    case vr_tag:
        ASSERT_NVALUES(1);
        strncpy(M(tag), values[(*index)++], STRING_MAX_LEN - 1);
        M(tag)[STRING_MAX_LEN - 1] = 0;
        break;
    default: logError(comp, "Set String is not allowed for value reference %u.", vr); return Error;
    }
    return OK;
}

Status setBinary(ModelInstance* comp, ValueReference vr, const size_t size[], const char* const values[], size_t nValues, size_t* index) {
    switch (vr) {
    case vr_blob:
        ASSERT_NVALUES(1);
        if (size[*index] > BINARY_MAX_LEN) { logError(comp, "blob: at most %d bytes.", BINARY_MAX_LEN); return Error; }
        M(blob_size) = size[*index];
        memcpy(M(blob), values[(*index)++], M(blob_size));
        break;
    default: logError(comp, "Set Binary is not allowed for value reference %u.", vr); return Error;
    }
    return OK;
}
