"""The compiled cone kernel's cache (mapper/cones_native.py): a damaged or foreign file in
``$XDG_CACHE_HOME/sonarhil`` must not take the process down, and a home that cannot be found
must not either; the kernel is rebuilt (or the numpy path used) instead.

Each case runs in its own interpreter (the library is loaded once per process) with its own
cache directory. A truncated .so was loaded as it was and killed the process with SIGBUS
(``sonarhil run`` exit 135, every run after it too, until the file was deleted by hand).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

PROBE = r"""
import numpy as np
from mapper import cones_native
from mapper.mapping import Canvas, GridConfig, OccupancyGrid, Pose, Sweep

lib = cones_native.library()
print("native" if lib is not None else "numpy")
cv = Canvas(size_cm=400.0, cell_cm=2.0)
a, b = OccupancyGrid(cv), OccupancyGrid(cv)
b.native = False
sweep = Sweep(tuple(40.0 + 3 * i for i in range(12)))
for g in (a, b):
    g.integrate(sweep, Pose(3.0, -7.0, 10.0))
assert np.array_equal(a.logodds.view(np.uint32), b.logodds.view(np.uint32))
print("same")
"""


def probe(cache: Path, **env: str) -> subprocess.CompletedProcess[str]:
    full = {**os.environ, "XDG_CACHE_HOME": str(cache), **env}
    full.pop("SONARHIL_MAP_NATIVE", None)
    return subprocess.run([sys.executable, "-c", PROBE], env=full, capture_output=True, text=True, timeout=120)


def the_library(cache: Path) -> Path:
    (lib,) = (cache / "sonarhil").glob("cones-*.so")
    return lib


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> bytes:
    """A cache built once here: the library's bytes, to damage copies of."""
    cache = tmp_path_factory.mktemp("cache")
    done = probe(cache)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["native", "same"]
    return the_library(cache).read_bytes()


def damaged_cache(tmp_path: Path, built: bytes, content: bytes) -> Path:
    first = probe(tmp_path)  # lays out the cache (and whatever goes with the library)
    assert first.returncode == 0, first.stderr
    lib = the_library(tmp_path)
    assert lib.read_bytes() == built
    lib.write_bytes(content)
    return tmp_path


@pytest.mark.parametrize(
    "damage",
    ["half", "last-block", "empty", "garbage", "another-library"],
)
def test_a_damaged_cached_library_is_rebuilt(tmp_path, built, damage):
    content = {
        "half": built[: len(built) // 2],
        "last-block": built[:-512],
        "empty": b"",
        "garbage": bytes(range(256)) * 8,
        "another-library": Path(next(p for p in ("/lib/x86_64-linux-gnu/libm.so.6", "/usr/lib/libm.so.6")
                                     if os.path.exists(p))).read_bytes(),
    }[damage]  # fmt: skip
    cache = damaged_cache(tmp_path, built, content)
    done = probe(cache)
    assert done.returncode == 0, f"exit {done.returncode}: {done.stderr[-400:]}"
    assert done.stdout.split() == ["native", "same"]  # rebuilt, not only survived
    assert the_library(cache).read_bytes() == built  # and the cache repaired


def test_no_home_directory_is_not_a_crash():
    """``Path.home()`` raises RuntimeError when neither HOME nor the password file names one
    (a container run as a uid with no entry): the kernel is built in a private directory."""
    env = {k: v for k, v in os.environ.items() if k not in ("HOME", "XDG_CACHE_HOME", "SONARHIL_MAP_NATIVE")}
    code = "import pathlib\ndef _no_home(cls=None):\n    raise RuntimeError('Could not determine home directory.')\n"
    code += "pathlib.Path.home = classmethod(_no_home)\n" + PROBE
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-400:]
    assert done.stdout.split() == ["native", "same"]


def test_a_cache_that_cannot_be_written_still_gets_the_kernel(tmp_path):
    """An existing cache directory the library cannot be written into (a read-only or shared
    home; simulated, since root writes anywhere): built in a private directory, as when the
    directory cannot be made, not the numpy path for good."""
    (tmp_path / "sonarhil").mkdir()
    code = (
        "import os, shutil\n"
        "_copy = shutil.copyfile\n"
        "def copyfile(src, dst, **kw):\n"
        f"    if str(dst).startswith({str(tmp_path / 'sonarhil')!r}):\n"
        "        raise PermissionError(13, 'Permission denied', str(dst))\n"
        "    return _copy(src, dst, **kw)\n"
        "shutil.copyfile = copyfile\n"
    )
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path)}
    env.pop("SONARHIL_MAP_NATIVE", None)
    done = subprocess.run([sys.executable, "-c", code + PROBE], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-400:]
    assert done.stdout.split() == ["native", "same"]
