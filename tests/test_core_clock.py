"""VirtualClock: a deterministic discrete-event scheduler."""

from hypothesis import given
from hypothesis import strategies as st

from emulators.clock import VirtualClock


@given(st.lists(st.integers(min_value=0, max_value=10_000), max_size=40))
def test_callbacks_run_in_time_then_scheduling_order(times):
    clock = VirtualClock()
    ran = []
    for i, t in enumerate(times):
        clock.call_at(t, lambda i=i, t=t: ran.append((t, i, clock.now_ns())))
    clock.run_until_idle()
    assert [(t, i) for t, i, _ in ran] == sorted((t, i) for i, t in enumerate(times))
    assert all(now == t for t, _, now in ran)  # each runs at its own instant


@given(st.lists(st.integers(min_value=0, max_value=1000), min_size=1, max_size=20), st.data())
def test_cancelled_callbacks_never_run(times, data):
    clock = VirtualClock()
    ran = []
    handles = [clock.call_at(t, lambda i=i: ran.append(i)) for i, t in enumerate(times)]
    cancelled = data.draw(st.sets(st.integers(0, len(times) - 1)))
    for i in cancelled:
        clock.cancel(handles[i])
    clock.run_until_idle()
    assert sorted(ran) == sorted(set(range(len(times))) - cancelled)


@given(
    st.lists(st.integers(min_value=0, max_value=200), max_size=12),
    st.lists(st.integers(min_value=-3, max_value=60), min_size=1, max_size=12),
    st.data(),
)
def test_sleeps_run_exactly_the_due_uncancelled_events_at_their_instants(times, sleeps, data):
    # the reference: an event runs in the first sleep whose end is at or after its time
    clock = VirtualClock()
    ran = []
    handles = [clock.call_at(t, lambda i=i: ran.append((i, clock.now_ns()))) for i, t in enumerate(times)]
    cancelled = data.draw(st.sets(st.integers(0, len(times) - 1))) if times else set()
    for i in cancelled:
        clock.cancel(handles[i])
    now = 0
    for dt in sleeps:
        now += max(0, dt)
        clock.sleep_ns(dt)
        assert clock.now_ns() == now
        due = sorted((t, i) for i, t in enumerate(times) if t <= now and i not in cancelled)
        assert ran == [(i, t) for t, i in due]


def test_sleep_advances_exactly_and_runs_due_events():
    clock = VirtualClock()
    seen = []
    clock.call_at(5, lambda: seen.append(clock.now_ns()))
    clock.call_at(11, lambda: seen.append(clock.now_ns()))
    clock.sleep_ns(10)
    assert clock.now_ns() == 10 and seen == [5]
    clock.sleep_ns(1)
    assert clock.now_ns() == 11 and seen == [5, 11]


def test_advance_until_stops_at_the_satisfying_event():
    clock = VirtualClock()
    box = []
    clock.call_at(300, lambda: box.append(1))
    clock.call_at(900, lambda: box.append(2))
    assert clock.advance_until(lambda: bool(box), deadline_ns=1000)
    assert clock.now_ns() == 300  # a read returns when its data arrived, not at timeout


def test_advance_until_times_out_at_deadline():
    clock = VirtualClock()
    clock.call_at(2000, lambda: None)
    assert not clock.advance_until(lambda: False, deadline_ns=1000)
    assert clock.now_ns() == 1000


def test_callbacks_may_schedule_more_work_now():
    clock = VirtualClock()
    seen = []

    def first():
        clock.call_at(clock.now_ns(), lambda: seen.append(("second", clock.now_ns())))
        seen.append(("first", clock.now_ns()))

    clock.call_at(7, first)
    clock.run_until_idle()
    assert seen == [("first", 7), ("second", 7)]


def test_time_cannot_go_back():
    clock = VirtualClock(start_ns=100)
    try:
        clock.advance_to(50)
    except ValueError as exc:
        assert "back" in str(exc)
    else:
        raise AssertionError("advance_to into the past must fail")


def test_run_until_idle_respects_limit_for_self_rescheduling_work():
    clock = VirtualClock()
    ticks = []

    def tick():
        ticks.append(clock.now_ns())
        clock.call_later(10, tick)

    clock.call_at(0, tick)
    clock.run_until_idle(limit_ns=35)
    assert ticks == [0, 10, 20, 30]


def test_real_clock_survives_a_failing_callback_and_close_waits_for_a_running_one(capsys):
    """No sleeps: events order the threads. The slow callback starts, then waits (on the clock's
    own condition, which close() notifies) until close() has been called; close() must still
    wait for it to end before returning."""
    import threading

    from emulators.clock import RealClock

    clock = RealClock()
    later, started = threading.Event(), threading.Event()
    order = []

    def boom():
        raise RuntimeError("a model bug")

    def slow():
        started.set()
        with clock._cond:  # close() sets _closed and notifies under this condition, then joins
            assert clock._cond.wait_for(lambda: clock._closed, timeout=10), "close() was never called"
        order.append("callback ended")

    clock.call_later(0, boom)
    clock.call_later(1_000_000, later.set)
    assert later.wait(10), "a callback after a failing one never ran"
    assert "a model bug" in capsys.readouterr().err  # reported, not swallowed
    clock.call_later(0, slow)
    assert started.wait(10), "the slow callback never started"
    clock.close()
    order.append("close returned")
    assert order == ["callback ended", "close returned"]  # close() returned only after the callback ended
