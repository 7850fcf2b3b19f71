/*
 * serial.c - served ptys: tell the server what line settings a program asks for.
 *
 * A pty slave the emulator serves is a real tty and stays one: every call on it goes to
 * libc unchanged. But Linux's pty driver forces CS8 and clears PARENB on every
 * tcsetattr (pty_set_termios), so the emulator, reading termios through the master,
 * would see a 7E1 host as 8N1. On fds opened by one of SONARHIL_SERIAL_DEVICES' paths,
 * tcsetattr and ioctl(TCSETS*, TCSETS2*, TCSETA*) send what was asked for to the server
 * (LINE, wire version 3) once the real call has succeeded (a call the kernel refuses is
 * never reported) and wait for the acknowledgement at most the timeout, so the settings
 * are in place before the program's next write; the last close() of the path in the
 * process sends RELEASE. No server, an old server or any error: nothing happens, and the
 * program's result and errno are what libc gives.
 *
 * Host-stamped writes: write() on such an fd reads CLOCK_MONOTONIC first, then sends the bytes
 * with that time to the server (WRITE, wire version 4) instead of the pty, and returns once the
 * server has them on the line at that time: a late bridge thread no longer makes a host's byte
 * late in the trace and the model. The pty is left to the kernel when output processing is on
 * (OPOST: the kernel would change the bytes), for a server that does not know WRITE (older
 * version: EPROTONOSUPPORT) and when there is no server: then the bytes are written to the pty
 * and stamped when the bridge reads them (docs/serial.md).
 *
 * The reports of a process go over one connection of its own, held for as long as the
 * process has a served pty open (the "held report connection", fd >= 256, close-on-exec):
 * the server drops the process's reports when it closes, so a killed program leaves no
 * report behind. A forked child drops its copy (atfork) and connects anew when it reports
 * (the server only takes reports for the connecting process's own pid). When the server
 * closed it (idle, restarted), the next report reconnects once.
 */
#include "shim.h"

#include <fcntl.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "termios_kernel.h"

static pthread_mutex_t held_mu = PTHREAD_MUTEX_INITIALIZER; /* one report at a time on it */
static _Atomic int held_fd = -1;                            /* -1: none (or forgotten) */
static _Atomic pid_t held_pid;                              /* the process that connected it */
static uint32_t held_seq;

/* stop using the held connection s; close it unless the program already closed its number */
static void held_drop(int s) {
    int expect = s;
    if (atomic_compare_exchange_strong(&held_fd, &expect, -1)) real_close(s);
}

static int held_connect(void) {
    int s = connect_server(SOCK_CLOEXEC | SOCK_NONBLOCK);
    if (s < 0) return -1;
    int hi = real_fcntl(s, F_DUPFD_CLOEXEC, 256); /* out of the way of the program's own numbers */
    if (hi >= 0) {
        real_close(s);
        s = hi;
    }
    atomic_store(&held_pid, getpid());
    atomic_store(&held_fd, s);
    return s;
}

/* one request / answer on the held connection: the server's status (>= 0), or -1 (fail_at_once: it
 * failed before the deadline, the server closed the connection) */
static int held_transact(int s, const uint8_t *req, size_t len, uint8_t op, uint32_t seq, int *fail_at_once) {
    int64_t deadline = now_ms() + timeout_ms;
    uint8_t hdr[REP_HDR];
    *fail_at_once = 0;
    if (send_all(s, req, len, deadline) || recv_all(s, hdr, REP_HDR, deadline)) {
        *fail_at_once = now_ms() < deadline; /* closed by the server, not silent */
        return -1;
    }
    uint32_t plen = get32(hdr + 12);
    if (hdr[0] != WIRE_MAGIC0 || hdr[1] != WIRE_MAGIC1 || hdr[3] != (op | OP_REPLY) || get32(hdr + 4) != seq ||
        plen > 64)
        return -1; /* out of step (an old server answers in its own version: fine, the status says no) */
    uint8_t body[64];
    if (plen && recv_all(s, body, plen, deadline)) return -1;
    int32_t status = (int32_t)get32(hdr + 8);
    LOG("serial: op %u -> status %d", op, status);
    return status < 0 ? -1 : status;
}

/* One request (head, the path, data) on the process's held report connection, its answer awaited
 * at most the timeout. The server's status; SERIAL_NOT_SENT when it never reached a server (none
 * to connect to), SERIAL_NO_ANSWER when it may have (sent, no answer in time). Keeps errno. */
#define SERIAL_STACK_REQ 768  /* requests up to this size are built on the stack */
#define SERIAL_STACK_DATA 256 /* writes up to this size are copied on the stack */
#define SERIAL_NOT_SENT (-2)
#define SERIAL_NO_ANSWER (-1)
static int serial_request(uint8_t op, uint8_t version, int idx, const uint8_t *head, size_t head_len,
                          const uint8_t *data, size_t data_len) {
    int saved = errno, result = SERIAL_NOT_SENT;
    const char *path = serial_paths[idx];
    size_t plen = strlen(path), len = head_len + plen + data_len;
    uint8_t small[SERIAL_STACK_REQ]; /* a usual request (a few bytes of a command) needs no malloc: a
                                      * signal handler may write() to a served pty (write is async-signal-safe) */
    uint8_t *req = REQ_HDR + len <= sizeof small ? small : malloc(REQ_HDR + len);
    if (!req) {
        errno = saved;
        return result;
    }
    sigset_t old;
    shim_block_signals(&old);
    pthread_mutex_lock(&held_mu);
    memcpy(req + REQ_HDR, head, head_len);
    memcpy(req + REQ_HDR + head_len, path, plen);
    if (data_len) memcpy(req + REQ_HDR + head_len + plen, data, data_len);
    for (int attempt = 0; attempt < 2; attempt++) {
        int s = atomic_load(&held_fd), fresh = 0, at_once = 0;
        if (s >= 0 && atomic_load(&held_pid) != getpid()) {
            atomic_store(&held_fd, -1); /* a child the atfork handler did not see: not ours to use */
            s = -1;
        }
        if (s < 0) {
            if ((s = held_connect()) < 0) {
                LOG("serial %s: no server at %s (%s): op %u not sent", path, socket_path, strerror(errno), op);
                break;
            }
            fresh = 1;
        }
        uint32_t seq = ++held_seq;
        put_req_header(req, version, op, seq, len);
        result = held_transact(s, req, REQ_HDR + len, op, seq, &at_once);
        if (result >= 0) break;
        held_drop(s);
        /* closed at once by the server before it read it: not sent; silent: it may have it */
        result = at_once ? SERIAL_NOT_SENT : SERIAL_NO_ANSWER;
        if (fresh || !at_once) {
            LOG("serial %s: no answer from the server (op %u)", path, op);
            break;
        }
        LOG("serial %s: report connection closed by the server: reconnecting", path);
    }
    if (op == OP_RELEASE && !serials_open()) { /* no served pty left: nothing to hold it for */
        int s = atomic_load(&held_fd);
        if (s >= 0) held_drop(s);
    }
    pthread_mutex_unlock(&held_mu);
    shim_restore_signals(&old);
    if (req != small) free(req);
    errno = saved;
    return result;
}

static void serial_send(uint8_t op, int idx, const uint8_t *head, size_t head_len) {
    serial_request(op, WIRE_VERSION_LINE, idx, head, head_len, NULL, 0);
}

ssize_t serial_write(int fd, const void *buf, size_t count, int *handled) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts); /* the moment of the call: the bytes' time on the line */
    *handled = 0;
    int idx = serial_get(fd), saved = errno;
    if (idx < 0 || count == 0) return 0;
    struct termios t;
    if (tcgetattr(fd, &t) != 0 || (t.c_oflag & OPOST)) { /* the kernel's output processing: leave it the pty */
        errno = saved;
        return 0;
    }
    size_t n = count > WRITE_MAX ? WRITE_MAX : count;
    uint8_t small[SERIAL_STACK_DATA];
    uint8_t *data = n <= sizeof small ? small : malloc(n);
    if (!data || copy_in(data, buf, n)) { /* a bad buffer: the real write() gives EFAULT */
        if (data != small) free(data);
        errno = saved;
        return 0;
    }
    uint8_t head[WRITE_HDR];
    put32(head, (uint32_t)getpid());
    put16(head + 4, (uint32_t)strlen(serial_paths[idx]));
    put16(head + 6, 0);
    put64(head + 8, (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec);
    int st = serial_request(OP_WRITE, WIRE_VERSION_WRITE, idx, head, sizeof head, data, n);
    if (data != small) free(data);
    errno = saved;
    if (st == 0 || st == SERIAL_NO_ANSWER) { /* on the line (or maybe: never send them twice) */
        *handled = 1;
        return (ssize_t)n;
    }
    LOG("serial %s: write of %zu not taken (status %d): to the pty", serial_paths[idx], n, st);
    return 0;
}

void serial_report(const struct line_report *r) {
    uint8_t head[24];
    put32(head, (uint32_t)getpid());
    put32(head + 4, r->cflag);
    put32(head + 8, r->ispeed);
    put32(head + 12, r->ospeed);
    put32(head + 16, r->iflag);
    head[20] = r->call;
    head[21] = r->action;
    put16(head + 22, 0);
    LOG("serial %s: %s cflag %#o at %u/%u baud", serial_paths[r->idx],
        r->call == LINE_CALL_TCSETATTR ? "tcsetattr" : "ioctl", r->cflag, r->ospeed, r->ispeed);
    serial_send(OP_LINE, r->idx, head, sizeof head);
}

void serial_release(int idx) {
    if (idx < 0) return;
    uint8_t head[4];
    put32(head, (uint32_t)getpid());
    serial_send(OP_RELEASE, idx, head, sizeof head);
}

/* ioctl(fd, TCSETS / TCSETS2 / TCSETA and their W, F forms, arg) on a served pty: what to report */
int serial_ioctl_prepare(int fd, unsigned long req, const void *argp, struct line_report *out) {
    int e = errno, idx = serial_get(fd), ok = 0;
    struct line_request lr;
    if (idx >= 0 && kernel_line_request(req, argp, &lr) && lr.call > 0) {
        *out = (struct line_report){idx, (uint8_t)lr.call, (uint8_t)lr.action, lr.cflag, lr.iflag, lr.ispeed,
                                    lr.ospeed};
        ok = 1;
    }
    errno = e;
    return ok;
}

int serial_tcsetattr_prepare(int fd, int action, const struct termios *t, struct line_report *out) {
    int idx = serial_get(fd), e = errno, ok = 0;
    struct termios copy;
    if (idx >= 0 && copy_in(&copy, t, sizeof copy) == 0) {
        *out = (struct line_report){idx,
                                    LINE_CALL_TCSETATTR,
                                    (uint8_t)action,
                                    (uint32_t)copy.c_cflag,
                                    (uint32_t)copy.c_iflag,
                                    code_baud(cfgetispeed(&copy)),
                                    code_baud(cfgetospeed(&copy))};
        ok = 1;
    }
    errno = e;
    return ok;
}

void serial_fd_closing(int fd) {
    int s = atomic_load(&held_fd);
    if (s >= 0 && s == fd && atomic_load(&held_pid) == getpid()) {
        int expect = s;
        atomic_compare_exchange_strong(&held_fd, &expect, -1); /* the program's call closes it */
    }
}

void serial_range_closing(unsigned first, unsigned last) {
    int s = atomic_load(&held_fd);
    if (s >= 0 && (unsigned)s >= first && (unsigned)s <= last) serial_fd_closing(s);
}

void serial_atfork_child(void) {
    pthread_mutex_init(&held_mu, NULL); /* another thread of the parent may have held it */
    int s = atomic_exchange(&held_fd, -1);
    if (s >= 0) real_close(s); /* the child's copy; the parent's connection and reports stay */
}
