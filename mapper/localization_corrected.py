"""Drift correction from what the robot measures (``--localization corrected``).

The paper's dead reckoning (mapper/localization.py, ``--localization paper``) trusts every
mouse count and every compass bearing. Measured on the arena, all its drift comes from two
places, and the robot's own sensors say when each happens:

- *The mouse cannot see the floor.* The ADNS-3080 reports SQUAL with every motion burst;
  under ``LOW_SQUAL`` it may not be tracking (docs/devices/adns3080.md), and on a glossy
  patch it reports no motion at all while the robot drives on. Here a poll whose SQUAL is
  low is distrusted: its counts are replaced by the mean counts per poll of the good polls
  next to the run of bad ones (``fill_polls`` polls on each side), i.e. the drive's own
  speed carried through the gap. The robot's drive moves at a steady speed along each leg
  (turn in place, straight, turn in place), so the neighbours are the best estimate there is.
- *The compass is turned by a magnetic zone.* The mouse is mounted off the robot's centre
  (``MouseMount.x_cm``), and a differential drive never moves its centre sideways, so the
  sensor's sideways counts in the robot frame are the turn: ``d_theta = d_y / m_x`` (radians,
  per poll; the forward offset ``m_x`` is the lever arm). Each move's mouse turn is compared
  with the compass's: the heading is a one-dimensional Kalman filter, predicted by the mouse
  turn (variance ``mouse_var_deg2`` per move, plus ``fill_var_deg2`` for each poll the SQUAL
  fill made up: the fill cannot know whether the robot was turning then) and corrected by the
  stop's compass heading (variance ``compass_var_deg2``), except when the two disagree by more than ``gate_sigma``
  standard deviations: then the compass is disturbed there and its bearing is not used.
  Inside a move the heading follows the mouse turn (no compass lag), shifted linearly to the
  filtered heading at the stop.

With the mouse on the robot's centre line and no forward offset (``|m_x| < min_lever_cm``)
the mouse cannot see turns: the compass is then used as in the paper's dead reckoning (the
SQUAL fill still applies).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mapper.acquisition import LOW_SQUAL
from mapper.localization import (
    DeadReckoning,
    LocalizationError,
    MouseMount,
    integrate_polls,
    poll_array,
    wrap180,
)
from mapper.mapping import Pose

LOCALIZATIONS = ("corrected", "paper", "matched")


@dataclass(frozen=True)
class CorrectionConfig:
    fill_polls: int = 10  # good polls on each side of a low-SQUAL run whose mean fills it
    # measured on both embedded scenarios, seeds 1-5, against the true headings (docs/mapper.md):
    compass_var_deg2: float = 0.6  # a stop's compass heading (calibrated): 0.77 deg RMS
    mouse_var_deg2: float = 0.001  # one move's mouse turn with every poll tracked: 0.005 deg RMS (a margin kept)
    fill_var_deg2: float = 0.0001  # more per poll the SQUAL fill made up (chosen on seeds 1-5: docs/mapper.md)
    gate_sigma: float = 3.0  # compass rejected beyond this many standard deviations
    min_lever_cm: float = 3.0  # the mouse's forward offset needed to see turns

    def __post_init__(self) -> None:
        if self.fill_polls < 1:
            raise LocalizationError(f"fill_polls must be >= 1, got {self.fill_polls}")
        for name in ("compass_var_deg2", "mouse_var_deg2", "fill_var_deg2", "gate_sigma"):
            if not getattr(self, name) >= 0:
                raise LocalizationError(f"{name} must be > 0")


def fill_low_squal(counts: np.ndarray, squals: Sequence[int], fill_polls: int) -> tuple[np.ndarray, int]:
    """``counts`` (polls x 2) with each run of low-SQUAL polls replaced by the mean of up to
    ``fill_polls`` good polls on either side; returns the counts and how many polls were filled."""
    out = np.array(counts, dtype=float).reshape(-1, 2)
    low = np.asarray(squals, dtype=int) < LOW_SQUAL
    if low.shape[0] != out.shape[0]:
        raise LocalizationError(f"squals: need one per poll ({out.shape[0]}), got {low.shape[0]}")
    if not low.any() or low.all():
        return out, 0
    good = np.nonzero(~low)[0]
    edges = np.diff(np.concatenate(([0], low.astype(np.int8), [0])))
    for a, b in zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]):
        near = np.concatenate([good[good < a][-fill_polls:], good[good >= b][:fill_polls]])
        out[a:b] = out[near].mean(axis=0)
    return out, int(low.sum())


class CorrectedReckoning(DeadReckoning):
    """Dead reckoning with the SQUAL fill and the mouse-gated compass (module docstring)."""

    def __init__(
        self,
        mount: MouseMount | None = None,
        *,
        compass_lag_ns: int = 33_000_000,
        config: CorrectionConfig | None = None,
    ) -> None:
        super().__init__(mount or MouseMount(), compass_lag_ns=compass_lag_ns)
        self.config = config or CorrectionConfig()
        self.var_deg2 = 0.0
        self.rejected: list[int] = []  # moves (1-based: move i arrives at stop i) whose compass was not used
        self.filled_polls = 0
        self._moves = 0

    def start(self, bearing_deg: float) -> Pose:
        self.var_deg2 = 0.0
        return super().start(bearing_deg)

    def move(
        self,
        t_start_ns: int,
        polls: Sequence[tuple[int, int, int]] | np.ndarray,
        compass: Sequence[tuple[int, float]],
        stop_bearing_deg: float,
        squals: Sequence[int] | None = None,
    ) -> Pose:
        cfg = self.config
        self._moves += 1
        if self.heading is None:
            raise LocalizationError("start(bearing) must come before move()")
        if not len(polls) or abs(self.mount.x_cm) < cfg.min_lever_cm:
            return super().move(t_start_ns, self._filled(polls, squals), compass, stop_bearing_deg)
        filled_before = self.filled_polls
        raw = poll_array(polls)  # converted once: the filled counts and the raw totals read it
        arr = poll_array(self._filled(raw, squals))
        dxr, dyr = self.mount.counts_to_robot_cm(arr[:, 1], arr[:, 2])
        # the turn the offset mouse saw: sideways counts over the lever arm (the centre never moves sideways)
        dth = np.degrees(np.asarray(dyr) / self.mount.x_cm)
        theta0 = self.heading.theta_deg
        mouse_end = theta0 + float(dth.sum())
        # the compass's heading at the stop, unwrapped near the mouse's
        z = -wrap180(stop_bearing_deg - self.heading.bearing0)
        z = mouse_end + wrap180(z - mouse_end)
        p = self.var_deg2 + cfg.mouse_var_deg2 + cfg.fill_var_deg2 * (self.filled_polls - filled_before)
        innovation = z - mouse_end
        if abs(innovation) <= cfg.gate_sigma * math.sqrt(p + cfg.compass_var_deg2):
            k = p / (p + cfg.compass_var_deg2)
            theta_end = mouse_end + k * innovation
            self.var_deg2 = (1.0 - k) * p
        else:
            theta_end = mouse_end
            self.var_deg2 = p
            self.rejected.append(self._moves)
        # headings after each poll: the mouse's, shifted linearly to the filtered end
        frac = np.arange(1, dth.size + 1) / dth.size
        thetas = np.concatenate(([theta0], theta0 + np.cumsum(dth) + frac * (theta_end - mouse_end)))
        self.heading.theta_deg = theta_end
        self.heading._last_bearing = float(stop_bearing_deg)
        self.total_counts[0] += int(raw[:, 1].sum())
        self.total_counts[1] += int(raw[:, 2].sum())
        self.pose = integrate_polls(self.pose, dxr, dyr, thetas, self.mount)
        return self.pose

    def _filled(self, polls, squals):
        """``polls`` with their low-SQUAL counts filled (`fill_low_squal`), as a `poll_array`
        (the times as they were; polls as given when there are no SQUALs or no polls)."""
        if squals is None or not len(polls):
            return polls
        arr = poll_array(polls)
        counts, n = fill_low_squal(arr[:, 1:], squals, self.config.fill_polls)
        self.filled_polls += n
        return np.column_stack((arr[:, 0], counts))


def make_localizer(name: str, mount: MouseMount) -> DeadReckoning:
    """``paper``: the open-loop dead reckoning as the paper; ``corrected`` (default): this module's;
    ``matched``: corrected, then each sweep matched to the map of the sweeps before it."""
    if name == "paper":
        return DeadReckoning(mount)
    if name == "corrected":
        return CorrectedReckoning(mount)
    if name == "matched":
        return MatchedReckoning(mount)
    raise LocalizationError(f"localization must be one of {LOCALIZATIONS}, got {name!r}")


# ---------------------------------------------------------------------------- sweep-to-map matching


@dataclass(frozen=True)
class MatchConfig:
    step_cm: float = 1.0  # search grid around the dead-reckoned pose
    reach_cm: float = 6.0
    step_deg: float = 0.5
    reach_deg: float = 2.0
    sigma_cm: float = 3.0  # the prior: how far the dead reckoning is trusted
    sigma_deg: float = 1.0
    arc_step_deg: float = 3.0
    min_gain: float = 2.0  # log-odds the match must gain over the dead-reckoned pose


class SweepMatcher:
    """Sweep-to-map matching: the new sweep's arcs against a log-odds grid of the sweeps
    before it. Each reading is scored by the most occupied cell on its arc (the reflector is
    somewhere on it) minus the occupied cells its inner beam crosses (it saw those free); the
    pose that maximises the sum less a Gaussian prior around the dead-reckoned pose wins if it
    gains ``min_gain`` over the dead-reckoned pose itself."""

    def __init__(self, canvas, config: MatchConfig | None = None) -> None:
        from mapper.mapping import OccupancyGrid

        self.config = config or MatchConfig()
        self.grid = OccupancyGrid(canvas)
        self.corrections: list[tuple[float, float, float]] = []

    def refine(self, sweep, pose: Pose) -> Pose:
        best = self._search(sweep, pose) if self.grid.poses else pose
        self.corrections.append((best.x_cm - pose.x_cm, best.y_cm - pose.y_cm, best.theta_deg - pose.theta_deg))
        self.grid.integrate(sweep, best)
        return best

    def _search(self, sweep, pose: Pose) -> Pose:
        from mapper.mapping import rotate

        cfg = self.config
        canvas, lo = self.grid.canvas, self.grid.logodds
        use = [
            (r, a)
            for r, a in zip(sweep.ranges_cm, sweep.angles_deg)
            if 0 < r <= sweep.max_cm and not (sweep.min_cm > 0 and r <= sweep.min_cm + 1.0)
        ]
        if len(use) < 4:
            return pose
        r = np.array([u[0] for u in use])[:, None]
        a = np.array([u[1] for u in use])[:, None]
        arc = np.arange(-27.0, 27.0 + 1e-9, cfg.arc_step_deg)[None, :]
        inner = np.linspace(0.2, 1.0, 6)[None, :]
        shifts = np.arange(-cfg.reach_cm, cfg.reach_cm + 1e-9, cfg.step_cm)
        turns = np.arange(-cfg.reach_deg, cfg.reach_deg + 1e-9, cfg.step_deg)
        best, best_val, base_val = pose, -np.inf, None
        for dth in turns:
            th = pose.theta_deg + dth
            sx, sy = rotate(sweep.sensor_x_cm, sweep.sensor_y_cm, th)
            ang = np.radians(th + a + arc)
            ax_ = np.radians(th + a)
            for dx in shifts:
                for dy in shifts:
                    ox, oy = pose.x_cm + dx + sx, pose.y_cm + dy + sy
                    rows, cols = canvas.cell_of(ox + r * np.cos(ang), oy + r * np.sin(ang))
                    hit = _lookup(canvas, lo, rows, cols).max(axis=1)
                    d = np.maximum(r - 10.0, 0.0) * inner
                    rows, cols = canvas.cell_of(ox + d * np.cos(ax_), oy + d * np.sin(ax_))
                    crossed = np.maximum(_lookup(canvas, lo, rows, cols), 0.0).sum(axis=1)
                    val = float(np.sum(np.clip(hit, 0.0, None) - crossed))
                    prior = 0.5 * ((dx * dx + dy * dy) / cfg.sigma_cm**2 + (dth / cfg.sigma_deg) ** 2)
                    if dx == 0 and dy == 0 and dth == 0:
                        base_val = val
                    if val - prior > best_val:
                        best_val, best = val - prior, Pose(pose.x_cm + dx, pose.y_cm + dy, th)
        if base_val is None or best_val < base_val + cfg.min_gain:
            return pose
        return best


def _lookup(canvas, lo: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    ok = canvas.inside(rows, cols)
    out = np.zeros(rows.shape, dtype=float)
    out[ok] = lo[rows[ok], cols[ok]]
    return out


class MatchedReckoning(CorrectedReckoning):
    """The corrected dead reckoning, then each stop's pose refined by sweep-to-map matching
    (``refine``, called by the mission with the stop's sweep); the refined pose is where the
    next move starts. Measured (docs/mapper.md): with 12 readings a stop it does not improve
    on the corrected dead reckoning, so it is not the default."""

    def __init__(self, mount: MouseMount | None = None, *, canvas=None, match: MatchConfig | None = None) -> None:
        from mapper.mapping import Canvas

        super().__init__(mount)
        self.matcher = SweepMatcher(canvas or Canvas(), match)

    def refine(self, sweep, pose: Pose) -> Pose:
        self.pose = self.matcher.refine(sweep, pose)
        if self.heading is not None:
            self.heading.theta_deg = self.pose.theta_deg
        return self.pose
