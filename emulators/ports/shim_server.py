"""The Unix socket server behind the LD_PRELOAD i2c-dev / spidev shim (``shim/``).

A program started with ``LD_PRELOAD=<library_path()>`` and the environment from
`ShimServer.client_env` sees ``/dev/i2c-N`` and ``/dev/spidevB.C`` as kernel devices; the
shim sends every transaction here, one connection per open file. The server runs the same
models through the same `I2CBus` (so I2C is traced and NAKed exactly as in process) and
runs SPI messages through `run_spi_message`, which traces one ``spi`` event per transfer.

Time: the server stands in real time (`RealClock` by default). A transaction starts at
``max(now, the moment the bus became free)``, which is its time in the trace, and, with
``pace=True`` (default), the answer goes back when its wire time at the bus speed has
passed, as a kernel ioctl returns after the transfer.

Serial: ``serial`` maps pty slave paths (a `PtyBridge`'s ``path``) to their bridges. The
shim reports what a program asks tcsetattr / TCSETS* for on those paths (a Linux pty
hides data bits and parity from the bridge's termios reads) and the server hands that to
the bridge (`PtyBridge.shim_settings` / `shim_release`).

Host-stamped serial writes (wire version 4, WRITE): a program under the shim sends what it
write()s on a served pty here, with the CLOCK_MONOTONIC time of the call, instead of into the
pty; the server hands bytes and time to the bridge (`PtyBridge.stamped_write`), so the trace and
the model see the byte when the program wrote it, not when a thread got round to reading it
(docs/serial.md, "Host-stamped writes"). Only for the peer's own pid, only on a `RealClock`
(whose time is CLOCK_MONOTONIC less its epoch); answered once the bytes are on the line.

Wire protocol (version 2 = version 1 + LINE and RELEASE; 3: the held report connection; 4:
WRITE; little-endian): the format, its codecs and the kernel's limits live in
`protocol.shim_wire` (documented in docs/shim.md). The server accepts versions 1 to 4 and
answers in the request's version; the shim sends v1 ops as version 1, so either side may be
older. Anything that reaches the socket is checked as the kernel checks it (i2c-dev's message count and length, the
7-bit address, spidev's buffer size and speed) before any wire time is booked, and gets
the kernel's errno.

Limits (docs/shim.md, "Limits"): at most ``max_connections`` (64) connections at once,
further ones are closed as soon as they are accepted; a peer of another uid (SO_PEERCRED)
than the server's, unless root, is closed the same way. A request must arrive whole within
``request_timeout_ns`` (5 s) of its first byte, its payload (at most ``MAX_REQUEST``) read as
it comes, never allocated ahead; a connection that holds nothing (no device OPEN, no serial
report in force) and sends nothing for ``idle_timeout_ns`` (30 s) is closed. A connection
with an open device or a report is never closed for being quiet. LINE / RELEASE are only
taken for the peer's own pid; version-3 reports (the shim's held report connection) are
dropped when their connection closes, so a killed program leaves none behind.
"""

from __future__ import annotations

import errno
import os
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from emulators.buses.i2c import I2CBus, I2CMsg, I2CNak, transaction_ns
from emulators.clock import Clock, RealClock, VirtualClock
from emulators.ports.spidev import BUFSIZ as SPI_BUFSIZ
from emulators.ports.spidev import VirtualSpiDev, _reverse_bits
from emulators.trace import Trace
from protocol import shim_wire as wire
from protocol.shim_wire import (
    KIND_I2C,
    KIND_SPI,
    OP_I2C,
    OP_LINE,
    OP_OPEN,
    OP_RELEASE,
    OP_SET,
    OP_SPI,
    OP_WRITE,
    REQ,
    WIRE_VERSION,
    WIRE_VERSIONS,
    WireError,
)

# what i2c-dev reports for the emulated adapter: plain I2C, PEC and every SMBus transaction
# the shim emulates (quick .. I2C block, block read, block process call)
I2C_FUNCS = 0x0FFF8009
SPI_CS_CHANGE_NS = 10_000  # CS inactive time between transfers with cs_change (kernel default 10 us)
SPI_CS_HIGH = 0x04
SPI_LSB_FIRST = 0x08
SPI_LOOP = 0x20
DEFAULT_SPI_SPEED_HZ = 125_000_000  # what a Raspberry Pi's spidev node reports until set (as VirtualSpiDev)
MAX_CONNECTIONS = 64  # connections served at once (one per open file, one per process with served ptys)
REQUEST_TIMEOUT_NS = 5_000_000_000  # a request (header and payload) must arrive whole this soon after its first byte
IDLE_TIMEOUT_NS = (
    30_000_000_000  # a connection that holds nothing (no OPEN, no report) is closed after this much silence
)
RECV_CHUNK = 65536  # a payload is read (and kept) as it arrives, at most this much at a time
_PEERCRED = struct.Struct("3i")  # struct ucred: pid, uid, gid

REPO = Path(__file__).resolve().parents[2]
SHIM_DIR = REPO / "shim"
LIBRARY_NAME = "libsonarhil_preload.so"


class ShimError(OSError):
    """The shim library is missing and cannot be built."""


INSTALLED_LIBRARY = Path(__file__).resolve().parent / LIBRARY_NAME  # where setup.py puts it in a wheel


def library_path() -> Path:
    """Where the LD_PRELOAD library is: ``$SONARHIL_PRELOAD_LIB`` if set; in a checkout (or an
    editable install) shim/ beside the packages, built from its sources; in an installed wheel
    the copy setup.py built into this package."""
    override = os.environ.get("SONARHIL_PRELOAD_LIB")
    if override:
        return Path(override)
    if not (SHIM_DIR / "shim.h").is_file() and INSTALLED_LIBRARY.is_file():
        return INSTALLED_LIBRARY
    return SHIM_DIR / LIBRARY_NAME


def shim_sources() -> list[Path]:
    """What the library is built from: shim/*.c, shim/*.h and shim/Makefile."""
    if not SHIM_DIR.is_dir():
        return []
    return sorted(p for p in SHIM_DIR.iterdir() if p.suffix in (".c", ".h") or p.name == "Makefile")


def build_library() -> Path:
    """Build the shim with ``make -C shim`` when it is missing or older than its sources."""
    lib = library_path()
    sources = shim_sources()
    if lib.exists() and all(lib.stat().st_mtime >= src.stat().st_mtime for src in sources):
        return lib
    if not sources:
        raise ShimError(f"{lib} is missing and the sources in {SHIM_DIR} are not there to build it")
    proc = subprocess.run(["make", "-C", str(SHIM_DIR)], capture_output=True, text=True, timeout=120)
    if proc.returncode != 0 or not lib.exists():
        raise ShimError(f"building the shim failed (make -C {SHIM_DIR}):\n{proc.stdout}{proc.stderr}")
    return lib


# One segment of an SPI message, as spidev's ``struct spi_ioc_transfer``: tx, speed_hz,
# delay_us, cs_change, word_delay_us (and the wire's tx/rx flags)
SpiTransfer = wire.SpiWireXfer


@dataclass
class SpiPort:
    """One spidev device node: a model behind a chip select, its trace port name and state.

    ``phys`` is an `emulators.ports.spidev.VirtualSpiDev` on the same model: the shim reuses its
    physical layer (mode / bit order / cshigh / word size mismatches, what the host reads
    then, and their ``violation`` notes) so both ways of reaching a device behave alike.
    """

    device: Any  # model.SPIModel
    port: str = "spi0.0"
    trace: Trace | None = None
    max_speed_hz: int = DEFAULT_SPI_SPEED_HZ
    mode: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)
    free_at_ns: int = 0  # when the last message's last bit (and delay) is over
    selected_by: object | None = None  # a connection that left CS asserted (cs_change on the last transfer)
    phys: VirtualSpiDev | None = None

    def __post_init__(self) -> None:
        if self.phys is None:
            # only its physical-layer helpers are used; they never read its clock
            self.phys = VirtualSpiDev(self.device, VirtualClock(), None, self.port)
            self.phys.open(0, 0)


def run_spi_message(
    port: SpiPort, t_ns: int, transfers: list[SpiTransfer], *, mode: int = 0, keep_selected: bool = False
) -> tuple[list[bytes], int]:
    """Clock one spidev message (``SPI_IOC_MESSAGE``) through ``port.device`` from ``t_ns``.

    As the kernel: CS is asserted for the whole message (unless ``keep_selected`` says it
    still is), dropped and re-asserted after a transfer with ``cs_change``, and dropped at
    the end unless the last transfer has ``cs_change``. Each byte takes ``ceil(8e9 /
    speed)`` ns plus the word delay; ``delay_us`` (the kernel struct's unit) follows the transfer. One ``spi`` trace
    event per transfer (fields as `VirtualSpiDev`, ``op`` "ioctl"). Returns the rx of each
    transfer and when the message is over.
    """
    dev, trace, phys = port.device, port.trace, port.phys
    assert phys is not None
    phys._mode = mode & 0x03
    phys._cshigh = bool(mode & SPI_CS_HIGH)
    phys._lsbfirst = bool(mode & SPI_LSB_FIRST)
    phys._bits = 8
    t = t_ns
    selected = keep_selected
    out: list[bytes] = []
    for i, xf in enumerate(transfers):
        byte_ns = -(-8 * 1_000_000_000 // max(1, xf.speed_hz)) + xf.word_delay_us * 1000
        why = phys._mismatch(xf.speed_hz, 8)
        if mode & SPI_LOOP:  # the controller's loopback: MISO is MOSI, the device sees nothing
            why, rx = [], xf.tx
        elif any(fatal for _, fatal in why):
            rx = bytes(phys._rng.randrange(256) for _ in xf.tx)
        else:
            if not selected:
                dev.select(t)
                selected = True
            flip = phys._lsbfirst != phys._dev_lsb()
            wire = dev.transfer(t, _reverse(xf.tx) if flip else xf.tx, byte_ns)
            if (phys._mode ^ phys._dev_mode()) == 3:
                wire = phys._half_cycle_late(wire)
            rx = _reverse(wire) if flip else bytes(wire)
        out.append(bytes(rx))
        if trace is not None:
            trace.emit(
                t,
                port.port,
                "spi",
                op="ioctl",
                tx=xf.tx,
                rx=bytes(rx),
                speed_hz=xf.speed_hz,
                byte_ns=byte_ns,
                delay_us=xf.delay_us,
                mode=mode & 0x03,
                cs_change=xf.cs_change,
                cs=None if mode & 0x40 else int(bool(mode & SPI_CS_HIGH)),
            )  # 0x40: SPI_NO_CS
            for w, _ in why:
                trace.emit(t, port.port, "violation", why=f"spi: {w}")
        t += len(xf.tx) * byte_ns + xf.delay_us * 1000
        last = i == len(transfers) - 1
        if xf.cs_change and not last and selected:
            dev.deselect(t)
            selected = False
            t += SPI_CS_CHANGE_NS
    if selected and not (transfers and transfers[-1].cs_change):
        dev.deselect(t)
    notes = dev.take_notes()
    if trace is not None:
        for note in notes:
            trace.emit(note.t_ns, port.port, note.kind, **note.fields)
    return out, t


def _reverse(data: bytes) -> bytes:
    return bytes(_reverse_bits(b) for b in data)


class _Conn:
    def __init__(self, sock: socket.socket, peer_pid: int = 0, peer_uid: int = -1) -> None:
        self.sock = sock
        self.kind = 0
        self.path = ""
        self.pid = 0
        self.peer_pid = peer_pid  # SO_PEERCRED: the process that connected
        self.peer_uid = peer_uid
        self.bus: I2CBus | None = None
        self.spi: SpiPort | None = None
        self.reports: set[str] = set()  # served ptys with a version-3 report of this connection's

    def holds(self) -> bool:
        """Whether the connection stands for something a quiet program keeps: an open
        device or a line report in force. Such a connection is never closed for idleness."""
        return self.bus is not None or self.spi is not None or bool(self.reports)


def peer_credentials(sock: socket.socket) -> tuple[int, int, int]:
    """(pid, uid, gid) of the process at the other end of a Unix socket (SO_PEERCRED)."""
    return _PEERCRED.unpack(sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, _PEERCRED.size))


def peer_allowed(uid: int, own_uid: int) -> bool:
    """Only the server's own user, or root, may be a client."""
    return uid == own_uid or uid == 0


class _Closed(Exception):
    """The connection ends (peer gone, timeout, not the protocol)."""


class ShimServer:
    """Serves I2C buses and SPI devices to shim clients on a Unix socket.

    ``i2c``: device path -> `I2CBus`; ``spi``: device path -> SPI model or `SpiPort`;
    ``serial``: pty slave path -> `PtyBridge` (gets the line settings shim programs ask for).
    Thread per client, at most ``max_connections`` at once (see the module's "Limits").
    """

    def __init__(
        self,
        *,
        i2c: dict[str, I2CBus] | None = None,
        spi: dict[str, Any] | None = None,
        serial: dict[str, Any] | None = None,
        socket_path: str | os.PathLike[str] | None = None,
        clock: Clock | None = None,
        trace: Trace | None = None,
        pace: bool = True,
        i2c_funcs: int = I2C_FUNCS,
        max_connections: int = MAX_CONNECTIONS,
        request_timeout_ns: int = REQUEST_TIMEOUT_NS,
        idle_timeout_ns: int = IDLE_TIMEOUT_NS,
    ) -> None:
        self.i2c: dict[str, I2CBus] = dict(i2c or {})
        self.spi: dict[str, SpiPort] = {}
        for path, dev in (spi or {}).items():
            if not isinstance(dev, SpiPort):
                dev = SpiPort(dev, port=_spi_port_name(path), trace=trace)
            self.spi[path] = dev
        self.serial: dict[str, Any] = dict(serial or {})
        for path in list(self.i2c) + list(self.spi) + list(self.serial):
            if not path.startswith("/"):
                raise ValueError(f"device path must be absolute, got {path!r}")
        self.clock = clock or RealClock()
        self.trace = trace
        self.pace = pace
        self.i2c_funcs = i2c_funcs
        self.max_connections = max_connections
        self.request_timeout_ns = request_timeout_ns
        self.idle_timeout_ns = idle_timeout_ns
        # connections refused / closed, by reason ("limit", "uid", "timeout", "idle", "protocol")
        self.refused: dict[str, int] = {}
        self._uid = os.geteuid()
        self._tmpdir: str | None = None
        if socket_path is None:
            self._tmpdir = tempfile.mkdtemp(prefix="sonarhil-")
            socket_path = os.path.join(self._tmpdir, "shim.sock")
        self.socket_path = str(socket_path)
        # per bus: when it is free, and a lock so that clients' transactions take turns on it
        self._bus_free: dict[int, int] = {}
        self._bus_locks: dict[int, threading.Lock] = {id(bus): threading.Lock() for bus in self.i2c.values()}
        self._listener: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._conns: set[_Conn] = set()
        self._lock = threading.Lock()
        self._closed = threading.Event()

    # -- lifetime ----------------------------------------------------------------------
    def start(self) -> ShimServer:
        if os.path.exists(self.socket_path):
            os.unlink(self.socket_path)
        lst = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        lst.bind(self.socket_path)
        lst.listen(64)
        self._listener = lst
        self._thread = threading.Thread(target=self._accept_loop, name="shim-accept", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving: clients' next calls fail with EIO."""
        self._closed.set()
        if self._listener is not None:
            try:
                self._listener.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            self._listener.close()
            self._listener = None
        with self._lock:
            conns = list(self._conns)
        for conn in conns:
            try:
                conn.sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        if self._thread is not None:
            self._thread.join(timeout=2)
        try:
            os.unlink(self.socket_path)
        except OSError:
            pass
        if self._tmpdir is not None:
            try:
                os.rmdir(self._tmpdir)
            except OSError:
                pass

    def __enter__(self) -> ShimServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- what a client needs -------------------------------------------------------------
    def client_env(self, base: dict[str, str] | None = None, *, timeout_ns: int | None = None) -> dict[str, str]:
        """The environment for a client program (``base`` defaults to os.environ)."""
        env = dict(os.environ if base is None else base)
        lib = str(library_path())
        preload = env.get("LD_PRELOAD", "")
        env["LD_PRELOAD"] = lib if not preload else (preload if lib in preload.split() else f"{lib} {preload}")
        env.update(self.env_vars(timeout_ns=timeout_ns))
        return env

    def env_vars(self, *, timeout_ns: int | None = None) -> dict[str, str]:
        """The shim's variables; ``timeout_ns`` (the shim's per-call timeout) goes out in
        whole ms, rounded up, as the shim reads SONARHIL_TIMEOUT_MS."""
        out = {
            "SONARHIL_SOCKET": self.socket_path,
            "SONARHIL_I2C_DEVICES": ":".join(self.i2c),
            "SONARHIL_SPI_DEVICES": ":".join(self.spi),
        }
        if self.serial:
            out["SONARHIL_SERIAL_DEVICES"] = ":".join(self.serial)
        if timeout_ns is not None:
            out["SONARHIL_TIMEOUT_MS"] = str(-(-int(timeout_ns) // 1_000_000))
        return out

    # -- serving -----------------------------------------------------------------------
    def _accept_loop(self) -> None:
        assert self._listener is not None
        lst = self._listener
        while not self._closed.is_set():
            try:
                sock, _ = lst.accept()
            except OSError:
                if self._closed.is_set():
                    return
                time.sleep(0.01)  # EMFILE, ECONNABORTED...: keep serving the others, try again
                continue
            try:
                pid, uid, _gid = peer_credentials(sock)
            except OSError:
                pid, uid = 0, -1
            reason = None
            if not peer_allowed(uid, self._uid):
                reason = "uid"
            else:
                with self._lock:
                    if len(self._conns) >= self.max_connections:
                        reason = "limit"
            if reason is not None:  # refused at once: no thread, nothing read, nothing traced
                self._count(reason)
                sock.close()
                continue
            conn = _Conn(sock, pid, uid)
            with self._lock:
                self._conns.add(conn)
            try:
                threading.Thread(target=self._serve, args=(conn,), name="shim-client", daemon=True).start()
            except RuntimeError:  # no thread for it: refuse this client, not the next ones
                with self._lock:
                    self._conns.discard(conn)
                sock.close()

    def _count(self, reason: str) -> None:
        with self._lock:
            first = reason not in self.refused
            self.refused[reason] = self.refused.get(reason, 0) + 1
        if first and reason in ("limit", "uid"):
            why = (
                f"{self.max_connections} connections already open (the limit)"
                if reason == "limit"
                else "a client of another user"
            )
            print(f"sonarhil shim server: refusing connections: {why}", file=sys.stderr)

    @property
    def connections(self) -> int:
        """How many client connections are being served now."""
        with self._lock:
            return len(self._conns)

    def _recv_request(self, conn: _Conn) -> tuple[int, int, int, bytes]:
        """(version, op, seq, payload) of the next request, read as the limits say; _Closed
        when the connection is to end."""
        sock = conn.sock
        sock.settimeout(None if conn.holds() else self.idle_timeout_ns / 1e9)
        try:
            first = sock.recv(REQ.size)
        except TimeoutError:
            raise _Closed("idle") from None
        except OSError:
            raise _Closed("") from None
        if not first:
            raise _Closed("")
        deadline = time.monotonic() + self.request_timeout_ns / 1e9
        head = first + self._recv_until(sock, REQ.size - len(first), deadline)
        fields = wire.decode_request_header(head)
        if fields is None:
            raise _Closed("protocol")  # not a shim client (or a length over MAX_REQUEST)
        version, op, seq, length = fields
        return version, op, seq, self._recv_until(sock, length, deadline)

    def _recv_until(self, sock: socket.socket, n: int, deadline: float) -> bytes:
        """n bytes, kept only as they arrive (RECV_CHUNK at a time), all before deadline."""
        parts: list[bytes] = []
        while n > 0:
            left = deadline - time.monotonic()
            if left <= 0:
                raise _Closed("timeout")
            sock.settimeout(left)
            try:
                chunk = sock.recv(min(n, RECV_CHUNK))
            except TimeoutError:
                raise _Closed("timeout") from None
            except OSError:
                raise _Closed("") from None
            if not chunk:
                raise _Closed("")
            parts.append(chunk)
            n -= len(chunk)
        return b"".join(parts)

    def _serve(self, conn: _Conn) -> None:
        sock = conn.sock
        try:
            while not self._closed.is_set():
                try:
                    version, op, seq, payload = self._recv_request(conn)
                except _Closed as end:
                    if end.args[0]:
                        self._count(end.args[0])
                    return
                if version not in WIRE_VERSIONS:
                    status, body, version = errno.EPROTONOSUPPORT, b"", WIRE_VERSION
                else:
                    status, body = self._dispatch(conn, op, payload, version)
                try:
                    sock.settimeout(self.request_timeout_ns / 1e9)  # a client that never reads its answer
                    sock.sendall(wire.encode_reply(op, seq, status, body, version=version))
                except OSError:
                    return
        finally:
            self._release(conn)
            with self._lock:
                self._conns.discard(conn)
            try:
                sock.close()
            except OSError:
                pass

    def _release(self, conn: _Conn) -> None:
        for path in sorted(conn.reports):  # the program is gone (closed, exited or killed)
            bridge = self.serial.get(path)
            if bridge is not None:
                try:
                    bridge.shim_release(conn.peer_pid)
                except Exception:
                    traceback.print_exc(file=sys.stderr)
        conn.reports.clear()
        port = conn.spi
        if port is not None:
            with port.lock:
                if port.selected_by is conn:  # the client left CS asserted and closed
                    port.device.deselect(max(self.clock.now_ns(), port.free_at_ns))
                    port.selected_by = None

    def _dispatch(self, conn: _Conn, op: int, payload: bytes, version: int = 1) -> tuple[int, bytes]:
        try:
            if op == OP_OPEN:
                return self._open(conn, payload)
            if op == OP_I2C and conn.bus is not None:
                return self._i2c(conn.bus, payload)
            if op == OP_SPI and conn.spi is not None:
                return self._spi(conn, conn.spi, payload)
            if op in (OP_LINE, OP_RELEASE):
                return self._line(conn, op, payload, version)
            if op == OP_WRITE and version >= wire.WIRE_VERSION_WRITE:
                return self._write(conn, payload)
            if op == OP_SET and conn.spi is not None:
                mode, speed = wire.decode_set(payload)
                with conn.spi.lock:
                    conn.spi.mode, conn.spi.max_speed_hz = mode, speed
                return 0, b""
            return errno.EBADF if op in (OP_I2C, OP_SPI, OP_SET) else errno.ENOSYS, b""
        except WireError as exc:  # what the kernel refuses, with the kernel's errno
            return exc.errno, b""
        except (struct.error, IndexError):
            return errno.EPROTO, b""
        except ValueError:
            return errno.EINVAL, b""
        except Exception:  # a model bug must not kill the connection: the client gets EIO
            traceback.print_exc(file=sys.stderr)
            return errno.EIO, b""

    def _open(self, conn: _Conn, payload: bytes) -> tuple[int, bytes]:
        kind, pid, path = wire.decode_open(payload)
        conn.kind, conn.pid, conn.path = kind, pid, path
        if kind == KIND_I2C and path in self.i2c:
            conn.bus = self.i2c[path]
            return 0, wire.OPEN_REPLY.pack(self.i2c_funcs & 0xFFFFFFFF, conn.bus.bus_hz, 0)
        if kind == KIND_SPI and path in self.spi:
            port = self.spi[path]
            conn.spi = port
            return 0, wire.OPEN_REPLY.pack(port.max_speed_hz, port.mode, SPI_BUFSIZ)
        return errno.ENOENT, b""

    def _line(self, conn: _Conn, op: int, payload: bytes, version: int) -> tuple[int, bytes]:
        """LINE / RELEASE: a shim program's serial settings, for the bridge of that pty.

        Only for the connecting process's own pid (SO_PEERCRED; EPERM otherwise). A version-3
        report belongs to its connection: dropped when the connection closes."""
        pid, path, line = wire.decode_line(op, payload)
        if pid != conn.peer_pid:
            return errno.EPERM, b""
        bridge = self.serial.get(path)
        if bridge is None:
            return errno.ENOENT, b""
        if line is not None:
            bridge.shim_settings(pid, *line)
            if version >= wire.WIRE_VERSION_HELD:
                conn.reports.add(path)
        else:
            bridge.shim_release(pid)
            conn.reports.discard(path)
        return 0, b""

    def _write(self, conn: _Conn, payload: bytes) -> tuple[int, bytes]:
        """WRITE: a shim program's bytes on a served pty, at the time of its write() call.

        The peer's own pid only (EPERM); a pty the server serves (ENOENT). The time goes from
        CLOCK_MONOTONIC to the rig's clock; on any clock but a `RealClock` the stamp means
        nothing here and the bytes are taken now."""
        w = wire.decode_write(payload)
        if w.pid != conn.peer_pid:
            return errno.EPERM, b""
        bridge = self.serial.get(w.path)
        if bridge is None:
            return errno.ENOENT, b""
        t_ns = None
        if isinstance(self.clock, RealClock):
            now = self.clock.now_ns()
            t_ns = min(now, w.t_mono_ns - (time.monotonic_ns() - now))  # never in the future
        bridge.stamped_write(w.data, t_ns)
        return 0, b""

    def _i2c(self, bus: I2CBus, payload: bytes) -> tuple[int, bytes]:
        # refused as i2c-dev refuses (WireError -> its errno) before the bus is booked
        msgs = [
            I2CMsg(m.addr, read=True, length=m.length) if m.read else I2CMsg(m.addr, data=m.data)
            for m in wire.decode_i2c(payload)
        ]
        key = id(bus)
        with self._bus_locks[key]:  # start, run and book the transaction as one step
            t0 = max(self.clock.now_ns(), self._bus_free.get(key, 0))
            try:
                results = bus.transfer(t0, msgs)
                status, body, done = 0, b"".join(results), msgs
            except I2CNak as nak:
                status, body, done = errno.ENXIO, wire.NAK_REPLY.pack(nak.index), msgs[: nak.index + 1]
            end = t0 + transaction_ns(done, bus.bus_hz)
            self._bus_free[key] = end
        self._wait_until(end)
        return status, body

    def _spi(self, conn: _Conn, port: SpiPort, payload: bytes) -> tuple[int, bytes]:
        mode, xfers = wire.decode_spi(payload, SPI_BUFSIZ)  # EMSGSIZE / EINVAL as spidev, before booking
        transfers = [x if x.speed_hz else replace(x, speed_hz=port.max_speed_hz) for x in xfers]
        with port.lock:
            if port.selected_by is not None and port.selected_by is not conn:
                port.device.deselect(max(self.clock.now_ns(), port.free_at_ns))  # another client's message
                port.selected_by = None
            t0 = max(self.clock.now_ns(), port.free_at_ns)
            rx, end = run_spi_message(port, t0, transfers, mode=mode, keep_selected=port.selected_by is conn)
            port.free_at_ns = end
            port.selected_by = conn if transfers and transfers[-1].cs_change else None
        self._wait_until(end)
        return 0, b"".join(rx)

    def _wait_until(self, t_ns: int) -> None:
        if self.pace:
            dt = t_ns - self.clock.now_ns()
            if dt > 0:
                self.clock.sleep_ns(dt)


def bus_number(path: str) -> int | None:
    """The N of /dev/i2c-N (None for other paths)."""
    name = os.path.basename(path)
    if name.startswith("i2c-") and name[4:].isdigit():
        return int(name[4:])
    return None


def _spi_port_name(path: str) -> str:
    name = os.path.basename(path)
    return "spi" + name[len("spidev") :] if name.startswith("spidev") else name


def server_for_rig(
    rig: Any,
    *,
    i2c_path: str = "/dev/i2c-1",
    spi_paths: Iterable[str] | None = None,
    socket_path: str | os.PathLike[str] | None = None,
    pace: bool = True,
) -> ShimServer:
    """A `ShimServer` for an `emulators.rig.Rig`: its I2C bus at ``i2c_path`` and its SPI
    devices at ``/dev/spidev0.0``, ``/dev/spidev0.1``... (or ``spi_paths`` in order)."""
    i2c = {i2c_path: rig.i2c_bus} if getattr(rig, "i2c_bus", None) is not None else {}
    names = list(getattr(rig, "spi_devices", {}) or {})
    paths = list(spi_paths) if spi_paths is not None else [f"/dev/spidev0.{i}" for i in range(len(names))]
    spi = {paths[i]: rig.spi_devices[name] for i, name in enumerate(names) if i < len(paths)}
    # the rig's serial endpoints already on ptys (PtyBridge.start sets endpoint.pty_bridge)
    serial = {
        b.path: b
        for ep in (getattr(rig, "serial_endpoints", {}) or {}).values()
        if (b := getattr(ep, "pty_bridge", None)) is not None and b.path
    }
    return ShimServer(
        i2c=i2c, spi=spi, serial=serial, socket_path=socket_path, clock=rig.clock, trace=rig.trace, pace=pace
    )


def serve_shim(
    rig: Any, *, i2c_path: str = "/dev/i2c-1", spi_paths: Iterable[str] | None = None, timeout_ns: int | None = None
) -> list[tuple[dict[str, Any], Any]]:
    """For ``sonarhil serve``: start a `ShimServer` on the rig and describe its endpoints.

    One line per I2C device (as `Rig.endpoints`, plus ``path``, ``i2c_bus``, ``socket``
    and the client ``env``) and one per SPI device. The close function stops the server.
    """
    server = server_for_rig(rig, i2c_path=i2c_path, spi_paths=spi_paths)
    if not server.i2c and not server.spi and not server.serial:
        return []
    try:
        lib = build_library()
    except ShimError as exc:  # serial endpoints still work without a C compiler
        print(f"sonarhil: I2C/SPI endpoints not served: {exc}", file=sys.stderr)
        return []
    server.start()
    env = {"LD_PRELOAD": str(lib), **server.env_vars(timeout_ns=timeout_ns)}
    spi_path = {id(port.device): path for path, port in server.spi.items()}
    out: list[dict[str, Any]] = []
    for desc in rig.endpoints():
        if desc["bus"] == "i2c" and server.i2c:
            out.append(
                {**desc, "path": i2c_path, "i2c_bus": bus_number(i2c_path), "socket": server.socket_path, "env": env}
            )
        elif desc["bus"] == "spi":
            dev = rig.spi_devices.get(desc["endpoint"])
            path = spi_path.get(id(dev))
            if path is not None:
                out.append({**desc, "path": path, "socket": server.socket_path, "env": env})
    if not out:  # nothing a client reaches through the shim (a serial-only rig): do not leave it running
        server.stop()
        return []
    return [(d, server.stop if i == 0 else (lambda: None)) for i, d in enumerate(out)]
