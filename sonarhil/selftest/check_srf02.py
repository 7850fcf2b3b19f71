"""SRF02 datasheet checks, serial mode (docs/devices/srf02.md): reply lengths, the fixed 65 ms
busy window, ready by 70 ms, the units, a target at a known distance, the auto-tuned minimum
range and an address change there and back."""

from __future__ import annotations

from typing import Any

from protocol import srf02
from sonarhil.selftest.core import check, expect, ms

SETTLE_NS = 80_000_000  # after a ranging: past the 70 ms of SRF02-TIMING-1, with room
BYTE_NS = 11 * 1_000_000_000 // 9600  # one 8N2 frame at 9600 baud (SRF02-SER-1)


def _port(target: Any) -> Any:
    port = target.srf02_serial()
    port.reset_input_buffer()
    return port


def send(port: Any, command: int, address: int = 0) -> None:
    port.write(srf02.encode_command(address, command))
    port.flush()  # the frame has left: the ranger has it


def reply(target: Any, port: Any, command: int, address: int = 0, want: int = 2) -> bytes:
    """What the ranger sends back to one command: up to ``want`` bytes (or the port's timeout),
    then whatever more arrives within two frame times (a reply too long shows here)."""
    send(port, command, address)
    data = bytes(port.read(want))
    target.clock.sleep_ns(3 * BYTE_NS)
    extra = port.in_waiting
    return data + (bytes(port.read(extra)) if extra else b"")


def ranging(target: Any, port: Any, command: int = srf02.REAL_RANGE_CM, address: int = 0) -> int:
    """One ranging (no send-back), waited out, then its result through 0x5E."""
    send(port, command, address)
    target.clock.sleep_ns(SETTLE_NS)
    data = reply(target, port, srf02.GET_RANGE, address)
    expect(len(data) == 2, f"get range after a ranging gave {len(data)} bytes: {data.hex() or 'none'}")
    return srf02.decode_result(data)


@check("srf02", "reply lengths", "SRF02-CMD-5", "SRF02-CMD-2", "SRF02-DEC-10")
def test_reply_lengths(target: Any) -> None:
    port = _port(target)
    version = reply(target, port, srf02.GET_VERSION, want=1)
    expect(len(version) == 1, f"get version: {len(version)} bytes ({version.hex() or 'none'}), want 1")
    expect(1 <= version[0] <= 0xFE, f"version {version[0]} is not 1..254")
    target.record("srf02.version", version[0])
    sizes = {}
    for name, command in (("range", srf02.GET_RANGE), ("minimum", srf02.GET_MINIMUM)):
        sizes[name] = len(reply(target, port, command))
    # waited for as the other replies are, up to the port's timeout: a fixed wait (80 ms, 10 ms
    # past the send-back's end, SRF02-TIMING-2) missed it behind a USB adapter's 16 ms latency
    # (`HardwareTarget.latency_ns`) or a loaded machine, and counted a whole reply as 0 bytes
    sizes["send-back"] = len(reply(target, port, srf02.REAL_RANGE_CM_AUTO))
    target.measured(f"version {version[0]}; " + ", ".join(f"{k} {v} B" for k, v in sizes.items()))
    expect(set(sizes.values()) == {2}, "want 2 bytes each: " + ", ".join(f"{k} {v}" for k, v in sizes.items()))


@check("srf02", "65 ms busy (send-back)", "SRF02-TIMING-2", "SRF02-CMD-2")
def test_busy_65ms(target: Any) -> None:
    """From the end of the command to the end of the first reply byte: at least 65 ms on a part
    with the fixed window (the byte itself takes 1.1 ms more, more than the receiver's decision
    point can take off), at most 70 ms plus that byte plus the port's latency."""
    port = _port(target)
    # the frames end no sooner than two frame times after the write began; timing from there, not
    # from flush()'s return, a host descheduled after its command left cannot shorten the window
    t0 = target.clock.now_ns() + len(srf02.encode_command(0, srf02.REAL_RANGE_CM_AUTO)) * BYTE_NS
    send(port, srf02.REAL_RANGE_CM_AUTO)
    first = port.read(1)
    t1 = target.clock.now_ns()
    port.read(1)
    expect(len(first) == 1, "no send-back within the port's timeout")
    took = t1 - t0
    target.measured(f"first reply byte {ms(took)} after the command")
    target.record("srf02.busy_ns", took - BYTE_NS)
    expect(took >= srf02.MAX_RANGING_NS, f"reply byte {ms(took)} after the command: before the 65 ms window ended")
    expect(took <= srf02.READY_NS + BYTE_NS + target.latency_ns, f"reply byte {ms(took)} after the command: late")


@check("srf02", "ready by 70 ms", "SRF02-TIMING-1", "SRF02-RES-1")
def test_ready_by_70ms(target: Any) -> None:
    port = _port(target)
    send(port, srf02.REAL_RANGE_CM)
    target.clock.sleep_ns(srf02.READY_NS)
    data = reply(target, port, srf02.GET_RANGE)
    target.measured(f"{len(data)} B at 70 ms" + (f": {srf02.decode_result(data)} cm" if len(data) == 2 else ""))
    expect(len(data) == 2, f"get range at 70 ms gave {len(data)} bytes, want 2")


@check("srf02", "no answer while ranging", "SRF02-DEC-5", "SRF02-TIMING-2")
def test_silent_while_ranging(target: Any) -> None:
    port = _port(target)
    send(port, srf02.REAL_RANGE_CM)
    target.clock.sleep_ns(20_000_000)
    send(port, srf02.GET_VERSION)  # 20 ms in, well inside the window
    target.clock.sleep_ns(SETTLE_NS)
    answer = bytes(port.read(port.in_waiting)) if port.in_waiting else b""
    target.measured(f"{len(answer)} B back")
    expect(not answer, f"answered a command sent while ranging: {answer.hex()}")


@check(
    "srf02",
    "units (cm, inch, µs)",
    "SRF02-RES-1",
    "SRF02-CMD-1",
    "SRF02-DEC-1",
    setup="a flat target 30..300 cm straight in front of the SRF02",
)
def test_units(target: Any) -> None:
    port = _port(target)
    target.setup("a flat target 30..300 cm straight in front of the SRF02")
    cm = ranging(target, port, srf02.REAL_RANGE_CM)
    inch = ranging(target, port, srf02.REAL_RANGE_INCH)
    us = ranging(target, port, srf02.REAL_RANGE_US)
    target.measured(f"{cm} cm, {inch} in, {us} µs")
    expect(cm > 0 and inch > 0 and us > 0, f"no echo: {cm} cm, {inch} in, {us} µs")
    expect(abs(us / srf02.US_PER_CM - cm) <= 2, f"{us} µs is {us / srf02.US_PER_CM:.1f} cm, the cm reading {cm}")
    expect(abs(us / srf02.US_PER_INCH - inch) <= 1, f"{us} µs is {us / srf02.US_PER_INCH:.1f} in, read {inch}")


@check("srf02", "range to a known target", "SRF02-RES-1", "SRF02-RANGE-1", setup="a flat target at --target-cm")
def test_known_distance(target: Any) -> None:
    want, port = target.target_cm, _port(target)
    target.setup(f"a flat target {want:g} cm straight in front of the SRF02 (--target-cm)")
    cm = ranging(target, port)
    target.measured(f"{cm} cm (target {want:g} cm)")
    expect(abs(cm - want) <= max(2.0, 0.03 * want), f"{cm} cm for a target at {want:g} cm")


@check("srf02", "minimum range after auto-tune", "SRF02-TUNE-1", "SRF02-TUNE-2", "SRF02-RANGE-2")
def test_minimum_after_autotune(target: Any) -> None:
    port = _port(target)
    send(port, srf02.AUTOTUNE_RESTART)
    for _ in range(7):  # "within 5-6 rangings" (SRF02-TUNE-1), one more for margin
        ranging(target, port)
    data = reply(target, port, srf02.GET_MINIMUM)
    expect(len(data) == 2, f"get minimum gave {len(data)} bytes")
    minimum = srf02.decode_result(data)
    target.measured(f"{minimum} cm")
    expect(14 <= minimum <= 19, f"minimum {minimum} cm after auto-tune, want about 15..18 cm")


@check(
    "srf02",
    "address change round trip",
    "SRF02-CMD-6",
    "SRF02-SER-2",
    setup="only this SRF02 on the line (its stored address goes 0 -> 1 -> 0)",
)
def test_address_change_round_trip(target: Any) -> None:
    port = _port(target)
    target.setup("only this SRF02 on the serial line, at address 0: its stored address goes to 1 and back to 0")
    seen = []
    for old, new in ((0, 1), (1, 0)):
        for frame in srf02.change_address_frames(old, new):
            port.write(frame)
            port.flush()
            target.clock.sleep_ns(10_000_000)
        at_new = reply(target, port, srf02.GET_VERSION, new, want=1)
        at_old = reply(target, port, srf02.GET_VERSION, old, want=1)
        seen.append(f"{old}->{new}: new {len(at_new)} B, old {len(at_old)} B")
        expect(len(at_new) == 1 and not at_old, "; ".join(seen))
    target.measured("; ".join(seen))
