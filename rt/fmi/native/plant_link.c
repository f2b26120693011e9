/* See plant_link.h. Linux (fork, socketpair, prctl); the plant process dies with the host. */
#define _GNU_SOURCE
#include "plant_link.h"

#include <errno.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

static void say(PlantLink *p, int error, const char *fmt, ...) {
    char msg[2600];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (p->log) p->log(p->log_env, error, msg);
    else fprintf(stderr, "KlitsaPlant: %s\n", msg);
}

int plant_append(uint8_t **buf, size_t *len, size_t *cap, const void *data, size_t n) {
    if (*len + n > *cap) {
        size_t c = *cap ? *cap : 4096;
        while (c < *len + n) c *= 2;
        uint8_t *b = realloc(*buf, c);
        if (!b) return -1;
        *buf = b;
        *cap = c;
    }
    if (n) memcpy(*buf + *len, data, n);
    *len += n;
    return 0;
}

static int send_all(int fd, const void *data, size_t n) {
    const uint8_t *b = data;
    while (n) {
        ssize_t k = send(fd, b, n, MSG_NOSIGNAL);
        if (k < 0 && errno == EINTR) continue;
        if (k <= 0) return -1;
        b += k;
        n -= (size_t)k;
    }
    return 0;
}

static int recv_all(int fd, void *data, size_t n) {
    uint8_t *b = data;
    while (n) {
        ssize_t k = recv(fd, b, n, 0);
        if (k < 0 && errno == EINTR) continue;
        if (k <= 0) return -1;
        b += k;
        n -= (size_t)k;
    }
    return 0;
}

void plant_uri_to_path(const char *uri, char *out, size_t n) {
    const char *s = uri ? uri : "";
    if (strncmp(s, "file://", 7) == 0) s += 7;
    else if (strncmp(s, "file:", 5) == 0) s += 5;
    if (s[0] == '/' && s[1] == '/') s += 1;     /* file:////host-less forms */
    size_t j = 0;
    for (size_t i = 0; s[i] && j + 1 < n; i++) {
        if (s[i] == '%' && s[i + 1] && s[i + 2]) {
            char hex[3] = {s[i + 1], s[i + 2], 0};
            out[j++] = (char)strtol(hex, NULL, 16);
            i += 2;
        } else {
            out[j++] = s[i];
        }
    }
    out[j] = 0;
    while (j > 1 && out[j - 1] == '/') out[--j] = 0;
}

static void python_of(const PlantLink *p, char *out, size_t n) {
    const char *env = getenv("BEIPS_PYTHON");
    if (env && *env) {
        snprintf(out, n, "%s", env);
        return;
    }
    char path[4200];
    snprintf(path, sizeof path, "%s/python.txt", p->resources);
    FILE *f = fopen(path, "r");
    out[0] = 0;
    if (f) {
        if (fgets(out, (int)n, f)) out[strcspn(out, "\r\n")] = 0;
        fclose(f);
    }
    if (!out[0] || access(out, X_OK) != 0) snprintf(out, n, "python3");
}

static int reap(PlantLink *p, double seconds) {
    struct timespec ts = {0, 10 * 1000 * 1000};
    for (int i = 0; i < (int)(seconds * 100); i++) {
        int st;
        pid_t r = waitpid(p->pid, &st, WNOHANG);
        if (r == p->pid || (r < 0 && errno == ECHILD)) {
            p->pid = 0;
            return 0;
        }
        nanosleep(&ts, NULL);
    }
    return -1;
}

int plant_start(PlantLink *p, const char *resources, plant_log_fn log, void *env) {
    memset(p, 0, sizeof *p);
    p->fd = -1;
    p->log = log;
    p->log_env = env;
    snprintf(p->resources, sizeof p->resources, "%s", resources);
    char python[2048], config[4200];
    python_of(p, python, sizeof python);
    snprintf(config, sizeof config, "%s/beips_plant.json", p->resources);
    if (access(config, R_OK) != 0) {
        say(p, 1, "no %s: not a beips-hil plant FMU (or its resources were not extracted)", config);
        return -1;
    }
    int sv[2];
    if (socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv) != 0) {
        say(p, 1, "socketpair: %s", strerror(errno));
        return -1;
    }
    pid_t parent = getpid();
    pid_t pid = fork();
    if (pid < 0) {
        say(p, 1, "fork: %s", strerror(errno));
        close(sv[0]);
        close(sv[1]);
        return -1;
    }
    if (pid == 0) {
        prctl(PR_SET_PDEATHSIG, SIGTERM);        /* no orphan when the host dies */
        if (getppid() != parent) _exit(3);
        dup2(sv[1], 0);
        dup2(sv[1], 1);
        execlp(python, python, "-m", "rt.cli", "fmu", "serve", "--config", config, (char *)NULL);
        fprintf(stderr, "KlitsaPlant: cannot run %s: %s\n", python, strerror(errno));
        _exit(127);
    }
    close(sv[1]);
    p->fd = sv[0];
    p->pid = pid;
    char magic[4];
    uint32_t status = 0, len = 0;
    uint8_t hdr[24];
    if (recv_all(p->fd, magic, 4) || memcmp(magic, "BKP1", 4) || recv_all(p->fd, hdr, sizeof hdr)) {
        say(p, 1, "the plant process (%s -m rt.cli fmu serve) ended before it answered: install beips-hil for that "
                  "Python, or name one that has it in BEIPS_PYTHON (its own messages are on stderr)", python);
        plant_stop(p);
        return -1;
    }
    memcpy(&p->n_in, hdr, 4);
    memcpy(&p->n_out, hdr + 4, 4);
    memcpy(&p->dt, hdr + 8, 8);
    memcpy(&status, hdr + 16, 4);
    memcpy(&len, hdr + 20, 4);
    if (status != 0) {
        char msg[2048] = {0};
        recv_all(p->fd, msg, len < sizeof msg - 1 ? len : sizeof msg - 1);
        say(p, 1, "the plant did not start: %s", msg);
        plant_stop(p);
        return -1;
    }
    p->in = calloc(p->n_in ? p->n_in : 1, sizeof(double));
    p->given = calloc(p->n_in ? p->n_in : 1, 1);
    p->out = calloc(p->n_out ? p->n_out : 1, sizeof(double));
    return (p->in && p->given && p->out) ? 0 : -1;
}

int plant_step(PlantLink *p, double h) {
    if (p->fd < 0) {
        say(p, 1, "the plant process is not running");
        return -1;
    }
    size_t n = 1 + 9 + 9 * (size_t)p->n_in + 4 + p->rx_len;
    uint8_t *req = malloc(n);
    if (!req) return -1;
    uint8_t *w = req;
    *w++ = 'S';
    memcpy(w, &h, 8); w += 8;
    *w++ = (uint8_t)((p->want_tx != 0) | ((p->builtin != 0) << 1));
    memcpy(w, p->in, 8 * (size_t)p->n_in); w += 8 * (size_t)p->n_in;
    memcpy(w, p->given, p->n_in); w += p->n_in;
    uint32_t rl = (uint32_t)p->rx_len;
    memcpy(w, &rl, 4); w += 4;
    if (p->rx_len) memcpy(w, p->rx, p->rx_len);
    p->rx_len = 0;
    int bad = send_all(p->fd, req, n);
    free(req);
    uint32_t status = 0, len = 0;
    if (bad || recv_all(p->fd, &status, 4) || recv_all(p->fd, &len, 4)) goto died;
    char msg[2048];
    size_t keep = len < sizeof msg - 1 ? len : sizeof msg - 1;
    if (recv_all(p->fd, msg, keep)) goto died;
    msg[keep] = 0;
    for (size_t rest = len - keep; rest; rest--) {
        char c;
        if (recv_all(p->fd, &c, 1)) goto died;
    }
    if (recv_all(p->fd, &p->t_plant, 8) || recv_all(p->fd, p->out, 8 * (size_t)p->n_out)) goto died;
    uint32_t tl = 0;
    if (recv_all(p->fd, &tl, 4)) goto died;
    if (tl) {
        uint8_t *tx = malloc(tl);
        if (!tx || recv_all(p->fd, tx, tl)) { free(tx); goto died; }
        if (p->want_tx) plant_append(&p->tx, &p->tx_len, &p->tx_cap, tx, tl);
        free(tx);
    }
    if (keep) say(p, status != 0, "%s", msg);
    return status == 0 ? 0 : -1;
died:
    say(p, 1, "the plant process ended (see its messages on stderr)");
    plant_stop(p);
    return -1;
}

void plant_stop(PlantLink *p) {
    if (p->fd >= 0) {
        send_all(p->fd, "Q", 1);
        shutdown(p->fd, SHUT_WR);
    }
    if (p->pid > 0 && reap(p, 20.0) != 0) {
        kill(p->pid, SIGTERM);
        if (reap(p, 5.0) != 0) {
            kill(p->pid, SIGKILL);
            reap(p, 5.0);
        }
    }
    if (p->fd >= 0) close(p->fd);
    p->fd = -1;
    p->pid = 0;
}

void plant_free(PlantLink *p) {
    plant_stop(p);
    free(p->in); free(p->out); free(p->given); free(p->rx); free(p->tx);
    p->in = p->out = NULL; p->given = NULL; p->rx = p->tx = NULL;
}
