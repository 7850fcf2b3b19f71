"""What a fuzz run's fault schedule is drawn from: the device's fault targets in a rig, the
kinds each can carry, and the Hypothesis strategy that draws a `FaultSchedule` from them.

A drawn schedule is a short list of entries, each one fault of one kind at the n-th
opportunity of its target (docs/faults.md says what an opportunity is per kind), perhaps
one background probability (a kind at 1, 3 or 10 % per opportunity, for programs that run
longer than the first opportunities), and a plan seed for the seeded choices (which bit,
how many bytes a truncated reply keeps, which opportunities a rate hits).
Counts rather than times: an external program in real time meets the same n-th reply
byte on every run, so a failing schedule replays. Hypothesis (needed only when a schedule
is drawn: the ``fuzz`` extra) shrinks a failing schedule by dropping entries (and the
rate) and moving them earlier, which is what makes the result minimal.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import msgspec

from emulators.clock import VirtualClock
from emulators.faults import ALL_FAULTS, I2C_FAULTS, SERIAL_FAULTS, SPI_FAULTS, FaultPlan, FaultSchedule, Scheduled
from emulators.rig import Rig, build_rig, rig_options

if TYPE_CHECKING:
    from hypothesis.strategies import SearchStrategy

DEVICES = ("srf02", "tic", "cmps03", "adns3080")
__all__ = ["DEVICES", "FuzzSpace", "device_targets", "schedules"]


@dataclass(frozen=True)
class FuzzSpace:
    """``targets``: fault target -> the kinds drawn for it; at most ``max_entries`` faults a
    run, each at an opportunity 1..``max_at``; and at most one background rate (one kind on
    one target, per opportunity, from ``rates``) for faults all through a long run."""

    targets: Mapping[str, tuple[str, ...]]
    max_entries: int = 6
    max_at: int = 40
    rates: tuple[float, ...] = (0.01, 0.03, 0.1)

    def kinds(self) -> list[str]:
        return sorted({k for ks in self.targets.values() for k in ks})

    def as_dict(self) -> dict[str, Any]:
        return {
            "targets": {t: list(k) for t, k in self.targets.items()},
            "max_entries": self.max_entries,
            "max_at": self.max_at,
            "rates": list(self.rates),
        }


def _targets_in(rig: Rig, device: str) -> dict[str, tuple[str, ...]]:
    out: dict[str, tuple[str, ...]] = {}
    if device == "srf02":
        if "srf02" in rig.serial_endpoints:
            out["srf02"] = SERIAL_FAULTS
        for name in rig.devices:
            if name.startswith("srf02@0x"):
                out[name] = I2C_FAULTS
    elif device == "tic":
        if "tic" in rig.serial_endpoints:
            out["tic"] = SERIAL_FAULTS
        if rig.i2c_bus is not None and 14 in rig.i2c_bus.devices:
            out["i2c@0x0e"] = I2C_FAULTS
    elif device == "cmps03" and "cmps03" in rig.devices:
        out["cmps03"] = I2C_FAULTS
    elif device == "adns3080" and "adns3080" in rig.spi_devices:
        out["adns3080"] = SPI_FAULTS
    return out


def device_targets(device: str, options: Any = None, faults: Iterable[str] | None = None) -> dict[str, tuple[str, ...]]:
    """The fault targets of ``device`` in a rig built with ``options`` (`build_rig`'s), each with
    the kinds it carries, narrowed to ``faults`` when given. Every problem is a ValueError
    naming what is wrong (an unknown device or kind, a device the rig does not build, a kind
    that applies to none of the device's buses)."""
    if device not in DEVICES:
        raise ValueError(f"unknown device {device!r}; known: {', '.join(DEVICES)}")
    opts = rig_options(options)
    targets = _targets_in(build_rig(VirtualClock(), None, options=msgspec.structs.replace(opts, faults={})), device)
    if not targets:
        raise ValueError(f"the bench builds no {device}")
    if faults is None:
        return targets
    wanted = list(dict.fromkeys(faults))
    unknown = [k for k in wanted if k not in ALL_FAULTS]
    if unknown:
        raise ValueError(f"unknown fault kind(s) {', '.join(unknown)}; known: {', '.join(ALL_FAULTS)}")
    applies = {k for ks in targets.values() for k in ks}
    missing = [k for k in wanted if k not in applies]
    if missing:
        raise ValueError(
            f"fault kind(s) {', '.join(missing)} do not apply to the {device} here; "
            f"it takes: {', '.join(sorted(applies))}"
        )
    narrowed = {t: tuple(k for k in ks if k in wanted) for t, ks in targets.items()}
    return {t: ks for t, ks in narrowed.items() if ks}


def _entry(target: str, kind: str, max_at: int) -> SearchStrategy[tuple[str, Scheduled]]:
    from hypothesis import strategies as st

    # half the entries among the first 8 opportunities: a short program has only a few
    at = st.one_of(st.integers(1, min(8, max_at)), st.integers(1, max_at))
    if kind == "corrupt":
        made = st.builds(lambda n, bit: Scheduled(kind, n, bit=bit), at, st.integers(0, 7))
    elif kind == "truncate":
        made = st.builds(lambda n, keep: Scheduled(kind, n, keep=keep), at, st.integers(0, 3))
    else:
        made = at.map(lambda n: Scheduled(kind, n))
    return made.map(lambda s: (target, s))


def schedules(space: FuzzSpace) -> SearchStrategy[FaultSchedule]:
    """Schedules over ``space``: 1..max_entries entries, grouped into one plan per target.
    Hypothesis (the ``fuzz`` extra) is imported here, when a campaign needs it."""
    from hypothesis import strategies as st

    pairs = [(t, k) for t, ks in space.targets.items() for k in ks]
    if not pairs:
        raise ValueError("nothing to draw: no target has a fault kind")
    entry = st.sampled_from(pairs).flatmap(lambda tk: _entry(tk[0], tk[1], space.max_at))

    rate = st.tuples(st.sampled_from(pairs), st.sampled_from(space.rates)) if space.rates else st.nothing()

    def build(
        entries: list[tuple[str, Scheduled]], rates: list[tuple[tuple[str, str], float]], seed: int
    ) -> FaultSchedule:
        plans: dict[str, list[Scheduled]] = {}
        for target, s in entries:
            plans.setdefault(target, []).append(s)
        by_target = {t: {kind: p} for (t, kind), p in rates}
        names = list(dict.fromkeys([*plans, *by_target]))
        return FaultSchedule(
            {t: FaultPlan(seed=seed, rates=by_target.get(t, {}), schedule=tuple(plans.get(t, ()))) for t in names}
        )

    return st.builds(
        build,
        st.lists(entry, min_size=1, max_size=space.max_entries),
        st.lists(rate, max_size=1),
        st.integers(0, 255),
    )
