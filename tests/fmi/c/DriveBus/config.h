/* DriveBus: a drive ECU as an FMI 3.0 Network FMU speaking FMI-LS-BUS CAN (low cut), written from the
   layered standard's headers (tests/fmi/lsbus) and the DBC's documented frame layout (docs/ecu.md
   sections 4-5), on the Reference FMUs' framework - no code of the bench. Every Tx_Clock tick (10 ms) it
   sends Drv1_Cmd (0x020) with its own alive counter and CRC-8/SAE-J1850:
     IqRef = clamp(kp * (Helm_Cmd.Drv1SpeedRef - Drv1_Status.Speed), +-i_max), IdRef = 0,
     Enable = 1 and Mode = CURRENT once both frames were received (before: 0, STANDBY).
   It keeps CAN fault confinement counters from the bus notifications (Bus Error: +8 as the sender, +8 /
   +1 as a receiver detecting first / later; Confirm: -1), reports its node state with Status operations
   (error-active < 128 <= error-passive < 256 <= bus-off) and sends nothing when bus-off. Its Tx_Clock is
   periodic (10 ms) in FMI3.xml; a model description that makes it a countdown clock gets the same 10 ms
   announced through fmi3GetIntervalDecimal after each tick. */
#ifndef config_h
#define config_h

#include <stddef.h>
#include <stdbool.h>
#include <stdint.h>

#define MODEL_IDENTIFIER DriveBus
#define INSTANTIATION_TOKEN "{9d1f0a52-6a43-4c8e-a7f5-2b6f0e3c4d11}"

#define CO_SIMULATION
#define EVENT_UPDATE
#define ACTIVATE_CLOCK
#define GET_CLOCK
#define GET_INTERVAL
#define GET_INT32
#define GET_UINT32
#define GET_BOOLEAN
#define SET_BOOLEAN
#define GET_BINARY
#define SET_BINARY
#define SET_FLOAT64

#define FIXED_SOLVER_STEP 0.01
#define DEFAULT_STOP_TIME 1e9
#define BUF_MAX 4096

typedef enum {
    vr_time, vr_rx_data, vr_rx_clock, vr_tx_data, vr_tx_clock, vr_bus_notifications, vr_kp, vr_i_max,
    vr_tec, vr_rec, vr_node_state, vr_n_rx, vr_n_confirm, vr_n_bus_error, vr_n_tx, vr_n_crc_bad
} ValueReference;

typedef struct {
    uint8_t rx[BUF_MAX]; size_t rx_len; bool rx_pending;
    uint8_t tx[BUF_MAX]; size_t tx_len;
    bool tx_tick, tx_built, bus_notifications;
    bool announce;                 /* a countdown Tx_Clock (if the model description says so): say 10 ms */
    double kp, i_max;
    double speed_ref, speed; bool have_ref, have_speed;
    uint8_t counter;
    int32_t tec, rec, node_state;
    uint32_t n_rx, n_confirm, n_bus_error, n_tx, n_crc_bad;
} ModelData;

#endif
