"""Build steps pyproject.toml cannot say: the LD_PRELOAD shim goes into the wheel.

The shim (shim/*.c, the source of truth) is built with its own Makefile (``make -C shim``,
the same command `make install` and the tests use) and the library is copied into the built
package as ``emulators/ports/libsonarhil_preload.so``, where
``emulators.ports.shim_server.library_path()`` finds it in an installed (non-editable) copy.
The wheel is therefore a platform wheel (``py3-none-<platform>``): the library is native
code, but it does not link against Python, so one wheel serves every Python 3 on a platform.
An editable install (``pip install -e .``) skips the copy: there the library is found in the
checkout's shim/ (``make -C shim``).
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from setuptools import Distribution, setup
from setuptools.command.build_py import build_py

try:  # setuptools >= 70.1 ships bdist_wheel itself
    from setuptools.command.bdist_wheel import bdist_wheel
except ImportError:  # pragma: no cover - older setuptools with the wheel package
    from wheel.bdist_wheel import bdist_wheel  # type: ignore[no-redef]

HERE = Path(__file__).resolve().parent
LIBRARY = "libsonarhil_preload.so"
INSTALLED_AS = Path("emulators") / "ports" / LIBRARY


class BuildPyWithShim(build_py):
    """build_py, then ``make -C shim`` and the library into the package."""

    def run(self) -> None:
        if not getattr(self, "editable_mode", False):
            # setuptools keeps build/lib* between builds: a module renamed or deleted since the
            # last `pip wheel .` in this checkout would ride along into the new wheel
            shutil.rmtree(self.build_lib, ignore_errors=True)
        super().run()
        if getattr(self, "editable_mode", False):
            return
        shim = HERE / "shim"
        proc = subprocess.run(["make", "-C", str(shim)], capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(
                f"make -C shim failed (building the LD_PRELOAD shim needs gcc and make):\n{proc.stdout}{proc.stderr}"
            )
        target = Path(self.build_lib) / INSTALLED_AS
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(shim / LIBRARY, target)


class NativeDistribution(Distribution):
    """Holds native code (the shim), so it installs to platlib and its wheel is not pure."""

    def has_ext_modules(self) -> bool:
        return True


class PlatformWheel(bdist_wheel):
    """A wheel for this platform (it holds a native library) but any Python 3 (no extension module)."""

    def get_tag(self) -> tuple[str, str, str]:
        _, _, plat = super().get_tag()
        return "py3", "none", plat


setup(distclass=NativeDistribution, cmdclass={"build_py": BuildPyWithShim, "bdist_wheel": PlatformWheel})
