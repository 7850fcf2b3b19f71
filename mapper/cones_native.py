"""The grid's cone update compiled: the same float operations as mapper/cones.py, in C.

Why: the numpy update of one sweep is ~25 passes over every cell a cone touches (index
building, gathers, sqrt, two divisions, masks), 1.5-1.9 ms a sweep at 1 cm cells on this
machine; the issue asks for <= 1 ms. One C loop over the same cells does it in a fraction.

Same bits: every per-cell operation is the module docstring's of mapper/cones.py, in IEEE
double with no contraction into fused multiply-adds (``-ffp-contract=off``, no fast-math);
sqrt and division are correctly rounded in C as in numpy; ``w ** 2`` is numpy's ``w * w``
(only ``occ_power == 2`` is compiled, any other power takes the numpy path); the float32 sum
and clip are numpy's. Cells whose increment is 0 are skipped (adding 0 changes no bit). The
readings are applied in order, each with its clip, as before.
tests/test_mapper_grid_cones.py checks equal bits against the numpy path and the reference.

The library is compiled from ``SOURCE`` with the host's C compiler on first use and kept in
``$XDG_CACHE_HOME/sonarhil`` (``~/.cache/sonarhil``) under the hash of the source and flags,
with the digest of its bytes beside it (a damaged file is rebuilt, not loaded), so a process
normally only loads it; with no writable cache it is built into the process's own directory;
without a compiler, or with ``SONARHIL_MAP_NATIVE=0``, the grid uses the numpy path (the same
log-odds, slower). Like emulators/cosim/wake.py.
"""

from __future__ import annotations

import atexit
import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

SOURCE = r"""
/* sonarhil: the grid's cone update (mapper/cones_native.py, mapper/cones.py). */
#include <math.h>
#include <stdint.h>

enum { UX, UY, N1X, N1Y, N2X, N2Y, RADIUS, FREE_LIM, R_OCC, NPAR };
enum { R0, R1, C0, C1, NWIN };

void sonarhil_cones(float *logodds, int64_t n, double cell, double ox, double oy, int64_t ncones,
                    const double *par, const int64_t *win, double ch, double one_minus_ch,
                    double l_free, double l_occ, double tol, float lo, float hi, double margin) {
    const int64_t centre = n / 2;
    if (!(isfinite(ox) && isfinite(oy)))
        return; /* every cell's cosang is NaN: nothing changes (numpy's path agrees) */
    for (int64_t k = 0; k < ncones; k++) {
        const double *p = par + k * NPAR;
        const int64_t *wk = win + k * NWIN;
        const double ux = p[UX], uy = p[UY], radius = p[RADIUS], free_lim = p[FREE_LIM], r_occ = p[R_OCC];
        const double ro = radius + margin;
        for (int64_t row = wk[R0]; row < wk[R1]; row++) {
            const double dy = (double)(centre - row) * cell - oy;
            /* the row's span: the disc radius + margin cut by the edges' half-planes moved out by margin */
            if (dy * dy > ro * ro)
                continue;
            double lo_x = -sqrt(ro * ro - dy * dy), hi_x = -lo_x;
            const double nx[2] = {p[N1X], p[N2X]}, ny[2] = {p[N1Y], p[N2Y]};
            for (int e = 0; e < 2; e++) {
                const double bound = (-margin - ny[e] * dy) / nx[e];
                if (nx[e] > 1e-9 && bound > lo_x)
                    lo_x = bound;
                if (nx[e] < -1e-9 && bound < hi_x)
                    hi_x = bound;
            }
            if (!(lo_x <= hi_x))
                continue;
            int64_t c0 = (int64_t)floor((ox + lo_x) / cell) + centre;
            int64_t c1 = (int64_t)ceil((ox + hi_x) / cell) + centre + 1;
            if (c0 < wk[C0])
                c0 = wk[C0];
            if (c1 > wk[C1])
                c1 = wk[C1];
            float *line = logodds + row * n;
            for (int64_t col = c0; col < c1; col++) {
                const double dx = (double)(col - centre) * cell - ox;
                const double d = sqrt(dx * dx + dy * dy);
                double cosang = (dx * ux + dy * uy) / d;
                if (dx == 0.0 && dy == 0.0)
                    cosang = 1.0; /* the sonar on this cell's centre: on the axis by convention */
                if (!(cosang > ch))
                    continue;
                double w = (cosang - ch) / one_minus_ch;
                if (w > 1.0)
                    w = 1.0;
                double inc;
                if (d < free_lim)
                    inc = l_free * w;
                else if (fabs(d - r_occ) <= tol && d <= radius)
                    inc = l_occ * (w * w);
                else
                    continue;
                float v = line[col] + (float)inc;
                if (v < lo)
                    v = lo;
                if (v > hi)
                    v = hi;
                line[col] = v;
            }
        }
    }
}
"""
FLAGS = ("-O2", "-std=c11", "-ffp-contract=off", "-fno-fast-math", "-shared", "-fPIC", "-Wall", "-Wextra", "-Werror")

_lib: ctypes.CDLL | None = None
_tried = False


def _cache_dir() -> Path:
    """``$XDG_CACHE_HOME/sonarhil`` or ``~/.cache/sonarhil`` (OSError: no home to put it in)."""
    base = os.environ.get("XDG_CACHE_HOME")
    if not base:
        try:
            base = str(Path.home() / ".cache")
        except RuntimeError as exc:  # neither HOME nor the password file names one
            raise OSError(str(exc)) from None
    return Path(base) / "sonarhil"


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _intact(lib: Path) -> bool:
    """Whether ``lib`` is the library its build wrote: its bytes against the digest written
    beside it. A truncated file is not refused by the loader (it maps it and the process dies
    of SIGBUS), a foreign one lacks the symbol: neither is loaded, the kernel is built again."""
    try:
        return _digest(lib.read_bytes()) == Path(f"{lib}.sha256").read_text().strip()
    except (OSError, UnicodeDecodeError):
        return False


def _compile(cc: str) -> bytes | None:
    """The library's bytes, or None when the compiler refuses. Built under fixed relative names
    so that two processes building at once write the same bytes."""
    with tempfile.TemporaryDirectory(prefix="sonarhil-cones-") as tmp:
        (Path(tmp) / "cones.c").write_text(SOURCE)
        done = subprocess.run(
            [cc, *FLAGS, "-o", "cones.so", "cones.c", "-lm"], cwd=tmp, capture_output=True, check=False
        )
        part = Path(tmp) / "cones.so"
        return part.read_bytes() if done.returncode == 0 and part.is_file() else None


def _publish(out_dir: Path, lib: Path, data: bytes) -> None:
    """Write ``data`` as ``lib`` and its digest beside it, each whole or absent (a parallel
    process reads one or the other, never a part)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    for path, content in ((Path(f"{lib}.sha256"), _digest(data).encode()), (lib, data)):
        part = out_dir / f".{path.name}.{os.getpid()}.part"
        part.write_bytes(content)
        os.replace(part, path)


def _build(cc: str) -> Path | None:
    tag = hashlib.sha256((SOURCE + " ".join(FLAGS) + cc).encode()).hexdigest()[:16]
    name = f"cones-{tag}.so"
    try:
        cache: Path | None = _cache_dir()
    except OSError:
        cache = None
    if cache is not None and _intact(cache / name):
        return cache / name
    data = _compile(cc)
    if data is None:
        return None
    if cache is not None:
        try:
            _publish(cache, cache / name, data)
            return cache / name
        except OSError:
            pass
    own = Path(tempfile.mkdtemp(prefix="sonarhil-cones-"))  # no writable cache: this process's own
    atexit.register(shutil.rmtree, own, True)  # directory, removed at exit
    _publish(own, own / name, data)
    return own / name


def library() -> ctypes.CDLL | None:
    """The compiled kernel (built once per machine, loaded once per process), or None."""
    global _lib, _tried
    if os.environ.get("SONARHIL_MAP_NATIVE") == "0":
        return None
    if _tried:
        return _lib
    _tried = True
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    try:
        path = _build(cc)
        if path is None:
            return None
        lib = ctypes.CDLL(str(path))
    except OSError:
        return None
    f = lib.sonarhil_cones
    f.restype = None
    dp, fp, ip = (np.ctypeslib.ndpointer(t, flags="C_CONTIGUOUS") for t in (np.float64, np.float32, np.int64))
    c_d, c_i, c_f = ctypes.c_double, ctypes.c_int64, ctypes.c_float
    f.argtypes = [fp, c_i, c_d, c_d, c_d, c_i, dp, ip, c_d, c_d, c_d, c_d, c_d, c_f, c_f, c_d]
    _lib = lib
    return lib
