"""SRF02 host drivers: serial (a pyserial-like port) and I2C (an smbus2-like bus).

They wait on a `mapper.clock.HostClock`, so the same code runs on a robot (SystemClock and
real ports) and in virtual time against the emulators. They never import `emulators`.
"""

from __future__ import annotations

from typing import Any

from mapper.clock import NS_PER_S, HostClock, check_ns
from mapper.drivers.serial_io import ExtraReply, LineNotQuiet, NoReply, ReplyGuard, ShortReply, frames_ns
from protocol import srf02 as p

# two 9600 8N2 frames: a duplicated last byte arrives one frame after the reply
QUIET_AFTER_REPLY_NS = frames_ns(2, p.SERIAL_BAUD, 11)
# A reading can never exceed what fits into the 70 ms ready time; more is not a range.
_MAX_READING = {unit: p.convert_us(p.READY_NS // 1000, unit) for unit in p.UNITS}
_COMMANDS = {p.INCH: p.REAL_RANGE_INCH, p.CM: p.REAL_RANGE_CM, p.US: p.REAL_RANGE_US}


class SRF02Error(Exception):
    """Base of the driver's errors."""


class SRF02Timeout(SRF02Error, TimeoutError):
    """The ranger did not answer (or stayed busy) within the timeout."""


class SRF02BadReply(SRF02Error, ValueError):
    """A short, long or impossible reply."""


class SRF02NoDevice(SRF02Error):
    """I2C: the ranger did not acknowledge a command write or a register read (nobody at the
    address, or a ranger that NAKs while busy); the bus's `OSError` is the ``__cause__``."""


def _check_reading(value: int, unit: str) -> int:
    if value > _MAX_READING[unit]:
        raise SRF02BadReply(
            f"range {value} {unit} is beyond what a 70 ms ranging can give "
            f"(max {_MAX_READING[unit]}): a garbled reply or a busy device"
        )
    return value


class _Units:
    """The public methods both drivers share, on top of each driver's ``_range(unit)``
    and ``_minimum()``."""

    _unit: str | None = None  # unit of the last ranging this driver started
    _range: Any
    _minimum: Any

    def range_cm(self) -> int:
        return self._range(p.CM)

    def range_inch(self) -> int:
        return self._range(p.INCH)

    def range_us(self) -> int:
        return self._range(p.US)

    def minimum_cm(self) -> int:
        """The auto-tune minimum in cm. The device reports it in the unit of its last
        ranging, so this ranges in cm first unless the last ranging already was."""
        if self._unit != p.CM:
            self.range_cm()
        return _check_reading(self._minimum(), p.CM)


class SRF02SerialDriver(_Units):
    """A ranger on a serial bus (9600 8N2), addressed 0..15.

    ``send_back=True`` uses the automatic send-back commands (0x53..0x55) and reads the
    result as soon as it comes; otherwise the driver waits the datasheet's 70 ms, then
    sends "get range". ``timeout_ns`` bounds every wait for a reply.

    The SRF02 wire has no checksum, so the driver guards what it can: a reply counts only
    when the line stays quiet for two frames after it (a duplicated byte is caught), and
    after a failed exchange the next command waits until the line has been quiet for
    ``resync_ns`` (a late reply to the failed command is not taken for the next answer).
    After a request that got no answer at all, the next call first brings the ranger's
    framing back in step (`_align`).
    """

    def __init__(
        self,
        port: Any,
        clock: HostClock,
        address: int = 0,
        *,
        send_back: bool = False,
        timeout_ns: int = 100_000_000,
        resync_ns: int = 100_000_000,
    ) -> None:
        self.port = port
        self.clock = clock
        self.address = p.check_serial_address(address)
        self.send_back = send_back
        self.timeout_ns = check_ns("timeout_ns", timeout_ns)
        check_ns("resync_ns", resync_ns, allow_zero=True)
        self._line = ReplyGuard(
            port, clock, quiet_ns=QUIET_AFTER_REPLY_NS, resync_ns=resync_ns, resync_limit_ns=10 * resync_ns + p.READY_NS
        )
        if getattr(port, "timeout", 0) is None:  # a blocking read could hang forever
            port.timeout = timeout_ns / NS_PER_S  # pyserial's timeout is in seconds
        self._realign = False  # a request went unanswered: the ranger may hold half a frame

    def _align(self) -> None:
        """Bring the ranger's framing back in step after a request went unanswered.

        Frames have no delimiter: a lone byte pairs with the next one that arrives
        (docs/devices/srf02.md SRF02-DEC-6), so one lost byte leaves the ranger pairing each
        byte with the one before it, and it never answers again. Probe with "get version";
        if nothing comes, one lone byte (the address: after a command byte it makes a frame
        for no ranger, as command bytes are no addresses) completes the half frame, and the
        next probe is answered. Found by `sonarhil fuzz` (a port closed and reopened while
        a command was on the line)."""
        for attempt in range(2):
            try:
                self._line.before_request()
            except LineNotQuiet:
                return
            self.port.write(p.encode_command(self.address, p.GET_VERSION))
            try:
                self._line.read(1, self.timeout_ns)
                return
            except (NoReply, ShortReply, ExtraReply):
                pass
            if attempt == 0:
                self.port.write(bytes((self.address,)))

    def _send(self, command: int) -> None:
        if self._realign:
            self._realign = False
            self._align()
        try:
            self._line.before_request()
        except LineNotQuiet:
            raise SRF02BadReply(f"the line to SRF02 {self.address} never went quiet after a failed reply") from None
        self.port.write(p.encode_command(self.address, command))

    def _read(self, n: int, timeout_ns: int | None = None) -> bytes:
        timeout_ns = self.timeout_ns if timeout_ns is None else timeout_ns
        try:
            return self._line.read(n, timeout_ns)
        except ShortReply as exc:
            raise SRF02BadReply(f"short reply from SRF02 {self.address}: {exc}") from None
        except NoReply:
            self._realign = True
            raise SRF02Timeout(f"no reply from SRF02 {self.address} within {timeout_ns / 1e6:g} ms") from None
        except ExtraReply as exc:
            raise SRF02BadReply(f"SRF02 {self.address} sent {exc}") from None

    def _ask(self, command: int, n: int) -> bytes:
        self._send(command)
        return self._read(n)

    def _range(self, unit: str) -> int:
        command = _COMMANDS[unit]
        if self.send_back:
            self._send(command + 3)  # the automatic send-back variant
            self._unit = unit
            raw = self._read(2, p.READY_NS + self.timeout_ns)
        else:
            self._send(command)
            self._unit = unit
            self.clock.sleep_ns(p.READY_NS)
            raw = self._ask(p.GET_RANGE, 2)
        return _check_reading(p.decode_result(raw), unit)

    def _minimum(self) -> int:
        return p.decode_result(self._ask(p.GET_MINIMUM, 2))

    def version(self) -> int:
        value = self._ask(p.GET_VERSION, 1)[0]
        if value in (0x00, 0xFF):
            raise SRF02BadReply(f"software version {value:#04x} from SRF02 {self.address} is not a version")
        return value

    def change_address(self, new: int) -> None:
        """Move the ranger to serial address ``new`` (0..15); only that ranger may be at the old one."""
        for frame in p.change_address_frames(self.address, new):
            self.port.write(frame)
        self.address = new


class SRF02I2CDriver(_Units):
    """A ranger on an I2C bus (smbus2-like), 7-bit address 0x70..0x7F.

    ``poll=True`` first waits out the part's fixed 65 ms ranging window (the SRF02 is busy
    for all of it whatever the echo, docs/devices/srf02.md), then polls register 0 every
    ``poll_ns`` until it reads other than 0xFF (a bus error while busy, as from a ranger
    that NAKs, counts as busy); ``poll=False`` waits the datasheet's 70 ms. ``timeout_ns``
    bounds the polling. A NAK anywhere else (the command write, the result read) raises
    `SRF02NoDevice`.

    Why no polling inside the window: a poll that a fault corrupts (0xFF with a bit
    flipped) looks like "ready"; read early, the result registers still hold the previous
    ranging, and the next command, sent while the part still ranges, is ignored. Waiting
    the window costs nothing on this part (it is never ready earlier) and leaves a false
    "ready" harmless. For the same reason no command goes out before the previous one's
    window is over, even after a failed call.
    """

    def __init__(
        self,
        bus: Any,
        clock: HostClock,
        address7: int = 0x70,
        poll: bool = True,
        *,
        timeout_ns: int = 100_000_000,
        poll_ns: int = 2_000_000,
    ) -> None:
        self.bus = bus
        self.clock = clock
        self.address7 = p.check_i2c_address7(address7)
        self.poll = poll
        self.timeout_ns = check_ns("timeout_ns", timeout_ns)
        self.poll_ns = check_ns("poll_ns", poll_ns)
        self._window_end_ns: int | None = None  # the last command's ranging window ends then

    def _wait_window(self) -> None:
        if self._window_end_ns is not None:
            left = self._window_end_ns - self.clock.now_ns()
            if left > 0:
                self.clock.sleep_ns(left)

    def _wait_ready(self) -> int:
        """Poll register 0 until the ranger answers; returns the software revision."""
        deadline = self.clock.now_ns() + self.timeout_ns
        last: str = "0xff"
        while True:
            try:
                value = self.bus.read_byte_data(self.address7, p.REG_REVISION)
                if value != p.BUSY_VALUE:
                    return value
            except OSError as exc:
                last = f"bus error {exc}"
            if self.clock.now_ns() >= deadline:
                raise SRF02Timeout(
                    f"SRF02 0x{self.address7:02x} still busy after {self.timeout_ns / 1e6:g} ms ({last})"
                )
            self.clock.sleep_ns(self.poll_ns)

    def _bus(self, what: str, fn: Any, *args: Any) -> Any:
        try:
            return fn(self.address7, *args)
        except OSError as exc:
            raise SRF02NoDevice(f"SRF02 0x{self.address7:02x} did not answer {what}: {exc}") from exc

    def _command(self, command: int) -> None:
        self._bus(f"command 0x{command:02x}", self.bus.write_byte_data, p.REG_COMMAND, command)

    def _read16(self, register: int) -> int:
        data = self._bus(f"a read of register {register}", self.bus.read_i2c_block_data, register, 2)
        if len(data) != 2:
            raise SRF02BadReply(f"short read from SRF02 0x{self.address7:02x}: {len(data)} of 2 bytes")
        return p.decode_result(bytes(data))

    def _range(self, unit: str) -> int:
        self._wait_window()
        self._command(_COMMANDS[unit])
        self._window_end_ns = self.clock.now_ns() + p.MAX_RANGING_NS
        self._unit = unit
        if self.poll:
            self._wait_window()
            self._wait_ready()
        else:
            self.clock.sleep_ns(p.READY_NS)
        raw = self._read16(p.REG_RANGE_HIGH)
        if raw == 0xFFFF:
            raise SRF02BadReply(f"SRF02 0x{self.address7:02x} read 0xFFFF: still busy after 70 ms")
        return _check_reading(raw, unit)

    def _minimum(self) -> int:
        self._wait_window()
        self._wait_ready()
        return self._read16(p.REG_MINIMUM_HIGH)

    def version(self) -> int:
        self._wait_window()
        return self._wait_ready()

    def change_address(self, new: int) -> None:
        """Move the ranger to ``new``: 7-bit 0x70..0x7F or the datasheet's 8-bit 0xE0..0xFE.
        Only one ranger may be on the bus."""
        new8 = p.address7_to_8(new) if new in p.I2C_ADDRESSES7 else p.check_i2c_address8(new)
        for command in (*p.CHANGE_ADDRESS_SEQUENCE, new8):
            self._command(command)
        self.address7 = new8 >> 1
