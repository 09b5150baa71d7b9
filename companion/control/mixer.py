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

from companion.param_schema import ParamSet, param
from companion.types import clamp, frozen_constructor


class MixerInputError(ValueError):
    """A non-finite thrust or speed, or a negative obstacle distance (bad parameters raise ParamError)."""


@dataclass(frozen=True, slots=True)
class ThrustLimits(ParamSet):
    min_pct: float = param(-100.0, lo=-100.0, hi=100.0, unit="%", gcs="THR_MIN_PCT", doc="lowest thrust per side (full astern)")
    max_pct: float = param(100.0, lo=-100.0, hi=100.0, unit="%", gcs="THR_MAX_PCT", doc="highest thrust per side (full ahead)")

    def _check(self) -> None:
        if not self.min_pct < self.max_pct:
            self._refuse("max_pct", f"must exceed min_pct, got min {self.min_pct}, max {self.max_pct}")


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
class BaseThrustSchedule(ParamSet):
    """n0 against the distance to the nearest obstacle (piecewise linear).

    ``distances_m`` ascending; ``n0_pct`` the base thrust at each.  Below the first
    distance (the stop distance) n0 is the first value (0: stop); beyond the last it is
    the last value (cruise), which also applies when no obstacle is seen.
    """

    distances_m: tuple[float, ...] = param((1.0, 2.0, 4.0), kind="floats", lo=0.0, hi=200.0, unit="m", key="n0_distances_m",
                                           cite="ours (paper: section 3.2, n0 set by the obstacle distance; numbers not given)",
                                           doc="obstacle distances of the n0 schedule, ascending (the first: stop distance)")
    n0_pct: tuple[float, ...] = param((0.0, 30.0, 60.0), kind="floats", lo=-100.0, hi=100.0, unit="%",
                                      cite="ours (paper: section 3.2; 60 % is 1.5 m/s by Table 5)",
                                      doc="base thrust n0 at each distance (the last: cruise)")

    def _check(self) -> None:
        if len(self.distances_m) != len(self.n0_pct):
            self._refuse("n0_pct", f"n0_distances_m and n0_pct must be equally long, got {len(self.distances_m)} and {len(self.n0_pct)}")
        if any(b <= a for a, b in zip(self.distances_m, self.distances_m[1:])):
            self._refuse("distances_m", f"must be strictly ascending, got {list(self.distances_m)}")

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
class SpeedTable(ParamSet):
    """Steady speed against thrust on both sides (Table 5, towing tank, beacons)."""

    thrust_pct: tuple[float, ...] = param((30.0, 40.0, 60.0, 80.0), kind="floats", lo=-100.0, hi=100.0, unit="%",
                                          cite="paper: Table 5", doc="thrust on both sides, ascending")
    speed_m_s: tuple[float, ...] = param((1.0, 1.2, 1.5, 1.8), kind="floats", lo=0.0, hi=20.0, unit="m/s",
                                         cite="paper: Table 5", doc="steady speed at each thrust, ascending")

    def _check(self) -> None:
        if len(self.thrust_pct) < 2 or len(self.thrust_pct) != len(self.speed_m_s):
            self._refuse("speed_m_s", f"the speed table needs at least two equally long rows, got {len(self.thrust_pct)} and {len(self.speed_m_s)}")
        for attr in ("thrust_pct", "speed_m_s"):
            row = getattr(self, attr)
            if any(b <= a for a, b in zip(row, row[1:])):
                self._refuse(attr, f"must be strictly ascending, got {list(row)}")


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

