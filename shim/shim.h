/*
 * shim.h - internal interface between the parts of the LD_PRELOAD shim
 * (libsonarhil_preload.so, docs/shim.md "Source layout"). Nothing here is exported: the
 * library is built with -fvisibility=hidden and only the libc wrappers in interpose.c
 * carry EXPORT.
 */
#ifndef SONARHIL_SHIM_H
#define SONARHIL_SHIM_H

#define _GNU_SOURCE
#include <errno.h>
#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>
#include <sys/stat.h>
#include <sys/types.h>

#include "wire.h"

#define EXPORT __attribute__((visibility("default")))
#define MAX_PATHS 16
#define I2C_MAX_MSG_LEN 8192 /* i2c-dev: largest I2C_RDWR message, read() and write() */

/* ---- libc entry points (core.c) --------------------------------------------------- */
struct termios;
struct stat64;
extern int (*real_open)(const char *, int, ...);
extern int (*real_open64)(const char *, int, ...);
extern int (*real_openat)(int, const char *, int, ...);
extern int (*real_openat64)(int, const char *, int, ...);
extern int (*real___open_2)(const char *, int);
extern int (*real___open64_2)(const char *, int);
extern int (*real___openat_2)(int, const char *, int);
extern int (*real___openat64_2)(int, const char *, int);
extern int (*real_close)(int);
extern int (*real_close_range)(unsigned int, unsigned int, int);
extern ssize_t (*real_read)(int, void *, size_t);
extern ssize_t (*real___read_chk)(int, void *, size_t, size_t);
extern int (*real_tcsetattr)(int, int, const struct termios *);
extern ssize_t (*real_write)(int, const void *, size_t);
extern int (*real_ioctl)(int, unsigned long, ...);
extern int (*real_dup)(int);
extern int (*real_dup2)(int, int);
extern int (*real_dup3)(int, int, int);
extern int (*real_fcntl)(int, int, ...);
extern int (*real_fcntl64)(int, int, ...);
extern int (*real_access)(const char *, int);
extern int (*real_faccessat)(int, const char *, int, int);
extern int (*real_stat)(const char *, struct stat *);
extern int (*real_stat64)(const char *, struct stat64 *);
extern int (*real_lstat)(const char *, struct stat *);
extern int (*real_lstat64)(const char *, struct stat64 *);
extern int (*real_fstat)(int, struct stat *);
extern int (*real_fstat64)(int, struct stat64 *);

/* ---- configuration (core.c); written once by init(), read-only afterwards ---------- */
extern char *i2c_paths[MAX_PATHS], *spi_paths[MAX_PATHS], *serial_paths[MAX_PATHS];
extern int n_i2c_paths, n_spi_paths, n_serial_paths;
extern char socket_path[108];
extern int active, debug, timeout_ms;

void ensure_init(void);
int match_path(const char *path, int *index); /* KIND_I2C / KIND_SPI and the list index, or 0 */
void log_line(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
#define LOG(...)                              \
    do {                                      \
        if (debug) log_line(__VA_ARGS__);     \
    } while (0)

/* copy_from_user / copy_to_user: 0, or -1 with EFAULT (core.c) */
int copy_in(void *dst, const void *user, size_t len);
int copy_out(void *user, const void *src, size_t len);

/* Emulated calls run with the asynchronous signals blocked, as a kernel ioctl is not
 * interrupted by a handler half way: no handler can run on a thread while it holds one
 * of the shim's locks (core.c). Both keep errno. */
void shim_block_signals(sigset_t *old);
void shim_restore_signals(const sigset_t *old);

/* ---- emulated open files (fdtable.c) ---------------------------------------------- */
struct dev {
    int refs;           /* table entries and calls in progress; under the table lock */
    int sock;           /* the connection, shared by every dup of the fd */
    atomic_int sock_gone; /* close_range() closed sock behind the shim's back: never close it again */
    int kind;
    int index;          /* position in the configured list: bus number for st_rdev */
    atomic_int broken;  /* a timeout or a short reply desynchronised the connection */
    uint32_t seq;
    pthread_mutex_t mu; /* one request/answer at a time on the connection */
    /* i2c-dev state */
    uint16_t addr;
    int tenbit, pec, retries, timeout10;
    unsigned long funcs;
    uint32_t bus_hz;    /* the bus speed, for the time a transaction may take */
    /* spidev state */
    uint32_t mode, speed_hz, bufsiz;
    uint8_t bits;
};

/* Lock-free: whether fd may be an emulated fd / a served pty. A 0 answer is final (the fd
 * is none of the shim's business: pass it on without taking any lock); nonzero means
 * look again under the lock (dev_get, serial_get). Async-signal-safe. */
int dev_maybe(int fd);
int serial_maybe(int fd);
int devs_open(void);    /* whether any emulated fd is open (lock-free) */
int serials_open(void); /* whether any served pty fd is tracked (lock-free) */

struct dev *dev_get(int fd); /* one more reference, or NULL */
void dev_put(struct dev *d);
void dev_free(struct dev *d); /* a dev that never made it into the table */
int dev_bind(int fd, struct dev *d); /* fd -> d (one more reference); -1 with ENOMEM */
int dev_drop(int fd);        /* forget fd; whether it was emulated */
void fdtable_lock(void);     /* both tables, for close_range and fork */
void fdtable_unlock(void);
void fdtable_atfork_child(void);
/* close_range(first, last) succeeded (tables locked): forget those fds; the served ptys
 * whose RELEASE is due go to rel[] (at most MAX_PATHS); returns their number */
int fdtable_closed_range_locked(unsigned first, unsigned last, int *rel);

int serial_get(int fd); /* index in serial_paths, or -1; lock-free */
void serial_track(int fd, int idx);
int serial_untrack(int fd); /* the path index when RELEASE is due, else -1 */

/* ---- transport (transport.c) ------------------------------------------------------ */
int64_t now_ms(void);
int connect_server(int flags);
int send_all(int fd, const uint8_t *buf, size_t len, int64_t deadline);
int recv_all(int fd, uint8_t *buf, size_t len, int64_t deadline);
void put_req_header(uint8_t *req, uint8_t version, uint8_t op, uint32_t seq, size_t payload_len);
int transact(struct dev *d, uint8_t op, uint8_t *req, size_t payload_len, int64_t wire_ms, uint8_t **reply,
             uint32_t *reply_len);
int request(struct dev *d, uint8_t op, uint8_t *req, size_t size, int64_t wire_ms, size_t want, uint8_t **out);

static inline void put16(uint8_t *p, uint32_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static inline void put32(uint8_t *p, uint32_t v) { put16(p, v & 0xFFFF); put16(p + 2, v >> 16); }
static inline uint32_t get16(const uint8_t *p) { return (uint32_t)p[0] | (uint32_t)p[1] << 8; }
static inline uint32_t get32(const uint8_t *p) { return get16(p) | get16(p + 2) << 16; }
static inline void put64(uint8_t *p, uint64_t v) { put32(p, (uint32_t)v); put32(p + 4, (uint32_t)(v >> 32)); }

/* ---- the devices (i2c.c, spi.c) ----------------------------------------------------- */
int i2c_ioctl(struct dev *d, unsigned long req, void *argp);
ssize_t i2c_rw(struct dev *d, void *buf, size_t count, int is_read);
int spi_ioctl(struct dev *d, unsigned long req, void *argp);
ssize_t spi_rw(struct dev *d, void *buf, size_t count, int is_read);

/* ---- served ptys (serial.c, termios_kernel.c) ------------------------------------- */
/* What a tcsetattr / TCSETS* call asks for, read before the call and reported (LINE) only
 * once the kernel has accepted it. */
struct line_report {
    int idx; /* in serial_paths */
    uint8_t call, action;
    uint32_t cflag, iflag, ispeed, ospeed;
};
int serial_ioctl_prepare(int fd, unsigned long req, const void *argp, struct line_report *out); /* 1: report */
int serial_tcsetattr_prepare(int fd, int action, const struct termios *t, struct line_report *out);
void serial_report(const struct line_report *r); /* keeps errno */
void serial_release(int idx);
/* write(fd, ...) on a served pty: the bytes go to the server (WRITE) stamped with CLOCK_MONOTONIC at
 * the call; *handled 0 (not a served pty, output processing on, no server or an older one): the
 * caller writes them to the pty itself. Keeps errno when handled. */
ssize_t serial_write(int fd, const void *buf, size_t count, int *handled);
/* The program closes fd (close, dup2/dup3 over it) or [first, last] (close_range): if the
 * process's held report connection is among them, forget it (never used or closed again).
 * Lock-free, async-signal-safe. */
void serial_fd_closing(int fd);
void serial_range_closing(unsigned first, unsigned last);
void serial_atfork_child(void); /* the child drops its copy of the parent's report connection */

#endif
