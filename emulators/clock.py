"""One clock interface in integer nanoseconds, with a virtual and a real implementation.

Device models never read a clock: ports do. A port asks its clock to call it back at a
model's next deadline, and a host's sleep or blocking read moves time forward. With the
`VirtualClock` that movement is a jump (deterministic, far faster than real time); with
the `RealClock` it is the wall.
"""

from __future__ import annotations

import abc
import heapq
import itertools
import sys
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field

NS_PER_S = 1_000_000_000


@dataclass(order=True)
class Handle:
    """A scheduled callback; pass it to `Clock.cancel`."""

    t_ns: int
    seq: int
    fn: Callable[[], None] = field(compare=False)
    cancelled: bool = field(default=False, compare=False)


class Clock(abc.ABC):
    """The interface every port and host driver waits on."""

    @abc.abstractmethod
    def now_ns(self) -> int: ...

    @abc.abstractmethod
    def sleep_ns(self, dt_ns: int) -> None: ...

    @abc.abstractmethod
    def call_at(self, t_ns: int, fn: Callable[[], None]) -> Handle: ...

    def cancel(self, handle: Handle) -> None:
        handle.cancelled = True

    # conveniences shared by both clocks
    def call_later(self, dt_ns: int, fn: Callable[[], None]) -> Handle:
        return self.call_at(self.now_ns() + dt_ns, fn)


class VirtualClock(Clock):
    """Deterministic discrete-event scheduler.

    Callbacks run in (time, scheduling order). Time only moves when someone sleeps,
    advances or runs until idle; a callback may schedule further callbacks, including at
    the current instant. Not thread-safe by design: a virtual-time run is one thread.
    """

    def __init__(self, start_ns: int = 0) -> None:
        self._now = start_ns
        # (t_ns, as of, seq, handle): tuples order in C, a dataclass's generated __lt__ in Python
        self._queue: list[tuple[int, int, int, Handle]] = []
        self._seq = itertools.count()
        self._skipping: list[Callable[[int, int], list[int]]] = []
        self._skipped_as_of: list[Callable[[int], tuple[int, int] | None]] = []
        self._issued = -1  # the last sequence number handed out
        self._ran = (-(1 << 62), -1)  # (instant, last sequence number) after the latest callback run
        self._running: tuple[int, int, int] | None = None  # (t_ns, as of, seq) of the callback running now

    def now_ns(self) -> int:
        return self._now

    def add_skipped_wakeups(
        self, between: Callable[[int, int], list[int]], as_of: Callable[[int], tuple[int, int] | None] | None = None
    ) -> None:
        """Register a fast path that leaves out wake-ups the exact path schedules because they
        decide nothing (a serial reply's arrivals and frame ends: the host is handed the bytes
        when it looks). ``between(after_ns, before_ns)`` lists those strictly between the two
        instants, so `advance_until` tests its predicate and `run_until_idle` stops where the
        exact path would. ``as_of(t_ns)`` (optional) says when the exact path would have
        scheduled a left-out wake-up at ``t_ns``: (the instant, the last sequence number handed
        out before it, `issued_seq`; -1: before anything else scheduled at that instant), None:
        none there; so one at the instant of a scheduled event comes first where the exact
        path's would have (`_skipped_first`).
        `next_event_ns` names scheduled events only."""
        self._skipping.append(between)
        if as_of is not None:
            self._skipped_as_of.append(as_of)

    def _before(self, t_ns: int, nxt: int | None) -> bool:
        """Whether instant ``t_ns`` comes before the next scheduled event (at ``nxt``)."""
        if nxt is None or t_ns < nxt:
            return True
        return t_ns == nxt and bool(self._skipped_as_of) and self._skipped_first(t_ns)

    def _skipped_first(self, t_ns: int) -> bool:
        """Whether a left-out wake-up at ``t_ns`` would run before the scheduled event at the
        head of the queue (also at ``t_ns``): scheduled earlier than it on the exact path."""
        head = self._queue[0][1:3]
        return any((a := as_of(t_ns)) is not None and a < head for as_of in self._skipped_as_of)

    def issued_after_callbacks_at(self, t_ns: int) -> int:
        """The last sequence number handed out by the callbacks run at instant ``t_ns`` (-1:
        none ran there): an exact wake-up a fast path left out at ``t_ns`` comes after them."""
        t, seq = self._ran
        return seq if t == t_ns else -1

    def issued_seq(self) -> int:
        """The sequence number of the callback scheduled last (ties at one instant and one
        ``as of`` run in this order)."""
        return self._issued

    def _skipped(self, after_ns: int, before_ns: int) -> list[int]:
        return [t for between in self._skipping for t in between(after_ns, before_ns)]

    def last_skipped_ns(self, before_ns: int | None = None) -> int | None:
        """The latest wake-up a fast path left out after the present (and before ``before_ns``):
        where the exact path's last wake-up for it would stand (None: none)."""
        return max(self._skipped(self._now, 1 << 63 if before_ns is None else before_ns), default=None)

    def call_at(self, t_ns: int, fn: Callable[[], None], as_of_ns: int | None = None) -> Handle:
        """Schedule ``fn`` at ``t_ns``. Callbacks due at one instant run in the order they were
        scheduled; ``as_of_ns`` (a later instant, before ``t_ns``) makes this one count as
        scheduled then: a fast path that skips a model's wake-ups arms the next as the last
        skipped one would have, so ties with other ports' callbacks break as on the exact path."""
        handle = Handle(max(int(t_ns), self._now), next(self._seq), fn)
        self._issued = handle.seq
        as_of = self._now if as_of_ns is None else max(self._now, min(int(as_of_ns), handle.t_ns))
        heapq.heappush(self._queue, (handle.t_ns, as_of, handle.seq, handle))
        return handle

    def next_event_ns(self) -> int | None:
        queue = self._queue
        while queue and queue[0][3].cancelled:
            heapq.heappop(queue)
        return queue[0][0] if queue else None

    def _run_next(self) -> None:
        """Pop the next event (`next_event_ns` has dropped cancelled ones), stand at it, run it."""
        t, as_of, seq, handle = heapq.heappop(self._queue)
        self._now = t
        outer, self._running = self._running, (t, as_of, seq)
        try:
            handle.fn()
        finally:
            self._running = outer
            self._ran = (t, self._issued)

    def running_as_of(self) -> tuple[int, int] | None:
        """When the callback running at the present instant counts as scheduled, and its
        sequence number (None: none is, or its own wait has taken the clock past its instant):
        a fast path that leaves out a wake-up at this instant tells by it whether the exact
        path's has run before."""
        running = self._running
        return running[1:] if running is not None and running[0] == self._now else None

    def advance_to(self, t_ns: int) -> None:
        """Run every callback due up to and including `t_ns`, then stand at `t_ns`, or where a
        callback's own wait (a blocking read in a `call_at` callback) has taken the clock, if
        later: virtual time never goes back."""
        if t_ns < self._now:
            raise ValueError(f"virtual time cannot go back ({t_ns} < {self._now})")
        while True:
            nxt = self.next_event_ns()
            if nxt is None or nxt > t_ns:
                break
            self._run_next()
        if t_ns > self._now:
            self._now = t_ns

    def advance_until(self, predicate: Callable[[], bool], deadline_ns: int) -> bool:
        """Run events in order until `predicate()` holds or `deadline_ns` passes.

        Returns whether the predicate held. Time stops at the event that satisfied it, so a
        blocking read returns the instant its data arrived, not at its timeout.
        """
        while not predicate():
            nxt = self.next_event_ns()
            until = deadline_ns + 1 if nxt is None or nxt > deadline_ns else nxt
            skipped = self._skipped(self._now, until) if self._skipping else None
            if skipped:  # the exact path wakes there and tests the predicate
                self._now = min(skipped)
                continue
            if nxt is None or nxt > deadline_ns:
                self._now = max(self._now, deadline_ns)
                return predicate()
            if self._skipped_as_of and nxt > self._now and self._skipped_first(nxt):
                self._now = nxt  # the exact path's wake-up there runs before that event: test first
                if predicate():
                    return True
            self._run_next()
        return True

    def advance_to_ready(self, ready_at: Callable[[], int | None], deadline_ns: int | None) -> bool:
        """Run events in order until the instant ``ready_at()`` names comes before the next
        event, then stand at that instant without waking anything for the time between.

        ``ready_at()`` says when what is waited for will hold, from what is scheduled now
        (None: not known yet; at or before the present: holds now); it is asked again after
        each event, which may bring it forward. An event at that very instant runs first,
        unless the left-out wake-up that makes it ready would have been scheduled before it.
        Stops at ``deadline_ns`` (events due then run; None: when nothing is scheduled).
        Returns whether it stood at a ready instant."""
        while True:
            t = ready_at()
            if t is not None and t <= self._now:
                return True
            nxt = self.next_event_ns()
            if t is not None and (deadline_ns is None or t <= deadline_ns) and self._before(t, nxt):
                self._now = t
                return True
            if nxt is None or (deadline_ns is not None and nxt > deadline_ns):
                if deadline_ns is not None:
                    self._now = max(self._now, deadline_ns)
                return False
            self._run_next()

    def sleep_ns(self, dt_ns: int) -> None:
        t = self._now + max(0, dt_ns if type(dt_ns) is int else int(dt_ns))
        queue = self._queue
        if not queue or queue[0][0] > t:  # nothing due (a cancelled head is later still): just stand there
            self._now = t
            return
        self.advance_to(t)

    def run_until_idle(self, limit_ns: int | None = None) -> None:
        """Run until nothing is scheduled (or until `limit_ns`, for self-rescheduling models),
        standing at the last event run, or at the last wake-up a fast path skipped
        (`add_skipped_wakeups`) if that comes later: where the exact models stop."""
        while True:
            nxt = self.next_event_ns()
            if nxt is None or (limit_ns is not None and nxt > limit_ns):
                break
            self.advance_to(nxt)
        last = self.last_skipped_ns(None if limit_ns is None else limit_ns + 1)
        if last is not None:
            self._now = last


class RealClock(Clock):
    """Monotonic wall time; callbacks run on one daemon scheduler thread.

    Used by ports that external programs reach (ptys, sockets), where the host lives in
    real time. Callbacks must be short and must not block.
    """

    def __init__(self) -> None:
        # time 0 is when the clock was made, as for a VirtualClock: models that integrate
        # from t = 0 (a mouse sensor's frames) must not replay the host's whole uptime
        self._epoch = time.monotonic_ns()
        self._queue: list[Handle] = []
        self._seq = itertools.count()
        self._cond = threading.Condition()
        self._thread: threading.Thread | None = None
        self._closed = False

    def now_ns(self) -> int:
        return time.monotonic_ns() - self._epoch

    def sleep_ns(self, dt_ns: int) -> None:
        if dt_ns > 0:
            time.sleep(dt_ns / NS_PER_S)

    def call_at(self, t_ns: int, fn: Callable[[], None]) -> Handle:
        with self._cond:
            handle = Handle(int(t_ns), next(self._seq), fn)
            heapq.heappush(self._queue, handle)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="RealClock", daemon=True)
                self._thread.start()
            self._cond.notify()
        return handle

    def on_scheduler_thread(self) -> bool:
        """Whether the caller is this clock's scheduler thread (its callbacks run there; a port's
        host-side calls may come from any other, e.g. a pty bridge's reader)."""
        thread = self._thread
        return thread is not None and thread is threading.current_thread()

    def close(self, timeout_ns: int = 5 * NS_PER_S) -> None:
        """Stop the scheduler; waits for a callback that is running to finish."""
        with self._cond:
            self._closed = True
            self._cond.notify()
            thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout_ns / NS_PER_S)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._closed:
                    while self._queue and self._queue[0].cancelled:
                        heapq.heappop(self._queue)
                    if not self._queue:
                        self._cond.wait()
                        continue
                    wait_ns = self._queue[0].t_ns - self.now_ns()
                    if wait_ns <= 0:
                        break
                    self._cond.wait(wait_ns / NS_PER_S)
                if self._closed:
                    return
                handle = heapq.heappop(self._queue)
            try:
                handle.fn()
            except Exception:  # one failing callback must not stop every port's timing
                traceback.print_exc(file=sys.stderr)
