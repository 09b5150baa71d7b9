"""The paper's GPS low-pass filter (eq. 6-7) and speed estimate (eq. 12).

Each GPS fix (10 Hz on PASS Mk. I) goes through a first-order low-pass filter::

    x̂_k = α·x̂_{k-1} + (1 - α)·x_k          # eq. 6
    ŷ_k = α·ŷ_{k-1} + (1 - α)·y_k          # eq. 7

with α = 0.8 (section 3.3).  The first fix initialises the filter.  The boat's speed is
estimated from consecutive positions, U_k = sqrt((Δx/Δt)² + (Δy/Δt)²) (eq. 12).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from companion.param_schema import ParamSet, param


class FilterInputError(ValueError):
    """A non-finite position, a bad α given to the filter, or a non-increasing time stamp."""


@dataclass(frozen=True, slots=True)
class GpsFilterParams(ParamSet):
    """The GPS low-pass filter's constant and the GPS rate it was tuned for (section 3.3)."""

    alpha: float = param(0.8, lo=0.0, hi=0.999, gcs="LPF_ALPHA", cite="paper: section 3.3, eq. 6-7 (chosen by trial)",
                         doc="low-pass constant: the weight of the previous estimate")
    rate_hz: float = param(10.0, lo=0.1, hi=100.0, unit="Hz", cite="paper: section 2 (GPS at 10 Hz)",
                           doc="the GPS rate alpha was tuned for")


@dataclass(frozen=True, slots=True)
class LpfState:
    """Filtered position in the local NED frame, or ``None`` before the first fix."""

    north_m: float | None = None
    east_m: float | None = None


_new_object = object.__new__
_set_north_m, _set_east_m = (LpfState.__dict__["north_m"].__set__,  # LpfState(...) without its __init__
                              LpfState.__dict__["east_m"].__set__)


def lpf_step(state: LpfState, north_m: float, east_m: float, alpha: float) -> LpfState:
    """One step of the low-pass filter of eq. 6-7.

    Parameters
    ----------
    state : LpfState
        The previous estimate x̂_{k-1}, ŷ_{k-1} (empty before the first fix).
    north_m, east_m : float
        The new measured position x_k, y_k.
    alpha : float
        Filter constant α in [0, 1); 0.8 in the paper.
    """
    if not 0.0 <= alpha < 1.0:
        raise FilterInputError(f"alpha must be in [0, 1), got {alpha}")
    if not (math.isfinite(north_m) and math.isfinite(east_m)):
        raise FilterInputError(f"position must be finite, got ({north_m}, {east_m})")
    if state.north_m is None or state.east_m is None:
        return LpfState(north_m, east_m)
    return LpfState(
        alpha * state.north_m + (1.0 - alpha) * north_m,  # eq. 6
        alpha * state.east_m + (1.0 - alpha) * east_m,  # eq. 7
    )


class PositionLpf:
    """A small stateful wrapper of :func:`lpf_step` for a stream of fixes."""

    def __init__(self, alpha: float = 0.8) -> None:
        if not 0.0 <= alpha < 1.0:
            raise FilterInputError(f"alpha must be in [0, 1), got {alpha}")
        self.alpha = alpha
        self.state = LpfState()

    def update(self, north_m: float, east_m: float) -> tuple[float, float]:
        """Filter one fix: ``state = lpf_step(state, north_m, east_m, alpha)``.

        Returns
        -------
        (float, float)
            The filtered north and east position, m.
        """
        # lpf_step, written out
        alpha = self.alpha
        if not 0.0 <= alpha < 1.0:
            raise FilterInputError(f"alpha must be in [0, 1), got {alpha}")
        if not (math.isfinite(north_m) and math.isfinite(east_m)):
            raise FilterInputError(f"position must be finite, got ({north_m}, {east_m})")
        state = self.state
        prev_north_m, prev_east_m = state.north_m, state.east_m
        if prev_north_m is not None and prev_east_m is not None:
            north_m = alpha * prev_north_m + (1.0 - alpha) * north_m  # eq. 6
            east_m = alpha * prev_east_m + (1.0 - alpha) * east_m  # eq. 7
        state = _new_object(LpfState)
        _set_north_m(state, north_m)
        _set_east_m(state, east_m)
        self.state = state
        return float(north_m), float(east_m)

    def reset(self) -> None:
        self.state = LpfState()


def speed_from_fixes(
    prev_north_m: float, prev_east_m: float, prev_t_s: float, north_m: float, east_m: float, t_s: float
) -> float:
    """Speed over ground from two consecutive positions (eq. 12), m/s.

    Raises
    ------
    FilterInputError
        If the time stamps do not increase.
    """
    dt_s = t_s - prev_t_s
    if not dt_s > 0.0:
        raise FilterInputError(f"time stamps must increase, got dt = {dt_s} s")
    return math.hypot((north_m - prev_north_m) / dt_s, (east_m - prev_east_m) / dt_s)  # eq. 12
