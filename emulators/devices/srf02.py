"""SRF02 ultrasonic ranger: one ranging core, a serial-mode and an I2C-mode front end.

Sans-I/O (see `emulators/devices/model.py`): the models take ``t_ns`` with every input and compute
"busy until" lazily; they never read a clock. The behaviour follows
``docs/devices/srf02.md``; every decision there (SRF02-DEC-n) is a field of `SRF02Config`
(documented in ``docs/srf02.md``).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass

from emulators.devices.model import Emit, Note, attach_following
from emulators.devices.sources import FixedTarget, RangeSource
from protocol import srf02 as p

# Echo distances are clamped here before they become a time of flight: 10 km is far beyond any
# 70 ms window, and a larger finite distance (1e305 cm) would overflow the conversion.
_FAR_CM = 1e6

SERIAL_BUSY_POLICIES = ("ignore", "queue")
I2C_BUSY_POLICIES = ("ack", "nak")
BUSY_MODES = ("fixed", "echo")


@dataclass(frozen=True)
class SRF02Config:
    """The emulator's decisions where the public sources leave a choice.

    The beam (cone, critical angle, edges) is the range source's business: the world's
    sonar physics (``[sonar]`` in a scenario) decides whether a ping has an echo.

    Timing: the SRF02 has no range register, so its listen window is fixed: with
    ``busy="fixed"`` (the default, as strict as the part) every ranging keeps it busy for
    the whole ``max_busy_ns`` (65 ms) whatever the echo distance, and an automatic send-back
    leaves after it. ``busy="echo"`` (a lenient option) makes a real ranging busy for the
    echo's time of flight (at least the auto-tune minimum) plus ``processing_ns``, capped at
    ``max_busy_ns``; no echo, and every fake ranging, is still busy for ``max_busy_ns``. A
    set ``busy_ns`` overrides both and makes every ranging take exactly that long. Either
    way the device is ready by 70 ms.

    I2C while ranging: the part "will not respond to any I2C activity", so by default
    (``i2c_busy_policy="nak"``) it does not acknowledge its address, for reads and writes;
    ``"ack"`` acknowledges, ignores writes and reads 0xFF (what a master clocks in from the
    pulled-up SDA).
    """

    version: int = 6  # software revision: get version, I2C register 0
    temperature_c: float = 20.0  # sets the speed of sound and the auto-tune minimum
    busy: str = "fixed"  # "fixed": the whole 65 ms window; "echo": echo-dependent (see above)
    busy_ns: int | None = None  # overrides ``busy``: every ranging takes exactly this long
    processing_ns: int = 1_000_000  # after the echo, before the result is ready
    max_busy_ns: int = p.MAX_RANGING_NS  # 65 ms cap
    window_ns: int = p.MAX_RANGING_NS  # echoes later than this read 0
    burst_ns: int = p.BURST_NS  # busy time of a plain 0x5C burst (8 cycles at 40 kHz)
    noise_ns: int = 15_000  # standard deviation of the time of flight, seeded
    max_range_cm: float | None = None  # optional hard limit; None: only the window limits
    autotune_start_cm: float = 28.0  # power-up / 0x60 detection threshold: 28 cm (11")
    autotune_pings: int = 6  # real rangings until the minimum reaches its final value
    min_cm_at_20c: float = 16.5  # final auto-tune minimum at 20 degC
    min_cm_per_degc: float = 0.1  # warmer day, larger minimum (17-18 cm warm, 15-16 cool)
    serial_busy_policy: str = "ignore"  # bytes while ranging: "ignore" (noted) or "queue"
    i2c_busy_policy: str = "nak"  # while ranging: "nak" the address, or "ack" (reads 0xFF)
    reply_delay_ns: int = 0  # serial: command received -> reply starts
    unknown_register_value: int = 0x00  # I2C locations 6..255

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> None:
            raise ValueError(f"SRF02Config.{name} {why}, got {getattr(self, name)!r}")

        if not 1 <= self.version <= 0xFE:
            bad("version", "must be 1..254 (0xFF means busy)")
        if not math.isfinite(self.temperature_c) or not -40 <= self.temperature_c <= 85:
            bad("temperature_c", "must be -40..85 degC")
        if self.busy not in BUSY_MODES:
            bad("busy", f"must be one of {BUSY_MODES}")
        if self.busy_ns is not None and not 0 < self.busy_ns <= p.READY_NS:
            bad("busy_ns", "must be None or 1..70 ms in ns")
        if not 0 < self.max_busy_ns <= p.READY_NS:
            bad("max_busy_ns", "must be 1..70 ms in ns")
        if not 0 < self.window_ns <= p.READY_NS:
            bad("window_ns", "must be 1..70 ms in ns")
        if not 0 <= self.processing_ns <= p.READY_NS:
            bad("processing_ns", "must be 0..70 ms in ns")
        if not 0 < self.burst_ns <= p.READY_NS:
            bad("burst_ns", "must be 1..70 ms in ns")
        if isinstance(self.noise_ns, bool) or not isinstance(self.noise_ns, int) or self.noise_ns < 0:
            bad("noise_ns", "must be an int >= 0")
        if self.max_range_cm is not None and not self.max_range_cm > 0:
            bad("max_range_cm", "must be None or > 0")
        if self.autotune_pings < 1:
            bad("autotune_pings", "must be >= 1")
        if not self.autotune_start_cm >= self.final_minimum_cm() > 0:
            bad("autotune_start_cm", "must be >= the final minimum (> 0)")
        if self.serial_busy_policy not in SERIAL_BUSY_POLICIES:
            bad("serial_busy_policy", f"must be one of {SERIAL_BUSY_POLICIES}")
        if self.i2c_busy_policy not in I2C_BUSY_POLICIES:
            bad("i2c_busy_policy", f"must be one of {I2C_BUSY_POLICIES}")
        if not 0 <= self.reply_delay_ns <= p.READY_NS:
            bad("reply_delay_ns", "must be 0..70 ms in ns")
        if not 0 <= self.unknown_register_value <= 0xFF:
            bad("unknown_register_value", "must be 0..255")

    def final_minimum_cm(self) -> float:
        return self.min_cm_at_20c + self.min_cm_per_degc * (self.temperature_c - 20.0)


class SRF02Air:
    """Lets rangers hear each other's bursts, which is what fake ranging listens for.

    When a joined core transmits (a real ranging or 0x5C), every other joined core hears
    the echo off the sender's target (the sender's source distance, a side-by-side pair).
    """

    def __init__(self) -> None:
        self.cores: list[SRF02Core] = []

    def join(self, core: SRF02Core) -> None:
        core.air = self
        self.cores.append(core)

    def broadcast(self, t_ns: int, sender: SRF02Core, echo_cm: float | None) -> None:
        if echo_cm is None:
            return
        for core in self.cores:
            if core is not sender:
                core.hear_burst(t_ns, echo_cm)


class SRF02Core:
    """The ranging engine shared by both front ends: busy time, last range, auto-tune."""

    def __init__(self, source: RangeSource | None = None, *, seed: int = 0, config: SRF02Config | None = None) -> None:
        self.config = config or SRF02Config()
        self.source: RangeSource = source if source is not None else FixedTarget()
        self.air: SRF02Air | None = None
        self._rng = random.Random(seed)
        self.busy_until_ns = 0
        self.unit = p.CM  # of the most recent ranging; the minimum is reported in it too
        self._value = 0  # most recent result, in `unit`
        self._pings = 0  # real rangings since power-up or auto-tune restart
        self._fake_start: int | None = None  # a fake ranging whose result is not settled yet
        self._heard: list[int] = []  # arrival times of other rangers' echoes

    # state queries
    def busy(self, t_ns: int) -> bool:
        return t_ns < self.busy_until_ns

    def minimum_us(self) -> int:
        cfg = self.config
        final = cfg.final_minimum_cm()
        left = max(0, cfg.autotune_pings - self._pings) / cfg.autotune_pings
        return p.cm_to_us(final + (cfg.autotune_start_cm - final) * left, cfg.temperature_c)

    def minimum_value(self) -> int:
        return p.convert_us(self.minimum_us(), self.unit)

    def last_value(self) -> int:
        """The most recent result in its unit (0: no echo)."""
        if self._fake_start is not None:
            start = self._fake_start
            end = start + self.config.window_ns
            arrivals = [a for a in self._heard if start <= a <= end]
            self._value = p.convert_us((min(arrivals) - start) // 1000, self.unit) if arrivals else 0
            self._fake_start = None
            self._heard = [a for a in self._heard if a > end]
        return self._value

    # actions
    def restart_autotune(self) -> None:
        self._pings = 0

    def hear_burst(self, t_ns: int, echo_cm: float) -> None:
        if not math.isfinite(echo_cm) or echo_cm < 0:
            return
        arrival = t_ns + p.cm_to_us(min(echo_cm, _FAR_CM), self.config.temperature_c) * 1000
        # keep only what can still be heard: by a fake ranging not yet started, echoes that
        # arrive from now on (bursts come in time order, so at most a flight time's worth);
        # by the pending one, only the first echo inside its listening window counts
        heard = [a for a in self._heard if a >= t_ns]
        if self._fake_start is not None:
            start, end = self._fake_start, self._fake_start + self.config.window_ns
            in_window = [a for a in self._heard if start <= a <= end]
            if start <= arrival <= end:
                in_window.append(arrival)
            if in_window and min(in_window) < t_ns:
                heard.append(min(in_window))  # the first one heard so far, already past
        heard.append(arrival)
        self._heard = heard

    def start(self, t_ns: int, command: int, device: str) -> tuple[int, list[Note]]:
        """Start a ranging (any `protocol.srf02.RANGING` command) or a burst (0x5C).

        Returns when the device is ready again and the ``truth`` note of the ping.
        """
        cfg = self.config
        if command == p.BURST:
            ping = self.source.ping(t_ns)
            self._transmit(t_ns, ping.echo_cm)
            self.busy_until_ns = t_ns + cfg.burst_ns
            return self.busy_until_ns, [
                Note(t_ns, "truth", {**ping.truth, "device": device, "mode": "burst", "echo": ping.echo_cm is not None})
            ]
        how = p.RANGING[command]
        self.last_value()  # settle an earlier fake ranging before the unit changes
        self.unit = how.unit
        if not how.real:
            self._fake_start = t_ns
            self.busy_until_ns = t_ns + (cfg.busy_ns or cfg.max_busy_ns)
            return self.busy_until_ns, [
                Note(
                    t_ns,
                    "truth",
                    {"device": device, "mode": "fake", "unit": how.unit, "heard_by_ns": t_ns + cfg.window_ns},
                )
            ]
        ping = self.source.ping(t_ns)
        self._transmit(t_ns, ping.echo_cm)
        min_us = self.minimum_us()
        tof_us: int | None = None
        echo_cm = ping.echo_cm
        if echo_cm is not None and math.isfinite(echo_cm) and (cfg.max_range_cm is None or echo_cm <= cfg.max_range_cm):
            tof_us = p.cm_to_us(min(max(0.0, echo_cm), _FAR_CM), cfg.temperature_c)
            if cfg.noise_ns:  # the device resolves whole microseconds
                tof_us = max(0, round(tof_us + self._rng.gauss(0.0, cfg.noise_ns / 1000)))
            if tof_us * 1000 > cfg.window_ns:
                tof_us = None
        if tof_us is None:
            reading_us = 0
            busy = cfg.max_busy_ns
        else:
            reading_us = max(tof_us, min_us)
            busy = cfg.max_busy_ns  # the fixed listen window: no range register shortens it
            if cfg.busy == "echo":
                busy = min(cfg.max_busy_ns, reading_us * 1000 + cfg.processing_ns)
        if cfg.busy_ns is not None:
            busy = cfg.busy_ns
        self._value = p.convert_us(reading_us, how.unit)
        self._pings += 1
        self.busy_until_ns = t_ns + busy
        truth = {
            **ping.truth,
            "device": device,
            "mode": "real",
            "unit": how.unit,
            "echo": tof_us is not None,
            "echo_cm": ping.echo_cm,
            "tof_us": tof_us,
            "min_us": min_us,
            "reading": self._value,
            "ready_ns": self.busy_until_ns,
        }
        return self.busy_until_ns, [Note(t_ns, "truth", truth)]

    def _transmit(self, t_ns: int, echo_cm: float | None) -> None:
        if self.air is not None:
            self.air.broadcast(t_ns, self, echo_cm)


class _AddressChange:
    """The 0xA0, 0xAA, 0xA5, new-address sequence: consecutive commands to this device."""

    def __init__(self) -> None:
        self.step = 0

    def feed(self, command: int) -> str | None:
        """'step' (part of the sequence), 'new' (this is the new address), 'stray' (a
        sequence byte out of order) or None (an ordinary command; any sequence is dropped)."""
        if self.step == 3:
            self.step = 0
            return "new"
        if command == p.CHANGE_ADDRESS_SEQUENCE[self.step]:
            self.step += 1
            return "step"
        self.step = 0
        if command == p.CHANGE_ADDRESS_1:
            self.step = 1
            return "step"
        return "stray" if command in p.CHANGE_ADDRESS_SEQUENCE else None


class SRF02Serial:
    """Serial-mode SRF02 (a `model.SerialModel`): (address, command) frames at 9600 8N2."""

    def __init__(
        self,
        address: int = 0,
        source: RangeSource | None = None,
        *,
        seed: int = 0,
        config: SRF02Config | None = None,
        core: SRF02Core | None = None,
    ) -> None:
        self.address = p.check_serial_address(address)
        self.core = core or SRF02Core(source, seed=seed, config=config)
        self.config = self.core.config
        self._parser = p.SerialCommandParser()
        self._change = _AddressChange()
        self._out: list[tuple[int, int, Callable[[], bytes]]] = []  # (t, seq, data) pending replies
        self._seq = 0
        self._queued = bytearray()  # "queue" policy: bytes that arrived while ranging
        self._notes: list[Note] = []

    @property
    def name(self) -> str:
        return f"srf02@{self.address}"

    def take_notes(self) -> list[Note]:
        notes, self._notes = self._notes, []
        return notes

    def receive(self, t_ns: int, data: bytes) -> list[Emit]:
        # what was due before this input goes first: replies, and bytes queued while ranging
        out = self.poll(t_ns)
        self._feed(t_ns, bytes(data))
        return out + self._due(t_ns)

    def poll(self, t_ns: int) -> list[Emit]:
        out: list[Emit] = []
        while self._queued and not self.core.busy(t_ns):
            at = self.core.busy_until_ns  # queued bytes are handled the instant ranging ends
            out += self._due(at)  # e.g. the send-back of the ranging the queue waited for
            queued, self._queued = bytes(self._queued), bytearray()
            self._feed(at, queued)
        return out + self._due(t_ns)

    def _feed(self, t_ns: int, data: bytes) -> None:
        """Parse ``data`` and act on its commands (replies are scheduled: see `_due`)."""
        dropped = bytearray()
        for i, byte in enumerate(data):
            if self.core.busy(t_ns) or self._queued:
                if self.config.serial_busy_policy == "queue":
                    self._queued += data[i:]
                    break
                dropped.append(byte)
                continue
            for address, command in self._parser.feed(bytes((byte,))):
                self._command(t_ns, address, command)
        if dropped:
            self._notes.append(
                Note(
                    t_ns,
                    "ignored",
                    {
                        "device": self.name,
                        "why": "bytes while ranging",
                        "data": bytes(dropped).hex(),
                        "busy_until_ns": self.core.busy_until_ns,
                    },
                )
            )

    def next_deadline(self) -> int | None:
        if not self._out and not self._queued:  # asked at every serial wake-up: usually nothing due
            return None
        times = [t for t, _, _ in self._out]
        if self._queued:
            times.append(self.core.busy_until_ns)
        return min(times) if times else None

    def _reply(self, t_ns: int, data: Callable[[], bytes]) -> None:
        self._out.append((t_ns, self._seq, data))
        self._seq += 1

    def _due(self, t_ns: int) -> list[Emit]:
        due = sorted(o for o in self._out if o[0] <= t_ns)
        self._out = [o for o in self._out if o[0] > t_ns]
        return [Emit(t, data()) for t, _, data in due]

    def _ignored(self, t_ns: int, why: str, command: int) -> None:
        self._notes.append(
            Note(t_ns, "ignored", {"device": self.name, "why": why, "data": bytes((self.address, command)).hex()})
        )

    def _command(self, t_ns: int, address: int, command: int) -> None:
        if address != self.address:
            return  # another ranger's frame
        core = self.core
        step = self._change.feed(command)
        if step == "step":
            return
        if step == "new":
            if command not in p.SERIAL_ADDRESSES:
                return self._ignored(t_ns, "invalid new address", command)
            self.address = command
            return
        if step == "stray":
            return self._ignored(t_ns, "address change out of sequence", command)
        reply_at = t_ns + self.config.reply_delay_ns
        if command in p.RANGING or command == p.BURST:
            done, notes = core.start(t_ns, command, self.name)
            if command in p.RANGING and p.RANGING[command].auto:
                self._reply(done, lambda: p.encode_result(core.last_value()))
            self._notes += notes
            return
        if command == p.GET_VERSION:
            self._reply(reply_at, lambda v=self.config.version: bytes((v,)))
        elif command == p.GET_RANGE:
            value = core.last_value()
            self._reply(reply_at, lambda: p.encode_result(value))
        elif command == p.GET_MINIMUM:
            value = core.minimum_value()
            self._reply(reply_at, lambda: p.encode_result(value))
        elif command == p.AUTOTUNE_RESTART:
            core.restart_autotune()
        else:
            self._ignored(t_ns, "unknown command", command)


class SRF02I2C:
    """I2C-mode SRF02 (a `model.I2CModel`): six registers; while ranging it NAKs its address
    (``i2c_busy_policy="nak"``, the default) or reads 0xFF everywhere (``"ack"``).

    An address change moves ``address8``; `attach` puts the model on an `I2CBus` and
    re-attaches it under its new address when that happens.
    """

    def __init__(
        self,
        address8: int = p.I2C_DEFAULT_ADDRESS8,
        source: RangeSource | None = None,
        *,
        seed: int = 0,
        config: SRF02Config | None = None,
        core: SRF02Core | None = None,
    ) -> None:
        self.address8 = p.check_i2c_address8(address8)
        self.core = core or SRF02Core(source, seed=seed, config=config)
        self.config = self.core.config
        self.pointer = 0
        self._change = _AddressChange()
        self._notes: list[Note] = []
        self.on_address_change: Callable[[int, int], None] | None = None  # (old7, new7)

    @property
    def address7(self) -> int:
        return self.address8 >> 1

    @property
    def name(self) -> str:
        return f"srf02@0x{self.address8:02x}"

    def attach(self, bus: object) -> None:
        """Attach to an `emulators.buses.i2c.I2CBus` and follow address changes on it."""
        attach_following(bus, self)

    def take_notes(self) -> list[Note]:
        notes, self._notes = self._notes, []
        return notes

    def _note(self, t_ns: int, why: str, data: bytes = b"") -> None:
        self._notes.append(Note(t_ns, "ignored", {"device": self.name, "why": why, "data": data.hex()}))

    def ack_address(self, t_ns: int, read: bool) -> bool:
        if self.config.i2c_busy_policy == "nak" and self.core.busy(t_ns):
            self._note(t_ns, "address NAK while ranging")
            return False
        return True

    def write(self, t_ns: int, data: bytes) -> None:
        if not data:
            return
        if self.core.busy(t_ns):
            self._note(t_ns, "write while ranging", data)
            return
        register = data[0]
        for i, value in enumerate(data[1:], 1):
            if self.core.busy(t_ns):
                self._note(t_ns, "write while ranging", data[i:])
                break
            if register in p.WRITABLE_REGISTERS:
                self._command(t_ns, value)
            else:
                self._note(t_ns, f"register {register} is read-only", bytes((register, value)))
            register = (register + 1) & 0xFF
        self.pointer = register

    def read(self, t_ns: int, length: int) -> bytes:
        if self.core.busy(t_ns):
            return bytes([p.BUSY_VALUE]) * length
        out = bytes(self._register((self.pointer + i) & 0xFF) for i in range(length))
        self.pointer = (self.pointer + length) & 0xFF
        return out

    def _register(self, register: int) -> int:
        if register == p.REG_REVISION:
            return self.config.version
        if register == p.REG_UNUSED:
            return p.UNUSED_VALUE
        if register in (p.REG_RANGE_HIGH, p.REG_RANGE_LOW):
            return p.encode_result(self.core.last_value())[register - p.REG_RANGE_HIGH]
        if register in (p.REG_MINIMUM_HIGH, p.REG_MINIMUM_LOW):
            return p.encode_result(self.core.minimum_value())[register - p.REG_MINIMUM_HIGH]
        return self.config.unknown_register_value

    def _command(self, t_ns: int, command: int) -> None:
        step = self._change.feed(command)
        if step == "step":
            return
        if step == "new":
            if command not in p.I2C_ADDRESSES8:
                self._note(t_ns, "invalid new address", bytes((command,)))
                return
            old7, new7 = self.address7, command >> 1
            if self.on_address_change is not None and old7 != new7:
                try:
                    self.on_address_change(old7, new7)
                except ValueError as exc:
                    self._notes.append(
                        Note(t_ns, "collision", {"device": self.name, "why": f"address change refused: {exc}"})
                    )
                    return
            self.address8 = command
            return
        if step == "stray":
            self._note(t_ns, "address change out of sequence", bytes((command,)))
        elif command in p.I2C_COMMANDS:
            if command == p.AUTOTUNE_RESTART:
                self.core.restart_autotune()
            else:
                self._notes += self.core.start(t_ns, command, self.name)[1]
        else:
            self._note(t_ns, "not an I2C command", bytes((command,)))
