"""`SerialEndpoint`: a serial model (or bus) + its `SerialLine` + a clock + the trace.

The one adapter every serial transport uses (the real pty bridge in real time, the
pyserial ``sonarhil://`` URL in virtual time). A transport tells the endpoint the host's
settings (`set_host`), hands it what the host wrote (`host_write`) and receives what the
host's UART reads through ``host_sink`` (default: the endpoint's own ``host_rx`` buffer).
The endpoint keeps one clock callback armed at the next deadline of the line or the model,
so automatic send-backs and paced replies happen on time in either clock.

Lazy arrivals (virtual time, the line's fast path, no ``host_sink``): a device byte's arrival
at the host decides nothing for the line or the model, so the clock is not woken for it.
The bytes are handed over when the host looks (``host_rx``, `take_host_rx`, `service`, a
transport's read that goes straight to `host_ready_ns`), filtered by the clock's present,
as the wake-up at each arrival would have delivered them. Where such a wake-up, or the
bit-level line's wake-up at a frame's end (which the fast line never schedules), would also
have decided a device-side character (it polls one ns past its own time), the callback is
armed there instead, so the model gets every byte at the same instant as before. The
left-out wake-ups still count where the exact path's would act: a host action at one of them
comes after it (`_host_acts`), a frame end the host looked at 1 ns before stays a wake-up
(`service`), and each says when the exact path would have armed it (`_skipped_as_of`), so a
callback at its instant runs after it where it would have
(tests/test_speed_review_frame_ends.py).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from emulators.buses.serial_line import HostInput, SerialLine
from emulators.clock import Clock, Handle, VirtualClock
from emulators.devices.model import Emit, SerialModel
from emulators.trace import Trace
from protocol.uart import LineConfig

HostSink = Callable[[int, bytes], None]


class SerialEndpoint:
    def __init__(
        self,
        name: str,
        model: SerialModel,
        line: SerialLine,
        clock: Clock,
        trace: Trace | None = None,
        *,
        description: dict[str, Any] | None = None,
    ) -> None:
        self.name = name
        self.model = model
        self.line = line
        self.clock = clock
        self.trace = trace if trace is not None else line.trace
        line.trace = self.trace
        line.port = name
        self.description = dict(description or {})
        self._host_rx = bytearray()
        self._host_sink: HostSink | None = None
        self._virtual = isinstance(clock, VirtualClock)
        self.lock = threading.RLock()
        self.data_ready = threading.Condition(self.lock)
        self._handle: Handle | None = None
        self._armed_at: int | None = None
        self._as_of: int | None = None  # the instant the armed callback counts as scheduled at (`_arm`)
        self._model_t_ns = -(1 << 62)  # the latest time given to the model (receive, poll)
        # a left-out wake-up (a frame's end, an arrival) that the host's look one ns before
        # passed (`service`), where the bit-level line's port still has its wake-up armed
        self._stale_ns: int | None = None
        self.late_stamps = 0
        self.closed = False
        self._tick_ns = -(1 << 62)  # the port's last own wake-up (`_skipped_as_of`)
        self._tick_seq = -1  # the clock's last sequence number after it had armed then
        if isinstance(clock, VirtualClock):
            clock.add_skipped_wakeups(self._skipped_wakeups, self._skipped_as_of)

    @property
    def device_line(self) -> LineConfig:
        return self.line.device

    @property
    def host_sink(self) -> HostSink | None:
        return self._host_sink

    @host_sink.setter
    def host_sink(self, sink: HostSink | None) -> None:
        with self.lock:
            self._catch_up()  # bytes already arrived go where they went so far
            pending = self.lazy and bool(self.line.host_arrivals())
            self._host_sink = sink
            if pending:  # those still on the wire now need their wake-ups (nothing else is armed anew)
                self._arm(arrivals=True)

    def _skipped_wakeups(self, after_ns: int, before_ns: int) -> list[int]:
        """The bit-level line's wake-ups strictly between the two instants that the fast line
        may not schedule (`VirtualClock.add_skipped_wakeups`)."""
        if self.closed or not self.line.fast:
            return []
        skipped = self.line.wakeups_between_ns(after_ns, before_ns)
        stale = self._stale_ns
        if stale is not None and after_ns < stale < before_ns:
            skipped.append(stale)
        return skipped

    def _skipped_as_of(self, t_ns: int) -> tuple[int, int] | None:
        """When the bit-level line's port would have armed a wake-up at ``t_ns`` that the fast
        line leaves out (`VirtualClock.add_skipped_wakeups`): at its wake-up before, its own
        (then after what was scheduled by then) or a left-out one (then after the callbacks run
        at that instant, before whatever the host did there after); None: none at ``t_ns``."""
        if t_ns not in self._skipped_wakeups(t_ns - 1, t_ns + 1):
            return None
        gone = self.line.tx.gone_end  # a frame end already off the wire (a wake-up left out too)
        left_out = max([*self._skipped_wakeups(self._tick_ns, t_ns), gone if gone < t_ns else self._tick_ns])
        if left_out > self._tick_ns:  # after the callbacks run there, before what the host did after
            return left_out, self.clock.issued_after_callbacks_at(left_out)  # type: ignore[attr-defined]
        return self._tick_ns, self._tick_seq

    @property
    def lazy(self) -> bool:
        """Arrivals at the host are handed over when the host looks (see the module's doc)."""
        return self._virtual and self._host_sink is None and self.line.fast

    @property
    def host_rx(self) -> bytearray:
        """What the host's UART has received and not yet read, as of the clock's present."""
        with self.lock:
            self._catch_up()
            return self._host_rx

    def host_ready_ns(self, size: int) -> int | None:
        """When ``size`` bytes will be readable, from what is on the wire now (the clock's
        present if they already are); None when not known yet (fewer on the wire, or the host
        side is bit-level and a callback delivers them)."""
        with self.lock:
            need = size - len(self._host_rx)
            if need <= 0:
                return self.clock.now_ns()
            if len(self.line.tx.frames) < need or not self.lazy:
                return None
            arrivals = self.line.host_arrivals()
            if arrivals is None or len(arrivals) < need:
                return None
            return arrivals[need - 1] + 1  # where the wake-up at that arrival would have been

    def _catch_up(self) -> None:
        """Hand over the arrivals a wake-up at each (stop sample + 1) would have delivered by now."""
        if self.lazy:
            arrived = self.line.take_host_before(self.clock.now_ns())
            if arrived:
                self._deliver_all(arrived)

    # --- host side -----------------------------------------------------------------------
    def _host_acts(self, now: int) -> None:
        """Bring line and model up to a host action at ``now`` (a write, a break, new settings).
        Where the bit-level line's port wakes at ``now`` and the fast one does not (a frame's
        end; a lazy arrival), that wake-up has run before the action (which then polls to
        ``now + 1`` as it did) when the host got to ``now`` by running the clock, or acts in a
        callback scheduled after that wake-up was armed (`VirtualClock.running_as_of`)."""
        horizon = now
        if isinstance(self.clock, VirtualClock) and self._left_out_at(now, self.lazy):
            running = self.clock.running_as_of()
            armed = self._skipped_as_of(now)
            if running is None or (armed is not None and armed < running):
                horizon = now + 1
        self._service_at(horizon)

    def _left_out_at(self, t_ns: int, lazy: bool) -> bool:
        """Whether the bit-level line's port wakes at ``t_ns`` and this fast one does not (a
        frame's end, one the host's look took off the wire, or with ``lazy`` an arrival)."""
        return self.line.fast and (self.line.skipped_wakeup_at(t_ns, lazy) or t_ns == self._stale_ns)

    def set_host(self, config: LineConfig, host_input: HostInput | None = None, source: str | None = None) -> bool:
        with self.lock:
            now = self.clock.now_ns()
            self._host_acts(now)
            if self.lazy and self.line.host_arrivals():  # new settings may hand the bytes on the wire
                # to the bit model: wake where the bit-level line would next (an arrival or a frame's end)
                self._arm(arrivals=True, ends=True)
            return self.line.set_host(now, config, host_input, source)

    def host_write(self, data: bytes, t_ns: int | None = None) -> int:
        """The host wrote ``data`` (now, or at ``t_ns``); returns when the wire is done with it.

        A ``t_ns`` in the past (a host-stamped write that arrived late) is taken as it is,
        unless the model has already been given a later time (an input or a deadline): then
        at that time, so the model's time never runs backwards (``late_stamps`` counts them)."""
        with self.lock:
            if t_ns is None:
                now = self.clock.now_ns()
            else:
                now = max(int(t_ns), self._model_t_ns)
                self.late_stamps += now != t_ns
            self._host_acts(now)
            end = self.line.host_write(now, bytes(data))
            self._arm()
            return end

    def host_break(self, duration_ns: int) -> int:
        with self.lock:
            now = self.clock.now_ns()
            self._host_acts(now)
            end = self.line.host_break(now, duration_ns)
            self._arm()
            return end

    def take_host_rx(self, n: int | None = None) -> bytes:
        with self.lock:
            self._catch_up()
            buf = self._host_rx
            n = len(buf) if n is None else min(n, len(buf))
            out = bytes(buf[:n])
            del buf[:n]
            return out

    def clear_host_rx(self) -> None:
        with self.lock:
            self._catch_up()
            self._host_rx.clear()

    def note(self, kind: str, **fields: Any) -> None:
        if self.trace is not None:
            self.trace.emit(self.clock.now_ns(), self.name, kind, **fields)

    # --- the engine ----------------------------------------------------------------------
    def _deliver_all(self, items: list[tuple[int, bytes]]) -> None:
        """What the host's UART received, (t_ns, bytes) in time order: to the ``host_sink``
        one by one, else into the buffer at once."""
        if self._host_sink is not None:
            for t, data in items:
                self._host_sink(t, data)
        else:
            self._host_rx += b"".join([data for _, data in items])
            self.data_ready.notify_all()

    def _handle_outputs(self, now: int, emits: list[Emit]) -> None:
        """What one call into the model made: its notes go to the trace, then its bytes on the line."""
        for note in self.model.take_notes():
            if self.trace is not None:
                self.trace.emit(note.t_ns, self.name, note.kind, **note.fields)
        for out in emits:
            driver = getattr(out, "driver", self.name)
            self.line.device_write(max(out.t_ns, now), out.data, driver=driver)
        if emits and isinstance(self.clock, VirtualClock):  # the bit-level port arms the reply's first wake-up now
            self._tick_ns = max(self._tick_ns, self.clock.now_ns())
            self._tick_seq = self.clock.issued_seq()

    def _service_at(self, now: int) -> None:
        """Bring line and model up to ``now`` (exclusive for the line's sampling).

        The line is polled once: what the model sends in reply starts at ``now`` or later,
        so a second poll before ``now`` would find nothing; the model's deadlines before
        ``now`` are then served one by one, in the order a poll-until-quiet loop serves them."""
        to_device, to_host = self.line.poll(now)
        model = self.model
        for _ in range(10_000):
            for item in to_device:
                if item.t_ns > self._model_t_ns:
                    self._model_t_ns = item.t_ns
                self._handle_outputs(now, model.receive(item.t_ns, bytes((item.value,))))
            deadline = model.next_deadline()
            due = deadline is not None and deadline < now
            if deadline is not None and due:
                self._model_t_ns = max(self._model_t_ns, deadline)
                self._handle_outputs(now, model.poll(deadline))
            if to_host:
                self._deliver_all(to_host)
            if not to_device and not to_host and not due:
                return
            to_device = to_host = ()  # type: ignore[assignment]
        raise RuntimeError(f"serial endpoint {self.name}: model keeps producing output at one instant")

    def _tick(self) -> None:
        with self.lock:
            self._handle = None
            self._armed_at = None
            if self.closed:
                return
            now = self._tick_ns = self.clock.now_ns()
            self._service_at(now + 1)
            self._arm()
            if isinstance(self.clock, VirtualClock):
                self._tick_seq = self.clock.issued_seq()

    def _arm(self, arrivals: bool = False, ends: bool = False) -> None:
        """Keep one callback armed at the earliest deadline (``arrivals``: the host's arrivals
        count too, even when lazy; ``ends``: the frames' ends too, which the fast line skips)."""
        if self.closed:
            return
        lazy = self.lazy and not arrivals
        line_at = self.line.next_deadline(not lazy)
        if ends and (end := self.line.next_wire_event_ns()) is not None and (line_at is None or end < line_at):
            line_at = end
        model_at = self.model.next_deadline()
        if line_at is None:
            if model_at is None:
                return
            at = model_at
        else:
            at = line_at if model_at is None or line_at <= model_at else model_at
            if at == line_at and self._left_out_at(at - 1, lazy):
                at -= 1  # the bit-level line's wake-up there (an arrival, a frame's end) polls to `at`: it decides this
        as_of = max(self._skipped_wakeups(self.clock.now_ns(), at), default=None) if self._virtual else None
        if self._armed_at is not None and self._armed_at <= at:
            later = self._armed_at == at and as_of is not None and (self._as_of is None or as_of > self._as_of)
            if not later:  # else the exact path would have armed it again at a wake-up skipped here
                return
        if self._handle is not None:
            self.clock.cancel(self._handle)
        self._armed_at, self._as_of = at, as_of
        if as_of is None:
            self._handle = self.clock.call_at(at, self._tick)
        else:  # armed as the skipped wake-up before it would have (ties with other ports' callbacks)
            self._handle = self.clock.call_at(at, self._tick, as_of)  # type: ignore[call-arg]

    def service(self) -> None:
        """Bring everything up to the clock's present (transports call this before reading).

        It polls to now + 1, past a frame end or an arrival due then; the bit-level line's
        port has its wake-up armed there all the same (nothing else can come first), which
        wakes, polls to now + 2 and stands as a wake-up for `run_until_idle` and
        `advance_until`: kept as ``_stale_ns`` (tests/test_speed_review_frame_ends.py)."""
        with self.lock:
            now = self.clock.now_ns()
            if self._virtual and self.line.fast and self.line.wakeups_between_ns(now, now + 2):
                self._stale_ns = now + 1
            self._service_at(now + 1)
            self._arm()

    def close(self) -> None:
        with self.lock:
            self.closed = True
            if self._handle is not None:
                self.clock.cancel(self._handle)
                self._handle = None

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "line": self.line.device.describe(), **self.description}
