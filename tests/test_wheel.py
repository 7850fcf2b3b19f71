"""A built wheel works as a new user gets it (issue 15): ``pip wheel .``, installed (not editable)
into a fresh venv, every command from a directory that is not the checkout.

To stay offline and fast the wheel is built without build isolation (the test venv has
setuptools) and installed without dependencies; the fresh venv reaches the test venv's
dependencies (numpy, pyserial, ...) through a path file, which adds that directory's modules
but runs none of its own path files, so the checkout's editable install stays out of it.
"""

from __future__ import annotations

import json
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
STALE = "zz_stale_from_an_earlier_build.py"


def _run(argv: list[str], cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, Path, Path]:
    """(the wheel, the fresh venv's sonarhil script, a working directory outside the checkout)."""
    tmp = tmp_path_factory.mktemp("wheel")
    dist = tmp / "dist"
    # a module left in the checkout's build/ by an earlier build (since renamed or deleted) must
    # not ride along into this wheel (found in review: setuptools keeps build/lib between builds)
    stale = REPO / "build" / f"lib.{sysconfig.get_platform()}-{sys.implementation.cache_tag}" / "sonarhil"
    stale.mkdir(parents=True, exist_ok=True)
    (stale / STALE).write_text("raise SystemExit('a stale module from an earlier build')\n")
    built = _run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(dist), str(REPO)],
        cwd=tmp,
        timeout=300,
    )
    assert built.returncode == 0, built.stdout + built.stderr
    (wheel,) = dist.glob("sonarhil-*.whl")
    venv = tmp / "venv"
    made = _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=tmp)
    assert made.returncode == 0, made.stderr
    python = venv / "bin" / "python"
    purelib = _run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], cwd=tmp)
    Path(purelib.stdout.strip(), "zz_test_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    inst = _run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps", "--no-index", str(wheel)],
        cwd=tmp,
    )
    assert inst.returncode == 0, inst.stdout + inst.stderr
    work = tmp / "elsewhere"
    work.mkdir()
    return wheel, venv / "bin" / "sonarhil", work


def test_the_wheel_is_a_platform_wheel_with_the_shim_inside(installed):
    wheel, _, _ = installed
    assert wheel.name.endswith("-py3-none-linux_x86_64.whl") or "-py3-none-linux_" in wheel.name
    names = zipfile.ZipFile(wheel).namelist()
    assert "emulators/ports/libsonarhil_preload.so" in names
    assert f"sonarhil/{STALE}" not in names
    assert not any(n.startswith(("tests/", "traces/", "shim/")) for n in names)


def test_the_installed_copy_is_the_wheels_not_the_checkout(installed):
    _, script, work = installed
    python = script.parent / "python"
    where = _run([str(python), "-c", "import emulators.ports.shim_server as s; print(s.library_path())"], cwd=work)
    assert where.returncode == 0, where.stderr
    lib = Path(where.stdout.strip())
    assert lib.is_file() and REPO not in lib.parents, lib


def test_exec_runs_a_program_under_the_installed_shim(installed):
    _, script, work = installed
    ran = _run([str(script), "exec", "--", "sh", "-c", 'test -f "$LD_PRELOAD" && echo "$LD_PRELOAD"'], cwd=work)
    assert ran.returncode == 0, ran.stderr
    assert "site-packages/emulators/ports/libsonarhil_preload.so" in ran.stdout
    assert _run([str(script), "exec", "--", "true"], cwd=work).returncode == 0


def test_run_help_and_a_short_run_work_from_elsewhere(installed):
    _, script, work = installed
    helped = _run([str(script), "run", "--help"], cwd=work)
    assert helped.returncode == 0 and "usage: sonarhil run" in helped.stdout
    ran = _run([str(script), "run", "paper-fig3", "--stops", "1", "--no-calibrate", "--no-progress"], cwd=work)
    assert ran.returncode == 0, ran.stderr
    report = json.loads((work / "out" / "paper-fig3-grid" / "report.json").read_text())
    assert report["status"] == "complete" and report["scenario"] == "paper-fig3"


def test_golden_check_outside_a_checkout_says_it_belongs_to_one(installed):
    _, script, work = installed
    checked = _run([str(script), "golden", "--check"], cwd=work)
    assert checked.returncode == 2
    assert checked.stdout == ""
    assert "belong to a source checkout" in checked.stderr and "--update" not in checked.stderr
    assert len(checked.stderr.strip().splitlines()) == 1
    listed = _run([str(script), "golden", "--list"], cwd=work)
    assert listed.returncode == 0 and "srf02-serial" in listed.stdout
