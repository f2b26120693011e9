/* The native plant FMU's link to the plant process (tool coupling): start `beips fmu serve` with the
   FMU's resources, exchange one request and one answer per communication step over a Unix socket pair,
   stop the process at terminate. No Python is linked: the FMU is plain C; the plant runs in the process
   it starts (rt/fmi/plant_server.py describes the protocol). */
#ifndef PLANT_LINK_H
#define PLANT_LINK_H

#include <stddef.h>
#include <stdint.h>
#include <sys/types.h>

typedef void (*plant_log_fn)(void *env, int error, const char *message);

typedef struct {
    pid_t pid;
    int fd;                       /* our end of the socket pair (-1: no process) */
    uint32_t n_in, n_out;
    double dt;                    /* the plant step */
    double *in, *out;
    uint8_t *given;               /* inputs the host has set at least once */
    double t_plant;
    uint8_t *rx; size_t rx_len, rx_cap;    /* LS-BUS operations for the plant, sent with the next step */
    uint8_t *tx; size_t tx_len, tx_cap;    /* LS-BUS operations from the plant, since the last Tx tick */
    int want_tx;
    int builtin;                  /* the plant process runs the bench's own controllers */
    char resources[4096];
    plant_log_fn log;
    void *log_env;
} PlantLink;

/* start the plant process; 0 on success, -1 with the reason logged */
int plant_start(PlantLink *p, const char *resources, plant_log_fn log, void *env);
/* one host step of h seconds (h = 0: the outputs at the start); 0 ok, -1 error (logged) */
int plant_step(PlantLink *p, double h);
/* stop the process (quit, wait, then kill); safe to call twice */
void plant_stop(PlantLink *p);
void plant_free(PlantLink *p);
int plant_append(uint8_t **buf, size_t *len, size_t *cap, const void *data, size_t n);
/* the resource directory of an FMI 2.0 resource URI (file:///...), percent-decoded */
void plant_uri_to_path(const char *uri, char *out, size_t n);

#endif
