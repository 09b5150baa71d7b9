"""Thrust allocation (section 3.2, eq. 3-4), the base thrust schedule, and Table 5.

The turn comes from the difference between the two thrusters::

    n_port = n0 + n        # eq. 4, n_port = n0 ∓ n with the sign chosen below
    n_stbd = n0 - n        # eq. 3, n_stbd = n0 ± n

The sign is chosen so that a positive heading error (target clockwise of the heading,
positive PID output n) turns the boat clockwise: more thrust to port, less to starboard.

Under saturation the difference (the turn) has priority: n0 is moved inside the limits
so that both sides fit, as ArduPilot's skid-steer mixer does with MOT_STR_THR_MIX = 1.

n0, the base thrust for going ahead, is set by the distance to the nearest obstacle
(section 3.2; the paper gives no numbers, the schedule is ours, in params): full cruise
thrust when nothing is near, a linear ramp down, and zero inside the stop distance.
"""
from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass
from math import isfinite, isinf, isnan

import numpy as np

from companion.types import clamp, frozen_constructor


class MixerInputError(ValueError):
    """A non-finite thrust, bad limits or a bad schedule."""


@dataclass(frozen=True, slots=True)
class ThrustLimits:
    min_pct: float = -100.0
    max_pct: float = 100.0

    def __post_init__(self) -> None:
        if not (-100.0 <= self.min_pct < self.max_pct <= 100.0):
            raise MixerInputError(f"thrust limits must satisfy -100 <= min < max <= 100, got {self.min_pct}, {self.max_pct}")


@dataclass(frozen=True, slots=True)
class ThrustCommand:
    port_pct: float
    stbd_pct: float


def mix_thrust(n0_pct: float, n_pct: float, limits: ThrustLimits = ThrustLimits()) -> ThrustCommand:
    """Port and starboard thrust from the base thrust n0 and the PID output n (eq. 3-4)."""
    if not (isfinite(n0_pct) and isfinite(n_pct)):
        raise MixerInputError(f"n0 and n must be finite, got n0 = {n0_pct}, n = {n_pct}")
    min_pct, max_pct = limits.min_pct, limits.max_pct
    half_span = 0.5 * (max_pct - min_pct)
    n = clamp(n_pct, -half_span, half_span)
    turn_pct = abs(n)
    n0 = clamp(n0_pct, min_pct + turn_pct, max_pct - turn_pct)
    port = n0 + n  # eq. 4
    stbd = n0 - n  # eq. 3
    return _new_thrust_command(clamp(port, min_pct, max_pct), clamp(stbd, min_pct, max_pct))


_new_thrust_command = frozen_constructor(ThrustCommand)


@dataclass(frozen=True, slots=True)
class BaseThrustSchedule:
    """n0 against the distance to the nearest obstacle (piecewise linear).

    ``distances_m`` ascending; ``n0_pct`` the base thrust at each.  Below the first
    distance (the stop distance) n0 is the first value (0: stop); beyond the last it is
    the last value (cruise), which also applies when no obstacle is seen.
    """

    distances_m: tuple[float, ...] = (1.0, 2.0, 4.0)
    n0_pct: tuple[float, ...] = (0.0, 30.0, 60.0)

    def __post_init__(self) -> None:
        d = np.asarray(self.distances_m, dtype=float)
        n = np.asarray(self.n0_pct, dtype=float)
        if d.ndim != 1 or d.size < 1 or d.size != n.size:
            raise MixerInputError(f"distances_m and n0_pct must be equally long and non-empty, got {d.size} and {n.size}")
        if not (np.all(np.isfinite(d)) and np.all(np.isfinite(n))):
            raise MixerInputError("the n0 schedule must be finite")
        if np.any(np.diff(d) <= 0.0) or d[0] < 0.0:
            raise MixerInputError(f"distances_m must be >= 0 and strictly ascending, got {self.distances_m}")
        if np.any(np.abs(n) > 100.0):
            raise MixerInputError(f"n0_pct must lie in [-100, 100], got {self.n0_pct}")

    @property
    def stop_distance_m(self) -> float:
        return float(self.distances_m[0])

    @property
    def cruise_pct(self) -> float:
        return float(self.n0_pct[-1])


def interp_one(x: float, xp: tuple[float, ...], fp: tuple[float, ...]) -> float:
    """``float(np.interp(x, xp, fp))`` for one finite ``x`` and strictly ascending ``xp``
    (the same arithmetic, without the array round trip): clamped to ``fp[0]``/``fp[-1]``
    outside ``xp``."""
    if x <= xp[0]:
        return float(fp[0])
    if x >= xp[-1]:
        return float(fp[-1])
    j = bisect_right(xp, x) - 1  # xp[j] <= x < xp[j + 1]
    x0, f0 = float(xp[j]), float(fp[j])
    if x0 == x:
        return f0
    x1, f1 = float(xp[j + 1]), float(fp[j + 1])
    slope = (f1 - f0) / (x1 - x0)
    out = slope * (x - x0) + f0
    if isnan(out):  # as numpy: try from the other end
        out = slope * (x - x1) + f1
        if isnan(out) and f0 == f1:
            out = f0
    return out


def base_thrust_pct(nearest_obstacle_m: float | None, schedule: BaseThrustSchedule = BaseThrustSchedule()) -> float:
    """n0 for the distance to the nearest obstacle (``None``: nothing seen, cruise)."""
    if nearest_obstacle_m is None or isinf(nearest_obstacle_m):
        return schedule.cruise_pct
    if isnan(nearest_obstacle_m) or nearest_obstacle_m < 0.0:
        raise MixerInputError(f"obstacle distance must be >= 0 m or None, got {nearest_obstacle_m}")
    return interp_one(float(nearest_obstacle_m), schedule.distances_m, schedule.n0_pct)


@dataclass(frozen=True, slots=True)
class SpeedTable:
    """Steady speed against thrust on both sides (Table 5, towing tank, beacons)."""

    thrust_pct: tuple[float, ...] = (30.0, 40.0, 60.0, 80.0)  # Table 5
    speed_m_s: tuple[float, ...] = (1.0, 1.2, 1.5, 1.8)  # Table 5

    def __post_init__(self) -> None:
        t = np.asarray(self.thrust_pct, dtype=float)
        s = np.asarray(self.speed_m_s, dtype=float)
        if t.size < 2 or t.size != s.size:
            raise MixerInputError("the speed table needs at least two equally long rows")
        if np.any(np.diff(t) <= 0.0) or np.any(np.diff(s) <= 0.0):
            raise MixerInputError("thrust and speed must both be strictly ascending in the speed table")


def speed_for_thrust_m_s(thrust_pct: float, table: SpeedTable = SpeedTable()) -> float:
    """Steady speed for a thrust, interpolated in Table 5 (clamped at its ends)."""
    if not isfinite(thrust_pct):
        return float(np.interp(thrust_pct, table.thrust_pct, table.speed_m_s))
    return interp_one(float(thrust_pct), table.thrust_pct, table.speed_m_s)


def thrust_for_speed_pct(speed_m_s: float, table: SpeedTable = SpeedTable()) -> float:
    """Thrust for a steady speed, interpolated in Table 5 (clamped at its ends)."""
    if not isfinite(speed_m_s):
        return float(np.interp(speed_m_s, table.speed_m_s, table.thrust_pct))
    return interp_one(float(speed_m_s), table.speed_m_s, table.thrust_pct)


def thrust_for_speed_from_rest_pct(speed_m_s: float, table: SpeedTable = SpeedTable()) -> float:
    """Thrust for a steady speed, from rest up to the table's fastest row (Table 5).

    Below the slowest row of the table (1.0 m/s at 30 %) the thrust falls in proportion to
    the speed, to 0 % at rest (at low speed the drag is nearly linear); above the fastest
    row it is clamped.  Negative speeds give 0 %.
    """
    if not isfinite(speed_m_s):
        raise MixerInputError(f"speed must be finite, got {speed_m_s}")
    speeds_m_s = table.speed_m_s
    v_min = speeds_m_s[0]
    if speed_m_s <= 0.0:
        return 0.0
    if speed_m_s < v_min:
        return table.thrust_pct[0] * speed_m_s / v_min
    return interp_one(float(speed_m_s), speeds_m_s, table.thrust_pct)  # thrust_for_speed_pct, finite

