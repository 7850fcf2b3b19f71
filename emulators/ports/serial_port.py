"""`SerialEndpoint`: a serial model (or bus) + its `SerialLine` + a clock + the trace.

The one adapter every serial transport uses (the real pty bridge in real time, the
pyserial ``sonarhil://`` URL in virtual time). A transport tells the endpoint the host's
settings (`set_host`), hands it what the host wrote (`host_write`) and receives what the
host's UART reads through ``host_sink`` (default: the endpoint's own ``host_rx`` buffer).
The endpoint keeps one clock callback armed at the next deadline of the line or the model,
so automatic send-backs and paced replies happen on time in either clock.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from emulators.buses.serial_line import HostInput, SerialLine
from emulators.clock import Clock, Handle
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
        self.host_rx = bytearray()
        self.host_sink: HostSink | None = None
        self.lock = threading.RLock()
        self.data_ready = threading.Condition(self.lock)
        self._handle: Handle | None = None
        self._armed_at: int | None = None
        self._model_t_ns = -(1 << 62)  # the latest time given to the model (receive, poll)
        self.late_stamps = 0
        self.closed = False

    @property
    def device_line(self) -> LineConfig:
        return self.line.device

    # --- host side -----------------------------------------------------------------------
    def set_host(self, config: LineConfig, host_input: HostInput | None = None, source: str | None = None) -> bool:
        with self.lock:
            now = self.clock.now_ns()
            self._service_at(now)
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
            self._service_at(now)
            end = self.line.host_write(now, bytes(data))
            self._arm()
            return end

    def host_break(self, duration_ns: int) -> int:
        with self.lock:
            now = self.clock.now_ns()
            self._service_at(now)
            end = self.line.host_break(now, duration_ns)
            self._arm()
            return end

    def take_host_rx(self, n: int | None = None) -> bytes:
        with self.lock:
            n = len(self.host_rx) if n is None else min(n, len(self.host_rx))
            out = bytes(self.host_rx[:n])
            del self.host_rx[:n]
            return out

    def clear_host_rx(self) -> None:
        with self.lock:
            self.host_rx.clear()

    def note(self, kind: str, **fields: Any) -> None:
        if self.trace is not None:
            self.trace.emit(self.clock.now_ns(), self.name, kind, **fields)

    # --- the engine ----------------------------------------------------------------------
    def _deliver_host(self, t_ns: int, data: bytes) -> None:
        if self.host_sink is not None:
            self.host_sink(t_ns, data)
        else:
            self.host_rx.extend(data)
            self.data_ready.notify_all()

    def _handle_outputs(self, now: int, emits: list[Emit]) -> None:
        """What one call into the model made: its notes go to the trace, then its bytes on the line."""
        for note in self.model.take_notes():
            if self.trace is not None:
                self.trace.emit(note.t_ns, self.name, note.kind, **note.fields)
        for out in emits:
            driver = getattr(out, "driver", self.name)
            self.line.device_write(max(out.t_ns, now), out.data, driver=driver)

    def _service_at(self, now: int) -> None:
        """Bring line and model up to ``now`` (exclusive for the line's sampling)."""
        for _ in range(10_000):
            to_device, to_host = self.line.poll(now)
            for item in to_device:
                self._model_t_ns = max(self._model_t_ns, item.t_ns)
                self._handle_outputs(now, self.model.receive(item.t_ns, bytes([item.value])))
            deadline = self.model.next_deadline()
            if deadline is not None and deadline < now:
                self._model_t_ns = max(self._model_t_ns, deadline)
                self._handle_outputs(now, self.model.poll(deadline))
            for t, data in to_host:
                self._deliver_host(t, data)
            if not to_device and not to_host and (deadline is None or deadline >= now):
                return
        raise RuntimeError(f"serial endpoint {self.name}: model keeps producing output at one instant")

    def _tick(self) -> None:
        with self.lock:
            self._handle = None
            self._armed_at = None
            if self.closed:
                return
            now = self.clock.now_ns()
            self._service_at(now + 1)
            self._arm()

    def _arm(self) -> None:
        cands = [self.line.next_deadline(), self.model.next_deadline()]
        due = [c for c in cands if c is not None]
        if not due or self.closed:
            return
        at = min(due)
        if self._armed_at is not None and self._armed_at <= at:
            return
        if self._handle is not None:
            self.clock.cancel(self._handle)
        self._armed_at = at
        self._handle = self.clock.call_at(at, self._tick)

    def service(self) -> None:
        """Bring everything up to the clock's present (transports call this before reading)."""
        with self.lock:
            self._service_at(self.clock.now_ns() + 1)
            self._arm()

    def close(self) -> None:
        with self.lock:
            self.closed = True
            if self._handle is not None:
                self.clock.cancel(self._handle)
                self._handle = None

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "line": self.line.device.describe(), **self.description}
