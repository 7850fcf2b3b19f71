"""An in-process, spidev-compatible SPI device node over an `SPIModel`, in the clock's time.

`VirtualSpiDev` has python-spidev's `SpiDev` API and semantics (checked against
py-spidev's ``spidev_module.c``, default build):

- ``xfer``, ``xfer2``: one ``spi_ioc_transfer`` each. CS is asserted for the whole list
  and released after it; ``delay_usecs`` is the delay after the last byte before CS is
  released. (py-spidev's README says ``xfer`` releases CS between bytes; that is only true
  of builds with ``SPIDEV_SINGLE`` defined, which the released wheels are not.) For a list
  argument the received bytes are written back into that same list, which is returned; a
  tuple gives a tuple.
- ``xfer3``: like ``xfer2`` but any length, sent as blocks of ``bufsiz`` (4096) bytes,
  each its own CS frame; returns a tuple.
- ``readbytes(n)`` clocks out n zero bytes (n < 1 reads 1); ``writebytes`` returns None.
- Values are truncated to 8 bits as the C code does, and the ``speed_hz`` /
  ``delay_usecs`` / ``bits_per_word`` arguments and ``max_speed_hz`` to 32 / 16 / 8 / 32
  bits (a negative speed is a huge one; time never runs backwards); non-ints raise TypeError, empty lists
  TypeError, lists over ``bufsiz`` OverflowError. ``mode`` accepts 0..3 and
  ``bits_per_word`` 8..32 (TypeError otherwise, as spidev). Any call on a closed device
  raises OSError(EBADF).

Timing: a transfer starts at the clock's now, each byte takes ``ceil(8e9 / speed)`` ns,
and the call returns (the clock advanced) after the bytes plus ``delay_usecs``. Every
transfer is traced as an ``spi`` event.

Physical layer: the device states the mode, bit order and top speed it speaks
(attributes ``spi_mode``, ``spi_lsb_first``, ``spi_max_hz``; default mode 0, MSB first,
no limit). A host on another setting gets what a real part gives, and a ``violation``:
- mode with the same clock phase but the other idle level (0 vs 3, 1 vs 2): the device
  reads MOSI correctly but its first MISO bit is late, so the host sees every MISO byte
  shifted right by one bit, the top bit being the line's previous bit;
- mode with the other clock phase: host and device sample on opposite edges; the device
  sees nothing it can decode (its state is not touched) and the host reads seeded noise;
- bit order reversed (``lsbfirst``): both directions arrive bit-reversed;
- ``cshigh`` or ``bits_per_word`` other than 8: the device is never (or wrongly) framed;
  it is not touched and the host reads seeded noise;
- speed over ``spi_max_hz``: recorded; the data passes (parts often work a little over
  their rating, and the emulator does not guess how they fail).
"""

from __future__ import annotations

import errno
import os
import random
from collections.abc import Callable, Sequence
from typing import Any

from emulators.clock import Clock
from emulators.devices.model import SPIModel
from emulators.trace import Trace

BUFSIZ = 4096  # /sys/module/spidev/parameters/bufsiz default


def _reverse_bits(byte: int) -> int:
    return int(f"{byte:08b}"[::-1], 2)


def _c_uint(value: Any, bits: int) -> int:
    """An int argument as py-spidev's ``PyArg_ParseTuple`` "I"/"H"/"B" takes it: any int,
    truncated to ``bits`` without overflow checking (-1 becomes the all-ones value);
    anything else is a TypeError."""
    if not isinstance(value, int):
        raise TypeError(f"'{type(value).__name__}' object cannot be interpreted as an integer")
    return value & ((1 << bits) - 1)


class VirtualSpiDev:
    """``spidev.SpiDev`` look-alike connected to one emulated device."""

    def __init__(
        self,
        device: SPIModel,
        clock: Clock,
        trace: Trace | None = None,
        port: str = "spi0.0",
        *,
        default_speed_hz: int = 125_000_000,
        seed: int = 0,
    ) -> None:
        self._device = device
        self._clock = clock
        self._trace = trace
        self.port = port
        self._default_speed_hz = default_speed_hz
        self._rng = random.Random(f"spidev:{port}:{seed}")
        self._open = False
        self._mode = 0
        self._bits = 0
        self._speed = 0
        self._cshigh = False
        self._lsbfirst = False
        self._plan: tuple[Any, ...] = (None,)  # the last frame's settings and what follows from them (`_make_plan`)
        self._no_cs = False  # True: the transfers leave CS alone (a GPIO chip select, `cs_line`)
        self._threewire = False
        self._loop = False
        self._read0 = False
        self._miso_bit = 1  # the MISO line's last bit, for the half-cycle-late mode

    # -- lifetime ----------------------------------------------------------------------
    def open(self, bus: int, device: int) -> None:
        self._open = True
        self._mode, self._bits, self._speed = 0, 8, self._default_speed_hz

    def open_path(self, path: str) -> None:
        self.open(0, 0)

    def close(self) -> None:
        self._open = False
        self._mode = self._bits = self._speed = 0

    def fileno(self) -> int:
        return 3 if self._open else -1

    def __enter__(self) -> VirtualSpiDev:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check_open(self) -> None:
        if not self._open:
            raise OSError(errno.EBADF, os.strerror(errno.EBADF))

    # -- settings, as spidev's getset table ---------------------------------------------
    @property
    def mode(self) -> int:
        return self._mode

    @mode.setter
    def mode(self, value: int) -> None:
        if not isinstance(value, int) or isinstance(value, bool):
            raise TypeError("The mode attribute must be an integer")
        if not 0 <= value <= 3:
            raise TypeError("The mode attribute must be an integerbetween 0 and 3.")  # sic, as spidev
        self._check_open()
        self._mode = value

    @property
    def bits_per_word(self) -> int:
        return self._bits

    @bits_per_word.setter
    def bits_per_word(self, value: int) -> None:
        if not isinstance(value, int):
            raise TypeError("The bits_per_word attribute must be an integer")
        if not 8 <= value <= 32:
            raise TypeError("invalid bits_per_word (8 to 32)")
        self._check_open()
        self._bits = value

    @property
    def max_speed_hz(self) -> int:
        return self._speed

    @max_speed_hz.setter
    def max_speed_hz(self, value: int) -> None:
        if not isinstance(value, int):
            raise TypeError("The max_speed_hz attribute must be an integer")
        self._check_open()
        self._speed = _c_uint(value, 32)  # a uint32_t in py-spidev

    def _bool_setting(name: str) -> Any:  # type: ignore[misc]
        attr = "_" + name

        def get(self: VirtualSpiDev) -> bool:
            return getattr(self, attr)

        def set_(self: VirtualSpiDev, value: bool) -> None:
            if not isinstance(value, bool):
                raise TypeError(f"The {name} attribute must be boolean")
            self._check_open()
            setattr(self, attr, value)

        return property(get, set_)

    cshigh = _bool_setting("cshigh")
    lsbfirst = _bool_setting("lsbfirst")
    no_cs = _bool_setting("no_cs")
    threewire = _bool_setting("threewire")
    loop = _bool_setting("loop")
    read0 = _bool_setting("read0")
    del _bool_setting

    # -- transfers ---------------------------------------------------------------------
    @staticmethod
    def _tx_bytes(values: Sequence[int], limit: int | None = BUFSIZ) -> bytes:
        try:
            n = len(values)
        except TypeError:
            raise TypeError("expected a sequence") from None
        if n <= 0:
            raise TypeError("Empty argument list.")
        if limit is not None and n > limit:
            raise OverflowError(f"Argument list size exceeds {limit} bytes.")
        if type(values) is list and set(map(type, values)) == {int}:  # the common case, at C speed
            try:
                return bytes(values)
            except ValueError:  # a value outside 0..255: truncated below
                pass
        out = bytearray()
        for v in values:
            if not isinstance(v, int):
                raise TypeError(f"Non-Int/Long value in arguments: {v!r}.")
            out.append(v & 0xFF)
        return bytes(out)

    def _frame(self, tx: bytes, speed_hz: int, delay_usecs: int, bits_per_word: int, op: str) -> bytes:
        """One CS frame: select, clock the bytes, wait delay_usecs, deselect, trace."""
        # the common case (plain ints) masked here; anything else through `_c_uint`
        speed_hz = speed_hz & 0xFFFFFFFF if type(speed_hz) is int else _c_uint(speed_hz, 32)
        delay_usecs = delay_usecs & 0xFFFF if type(delay_usecs) is int else _c_uint(delay_usecs, 16)
        bits_per_word = bits_per_word & 0xFF if type(bits_per_word) is int else _c_uint(bits_per_word, 8)
        if not self._open:
            self._check_open()
        speed = speed_hz or self._speed or self._default_speed_hz
        bits = bits_per_word or self._bits or 8
        dev = self._device
        key = (
            self._mode,
            self._cshigh,
            bits,
            self._lsbfirst,
            speed,
            self._dev_mode(),
            self._dev_lsb(),
            getattr(dev, "spi_max_hz", None),
            self._no_cs,
            delay_usecs,
            self.port,
        )
        plan = self._plan
        if key != plan[0]:  # the same settings as the last frame: the same findings and fields
            plan = self._plan = self._make_plan(key, speed, bits, delay_usecs)
        _, why, garbage, flip, late, byte_ns, spi_event = plan
        t0 = self._clock.now_ns()
        t_release = t0 + len(tx) * byte_ns + delay_usecs * 1000
        if garbage:
            rx = bytes(self._rng.randrange(256) for _ in tx)
        else:
            no_cs = self._no_cs
            if not no_cs:
                dev.select(t0)
            wire = dev.transfer(t0, bytes(_reverse_bits(b) for b in tx) if flip else tx, byte_ns)
            if not no_cs:
                dev.deselect(t_release)
            if late:
                wire = self._half_cycle_late(wire)
            rx = bytes(_reverse_bits(b) for b in wire) if flip else wire
        notes = dev.take_notes()
        trace = self._trace
        if trace is not None:
            spi_event(t0, op, tx, rx)
            for w in why:
                trace.emit(t0, self.port, "violation", why=f"spi: {w}")
            for note in notes:
                trace.emit(note.t_ns, self.port, note.kind, **note.fields)
        self._clock.sleep_ns(t_release - t0)
        return rx

    def _make_plan(self, key: tuple[Any, ...], speed: int, bits: int, delay_usecs: int) -> tuple[Any, ...]:
        """What every frame with these settings shares: (key, the mismatch findings, fatal,
        bit order flipped, MISO half a cycle late, the byte time, the ``spi`` event's writer:
        `Trace.shape` with the fields after op/tx/rx, in their order, written once; None
        without a trace)."""
        why = self._mismatch(speed, bits)
        # cs: the controller's chip-select line level during the transfer (0 = low, what
        # an active-low NCS needs; 1 with cshigh; None with no_cs: a GPIO frames it)
        fields = {
            "speed_hz": speed,
            "byte_ns": -(-8 * 1_000_000_000 // speed),
            "delay_us": delay_usecs,
            "mode": self._mode,
            "cs_change": False,
            "cs": None if self._no_cs else int(self._cshigh),
        }
        return (
            key,
            tuple(w for w, _ in why),
            any(fatal for _, fatal in why),
            self._lsbfirst != self._dev_lsb(),
            (self._mode ^ self._dev_mode()) == 3,
            fields["byte_ns"],
            None if self._trace is None else self._trace.shape(self.port, "spi", "op", "tx", "rx", **fields),
        )

    def _dev_mode(self) -> int:
        return getattr(self._device, "spi_mode", 0)

    def _dev_lsb(self) -> bool:
        return bool(getattr(self._device, "spi_lsb_first", False))

    def _mismatch(self, speed: int, bits: int) -> list[tuple[str, bool]]:
        """What the host does that the device does not speak: (why, fatal) pairs; fatal means
        the device cannot decode anything and the host reads noise."""
        why: list[tuple[str, bool]] = []
        dev_mode = self._dev_mode()
        if self._mode != dev_mode:
            if (self._mode ^ dev_mode) == 3:
                why.append((f"mode {self._mode} on a mode {dev_mode} device: MISO one bit late", False))
            else:
                why.append((f"clock phase: mode {self._mode} on a mode {dev_mode} device: no valid data", True))
        if self._cshigh:
            why.append(("cshigh: chip select active high on an active-low device", True))
        if bits != 8:
            why.append((f"bits_per_word {bits}: the device frames 8-bit words", True))
        if self._lsbfirst != self._dev_lsb():
            why.append(("bit order: lsbfirst differs from the device", False))
        limit = getattr(self._device, "spi_max_hz", None)
        if limit is not None and speed > limit:
            why.append((f"speed {speed} Hz over the device's {limit} Hz", False))
        return why

    def _half_cycle_late(self, rx: bytes) -> bytes:
        out = bytearray()
        for b in rx:
            out.append((self._miso_bit << 7) | (b >> 1))
            self._miso_bit = b & 1
        return bytes(out)

    def _write_back(self, values: Any, rx: bytes) -> Any:
        if isinstance(values, list):
            values[:] = list(rx)
            return values
        if isinstance(values, tuple):
            return tuple(rx)
        return list(rx)

    def xfer(self, values: Sequence[int], speed_hz: int = 0, delay_usecs: int = 0, bits_per_word: int = 0) -> Any:
        rx = self._frame(self._tx_bytes(values), speed_hz, delay_usecs, bits_per_word, "xfer")
        return self._write_back(values, rx)

    def xfer2(self, values: Sequence[int], speed_hz: int = 0, delay_usecs: int = 0, bits_per_word: int = 0) -> Any:
        rx = self._frame(self._tx_bytes(values), speed_hz, delay_usecs, bits_per_word, "xfer2")
        return self._write_back(values, rx)

    def xfer3(
        self, values: Sequence[int], speed_hz: int = 0, delay_usecs: int = 0, bits_per_word: int = 0
    ) -> tuple[int, ...]:
        tx = self._tx_bytes(values, limit=None)
        rx = bytearray()
        for i in range(0, len(tx), BUFSIZ):
            rx += self._frame(tx[i : i + BUFSIZ], speed_hz, delay_usecs, bits_per_word, "xfer3")
        return tuple(rx)

    def readbytes(self, n: int) -> list[int]:
        n = max(1, min(int(n), BUFSIZ))
        return list(self._frame(bytes(n), 0, 0, 0, "read"))

    def writebytes(self, values: Sequence[int]) -> None:
        self._frame(self._tx_bytes(values), 0, 0, 0, "write")

    def writebytes2(self, values: Sequence[int]) -> None:
        tx = self._tx_bytes(values, limit=None)
        for i in range(0, len(tx), BUFSIZ):
            self._frame(tx[i : i + BUFSIZ], 0, 0, 0, "write")


class VirtualGpioLine:
    """A gpiozero-``OutputDevice``-like output line (``on()``, ``off()``, ``value``) whose
    edges call ``on_change(t_ns, high)`` at the clock's now. Used for a device's reset pin."""

    def __init__(
        self, clock: Clock, on_change: Callable[[int, bool], None], trace: Trace | None = None, port: str = "gpio"
    ) -> None:
        self._clock = clock
        self._on_change = on_change
        self._trace = trace
        self.port = port
        self._value = False

    @property
    def value(self) -> int:
        return int(self._value)

    @value.setter
    def value(self, v: object) -> None:
        high = bool(v)
        if high != self._value:
            self._value = high
            t = self._clock.now_ns()
            if self._trace is not None:
                self._trace.emit(t, self.port, "gpio", level=int(high))
            self._on_change(t, high)

    def on(self) -> None:
        self.value = 1

    def off(self) -> None:
        self.value = 0


def cs_line(device: SPIModel, clock: Clock, trace: Trace | None = None, port: str = "spi0.0.cs") -> VirtualGpioLine:
    """A GPIO chip select for ``device`` (``on()`` = asserted), for hosts that set spidev's
    ``no_cs`` and frame accesses themselves (a gpiozero ``OutputDevice(pin,
    active_high=False)`` on a robot)."""

    def change(t_ns: int, asserted: bool) -> None:
        if asserted:
            device.select(t_ns)
        else:
            device.deselect(t_ns)

    return VirtualGpioLine(clock, change, trace, port)
