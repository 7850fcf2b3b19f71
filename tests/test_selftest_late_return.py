"""The SRF02 busy-window checks of `sonarhil selftest` against a host that is descheduled after
its command left: the part is not to blame, so the check must not fail it.

Found in review: under load (full suite, load average 6) the hardware-path test failed with
"reply byte 63.1 ms after the command: before the 65 ms window ended" on the strict emulator:
the check started its clock after write()+flush() returned, so every millisecond the host was
not scheduled after the frame had left was taken off the measured window. On a real part behind
a busy PC the same false fail happens. Here a virtual-time target whose write returns 3 ms late
stands for that host (docs/devices/srf02.md SRF02-TIMING-2: the window is 65 ms from the command)."""

from __future__ import annotations

from typing import Any

import pytest

from sonarhil.selftest import check_srf02, check_srf02_i2c
from sonarhil.selftest.runner import run_one
from sonarhil.selftest.targets import EmulatorTarget

LATE_NS = 3_000_000


class _LateReturn:
    """A port whose flush (the frame has left) or a bus whose write returns ``LATE_NS`` late."""

    def __init__(self, inner: Any, clock: Any) -> None:
        self._inner, self._clock = inner, clock

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._inner, name)
        if name not in ("flush", "write_byte_data"):
            return attr

        def late(*args: Any, **kwargs: Any) -> Any:
            out = attr(*args, **kwargs)
            self._clock.sleep_ns(LATE_NS)
            return out

        return late


class DescheduledHost(EmulatorTarget):
    def srf02_serial(self) -> Any:
        return _LateReturn(super().srf02_serial(), self.clock)

    def i2c(self) -> Any:
        return _LateReturn(super().i2c(), self.clock)


@pytest.mark.parametrize("fn", [check_srf02.test_busy_65ms, check_srf02_i2c.test_busy_65ms])
def test_a_late_return_from_write_does_not_fail_a_part_with_the_fixed_window(fn):
    outcome = run_one(DescheduledHost(), fn.selftest_check)
    assert outcome.status == "pass", outcome.detail


@pytest.mark.parametrize("fn", [check_srf02.test_busy_65ms, check_srf02_i2c.test_busy_65ms])
def test_a_window_1_ms_short_still_fails_on_that_host(fn):
    outcome = run_one(DescheduledHost({"srf02": {"busy_ms": 64.0}}), fn.selftest_check)
    assert outcome.status == "fail" and "before the 65 ms window ended" in outcome.detail
