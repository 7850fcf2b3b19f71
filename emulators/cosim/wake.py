"""A preload library that makes s51's idle console loop wake on input instead of sleeping.

Why: ucsim 0.6.4 (Debian's sdcc-ucsim) polls its consoles while the simulation is stopped
and, when none has input, calls ``loop_delay()``: ``nanosleep`` of 100 ms (sim/ucsim/fuio.cc;
cl_app::run in app.cc). A command sent just after an answer therefore waits ~100 ms, which
made every lockstep turn cost ~100 ms (docs/firmware.md, "Lockstep"). ``nanosleep`` is only
called there, so this library replaces it with ``poll`` on fd 0 (s51's console, our pipe) for
at most the same time: the loop wakes as soon as a command arrives and still sleeps when idle
(no busy loop). What s51 simulates is unchanged: the simulation is stopped in that loop.

The library is compiled from ``SOURCE`` with the host's C compiler on first use in a process
(a few tens of ms); without a compiler, or with ``SONARHIL_S51_WAKE=0`` in the environment
(bench/bench_firmware.py ``--compare``), s51 runs unchanged: ~100 ms an exchange, same traces.
"""

from __future__ import annotations

import atexit
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

SOURCE = r"""
/* sonarhil: s51's idle loop_delay() wakes on console input (emulators/cosim/wake.py). */
#define _GNU_SOURCE
#include <errno.h>
#include <poll.h>
#include <time.h>

int nanosleep(const struct timespec *req, struct timespec *rem) {
    struct pollfd console = {.fd = 0, .events = POLLIN, .revents = 0};
    long long ms;
    if (req == NULL || req->tv_nsec < 0 || req->tv_nsec >= 1000000000L || req->tv_sec < 0) {
        errno = EINVAL;
        return -1;
    }
    ms = (long long)req->tv_sec * 1000 + (req->tv_nsec + 999999L) / 1000000L;
    if (ms > 2147483647LL)
        ms = 2147483647LL;
    if (poll(&console, 1, (int)ms) < 0 && errno == EINTR) {
        if (rem != NULL) {
            rem->tv_sec = 0;
            rem->tv_nsec = 0;
        }
        return -1;
    }
    return 0;
}
"""

_built: Path | None = None
_failed = False


def wake_library() -> Path | None:
    """The compiled library (one per process), or None when no C compiler could build it."""
    global _built, _failed
    if os.environ.get("SONARHIL_S51_WAKE") == "0":
        return None
    if _built is not None or _failed:
        return _built
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        _failed = True
        return None
    out_dir = Path(tempfile.mkdtemp(prefix="sonarhil-s51wake-"))
    atexit.register(shutil.rmtree, out_dir, True)
    src, lib = out_dir / "s51_wake.c", out_dir / "s51_wake.so"
    src.write_text(SOURCE)
    flags = ["-O2", "-shared", "-fPIC", "-Wall", "-Wextra", "-Werror"]
    done = subprocess.run([cc, *flags, "-o", str(lib), str(src)], capture_output=True, check=False)
    if done.returncode != 0 or not lib.is_file():
        _failed = True
        return None
    _built = lib
    return lib
