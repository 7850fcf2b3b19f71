"""The fault kinds the fuzz campaign draws (docs/faults.md): truncate, noise, reopen, reset on
serial; drop, duplicate, truncate, reset on I2C; every SPI fault; and the `FaultSchedule` type
(JSON and TOML round trips, deterministic application, rate 0 transparent).

Reference models are written here (an echoing serial device, test_faults.py's I2C register file, an SPI
device that answers each MOSI byte inverted), so expected outputs come from the test.
"""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from emulators.buses.i2c import I2CBus, I2CMsg
from emulators.clock import VirtualClock
from emulators.devices.adns3080 import ADNS3080
from emulators.devices.cmps03 import CMPS03
from emulators.devices.model import Emit
from emulators.devices.sources import FixedTarget
from emulators.devices.srf02 import SRF02I2C, SRF02Serial
from emulators.devices.tic import TicController, TicI2C
from emulators.faults import (
    ALL_FAULTS,
    I2C_FAULTS,
    SERIAL_FAULTS,
    SPI_FAULTS,
    FaultPlan,
    FaultPlanError,
    FaultSchedule,
    FaultyI2C,
    FaultySerial,
    FaultySpi,
    Scheduled,
    plans_from_toml,
)
from emulators.power_cycle import power_cycle
from emulators.rig import build_rig
from protocol import srf02 as p
from protocol import tic as tic_p
from test_faults import Registers  # the I2C register file reference model

MS = 1_000_000


class Echo:
    """Answers every received byte b with (b, b ^ 0xff, b ^ 0x0f) 1 ms later."""

    def __init__(self) -> None:
        self.pending: list[tuple[int, bytes]] = []
        self.received = bytearray()

    def receive(self, t_ns, data):
        self.received += data
        self.pending += [(t_ns + MS, bytes((b, b ^ 0xFF, b ^ 0x0F))) for b in data]
        return self.poll(t_ns)

    def poll(self, t_ns):
        due = [x for x in self.pending if x[0] <= t_ns]
        self.pending = [x for x in self.pending if x[0] > t_ns]
        return [Emit(t, d) for t, d in due]

    def next_deadline(self):
        return min((t for t, _ in self.pending), default=None)

    def take_notes(self):
        return []


class Inverter:
    """An SPI device: MISO is each MOSI byte inverted, counted."""

    def __init__(self) -> None:
        self.seen = bytearray()

    def select(self, t_ns):
        pass

    def deselect(self, t_ns):
        pass

    def transfer(self, t_ns, tx, byte_ns):
        self.seen += tx
        return bytes(b ^ 0xFF for b in tx)

    def take_notes(self):
        return []


def _serial(plan, inner=None):
    inner = inner or Echo()
    return inner, FaultySerial(inner, plan, "srf02")


def _replies(faulty, t_ns, data):
    out = faulty.receive(t_ns, data)
    out += faulty.poll(t_ns + 2 * MS)
    return b"".join(e.data for e in out)


# --- serial ---------------------------------------------------------------------------------


def test_truncate_cuts_the_chosen_reply_to_keep_bytes():
    _, f = _serial({"schedule": [{"fault": "truncate", "at": 2, "keep": 1}]})
    assert _replies(f, 0, b"\x10") == bytes((0x10, 0xEF, 0x1F))  # reply 1 whole
    assert _replies(f, 10 * MS, b"\x20") == b"\x20"  # reply 2: one byte of three
    (note,) = [n for n in f.take_notes() if n.kind == "fault"]
    assert note.fields["fault"] == "truncate" and note.fields["keep"] == 1 and note.fields["reply"] == "20df2f"


def test_truncate_never_sends_the_whole_reply():
    _, f = _serial({"truncate": 1.0, "seed": 3})
    for i in range(20):
        assert len(_replies(f, i * 10 * MS, b"\x01")) < 3


def test_noise_garbles_the_received_byte_and_says_what_the_device_got():
    inner, f = _serial({"schedule": [{"fault": "noise", "at": 2}], "seed": 1})
    f.receive(0, b"\x11")
    f.receive(MS, b"\x22")
    f.receive(2 * MS, b"\x33")
    (note,) = [n for n in f.take_notes() if n.kind == "fault"]
    assert note.fields["value"] == 0x22 and note.fields["got"] != 0x22
    assert bytes(inner.received) == bytes((0x11, note.fields["got"], 0x33))


def test_reopen_kills_the_line_both_ways_for_reopen_ms():
    inner, f = _serial({"schedule": [{"fault": "reopen", "at": 2}], "reopen_ms": 20})
    assert _replies(f, 0, b"\x01") == bytes((1, 0xFE, 0x0E))
    assert _replies(f, 10 * MS, b"\x02") == b""  # the byte that met the reopen is lost
    assert _replies(f, 29 * MS, b"\x03") == b""  # still closed at 29.999 ms
    assert _replies(f, 30 * MS, b"\x04") == bytes((4, 0xFB, 0x0B))  # open again at 10 + 20 ms
    assert bytes(inner.received) == b"\x01\x04"


def test_reopen_loses_a_reply_due_while_closed():
    inner, f = _serial({"schedule": [{"fault": "reopen", "at": 2}], "reopen_ms": 20})
    f.receive(0, b"\x01")  # its reply is due at 1 ms
    f.receive(MS // 2, b"\x02")  # the port closes at 0.5 ms
    assert f.poll(2 * MS) == []


def test_reset_puts_a_ranging_srf02_back_to_power_up_mid_command():
    """docs/devices/srf02.md SRF02-RES-1 (0: no echo), SRF02-TUNE-1 (auto-tune starts over)."""
    model = SRF02Serial(0, FixedTarget(120.0))
    f = FaultySerial(model, {"schedule": [{"fault": "reset", "at": 6}]}, "srf02")
    for i, b in enumerate(p.encode_command(0, p.REAL_RANGE_CM)):
        f.receive(i * MS, bytes((b,)))
    f.poll(80 * MS)
    got = b"".join(e.data for e in f.receive(80 * MS, b"\x00") + f.receive(81 * MS, bytes((p.GET_RANGE,))))
    got += b"".join(e.data for e in f.poll(90 * MS))
    assert got == b"\x00\x78"  # the ranging before the glitch: 120 cm
    f.receive(100 * MS, b"\x00")
    f.receive(101 * MS, bytes((p.REAL_RANGE_CM,)))  # the 6th byte: the glitch hits, the command is lost
    assert not model.core.busy(102 * MS)
    assert model.core._pings == 0 and model.core.last_value() == 0
    assert [n.fields["fault"] for n in f.take_notes() if n.kind == "fault"] == ["reset"]


# --- I2C ------------------------------------------------------------------------------------


def _i2c(plan):
    inner = Registers()
    bus = I2CBus()
    f = FaultyI2C(inner, plan, "dev")
    bus.attach(0x20, f)
    return inner, f, bus


def test_i2c_drop_loses_an_acknowledged_write():
    inner, f, bus = _i2c({"schedule": [{"fault": "drop", "at": 2}]})
    bus.transfer(0, [I2CMsg(0x20, data=b"\x10\xaa")])
    bus.transfer(0, [I2CMsg(0x20, data=b"\x11\xbb")])  # acknowledged, lost
    assert inner.regs[0x10] == 0xAA and inner.regs[0x11] == 0x11
    assert f.injected == 1


def test_i2c_duplicate_repeats_the_byte_before_and_truncate_releases_sda():
    inner, f, bus = _i2c({"schedule": [{"fault": "duplicate", "at": 2}, {"fault": "truncate", "at": 2, "keep": 2}]})
    assert bus.transfer(0, [I2CMsg(0x20, data=b"\x40"), I2CMsg(0x20, read=True, length=4)]) == [b"\x40\x41\x41\x43"]
    assert bus.transfer(0, [I2CMsg(0x20, data=b"\x50"), I2CMsg(0x20, read=True, length=4)]) == [b"\x50\x51\xff\xff"]


def test_i2c_reset_at_the_read_phase_loses_the_pointer_mid_transaction():
    """A CMPS03 glitched between the register write and the read answers from register 0."""
    compass = CMPS03()
    bus = I2CBus()
    bus.attach(0x60, FaultyI2C(compass, {"schedule": [{"fault": "reset", "at": 2}]}, "cmps03"))
    (data,) = bus.transfer(0, [I2CMsg(0x60, data=b"\x01"), I2CMsg(0x60, read=True, length=1)])
    (rev,) = bus.transfer(MS, [I2CMsg(0x60, data=b"\x00"), I2CMsg(0x60, read=True, length=1)])
    assert data == rev  # register 0 (the revision), not register 1


def test_tic_reset_is_its_power_up():
    """docs/devices/tic.md: after a power-up reset the device-reset variable says so and the
    position is uncertain."""
    ctl = TicController()
    ctl.device_reset = tic_p.RESET_COMMAND
    power_cycle(TicI2C(ctl), 5 * MS)
    assert ctl.device_reset == tic_p.RESET_POWER_UP


def test_srf02_i2c_reset_keeps_the_address():
    dev = SRF02I2C(0xE2)
    power_cycle(dev, 0)
    assert dev.address8 == 0xE2 and dev.pointer == 0


def test_power_cycle_refuses_a_model_it_does_not_know():
    with pytest.raises(TypeError, match="Registers"):
        power_cycle(Registers(), 0)


# --- SPI ------------------------------------------------------------------------------------


def test_spi_faults_on_miso_and_lost_transfers():
    inner = Inverter()
    f = FaultySpi(
        inner,
        {
            "schedule": [
                {"fault": "drop", "at": 2},
                {"fault": "corrupt", "at": 1, "bit": 0},
                {"fault": "duplicate", "at": 2},
            ]
        },
        "adns3080",
    )
    f.select(0)
    assert f.transfer(0, b"\x10\x20\x30", 100) == b"\xee\xdf\xdf"  # bit 0 of byte 0 flipped; byte 2 repeats 1
    assert f.transfer(0, b"\x03", 100) == b"\xff"  # lost: the device never saw it
    assert bytes(inner.seen) == b"\x10\x20\x30"


def test_spi_busy_holds_miso_high_but_mosi_gets_through():
    inner = Inverter()
    f = FaultySpi(inner, {"schedule": [{"fault": "busy", "at": 1}], "busy_ms": 10}, "adns3080")
    f.select(0)
    assert f.transfer(0, b"\x00", 100) == b"\xff"
    f.select(10 * MS)
    assert f.transfer(10 * MS, b"\x00", 100) == b"\xff" and inner.seen == b"\x00\x00"  # 10 ms: over
    assert f.transfer(10 * MS, b"\x00", 100) == b"\xff"


def test_adns3080_reset_through_the_rig_target():
    rig = build_rig(VirtualClock(), None, options={"faults": {"adns3080": {"schedule": [{"fault": "reset", "at": 1}]}}})
    wrapped = rig.spi_devices["adns3080"]
    assert isinstance(wrapped, FaultySpi) and isinstance(wrapped.inner, ADNS3080)
    wrapped.inner._regs[0x0A] = 0x11  # Configuration_bits changed by a driver
    wrapped.select(MS)
    assert wrapped.inner._regs[0x0A] != 0x11 and rig.faults["adns3080"].injected == 1


def test_each_bus_refuses_faults_it_cannot_carry():
    with pytest.raises(FaultPlanError, match="nak"):
        FaultySpi(Inverter(), {"nak": 0.1})
    with pytest.raises(FaultPlanError, match="reopen"):
        FaultyI2C(Registers(), {"reopen": 0.1})
    with pytest.raises(FaultPlanError, match="keep"):
        FaultPlan.from_dict({"schedule": [{"fault": "drop", "at": 1, "keep": 1}]})


# --- rate 0 is transparent; the same schedule gives the same faults ------------------------


@given(st.lists(st.integers(0, 255), max_size=30), st.integers(0, 2**32))
def test_rate_zero_of_every_kind_is_transparent(data, seed):
    plain, faulty = Echo(), FaultySerial(Echo(), {"seed": seed, **dict.fromkeys(SERIAL_FAULTS, 0.0)})
    for i, b in enumerate(data):
        assert plain.receive(i * MS, bytes((b,))) == faulty.receive(i * MS, bytes((b,)))
    assert plain.poll(10**12) == faulty.poll(10**12)
    regs, fi2c = Registers(), FaultyI2C(Registers(), {"seed": seed, **dict.fromkeys(I2C_FAULTS, 0.0)})
    for b in data:
        regs.write(0, bytes((b,)))
        fi2c.write(0, bytes((b,)))
        assert fi2c.ack_address(0, True) and regs.read(0, 3) == fi2c.read(0, 3)
    assert fi2c.injected == 0


def schedules() -> st.SearchStrategy[FaultSchedule]:
    entry = st.builds(
        Scheduled,
        st.sampled_from(ALL_FAULTS),
        st.one_of(st.integers(1, 10**6), st.none()),
    ).map(lambda s: s if s.at is not None else Scheduled(s.fault, at_ns=17 * MS))
    plan = st.builds(
        FaultPlan,
        seed=st.integers(-(2**63), 2**63 - 1),
        rates=st.dictionaries(st.sampled_from(ALL_FAULTS), st.floats(0, 1)),
        schedule=st.lists(entry, max_size=4).map(tuple),
        reopen_ns=st.integers(1, 10**6).map(lambda ms: ms * MS),
    )
    return st.dictionaries(st.sampled_from(["srf02", "cmps03", "srf02@0xe0", "i2c@0x0e"]), plan, max_size=3).map(
        FaultSchedule
    )


@given(schedules())
def test_a_schedule_round_trips_through_json_and_bench_toml(schedule):
    assert FaultSchedule.from_json(schedule.to_json()) == FaultSchedule.from_dict(schedule.as_dict())
    assert FaultSchedule(plans_from_toml(schedule.to_toml(), "<schedule>")) == FaultSchedule.from_dict(
        schedule.as_dict()
    )
    assert FaultSchedule.from_dict(schedule.as_dict()).as_dict() == schedule.as_dict()


def test_schedule_describe_reads_as_a_sentence():
    s = FaultSchedule.from_dict(
        {"srf02": {"schedule": [{"fault": "duplicate", "at": 3}, {"fault": "truncate", "at": 1, "keep": 0}]}}
    )
    assert s.describe() == "srf02: duplicate at #3, truncate at #1 keep 0"
    assert FaultSchedule().describe() == "no faults"


@given(st.lists(st.integers(0, 255), min_size=1, max_size=20), st.integers(0, 99))
def test_the_same_schedule_gives_the_same_faults(data, seed):
    table = {"seed": seed, **dict.fromkeys(("truncate", "noise", "reopen", "drop"), 0.2)}

    def run():
        f = FaultySerial(Echo(), table)
        out = [f.receive(i * 3 * MS, bytes((b,))) for i, b in enumerate(data)] + [f.poll(10**12)]
        return out, [n.fields for n in f.take_notes()]

    assert run() == run()


@pytest.mark.parametrize("kinds", [SERIAL_FAULTS, I2C_FAULTS, SPI_FAULTS])
def test_every_kind_is_a_key_of_a_plan_file(kinds):
    plan = FaultPlan.from_dict({k: 0.1 for k in kinds})
    assert set(plan.rates) == set(kinds)
