/* DriveBus: see config.h. */
#include <math.h>
#include <string.h>
#include "config.h"
#include "model.h"
#include "fmi3LsBusUtilCan.h"

#define ID_DRV1_CMD 0x020
#define ID_DRV1_STATUS 0x040
#define ID_HELM_CMD 0x060

/* CRC-8/SAE-J1850: poly 0x1D, init 0xFF, final XOR 0xFF (docs/ecu.md section 4) */
static uint8_t crc8(const uint8_t *d, size_t n) {
    uint8_t c = 0xFF;
    for (size_t i = 0; i < n; i++) {
        c ^= d[i];
        for (int b = 0; b < 8; b++) c = (uint8_t)((c & 0x80) ? (c << 1) ^ 0x1D : c << 1);
    }
    return (uint8_t)(c ^ 0xFF);
}

static int32_t sbits(const uint8_t *d, int start, int len) {         /* Intel, signed */
    uint64_t raw = 0;
    for (int i = 7; i >= 0; i--) raw = (raw << 8) | d[i];
    uint64_t v = (raw >> start) & ((1ull << len) - 1);
    if (v & (1ull << (len - 1))) return (int32_t)(v - (1ull << len));
    return (int32_t)v;
}

Status setStartValues(ModelInstance *comp) {
    memset(&comp->modelData, 0, sizeof comp->modelData);
    M(kp) = 2.0;
    M(i_max) = 1200.0;
    M(node_state) = FMI3_LS_BUS_CAN_STATUS_PARAM_STATUS_KIND_ERROR_ACTIVE;
    M(announce) = true;
    return OK;
}

Status calculateValues(ModelInstance *comp) { UNUSED(comp); return OK; }

static void queue(ModelInstance *comp, const uint8_t *op, size_t n) {
    if (M(tx_len) + n <= BUF_MAX) { memcpy(M(tx) + M(tx_len), op, n); M(tx_len) += n; }
}

static void confine(ModelInstance *comp) {
    int32_t s = M(tec) >= 256 ? FMI3_LS_BUS_CAN_STATUS_PARAM_STATUS_KIND_BUS_OFF
              : (M(tec) >= 128 || M(rec) >= 128) ? FMI3_LS_BUS_CAN_STATUS_PARAM_STATUS_KIND_ERROR_PASSIVE
              : FMI3_LS_BUS_CAN_STATUS_PARAM_STATUS_KIND_ERROR_ACTIVE;
    if (s == M(node_state)) return;
    if (M(node_state) == FMI3_LS_BUS_CAN_STATUS_PARAM_STATUS_KIND_BUS_OFF) return;   /* no recovery here */
    M(node_state) = s;
    uint8_t buf[64];
    fmi3LsBusUtilBufferInfo info;
    FMI3_LS_BUS_BUFFER_INFO_INIT(&info, buf, sizeof buf);
    FMI3_LS_BUS_CAN_CREATE_OP_STATUS(&info, (fmi3LsBusCanStatusKind)s);
    queue(comp, buf, FMI3_LS_BUS_BUFFER_LENGTH(&info));
}

static void process_rx(ModelInstance *comp) {
    if (!M(rx_pending)) return;
    M(rx_pending) = false;
    fmi3LsBusOperationHeader *op;
    size_t pos = 0;
    const uint8_t *buf = M(rx);
    while (FMI3_LS_BUS_READ_NEXT_OPERATION_DIRECT(buf, M(rx_len), pos, op)) {
        if (op->opCode == FMI3_LS_BUS_CAN_OP_CAN_TRANSMIT) {
            fmi3LsBusCanOperationCanTransmit *t = (fmi3LsBusCanOperationCanTransmit *)op;
            M(n_rx)++;
            if (t->id == ID_DRV1_STATUS && t->dataLength == 8) {
                M(speed) = 0.25 * sbits(t->data, 0, 15);
                M(have_speed) = true;
            } else if (t->id == ID_HELM_CMD && t->dataLength == 8) {
                if (crc8(t->data, 7) != t->data[7]) { M(n_crc_bad)++; continue; }
                M(speed_ref) = sbits(t->data, 0, 13);
                M(have_ref) = true;
            }
        } else if (op->opCode == FMI3_LS_BUS_CAN_OP_CONFIRM) {
            M(n_confirm)++;
            if (M(tec) > 0) M(tec)--;
        } else if (op->opCode == FMI3_LS_BUS_CAN_OP_BUS_ERROR) {
            fmi3LsBusCanOperationBusError *e = (fmi3LsBusCanOperationBusError *)op;
            M(n_bus_error)++;
            if (e->isSender) M(tec) += 8;
            else M(rec) += e->errorFlag == FMI3_LS_BUS_CAN_BUSERROR_PARAM_ERROR_FLAG_PRIMARY_ERROR_FLAG ? 8 : 1;
            confine(comp);
        }
    }
}

static void build_tx(ModelInstance *comp) {
    if (!M(tx_tick) || M(tx_built)) return;
    M(tx_built) = true;
    if (M(node_state) == FMI3_LS_BUS_CAN_STATUS_PARAM_STATUS_KIND_BUS_OFF) return;
    bool on = M(have_ref) && M(have_speed);
    double iq = on ? M(kp) * (M(speed_ref) - M(speed)) : 0.0;
    if (iq > M(i_max)) iq = M(i_max);
    if (iq < -M(i_max)) iq = -M(i_max);
    int16_t raw = (int16_t)lround(iq * 10.0);
    uint8_t d[6] = {0, 0, (uint8_t)(raw & 0xFF), (uint8_t)((uint16_t)raw >> 8),
                    (uint8_t)((M(counter) & 0x0F) | ((on ? 1 : 0) << 4) | ((on ? 2 : 1) << 5)), 0};
    d[5] = crc8(d, 5);
    M(counter) = (uint8_t)((M(counter) + 1) & 0x0F);
    uint8_t buf[64];
    fmi3LsBusUtilBufferInfo info;
    FMI3_LS_BUS_BUFFER_INFO_INIT(&info, buf, sizeof buf);
    FMI3_LS_BUS_CAN_CREATE_OP_CAN_TRANSMIT(&info, ID_DRV1_CMD, FMI3_LS_BUS_FALSE, FMI3_LS_BUS_FALSE, 6, d);
    queue(comp, buf, FMI3_LS_BUS_BUFFER_LENGTH(&info));
    M(n_tx)++;
}

Status activateClock(ModelInstance *comp, ValueReference vr) {
    if (vr == vr_tx_clock) { M(tx_tick) = true; return OK; }
    if (vr == vr_rx_clock) return OK;
    logError(comp, "Activate Clock is not allowed for value reference %u.", vr);
    return Error;
}

Status getClock(ModelInstance *comp, ValueReference vr, bool *value) {
    if (vr == vr_tx_clock) { *value = M(tx_tick); return OK; }
    if (vr == vr_rx_clock) { *value = false; return OK; }
    logError(comp, "Get Clock is not allowed for value reference %u.", vr);
    return Error;
}

Status getInterval(ModelInstance *comp, ValueReference vr, double *interval, int *qualifier) {
    if (vr != vr_tx_clock) { logError(comp, "Get Interval is not allowed for value reference %u.", vr); return Error; }
    *interval = 0.01;
    *qualifier = M(announce) ? 2 : 1;            /* fmi3IntervalChanged : fmi3IntervalUnchanged */
    M(announce) = false;
    return OK;
}

Status eventUpdate(ModelInstance *comp) {
    process_rx(comp);
    if (M(tx_tick)) { M(tx_len) = 0; M(tx_tick) = false; M(tx_built) = false; M(announce) = true; }   /* read */
    comp->newDiscreteStatesNeeded = false;
    comp->terminateSimulation = false;
    comp->nextEventTimeDefined = false;
    return OK;
}

Status getBinary(ModelInstance *comp, ValueReference vr, size_t sizes[], const char *values[], size_t nValues, size_t *index) {
    if (vr != vr_tx_data) { logError(comp, "Get Binary is not allowed for value reference %u.", vr); return Error; }
    ASSERT_NVALUES(1);
    process_rx(comp);
    build_tx(comp);
    values[*index] = (const char *)M(tx);
    sizes[(*index)++] = M(tx_tick) ? M(tx_len) : 0;
    return OK;
}

Status setBinary(ModelInstance *comp, ValueReference vr, const size_t size[], const char *const values[], size_t nValues, size_t *index) {
    if (vr != vr_rx_data) { logError(comp, "Set Binary is not allowed for value reference %u.", vr); return Error; }
    ASSERT_NVALUES(1);
    if (size[*index] > BUF_MAX) { logError(comp, "Rx_Data: at most %d bytes.", BUF_MAX); return Error; }
    M(rx_len) = size[*index];
    memcpy(M(rx), values[(*index)++], M(rx_len));
    M(rx_pending) = true;
    return OK;
}

Status getFloat64(ModelInstance *comp, ValueReference vr, double values[], size_t nValues, size_t *index) {
    ASSERT_NVALUES(1);
    switch (vr) {
    case vr_time: values[(*index)++] = comp->time; return OK;
    case vr_kp: values[(*index)++] = M(kp); return OK;
    case vr_i_max: values[(*index)++] = M(i_max); return OK;
    default: logError(comp, "Get Float64 is not allowed for value reference %u.", vr); return Error;
    }
}
Status setFloat64(ModelInstance *comp, ValueReference vr, const double values[], size_t nValues, size_t *index) {
    ASSERT_NVALUES(1);
    switch (vr) {
    case vr_kp: M(kp) = values[(*index)++]; return OK;
    case vr_i_max: M(i_max) = values[(*index)++]; return OK;
    default: logError(comp, "Set Float64 is not allowed for value reference %u.", vr); return Error;
    }
}
Status getBoolean(ModelInstance *comp, ValueReference vr, bool values[], size_t nValues, size_t *index) {
    ASSERT_NVALUES(1);
    if (vr != vr_bus_notifications) { logError(comp, "Get Boolean is not allowed for value reference %u.", vr); return Error; }
    values[(*index)++] = M(bus_notifications);
    return OK;
}
Status setBoolean(ModelInstance *comp, ValueReference vr, const bool values[], size_t nValues, size_t *index) {
    ASSERT_NVALUES(1);
    if (vr != vr_bus_notifications) { logError(comp, "Set Boolean is not allowed for value reference %u.", vr); return Error; }
    M(bus_notifications) = values[(*index)++];
    return OK;
}
Status getInt32(ModelInstance *comp, ValueReference vr, int32_t values[], size_t nValues, size_t *index) {
    ASSERT_NVALUES(1);
    process_rx(comp);
    switch (vr) {
    case vr_tec: values[(*index)++] = M(tec); return OK;
    case vr_rec: values[(*index)++] = M(rec); return OK;
    case vr_node_state: values[(*index)++] = M(node_state); return OK;
    default: logError(comp, "Get Int32 is not allowed for value reference %u.", vr); return Error;
    }
}
Status getUInt32(ModelInstance *comp, ValueReference vr, uint32_t values[], size_t nValues, size_t *index) {
    ASSERT_NVALUES(1);
    process_rx(comp);
    switch (vr) {
    case vr_n_rx: values[(*index)++] = M(n_rx); return OK;
    case vr_n_confirm: values[(*index)++] = M(n_confirm); return OK;
    case vr_n_bus_error: values[(*index)++] = M(n_bus_error); return OK;
    case vr_n_tx: values[(*index)++] = M(n_tx); return OK;
    case vr_n_crc_bad: values[(*index)++] = M(n_crc_bad); return OK;
    default: logError(comp, "Get UInt32 is not allowed for value reference %u.", vr); return Error;
    }
}
