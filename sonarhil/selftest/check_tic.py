"""Tic stepper controller checks (docs/devices/tic.md), over its serial line: the variables, the
command timeout, safe start, and a motion to a target position."""

from __future__ import annotations

from typing import Any

from protocol import tic
from sonarhil.selftest.core import NotRun, check, expect, ms


def _port(target: Any) -> Any:
    port = target.tic_serial()
    port.reset_input_buffer()
    return port


def send(port: Any, cmd: int, *args: int) -> None:
    port.write(tic.encode_compact(cmd, *args))
    port.flush()


def block(port: Any, cmd: int, offset: int, length: int) -> bytes:
    send(port, cmd, offset, length)
    data = bytes(port.read(length))
    expect(len(data) == length, f"block read {offset:#04x}+{length}: {len(data)} bytes back")
    return data


def var(port: Any, offset: int) -> int:
    size = tic.VAR_LAYOUT[offset][0]
    return tic.decode_field(offset, block(port, tic.GET_VARIABLE, offset, size))


def errors(port: Any) -> int:
    return var(port, tic.Var.ERROR_STATUS)


def bit(n: int) -> int:
    return 1 << n


@check("tic", "variables", "TIC-VAR-1", "TIC-VAR-3", "TIC-LINK-7", "TIC-SET-1")
def test_variables(target: Any) -> None:
    port = _port(target)
    head = block(port, tic.GET_VARIABLE, 0, tic.MAX_BLOCK_LENGTH)
    state, flags = head[tic.Var.OPERATION_STATE], head[tic.Var.MISC_FLAGS1]
    device = block(port, tic.GET_SETTING, tic.SETTING_SERIAL_DEVICE_NUMBER, 1)[0]
    target.measured(f"state {state}, misc flags {flags:#04x}, device number {device}")
    expect(state in (0, 2, 4, 6, 8, 10), f"operation state {state} is none of 0, 2, 4, 6, 8, 10")
    expect(device == target.tic_device, f"device number {device}, want {target.tic_device}")


@check("tic", "command timeout", "TIC-SET-2", "TIC-ERR-2", "TIC-DEC-1")
def test_command_timeout(target: Any) -> None:
    port = _port(target)
    timeout_ms = int.from_bytes(block(port, tic.GET_SETTING, tic.SETTING_COMMAND_TIMEOUT, 2), "little")
    if timeout_ms == 0:
        raise NotRun("the command timeout is disabled on this Tic (setting 0x09 is 0)")
    # timed from when the reset's write began, not from its return: a host descheduled after the
    # write (or a write() that returns once the bytes are on the line, under the shim) must not
    # move the -100 ms query past the timeout (a correct Tic failing under load)
    t0 = target.clock.now_ns()
    send(port, tic.RESET_COMMAND_TIMEOUT)
    target.clock.sleep_ns(t0 + timeout_ms * 1_000_000 - 100_000_000 - target.clock.now_ns())
    before = errors(port) & bit(tic.ErrorBit.COMMAND_TIMEOUT)  # a get variable does not restart it
    target.clock.sleep_ns(t0 + timeout_ms * 1_000_000 + 100_000_000 - target.clock.now_ns())
    after = errors(port) & bit(tic.ErrorBit.COMMAND_TIMEOUT)
    send(port, tic.RESET_COMMAND_TIMEOUT)
    cleared = errors(port) & bit(tic.ErrorBit.COMMAND_TIMEOUT)
    target.measured(
        f"timeout {timeout_ms} ms: {'set' if before else 'clear'} at -100 ms, {'set' if after else 'clear'} at +100 ms"
    )
    expect(not before, f"command-timeout error 100 ms before the {timeout_ms} ms timeout")
    expect(bool(after), f"no command-timeout error 100 ms after the {timeout_ms} ms timeout")
    expect(not cleared, "reset command timeout did not clear the error")


@check("tic", "safe start", "TIC-ERR-3", "TIC-ERR-1", "TIC-DEC-2")
def test_safe_start(target: Any) -> None:
    port = _port(target)
    send(port, tic.ENERGIZE)
    send(port, tic.ENTER_SAFE_START)
    entered = errors(port)
    send(port, tic.EXIT_SAFE_START)
    exited = errors(port)
    send(port, tic.ENTER_SAFE_START)
    send(port, tic.DEENERGIZE)
    target.measured(f"errors {entered:#06x} after enter, {exited:#06x} after exit")
    expect(bool(entered & bit(tic.ErrorBit.SAFE_START_VIOLATION)), f"enter safe start: errors {entered:#06x}")
    expect(not exited & bit(tic.ErrorBit.SAFE_START_VIOLATION), f"exit safe start: errors {exited:#06x}")


MOVE = "the stepper's shaft free to turn (it moves 200 microsteps and back)"


@check("tic", "motion to a target", "TIC-VAR-1", "TIC-CMD-1", "TIC-DEC-4", setup=MOVE)
def test_motion_to_target(target: Any) -> None:
    port = _port(target)
    target.setup(MOVE)
    send(port, tic.HALT_AND_SET_POSITION, 0)
    send(port, tic.ENERGIZE)
    send(port, tic.EXIT_SAFE_START)
    reached = {}
    for goal in (200, 0):
        send(port, tic.SET_TARGET_POSITION, goal)
        t0 = target.clock.now_ns()
        position = var(port, tic.Var.CURRENT_POSITION)
        while position != goal and target.clock.now_ns() - t0 < 5_000_000_000:
            target.clock.sleep_ns(20_000_000)
            send(port, tic.RESET_COMMAND_TIMEOUT)  # keep it alive while waiting (TIC-ERR-2)
            position = var(port, tic.Var.CURRENT_POSITION)
        reached[goal] = (position, target.clock.now_ns() - t0)
    send(port, tic.DEENERGIZE)
    target.measured(", ".join(f"{g}: at {p} after {ms(t)}" for g, (p, t) in reached.items()))
    for goal, (position, _) in reached.items():
        expect(position == goal, f"target {goal}: stopped at {position} after 5 s")
