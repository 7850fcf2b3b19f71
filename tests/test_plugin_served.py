"""The plugin's real-time fixture (`sonarhil_served`: ptys and the LD_PRELOAD shim, as `sonarhil
exec`), and the plugin being inert where it is not used (docs/plugin.md).

A program in another process reaches the devices through the kernel interfaces a real part
uses: pyserial on the SRF02's pty, smbus2 on /dev/i2c-1 through the shim."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

import emulators.world.world  # noqa: F401  (before pytester's sys.modules snapshot: numpy imports once)
import sonarhil.testing  # noqa: F401
from shim_support import shim_lib  # noqa: F401  (the fixture)

pytest_plugins = ["pytester"]

CLIENT = """
import sys, time, serial, smbus2
tty, bus_number, wait_s = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
with smbus2.SMBus(bus_number) as bus:
    print("cmps03-revision", bus.read_byte_data(0x60, 0))  # CMPS03-DEC-1: 14
port = serial.Serial(tty, 9600, stopbits=2, timeout=1)
port.write(bytes([0, 0x51])); port.flush()
time.sleep(wait_s)
port.write(bytes([0, 0x5E]))
print("range-cm", int.from_bytes(port.read(2), "big"))
"""


@pytest.mark.usefixtures("shim_lib")  # the shim is built before the fixture needs it
def test_a_program_run_against_served_devices_is_judged_by_the_rules(pytester):
    pytester.makepyfile(client=CLIENT)
    pytester.makepyfile(
        test_user=f"""
import sys
import pytest

def _client(served, wait_s):
    proc = served.run([{sys.executable!r}, "client.py", "{{srf02_tty}}", "{{i2c_bus}}", str(wait_s)],
                      capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.split()

@pytest.mark.sonarhil
def test_waits(sonarhil_served):
    assert sonarhil_served.env["LD_PRELOAD"] and sonarhil_served.placeholders["i2c_bus"] == "1"
    out = _client(sonarhil_served, 0.1)
    assert out == ["cmps03-revision", "14", "range-cm", "100"]

@pytest.mark.sonarhil
def test_hurries(sonarhil_served):
    _client(sonarhil_served, 0.0)
"""
    )
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(passed=1, failed=1)
    out = result.stdout.str()
    assert "test_hurries" in out and "srf02-serial-wait" in out and "test_hurries.served.jsonl" in out


C_DRIVER = r"""
#include <fcntl.h>
#include <linux/i2c-dev.h>
#include <stdio.h>
#include <sys/ioctl.h>
#include <unistd.h>

int main(int argc, char **argv) {  /* the CMPS03's revision, register 0, over i2c-dev */
    if (argc != 2) return 2;
    int fd = open(argv[1], O_RDWR);
    if (fd < 0) { perror("open"); return 1; }
    if (ioctl(fd, I2C_SLAVE, 0x60) < 0) { perror("ioctl"); return 1; }
    unsigned char reg = 0, rev = 0;
    if (write(fd, &reg, 1) != 1 || read(fd, &rev, 1) != 1) { perror("i2c"); return 1; }
    printf("%d\n", rev);
    return 0;
}
"""


@pytest.mark.usefixtures("shim_lib")
def test_a_c_driver_built_by_the_test_runs_against_the_served_compass(pytester):
    """The docs' use: a C program (unchanged, plain open/ioctl/read/write on /dev/i2c-1) run
    with subprocess against the served devices; CMPS03-DEC-1: register 0 reads 14."""
    gcc = shutil.which("gcc")
    assert gcc, "gcc is needed (.ci/run installs it)"
    (pytester.path / "rev.c").write_text(C_DRIVER)
    subprocess.run([gcc, "-O1", "-o", "rev", "rev.c"], cwd=pytester.path, check=True, timeout=120)
    pytester.makepyfile(
        test_user="""
import pytest

@pytest.mark.sonarhil
def test_c_driver(sonarhil_served):
    proc = sonarhil_served.run(["./rev", "{i2c_dev}"], capture_output=True, text=True)
    assert (proc.returncode, proc.stdout) == (0, "14\\n"), proc.stderr
"""
    )
    pytester.runpytest("-p", "no:cacheprovider").assert_outcomes(passed=1)


def test_served_refuses_a_scenario(pytester):
    pytester.makepyfile(
        test_user="""
import pytest

@pytest.mark.sonarhil(scenario="arena")
def test_x(sonarhil_served):
    pass
"""
    )
    result = pytester.runpytest("-p", "no:cacheprovider")
    assert "sonarhil_served serves a bench; a scenario needs sonarhil_rig" in result.stdout.str()
    assert result.ret != 0


def test_the_plugin_is_inert_for_tests_that_do_not_use_it(pytester):
    pytester.makepyfile(test_plain="def test_plain():\n    assert True\n")
    result = pytester.runpytest("-p", "no:cacheprovider", "--setup-show")
    result.assert_outcomes(passed=1)
    after_header = result.stdout.str().split("collected 1 item", 1)[1]
    assert "sonarhil" not in after_header  # no autouse fixture, no report section


def test_loading_the_plugin_imports_nothing_of_the_emulators():
    """The plugin is loaded into every pytest run of an environment that has sonarhil: loading
    it must not import the emulators, the rules or the world (its fixtures do, when used)."""
    code = (
        "import sys, sonarhil.pytest_plugin\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('emulators', 'conformance', 'numpy')))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_the_cli_never_imports_pytest_or_the_plugin():
    """pytest is a test dependency: the CLI and every subcommand load without it."""
    code = (
        "import sys, importlib\n"
        "from sonarhil.cli import SUBCOMMANDS, build_parser\n"
        "build_parser()\n"
        "bad = [m for m in ('pytest', '_pytest', 'sonarhil.pytest_plugin') if m in sys.modules]\n"
        "print(bad)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_the_entry_point_names_the_plugin_module():
    from importlib.metadata import entry_points

    (ep,) = [e for e in entry_points(group="pytest11") if e.name == "sonarhil"]
    assert ep.value == "sonarhil.pytest_plugin"


@pytest.mark.parametrize("fixture", ["sonarhil_rig", "sonarhil_served"])
def test_both_fixtures_are_offered(pytester, fixture):
    pytester.makepyfile(test_plain="def test_plain():\n    pass\n")
    result = pytester.runpytest("-p", "no:cacheprovider", "--fixtures")
    assert fixture in result.stdout.str()
