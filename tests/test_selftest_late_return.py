"""The SRF02 busy-window checks and the Tic's command-timeout check of `sonarhil selftest`
against a host that is descheduled after its command left, and the reply-length check behind a
port that hands received bytes over late: the part is not to blame, so the check must not fail it.

Found in review: under load (full suite, load average 6) the hardware-path test failed with
"reply byte 63.1 ms after the command: before the 65 ms window ended" on the strict emulator:
the check started its clock after write()+flush() returned, so every millisecond the host was
not scheduled after the frame had left was taken off the measured window. On a real part behind
a busy PC the same false fail happens. Here a virtual-time target whose write returns 3 ms late
stands for that host (docs/devices/srf02.md SRF02-TIMING-2: the window is 65 ms from the command)."""

from __future__ import annotations

from typing import Any

import pytest

from sonarhil.selftest import check_srf02, check_srf02_i2c, check_tic
from sonarhil.selftest.runner import run_one
from sonarhil.selftest.targets import EmulatorTarget

LATE_NS = 3_000_000


class _LateReturn:
    """A port whose flush (the frame has left) or a bus whose write returns ``LATE_NS`` late."""

    def __init__(self, inner: Any, clock: Any, late_ns: int = LATE_NS) -> None:
        self._inner, self._clock, self._late_ns = inner, clock, late_ns

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._inner, name)
        if name not in ("flush", "write_byte_data"):
            return attr

        def late(*args: Any, **kwargs: Any) -> Any:
            out = attr(*args, **kwargs)
            self._clock.sleep_ns(self._late_ns)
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


TIC_LATE_NS = 150_000_000  # more than the check's 100 ms either side of the command timeout


class DescheduledTicHost(EmulatorTarget):
    def tic_serial(self) -> Any:
        return _LateReturn(super().tic_serial(), self.clock, TIC_LATE_NS)


def test_a_late_return_from_the_reset_does_not_set_off_a_correct_tics_command_timeout_early():
    """docs/devices/tic.md TIC-ERR-2, TIC-SET-2: the timeout runs from the reset command; the
    query 100 ms before it counts from when the reset was written. Counted from the write's
    return, 150 ms late, the query came 50 ms after the timeout and failed a correct Tic (seen
    once under 4 CPU hogs in tests/test_selftest_hardware.py)."""
    outcome = run_one(DescheduledTicHost(), check_tic.test_command_timeout.selftest_check)
    assert outcome.status == "pass", outcome.detail
    assert outcome.detail == "timeout 1000 ms: clear at -100 ms, set at +100 ms"


ADAPTER_LATENCY_NS = 16_000_000  # a USB serial adapter's latency timer (HardwareTarget.latency_ns allows 20 ms)
POLL_NS = 100_000  # how finely the stand-in adapter notices bytes (a frame is 1.15 ms, SRF02-SER-1)


class _AdapterLatency:
    """A serial port whose received bytes reach the host ADAPTER_LATENCY_NS after they came off
    the wire (an adapter holds a short packet until its latency timer runs out); a blocking read
    waits for them up to the port's timeout, as pyserial's does."""

    def __init__(self, inner: Any, clock: Any) -> None:
        self._inner, self._clock = inner, clock
        self._held: list[tuple[int, int]] = []  # (when the host can have it, byte)
        self._clock.call_later(POLL_NS, self._poll)

    def _poll(self) -> None:
        waiting = self._inner.in_waiting
        if waiting:
            at = self._clock.now_ns() + ADAPTER_LATENCY_NS
            self._held += [(at, b) for b in self._inner.read(waiting)]
        if self._inner.is_open:
            self._clock.call_later(POLL_NS, self._poll)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    @property
    def in_waiting(self) -> int:
        return sum(at <= self._clock.now_ns() for at, _ in self._held)

    def read(self, n: int = 1) -> bytes:
        deadline = self._clock.now_ns() + int(self._inner.timeout * 1e9)
        while self.in_waiting < n and self._clock.now_ns() < deadline:
            self._clock.sleep_ns(POLL_NS)
        got = min(n, self.in_waiting)
        data, self._held = bytes(b for _, b in self._held[:got]), self._held[got:]
        return data

    def reset_input_buffer(self) -> None:
        self._inner.reset_input_buffer()
        self._held = []


class BehindAnAdapter(EmulatorTarget):
    def srf02_serial(self) -> Any:
        if "late" not in self._cache:
            self._cache["late"] = _AdapterLatency(super().srf02_serial(), self.clock)
        return self._cache["late"]


def test_every_reply_is_counted_whole_behind_a_port_that_hands_bytes_over_16_ms_late():
    """docs/devices/srf02.md SRF02-CMD-5, SRF02-CMD-2: the send-back (two bytes, ending 69.6 ms
    after the command: SRF02-TIMING-2) is waited for like every other reply; counted after a
    fixed 80 ms it read as 0 bytes behind the adapter and failed a correct part."""
    outcome = run_one(BehindAnAdapter(), check_srf02.test_reply_lengths.selftest_check)
    assert outcome.status == "pass", outcome.detail
    assert outcome.detail.endswith("range 2 B, minimum 2 B, send-back 2 B")
