"""The LD_PRELOAD shim's wire protocol (version 4): constants, header layout and the
codecs of every op's payload. Pure functions, no I/O; the C side is ``shim/wire.h``
(tests/test_shim_wire.py checks the two agree) and docs/shim.md documents both.

Little-endian. One stream connection per open file (and one per process for its serial reports)::

    request : "SH" u8 version u8 op u32 seq u32 len | payload[len]
    reply   : "SH" u8 version u8 op|0x80 u32 seq i32 status u32 len | payload[len]

Limits are the kernel's: i2c-dev takes at most 42 messages of at most 8192 bytes in
one I2C_RDWR and none with a 7-bit address above 0x7F reaches this adapter; spidev's
bounce buffers are ``bufsiz`` (4096) bytes each way. `decode_i2c` and `decode_spi`
refuse what the kernel refuses, raising `WireError` with the kernel's errno.
"""

from __future__ import annotations

import errno
import struct
from dataclasses import dataclass

MAGIC = b"SH"
WIRE_VERSION = 4  # the newest version; a server answers in the request's version
WIRE_VERSIONS = (1, 2, 3, 4)
# version 3: LINE / RELEASE on the process's held report connection; its reports end with it
WIRE_VERSION_HELD = 3
# version 4: WRITE, a program's bytes on a served pty with the CLOCK_MONOTONIC time of its write()
WIRE_VERSION_WRITE = 4
OP_OPEN, OP_I2C, OP_SPI, OP_SET = 0x01, 0x02, 0x03, 0x04
OP_LINE, OP_RELEASE = 0x05, 0x06  # version 2: serial line settings a program asked for
OP_WRITE = 0x07  # version 4
OP_REPLY = 0x80
KIND_I2C, KIND_SPI = 1, 2
REQ = struct.Struct("<2sBBII")  # magic, version, op, seq, len
REP = struct.Struct("<2sBBIiI")  # magic, version, op | 0x80, seq, status, len
MAX_REQUEST = 1 << 20  # a longer request is not the protocol: the server drops the connection (before reading it)
MAX_REPLY = 1 << 20

OPEN_HEAD = struct.Struct("<B3xI")  # kind, pid; then the path
OPEN_REPLY = struct.Struct("<III")  # i2c: funcs, bus_hz, 0; spi: max_speed_hz, mode, bufsiz
I2C_HEAD = struct.Struct("<HH")  # n, 0
I2C_MSG = struct.Struct("<HHH")  # addr, flags (bit 0: read), len; then the data of a write
I2C_READ = 0x1
NAK_REPLY = struct.Struct("<H")  # ENXIO: the index of the message NAKed
SPI_HEAD = struct.Struct("<HHI")  # n, 0, mode
SPI_XFER = struct.Struct("<IIHBBI")  # len, speed_hz, delay_us, cs_change, word_delay_us, flags; then tx
SPI_TX, SPI_RX = 0x1, 0x2  # transfer flags: a tx buffer (or none at all) / an rx buffer; 0 = not said (both)
SET_BODY = struct.Struct("<II")  # mode, max_speed_hz
LINE_HEAD = struct.Struct("<IIIIIBBH")  # pid, c_cflag, ispeed, ospeed, c_iflag, call, action, 0; then the path
RELEASE_HEAD = struct.Struct("<I")  # pid; then the path
LINE_CALLS = {1: "tcsetattr", 2: "TCSETS", 3: "TCSETS2", 4: "TCSETA"}
WRITE_HEAD = struct.Struct("<IHHQ")  # pid, path length, 0, t_ns (CLOCK_MONOTONIC at the call); then path, data
WRITE_MAX = 65536  # the shim sends at most this much of one write() (the rest: a short write, as a tty may)

I2C_RDWR_MAX_MSGS = 42  # I2C_RDWR_IOCTL_MAX_MSGS
I2C_MAX_MSG_LEN = 8192  # i2c-dev: an I2C_RDWR message, a read() or write()
I2C_MAX_ADDR = 0x7F  # 7-bit addresses (the emulated adapter has no 10-bit addressing)
SPI_BUFSIZ = 4096  # spidev's default bufsiz
SPI_MODE_BITS = 0x7F  # CPHA CPOL CS_HIGH LSB_FIRST 3WIRE LOOP NO_CS


class WireError(Exception):
    """A request the kernel would refuse (or that is truncated): answer with ``errno``."""

    def __init__(self, code: int, why: str = "") -> None:
        super().__init__(why or errno.errorcode.get(code, str(code)))
        self.errno = code


@dataclass(frozen=True)
class I2CWireMsg:
    addr: int
    read: bool
    length: int
    data: bytes = b""


@dataclass(frozen=True)
class SpiWireXfer:
    tx: bytes
    speed_hz: int
    delay_us: int = 0
    cs_change: bool = False
    word_delay_us: int = 0
    flags: int = 0


def encode_request(op: int, payload: bytes, *, seq: int = 1, version: int = 1) -> bytes:
    return REQ.pack(MAGIC, version, op, seq, len(payload)) + payload


def encode_reply(op: int, seq: int, status: int, payload: bytes = b"", *, version: int = 1) -> bytes:
    return REP.pack(MAGIC, version, op | OP_REPLY, seq, status, len(payload)) + payload


def decode_request_header(head: bytes) -> tuple[int, int, int, int] | None:
    """(version, op, seq, len) of a request header, or None when it is not the protocol
    (wrong magic, or a length over MAX_REQUEST)."""
    magic, version, op, seq, length = REQ.unpack(head)
    if magic != MAGIC or length > MAX_REQUEST:
        return None
    return version, op, seq, length


def decode_reply_header(head: bytes) -> tuple[int, int, int, int, int]:
    """(version, op without the reply bit, seq, status, len); ValueError for a bad one."""
    magic, version, op, seq, status, length = REP.unpack(head)
    if magic != MAGIC or not op & OP_REPLY or length > MAX_REPLY:
        raise ValueError("not a shim reply")
    return version, op & ~OP_REPLY, seq, status, length


def encode_open(kind: int, pid: int, path: str) -> bytes:
    return OPEN_HEAD.pack(kind, pid) + path.encode()


def decode_open(payload: bytes) -> tuple[int, int, str]:
    """(kind, pid, path); EPROTO when too short."""
    if len(payload) < OPEN_HEAD.size:
        raise WireError(errno.EPROTO, "OPEN payload too short")
    kind, pid = OPEN_HEAD.unpack_from(payload, 0)
    return kind, pid, payload[OPEN_HEAD.size :].decode("utf-8", "replace")


def encode_i2c(msgs: list[I2CWireMsg]) -> bytes:
    out = [I2C_HEAD.pack(len(msgs), 0)]
    for m in msgs:
        out.append(I2C_MSG.pack(m.addr, I2C_READ if m.read else 0, m.length if m.read else len(m.data)))
        if not m.read:
            out.append(m.data)
    return b"".join(out)


def decode_i2c(payload: bytes) -> list[I2CWireMsg]:
    """The messages of an OP_I2C request, refused as i2c-dev and the emulated adapter
    refuse them (EINVAL: no messages, more than 42, one over 8192 bytes, an address
    above 0x7F); EPROTO for a truncated payload."""
    if len(payload) < I2C_HEAD.size:
        raise WireError(errno.EPROTO, "I2C payload too short")
    (n, _) = I2C_HEAD.unpack_from(payload, 0)
    if n == 0 or n > I2C_RDWR_MAX_MSGS:
        raise WireError(errno.EINVAL, f"{n} messages (1..{I2C_RDWR_MAX_MSGS})")
    off, msgs = I2C_HEAD.size, []
    for _ in range(n):
        if len(payload) < off + I2C_MSG.size:
            raise WireError(errno.EPROTO, "truncated I2C message header")
        addr, flags, length = I2C_MSG.unpack_from(payload, off)
        off += I2C_MSG.size
        if length > I2C_MAX_MSG_LEN:
            raise WireError(errno.EINVAL, f"message of {length} bytes (at most {I2C_MAX_MSG_LEN})")
        if addr > I2C_MAX_ADDR:
            raise WireError(errno.EINVAL, f"address {addr:#x} above {I2C_MAX_ADDR:#x}")
        if flags & I2C_READ:
            msgs.append(I2CWireMsg(addr, True, length))
            continue
        data = payload[off : off + length]
        if len(data) != length:
            raise WireError(errno.EPROTO, "write data shorter than its len")
        off += length
        msgs.append(I2CWireMsg(addr, False, length, bytes(data)))
    return msgs


def encode_spi(mode: int, xfers: list[SpiWireXfer]) -> bytes:
    out = [SPI_HEAD.pack(len(xfers), 0, mode)]
    for x in xfers:
        out.append(SPI_XFER.pack(len(x.tx), x.speed_hz, x.delay_us, int(x.cs_change), x.word_delay_us, x.flags))
        out.append(x.tx)
    return b"".join(out)


def decode_spi(payload: bytes, bufsiz: int = SPI_BUFSIZ) -> tuple[int, list[SpiWireXfer]]:
    """(mode, transfers) of an OP_SPI request. As spidev: EMSGSIZE when what has a tx (rx)
    buffer exceeds bufsiz (flags 0, an older shim: the transfer counts both ways); EINVAL
    for a message without transfers (the SPI core's empty message); EPROTO if truncated."""
    if len(payload) < SPI_HEAD.size:
        raise WireError(errno.EPROTO, "SPI payload too short")
    n, _, mode = SPI_HEAD.unpack_from(payload, 0)
    if n == 0:
        raise WireError(errno.EINVAL, "an SPI message without transfers")
    off, xfers, tx_total, rx_total = SPI_HEAD.size, [], 0, 0
    for _ in range(n):
        if len(payload) < off + SPI_XFER.size:
            raise WireError(errno.EPROTO, "truncated SPI transfer header")
        length, speed, delay, cs_change, word_delay, flags = SPI_XFER.unpack_from(payload, off)
        off += SPI_XFER.size
        both = not flags & (SPI_TX | SPI_RX)
        tx_total += length if both or flags & SPI_TX else 0
        rx_total += length if both or flags & SPI_RX else 0
        if tx_total > bufsiz or rx_total > bufsiz:
            raise WireError(errno.EMSGSIZE, f"message over the {bufsiz}-byte buffer")
        tx = payload[off : off + length]
        if len(tx) != length:
            raise WireError(errno.EPROTO, "tx shorter than its len")
        off += length
        xfers.append(SpiWireXfer(bytes(tx), speed, delay, bool(cs_change), word_delay, flags))
    return mode, xfers


def decode_set(payload: bytes) -> tuple[int, int]:
    """(mode, max_speed_hz) of an OP_SET; EINVAL as spidev for a speed of 0 or unknown mode bits."""
    if len(payload) < SET_BODY.size:
        raise WireError(errno.EPROTO, "SET payload too short")
    mode, speed = SET_BODY.unpack_from(payload, 0)
    if speed == 0 or mode & ~SPI_MODE_BITS:
        raise WireError(errno.EINVAL, "a speed of 0 Hz or unknown mode bits")
    return mode, speed


def decode_line(op: int, payload: bytes) -> tuple[int, str, tuple[int, int, int] | None]:
    """(pid, pty path, (c_cflag, ispeed, ospeed) for LINE / None for RELEASE); EPROTO if short."""
    head = LINE_HEAD if op == OP_LINE else RELEASE_HEAD
    if len(payload) < head.size:
        raise WireError(errno.EPROTO, "LINE / RELEASE payload too short")
    fields = head.unpack_from(payload, 0)
    path = payload[head.size :].decode("utf-8", "replace")
    if op == OP_LINE:
        pid, cflag, ispeed, ospeed = fields[:4]
        return pid, path, (cflag, ispeed, ospeed)
    return fields[0], path, None


@dataclass(frozen=True)
class SerialWrite:
    """What a program wrote on a served pty (OP_WRITE): its pid, the pty path, the
    CLOCK_MONOTONIC time of the write() call and the bytes."""

    pid: int
    path: str
    t_mono_ns: int
    data: bytes


def encode_write(pid: int, path: str, t_mono_ns: int, data: bytes) -> bytes:
    raw = path.encode()
    return WRITE_HEAD.pack(pid, len(raw), 0, t_mono_ns) + raw + data


def decode_write(payload: bytes) -> SerialWrite:
    """An OP_WRITE payload; EPROTO when short (the path longer than what follows the head),
    EMSGSIZE for more than WRITE_MAX bytes of data, EINVAL for none."""
    if len(payload) < WRITE_HEAD.size:
        raise WireError(errno.EPROTO, "WRITE payload too short")
    pid, path_len, _, t_ns = WRITE_HEAD.unpack_from(payload, 0)
    end = WRITE_HEAD.size + path_len
    if len(payload) < end:
        raise WireError(errno.EPROTO, "WRITE path longer than the payload")
    data = payload[end:]
    if not data:
        raise WireError(errno.EINVAL, "WRITE without data")
    if len(data) > WRITE_MAX:
        raise WireError(errno.EMSGSIZE, f"WRITE of {len(data)} bytes (at most {WRITE_MAX})")
    return SerialWrite(pid, payload[WRITE_HEAD.size : end].decode("utf-8", "replace"), t_ns, bytes(data))
