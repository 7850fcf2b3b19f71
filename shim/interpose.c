/*
 * interpose.c - the libc entry points the shim replaces (LD_PRELOAD): open*, close,
 * close_range, read, write, ioctl, dup*, fcntl, tcsetattr, access, stat*.
 *
 * An emulated fd is the client end of its own socket connection to the server: a real
 * fd, so its number never collides with other fds, and dup()/fork() share it like the
 * kernel shares an open file. The shim talks through a private close-on-exec duplicate
 * of it (numbered from 256 when the fd limit allows), so closing the original after a
 * dup() keeps the connection, as closing one of two fds keeps a kernel file open.
 *
 * Every wrapper first asks, without a lock (fdtable.c), whether the fd is the shim's at
 * all; a call on any other fd goes to libc at once and is exactly as async-signal-safe
 * as libc's. Calls on the shim's fds run with the asynchronous signals blocked
 * (shim_block_signals), so a handler never runs on a thread that holds one of the shim's
 * locks — the thread is "in the kernel" until the emulated call is over.
 */
#include "shim.h"

#include <fcntl.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/sysmacros.h>
#include <termios.h>
#include <unistd.h>

#ifndef CLOSE_RANGE_CLOEXEC
#define CLOSE_RANGE_CLOEXEC (1U << 2)
#endif

/* open() of an emulated path: connect, announce the path, get the device defaults. */
static int fake_open(const char *path, int kind, int index, int flags) {
    int s = connect_server((flags & O_CLOEXEC) ? SOCK_CLOEXEC : 0);
    if (s < 0) {
        LOG("open %s: cannot reach the server at %s (%s): EIO", path, socket_path, strerror(errno));
        return errno = EIO, -1;
    }
    struct dev *d = calloc(1, sizeof *d);
    if (!d) {
        real_close(s);
        return errno = ENOMEM, -1;
    }
    /* the connection is used through a private duplicate, so that it outlives the fd the
     * program got when the program dup()s that fd and closes the original */
    d->sock = real_fcntl(s, F_DUPFD_CLOEXEC, 256);
    if (d->sock < 0) d->sock = real_fcntl(s, F_DUPFD_CLOEXEC, 0);
    if (d->sock < 0) {
        int e = errno;
        real_close(s);
        free(d);
        return errno = e, -1;
    }
    d->kind = kind;
    d->index = index;
    d->bits = 8;
    d->bufsiz = 4096;
    pthread_mutex_init(&d->mu, NULL);
    size_t plen = strlen(path);
    uint8_t *req = malloc(REQ_HDR + 8 + plen), *rep = NULL;
    uint32_t rlen = 0;
    int st = ENOMEM;
    if (req) {
        req[REQ_HDR] = (uint8_t)kind;
        req[REQ_HDR + 1] = req[REQ_HDR + 2] = req[REQ_HDR + 3] = 0;
        put32(req + REQ_HDR + 4, (uint32_t)getpid());
        memcpy(req + REQ_HDR + 8, path, plen);
        st = transact(d, OP_OPEN, req, 8 + plen, 0, &rep, &rlen);
        free(req);
        if (st == 0 && rlen < 12) st = EPROTO;
    }
    if (st == 0) {
        if (kind == KIND_I2C) {
            d->funcs = get32(rep);
            d->bus_hz = get32(rep + 4) ? get32(rep + 4) : 100000;
        } else {
            d->speed_hz = get32(rep);
            d->mode = get32(rep + 4);
            d->bufsiz = get32(rep + 8);
        }
        if (dev_bind(s, d)) st = ENOMEM; /* no room to remember it: not a half-emulated fd */
    }
    free(rep);
    if (st != 0) {
        int e = st < 0 ? EIO : st;
        real_close(s);
        dev_free(d);
        LOG("open %s: %s", path, strerror(e));
        return errno = e, -1;
    }
    LOG("open %s -> fd %d (%s)", path, s, kind == KIND_I2C ? "i2c-dev" : "spidev");
    return s;
}

/* an emulated path: open it (signals blocked); otherwise -2: libc's turn */
static int open_common(const char *path, int flags) {
    int idx, kind = match_path(path, &idx);
    if (!kind) return -2;
    sigset_t old;
    shim_block_signals(&old);
    int r = fake_open(path, kind, idx, flags);
    shim_restore_signals(&old);
    return r;
}

static int serial_match(const char *path) {
    if (!active || !path) return -1;
    for (int i = 0; i < n_serial_paths; i++)
        if (strcmp(path, serial_paths[i]) == 0) return i;
    return -1;
}

/* a real open() returned fd: remember it when the path is a served pty */
static int serial_opened(const char *path, int fd) {
    int idx;
    if (fd >= 0 && n_serial_paths && (idx = serial_match(path)) >= 0) {
        int e = errno;
        sigset_t old;
        shim_block_signals(&old);
        serial_track(fd, idx);
        shim_restore_signals(&old);
        LOG("open %s -> fd %d (served pty)", path, fd);
        errno = e;
    }
    return fd;
}

static mode_t open_mode(int flags, va_list ap) {
    return (flags & O_CREAT) || (flags & O_TMPFILE) == O_TMPFILE ? (mode_t)va_arg(ap, int) : 0;
}

static int absolute(const char *path) { return path && path[0] == '/'; }

#define OPEN_WRAPPER(name)                                                      \
    EXPORT int name(const char *path, int flags, ...) {                         \
        ensure_init();                                                          \
        va_list ap;                                                             \
        va_start(ap, flags);                                                    \
        mode_t m = open_mode(flags, ap);                                        \
        va_end(ap);                                                             \
        int r = open_common(path, flags);                                       \
        return r != -2 ? r : serial_opened(path, real_##name(path, flags, m));  \
    }
#define OPENAT_WRAPPER(name)                                                    \
    EXPORT int name(int dirfd, const char *path, int flags, ...) {              \
        ensure_init();                                                          \
        va_list ap;                                                             \
        va_start(ap, flags);                                                    \
        mode_t m = open_mode(flags, ap);                                        \
        va_end(ap);                                                             \
        int r = absolute(path) ? open_common(path, flags) : -2;                 \
        return r != -2 ? r : serial_opened(path, real_##name(dirfd, path, flags, m)); \
    }
#define OPEN2_WRAPPER(name)                                                     \
    EXPORT int name(const char *path, int flags) {                              \
        ensure_init();                                                          \
        int r = open_common(path, flags);                                       \
        return r != -2 ? r : serial_opened(path, real_##name(path, flags));     \
    }
#define OPENAT2_WRAPPER(name)                                                   \
    EXPORT int name(int dirfd, const char *path, int flags) {                   \
        ensure_init();                                                          \
        int r = absolute(path) ? open_common(path, flags) : -2;                 \
        return r != -2 ? r : serial_opened(path, real_##name(dirfd, path, flags)); \
    }
OPEN_WRAPPER(open)
OPEN_WRAPPER(open64)
OPENAT_WRAPPER(openat)
OPENAT_WRAPPER(openat64)
OPEN2_WRAPPER(__open_2)
OPEN2_WRAPPER(__open64_2)
OPENAT2_WRAPPER(__openat_2)
OPENAT2_WRAPPER(__openat64_2)

static int is_ours(int fd) { return dev_maybe(fd) || serial_maybe(fd); }

EXPORT int close(int fd) {
    ensure_init();
    serial_fd_closing(fd); /* the held report connection's number: forget it */
    if (!is_ours(fd)) return real_close(fd);
    sigset_t old;
    shim_block_signals(&old);
    if (dev_drop(fd)) LOG("close fd %d", fd);
    int rel = serial_untrack(fd);
    int r = real_close(fd);
    serial_release(rel); /* keeps errno */
    shim_restore_signals(&old);
    return r;
}

/* Forget the fds only once the kernel has closed them: close_range may be missing
 * (ENOSYS, then the program closes one by one) or refuse its arguments (EINVAL). The
 * tables stay locked meanwhile, so no fd number the call frees can be re-bound first. */
EXPORT int close_range(unsigned int first, unsigned int last, int flags) {
    ensure_init();
    if (!real_close_range) return errno = ENOSYS, -1;
    if (!(flags & CLOSE_RANGE_CLOEXEC)) serial_range_closing(first, last);
    if ((!devs_open() && !serials_open()) || (flags & CLOSE_RANGE_CLOEXEC))
        return real_close_range(first, last, flags);
    sigset_t old;
    shim_block_signals(&old);
    int rel[MAX_PATHS], n_rel = 0;
    fdtable_lock();
    int r = real_close_range(first, last, flags);
    if (r == 0) n_rel = fdtable_closed_range_locked(first, last, rel);
    fdtable_unlock();
    for (int i = 0; i < n_rel; i++) serial_release(rel[i]);
    shim_restore_signals(&old);
    return r;
}

/* newfd now refers to oldfd's open file (newfd's old file, if any, was closed). 0, or -1
 * with ENOMEM when the shim cannot remember newfd (newfd is then closed again). */
static int after_dup_masked(int oldfd, int newfd) {
    int e = errno, idx = serial_get(oldfd);
    int rel = serial_untrack(newfd);
    if (idx >= 0) serial_track(newfd, idx);
    else serial_release(rel);
    errno = e;
    struct dev *d = dev_get(oldfd);
    if (!d) {
        dev_drop(newfd);
        return 0;
    }
    int r = dev_bind(newfd, d);
    dev_put(d);
    if (r) {
        dev_drop(newfd);
        real_close(newfd);
        return errno = ENOMEM, -1;
    }
    LOG("dup fd %d -> %d", oldfd, newfd);
    return 0;
}

static int after_dup(int oldfd, int newfd) {
    if (newfd < 0 || (!is_ours(oldfd) && !is_ours(newfd))) return newfd;
    sigset_t old;
    shim_block_signals(&old);
    int r = after_dup_masked(oldfd, newfd);
    shim_restore_signals(&old);
    return r ? -1 : newfd;
}

EXPORT int dup(int fd) {
    ensure_init();
    return after_dup(fd, real_dup(fd));
}

EXPORT int dup2(int oldfd, int newfd) {
    ensure_init();
    if (oldfd != newfd) serial_fd_closing(newfd);
    int r = real_dup2(oldfd, newfd);
    return (r >= 0 && oldfd != newfd) ? after_dup(oldfd, r) : r;
}

EXPORT int dup3(int oldfd, int newfd, int flags) {
    ensure_init();
    if (oldfd != newfd) serial_fd_closing(newfd);
    return after_dup(oldfd, real_dup3(oldfd, newfd, flags));
}

static int fcntl_common(int (*real)(int, int, ...), int fd, int cmd, va_list ap) {
    void *arg = va_arg(ap, void *);
    int r = real(fd, cmd, arg);
    return (cmd == F_DUPFD || cmd == F_DUPFD_CLOEXEC) ? after_dup(fd, r) : r;
}

EXPORT int fcntl(int fd, int cmd, ...) {
    ensure_init();
    va_list ap;
    va_start(ap, cmd);
    int r = fcntl_common(real_fcntl, fd, cmd, ap);
    va_end(ap);
    return r;
}

EXPORT int fcntl64(int fd, int cmd, ...) {
    ensure_init();
    va_list ap;
    va_start(ap, cmd);
    int r = fcntl_common(real_fcntl64 ? real_fcntl64 : real_fcntl, fd, cmd, ap);
    va_end(ap);
    return r;
}

/* ---- read / write / ioctl ---------------------------------------------------------- */
/* d's call, signals blocked, then the reference dropped; keeps the call's errno */
static ssize_t fake_rw(int fd, void *buf, size_t count, int is_read, int *handled) {
    sigset_t old;
    shim_block_signals(&old);
    struct dev *d = dev_get(fd);
    ssize_t r = -1;
    if ((*handled = d != NULL)) {
        r = d->kind == KIND_I2C ? i2c_rw(d, buf, count, is_read) : spi_rw(d, buf, count, is_read);
        int e = errno;
        dev_put(d);
        errno = e;
    }
    shim_restore_signals(&old);
    return r;
}

EXPORT ssize_t read(int fd, void *buf, size_t count) {
    ensure_init();
    int handled = 0;
    ssize_t r = dev_maybe(fd) ? fake_rw(fd, buf, count, 1, &handled) : 0;
    return handled ? r : real_read(fd, buf, count);
}

EXPORT ssize_t __read_chk(int fd, void *buf, size_t count, size_t buflen) {
    ensure_init();
    if (count > buflen) abort(); /* what glibc's fortify check does: __chk_fail */
    int handled = 0;
    ssize_t r = dev_maybe(fd) ? fake_rw(fd, buf, count, 1, &handled) : 0;
    return handled ? r : real___read_chk(fd, buf, count, buflen);
}

EXPORT ssize_t write(int fd, const void *buf, size_t count) {
    ensure_init();
    int handled = 0;
    ssize_t r = dev_maybe(fd)      ? fake_rw(fd, (void *)buf, count, 0, &handled)
                : serial_maybe(fd) ? serial_write(fd, buf, count, &handled)
                                   : 0;
    return handled ? r : real_write(fd, buf, count);
}

EXPORT int ioctl(int fd, unsigned long req, ...) {
    ensure_init();
    va_list ap;
    va_start(ap, req);
    void *argp = va_arg(ap, void *);
    va_end(ap);
    if (!dev_maybe(fd)) {
        struct line_report lr;
        if (!serial_maybe(fd) || !serial_ioctl_prepare(fd, req & 0xFFFFFFFFul, argp, &lr))
            return real_ioctl(fd, req, argp);
        int r = real_ioctl(fd, req, argp);
        if (r >= 0) serial_report(&lr); /* only what the kernel accepted; keeps errno */
        return r;
    }
    sigset_t old;
    shim_block_signals(&old);
    struct dev *d = dev_get(fd);
    req &= 0xFFFFFFFFul; /* the kernel takes the request as an unsigned int */
    int r;
    if (!d || req == FIOCLEX || req == FIONCLEX || req == FIONBIO || req == FIOASYNC) {
        r = real_ioctl(fd, req, argp); /* closed meanwhile, or a generic fd ioctl the VFS answers */
    } else {
        r = d->kind == KIND_I2C ? i2c_ioctl(d, req, argp) : spi_ioctl(d, req, argp);
    }
    int e = errno;
    LOG("ioctl fd %d req %#lx -> %d%s%s", fd, req, r, r < 0 ? " " : "", r < 0 ? strerror(e) : "");
    if (d) dev_put(d);
    shim_restore_signals(&old);
    errno = e;
    return r;
}

EXPORT int tcsetattr(int fd, int action, const struct termios *t) {
    ensure_init();
    if (!real_tcsetattr) return errno = ENOSYS, -1;
    struct line_report lr;
    if (!serial_maybe(fd) || !serial_tcsetattr_prepare(fd, action, t, &lr))
        return real_tcsetattr(fd, action, t); /* an unreadable t: whatever libc does with it */
    int r = real_tcsetattr(fd, action, t);
    if (r == 0) serial_report(&lr); /* only what the kernel accepted (EINVAL, EIO...: nothing); keeps errno */
    return r;
}

/* ---- access / stat: emulated paths look like character devices --------------------- */
static int fake_access(const char *path) {
    int idx;
    if (!match_path(path, &idx)) return 0;
    LOG("access %s -> 0", path);
    return 1;
}

static void fill_stat(struct stat *st, int kind, int index) {
    memset(st, 0, sizeof *st);
    st->st_mode = S_IFCHR | 0660;
    st->st_nlink = 1;
    st->st_rdev = kind == KIND_I2C ? makedev(89, index) : makedev(153, index);
    st->st_blksize = 4096;
}

static void fill_stat64(struct stat64 *st, int kind, int index) {
    struct stat s;
    fill_stat(&s, kind, index);
    memset(st, 0, sizeof *st);
    st->st_mode = s.st_mode;
    st->st_nlink = s.st_nlink;
    st->st_rdev = s.st_rdev;
    st->st_blksize = s.st_blksize;
}

EXPORT int access(const char *path, int mode) {
    ensure_init();
    return fake_access(path) ? 0 : real_access(path, mode);
}

EXPORT int faccessat(int dirfd, const char *path, int mode, int flags) {
    ensure_init();
    return fake_access(path) ? 0 : real_faccessat(dirfd, path, mode, flags);
}

#define STAT_WRAPPER(name, type, filler)                          \
    EXPORT int name(const char *path, struct type *st) {          \
        ensure_init();                                            \
        int idx, kind = match_path(path, &idx);                   \
        if (kind) {                                               \
            filler(st, kind, idx);                                \
            return 0;                                             \
        }                                                         \
        return real_##name(path, st);                             \
    }
STAT_WRAPPER(stat, stat, fill_stat)
STAT_WRAPPER(stat64, stat64, fill_stat64)
STAT_WRAPPER(lstat, stat, fill_stat)
STAT_WRAPPER(lstat64, stat64, fill_stat64)

#define FSTAT_WRAPPER(name, type, filler)                         \
    EXPORT int name(int fd, struct type *st) {                    \
        ensure_init();                                            \
        if (dev_maybe(fd)) {                                      \
            sigset_t old;                                         \
            shim_block_signals(&old);                             \
            struct dev *d = dev_get(fd);                          \
            int kind = d ? d->kind : 0, index = d ? d->index : 0; \
            if (d) dev_put(d);                                    \
            shim_restore_signals(&old);                           \
            if (kind) {                                           \
                filler(st, kind, index);                          \
                return 0;                                         \
            }                                                     \
        }                                                         \
        return real_##name(fd, st);                               \
    }
FSTAT_WRAPPER(fstat, stat, fill_stat)
FSTAT_WRAPPER(fstat64, stat64, fill_stat64)
