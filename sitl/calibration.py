"""Calibration of the boat model against the paper's Table 4, Table 5 and Fig. 6.

Run ``python -m sitl.calibration`` to print our figures next to the paper's::

    python -m sitl.calibration          # table for people
    python -m sitl.calibration --json   # the same figures as JSON
    python -m sitl.calibration --fit    # redo the fit (needs scipy) and print the result

The computations are plain functions so that tests and experiments can call them:

- :func:`steady_speed_m_s` runs the boat from rest with both thrusters at one thrust
  percent (Table 5);
- :func:`turning_test` runs the paper's turning test in place (Fig. 11, Table 4): the
  paper's PID (eq. 1-2, Table 2) at 10 Hz, derivative by finite difference of the error,
  ``port = +n``, ``stbd = -n`` (eq. 3-4 with n0 = 0), heading 0° to a target of 90°;
- :func:`fit_surge_drag` and :func:`fit_turning` redo the fit of ``docs/boat-model.md``.

The PID here is the paper's, kept small and separate from ``companion.control`` on
purpose: the SITL stands alone and imports nothing from ``companion``.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Sequence

from sitl.boat_model import BoatModelError, BoatParams, BoatState, boat_step, effective_thrust_pct
from sitl.geometry import wrap_pi

if TYPE_CHECKING:
    import numpy as np

__all__ = [
    "PAPER_GPS_FIGURES_M",
    "PAPER_SPEED_M_S_BY_THRUST_PCT",
    "PAPER_TURNING_TEST",
    "PaperPidGains",
    "PaperPidState",
    "TurningTrace",
    "fit_surge_drag",
    "fit_turning",
    "gps_figures",
    "main",
    "paper_pid_step",
    "steady_speed_closed_form_m_s",
    "steady_speed_m_s",
    "settling_margin_pct",
    "step_response_figures",
    "turning_test",
    "turning_trace",
]

logger = logging.getLogger(__name__)

PAPER_SPEED_M_S_BY_THRUST_PCT: dict[float, float] = {30.0: 1.0, 40.0: 1.2, 60.0: 1.5, 80.0: 1.8}  # Table 5
PAPER_TURNING_TEST: dict[str, float] = {  # Table 4
    "overshoot_pct": 25.37,
    "rise_time_s": 1.99,
    "settling_time_s": 14.39,
}
PAPER_GPS_FIGURES_M: dict[str, float] = {"raw_max_radius_m": 2.8, "lpf_max_radius_m": 2.3}  # Fig. 6


def _wrap_180_deg(angle_deg: float) -> float:
    """Wrap an angle in degrees to [-180, 180): :func:`sitl.geometry.wrap_pi` in degrees."""
    return math.degrees(wrap_pi(math.radians(angle_deg)))


@dataclass(frozen=True, slots=True)
class PaperPidGains:
    """The paper's heading PID gains (Table 2), degrees in, thrust percent out."""

    kp_pct_per_deg: float = 0.45  # Table 2
    ki_pct_per_deg_s: float = 0.01  # Table 2
    kd_pct_s_per_deg: float = 0.2  # Table 2
    output_limit_pct: float = 100.0

    def __post_init__(self) -> None:
        for name in ("kp_pct_per_deg", "ki_pct_per_deg_s", "kd_pct_s_per_deg", "output_limit_pct"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise BoatModelError(f"PaperPidGains.{name} must be finite and >= 0, got {value}")


@dataclass(frozen=True, slots=True)
class PaperPidState:
    """Integral and previous error of :func:`paper_pid_step`."""

    integral_deg_s: float = 0.0
    prev_error_deg: float | None = None


def paper_pid_step(
    state: PaperPidState, error_deg: float, dt_s: float, gains: PaperPidGains
) -> tuple[PaperPidState, float]:
    """One sample of the paper's PID, ``n = kp·e + ki·∫e dt + kd·ė`` (eq. 2).

    The integral is a rectangle sum and the derivative a backward difference of the
    error, as the paper's fixed-rate loop computes them; the first sample (no previous
    error) has neither.  No anti-windup: the paper names none.

    Parameters
    ----------
    state : PaperPidState
    error_deg : float
        Heading error e = ψd − ψ (eq. 1), degrees, already wrapped to ±180.
    dt_s : float
        Sample period, s (> 0).
    gains : PaperPidGains

    Returns
    -------
    (PaperPidState, float)
        New state and the output n, thrust percent, clipped to ±``output_limit_pct``.
    """
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise BoatModelError(f"dt_s must be finite and > 0, got {dt_s}")
    if not math.isfinite(error_deg):
        raise BoatModelError(f"error_deg must be finite, got {error_deg}")
    integral = state.integral_deg_s
    derivative_deg_s = 0.0
    if state.prev_error_deg is not None:
        integral += error_deg * dt_s
        derivative_deg_s = (error_deg - state.prev_error_deg) / dt_s
    n_pct = (
        gains.kp_pct_per_deg * error_deg + gains.ki_pct_per_deg_s * integral + gains.kd_pct_s_per_deg * derivative_deg_s
    )  # eq. 2
    limit = gains.output_limit_pct
    n_pct = min(max(n_pct, -limit), limit)
    return PaperPidState(integral, error_deg), n_pct


@dataclass(frozen=True, slots=True)
class TurningTrace:
    """Time history of a turning test in place, one entry per integration step.

    Attributes
    ----------
    t_s : tuple of float
        Time from the start, s (the first entry is 0).
    heading_change_deg : tuple of float
        Heading minus the initial heading, unwrapped, degrees (clockwise positive).
    thrust_port_pct, thrust_stbd_pct : tuple of float
        Actual thrust of each side, percent.
    step_deg : float
        The commanded heading change (target minus initial heading, wrapped).
    """

    t_s: tuple[float, ...]
    heading_change_deg: tuple[float, ...]
    thrust_port_pct: tuple[float, ...]
    thrust_stbd_pct: tuple[float, ...]
    step_deg: float


def turning_trace(
    params: BoatParams,
    gains: PaperPidGains = PaperPidGains(),
    target_deg: float = 90.0,
    initial_heading_deg: float = 0.0,
    duration_s: float = 60.0,
    control_rate_hz: float = 10.0,
    dt_s: float = 0.01,
    disturbance_yaw_moment_n_m: float = 0.0,
) -> TurningTrace:
    """Simulate the paper's turning test in place (Fig. 11).

    Every control period the PID reads the boat's heading, e = wrap(ψd − ψ) (eq. 1),
    computes n (eq. 2), and commands ``port = +n``, ``stbd = -n`` (eq. 3-4, n0 = 0),
    held until the next sample; the boat is integrated at ``dt_s`` in between.

    Parameters
    ----------
    params : BoatParams
    gains : PaperPidGains
    target_deg, initial_heading_deg : float
        Target ψd and start heading, degrees clockwise from north (paper: 90 and 0).
    duration_s : float
        Length of the run, s.
    control_rate_hz : float
        PID rate, Hz (paper: 10).  ``1 / control_rate_hz`` must be a whole number of
        ``dt_s`` steps.
    dt_s : float
        Integration step, s.
    disturbance_yaw_moment_n_m : float
        Constant extra yaw moment, N·m (0 in the paper's calm tank).

    Returns
    -------
    TurningTrace
    """
    for name, value in (("duration_s", duration_s), ("control_rate_hz", control_rate_hz), ("dt_s", dt_s)):
        if not (math.isfinite(value) and value > 0.0):
            raise BoatModelError(f"{name} must be finite and > 0, got {value}")
    period_s = 1.0 / control_rate_hz
    steps_per_sample = round(period_s / dt_s)
    if steps_per_sample < 1 or abs(steps_per_sample * dt_s - period_s) > 1e-9:
        raise BoatModelError(f"1/control_rate_hz = {period_s} s is not a whole number of dt_s = {dt_s} s steps")
    samples = math.ceil(duration_s / period_s - 1e-9)

    state = BoatState(heading_rad=math.radians(_wrap_180_deg(initial_heading_deg)))
    pid = PaperPidState()
    t_list = [0.0]
    change_list = [0.0]
    port_list = [0.0]
    stbd_list = [0.0]
    change_deg = 0.0
    heading_deg = math.degrees(state.heading_rad)
    step = 0
    for _ in range(samples):
        error_deg = _wrap_180_deg(target_deg - heading_deg)  # eq. 1
        pid, n_pct = paper_pid_step(pid, error_deg, period_s, gains)  # eq. 2
        cmd_port, cmd_stbd = n_pct, -n_pct  # eq. 3-4 with n0 = 0
        for _ in range(steps_per_sample):
            state = boat_step(
                state, cmd_port, cmd_stbd, params, dt_s, disturbance_yaw_moment_n_m=disturbance_yaw_moment_n_m
            )
            step += 1
            new_heading_deg = math.degrees(state.heading_rad)
            change_deg += _wrap_180_deg(new_heading_deg - heading_deg)
            heading_deg = new_heading_deg
            t_list.append(step * dt_s)
            change_list.append(change_deg)
            port_list.append(state.thrust_port_pct)
            stbd_list.append(state.thrust_stbd_pct)
    return TurningTrace(
        tuple(t_list),
        tuple(change_list),
        tuple(port_list),
        tuple(stbd_list),
        _wrap_180_deg(target_deg - initial_heading_deg),
    )


def step_response_figures(
    t_s: Sequence[float] | np.ndarray, response: Sequence[float] | np.ndarray, step: float, band_fraction: float = 0.05
) -> dict[str, float]:
    """Overshoot, 10-90 % rise time and settling time of a step response.

    Parameters
    ----------
    t_s : sequence of float
        Sample times, s, increasing; the step is applied at ``t_s[0]``.
    response : sequence of float
        Output, starting at 0 and heading for ``step`` (same units as ``step``).
    step : float
        Size of the step (non-zero; may be negative).
    band_fraction : float
        Half-width of the settling band as a fraction of ``step`` (0.05: the paper's 5 %).

    Returns
    -------
    dict
        ``overshoot_pct``: peak beyond the step, percent of the step (0 if none);
        ``rise_time_s``: from the first crossing of 10 % to the first of 90 % of the step,
        linearly interpolated (inf if 90 % is never reached);
        ``settling_time_s``: from ``t_s[0]`` until the response enters the band for good,
        interpolated (inf if it is outside at the last sample).
    """
    if len(t_s) != len(response) or len(t_s) < 2:
        raise BoatModelError(f"need two equal-length sequences of >= 2 samples, got {len(t_s)} and {len(response)}")
    if step == 0.0 or not math.isfinite(step):
        raise BoatModelError(f"step must be finite and non-zero, got {step}")
    t0 = t_s[0]
    y = [value / step for value in response]

    def first_crossing(level: float) -> float:
        for i in range(1, len(y)):
            if y[i] >= level:
                if y[i - 1] >= level:
                    return t_s[i - 1] - t0
                frac = (level - y[i - 1]) / (y[i] - y[i - 1])
                return t_s[i - 1] + frac * (t_s[i] - t_s[i - 1]) - t0
        return math.inf

    overshoot_pct = max(0.0, (max(y) - 1.0) * 100.0)
    rise_time_s = first_crossing(0.9) - first_crossing(0.1)

    settling_time_s = 0.0
    if abs(y[-1] - 1.0) > band_fraction:
        settling_time_s = math.inf
    else:
        for i in range(len(y) - 1, 0, -1):
            if abs(y[i - 1] - 1.0) > band_fraction:
                edge = 1.0 + band_fraction if y[i - 1] > 1.0 else 1.0 - band_fraction
                frac = (edge - y[i - 1]) / (y[i] - y[i - 1])
                settling_time_s = t_s[i - 1] + frac * (t_s[i] - t_s[i - 1]) - t0
                break
    return {"overshoot_pct": overshoot_pct, "rise_time_s": rise_time_s, "settling_time_s": settling_time_s}


def turning_test(
    params: BoatParams,
    gains: PaperPidGains = PaperPidGains(),
    target_deg: float = 90.0,
    initial_heading_deg: float = 0.0,
    duration_s: float = 60.0,
    control_rate_hz: float = 10.0,
    dt_s: float = 0.01,
) -> dict[str, float]:
    """Table 4 figures of the turning test in place.

    Runs :func:`turning_trace` and measures it with :func:`step_response_figures`
    against the commanded step (90°), as Table 4 does.

    Returns
    -------
    dict
        ``overshoot_pct``, ``rise_time_s``, ``settling_time_s`` (5 % band).
    """
    trace = turning_trace(params, gains, target_deg, initial_heading_deg, duration_s, control_rate_hz, dt_s)
    return step_response_figures(trace.t_s, trace.heading_change_deg, trace.step_deg)


def steady_speed_m_s(thrust_pct: float, params: BoatParams, duration_s: float = 60.0, dt_s: float = 0.02) -> float:
    """Surge speed after ``duration_s`` from rest with both thrusters at ``thrust_pct``.

    This is the towing-tank run of Table 5 on the model; 60 s is more than 20 surge
    time constants, so the value is the steady speed.

    Parameters
    ----------
    thrust_pct : float
        Command to both thrusters, percent.
    params : BoatParams
    duration_s, dt_s : float
        Length of the run and integration step, s.

    Returns
    -------
    float
        Surge speed, m/s.
    """
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise BoatModelError(f"duration_s must be finite and > 0, got {duration_s}")
    state = BoatState()
    for _ in range(math.ceil(duration_s / dt_s - 1e-9)):
        state = boat_step(state, thrust_pct, thrust_pct, params, dt_s)
    return state.surge_m_s


def steady_speed_closed_form_m_s(thrust_pct: float, params: BoatParams) -> float:
    """Steady surge speed from the force balance ``X_T = Xu·u + Xuu·u²``.

    Parameters
    ----------
    thrust_pct : float
        Command to both thrusters, percent (>= 0).
    params : BoatParams

    Returns
    -------
    float
        Speed, m/s, the positive root of the balance.
    """
    if not (math.isfinite(thrust_pct) and thrust_pct >= 0.0):
        raise BoatModelError(f"thrust_pct must be finite and >= 0, got {thrust_pct}")
    force_n = 2.0 * params.max_thrust_n * effective_thrust_pct(thrust_pct, params) / 100.0
    xu = params.surge_linear_drag_n_s_m
    xuu = params.surge_quadratic_drag_n_s2_m2
    if xuu == 0.0:
        return force_n / xu
    return (-xu + math.sqrt(xu * xu + 4.0 * xuu * force_n)) / (2.0 * xuu)


def fit_surge_drag(
    params: BoatParams, table: dict[float, float] = PAPER_SPEED_M_S_BY_THRUST_PCT
) -> tuple[float, float]:
    """Fit the surge drag to Table 5 for the given thrust and dead band.

    Least squares (scipy) on the relative speed error of the closed-form steady speed,
    with both coefficients kept >= 0.

    Returns
    -------
    (float, float)
        ``(surge_linear_drag_n_s_m, surge_quadratic_drag_n_s2_m2)``.
    """
    from scipy.optimize import least_squares  # only the fit needs scipy

    def residuals(x: Any) -> list[float]:
        trial = replace(params, surge_linear_drag_n_s_m=float(x[0]), surge_quadratic_drag_n_s2_m2=float(x[1]))
        return [(steady_speed_closed_form_m_s(p, trial) - u) / u for p, u in table.items()]

    start = [params.surge_linear_drag_n_s_m, params.surge_quadratic_drag_n_s2_m2]
    result = least_squares(residuals, start, bounds=([0.0, 0.0], [math.inf, math.inf]))
    logger.info("surge drag fitted to Table 5: %s (cost %.3g)", result.x, result.cost)
    return float(result.x[0]), float(result.x[1])


_TURNING_FIT_FIELDS = ("max_thrust_n", "yaw_linear_drag_n_m_s_rad", "yaw_quadratic_drag_n_m_s2_rad2")


def settling_margin_pct(trace: TurningTrace, band_pct: float = 5.0) -> float:
    """How far the residual oscillation of a turning test stays from the settling band.

    The settling time is set by the last extremum of the heading outside the band.  If
    that extremum is only just outside, or a later one only just inside, a small change
    of any coefficient moves the settling time by a whole half-period.  The margin is the
    smaller of (size of that extremum − band) and (band − size of the largest later
    extremum), in percent of the step.

    Parameters
    ----------
    trace : TurningTrace
    band_pct : float
        Half-width of the settling band, percent of the step.

    Returns
    -------
    float
        Margin, percentage points of the step (>= 0; 0 if an extremum sits on the band
        edge or the response never leaves the band).
    """
    y = [100.0 * (value / trace.step_deg - 1.0) for value in trace.heading_change_deg]
    extrema = [abs(y[i]) for i in range(1, len(y) - 1) if (y[i] - y[i - 1]) * (y[i + 1] - y[i]) < 0.0]
    outside = [i for i, size in enumerate(extrema) if size > band_pct]
    if not outside:
        return 0.0
    last = outside[-1]
    later = max(extrema[last + 1 :], default=0.0)
    return min(extrema[last] - band_pct, band_pct - later)


def fit_turning(params: BoatParams, min_margin_pct: float = 1.5, max_iter: int = 300) -> dict[str, float]:
    """Fit thrust and yaw damping to Table 4 (needs scipy; seconds from the defaults).

    Nelder-Mead over ``max_thrust_n``, ``yaw_linear_drag_n_m_s_rad`` and
    ``yaw_quadratic_drag_n_m_s2_rad2`` from the values in ``params``.  The cost is the sum
    of the squared relative errors of the three Table 4 figures plus
    ``(max(0, min_margin_pct − margin) / 10)²`` with ``margin`` from
    :func:`settling_margin_pct`.  The settling time jumps by a whole half-period when a
    peak of the residual oscillation crosses the 5 % band, and a fit on the figures alone
    lands right at such an edge, where a few percent change of any coefficient breaks the
    settling time; the margin term keeps the fit away from the edge.

    Returns
    -------
    dict
        The three fitted coefficients by field name.
    """
    from scipy.optimize import minimize  # only the fit needs scipy

    def cost(x: Any) -> float:
        if min(x) <= 0.0:
            return 1e3
        trial = replace(params, **dict(zip(_TURNING_FIT_FIELDS, (float(v) for v in x))))
        trace = turning_trace(trial)
        figures = step_response_figures(trace.t_s, trace.heading_change_deg, trace.step_deg)
        total = sum(((figures[k] - v) / v) ** 2 for k, v in PAPER_TURNING_TEST.items())
        shortfall = max(0.0, min_margin_pct - settling_margin_pct(trace))
        total += (shortfall / 10.0) ** 2
        return total if math.isfinite(total) else 1e3

    start = [getattr(params, name) for name in _TURNING_FIT_FIELDS]
    logger.info("fitting %s to Table 4 from %s", ", ".join(_TURNING_FIT_FIELDS), start)
    result = minimize(cost, start, method="Nelder-Mead", options={"xatol": 1e-4, "fatol": 1e-8, "maxiter": max_iter})
    logger.info("cost at the optimum: %.3g", result.fun)
    return dict(zip(_TURNING_FIT_FIELDS, (float(v) for v in result.x)))


def gps_figures() -> tuple[dict[str, float] | None, str]:
    """Fig. 6 figures from ``sitl.sensors`` if that module provides them.

    Returns
    -------
    (dict or None, str)
        The figures of ``stationary_gps_figures(GpsNoiseParams())`` (15 min, seed 0,
        α = 0.8), or ``None`` and the reason they are missing.
    """
    try:
        from sitl.sensors import GpsNoiseParams, stationary_gps_figures
    except ImportError as exc:
        return None, f"sitl.sensors does not provide GpsNoiseParams/stationary_gps_figures yet ({exc})"
    return dict(stationary_gps_figures(GpsNoiseParams(), duration_s=900.0, seed=0, alpha=0.8)), ""


def _json_safe(value: Any) -> Any:
    """Replace non-finite floats (a response that never settles) by None for JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


def _relative_error_pct(model: float, paper: float) -> float:
    return (model - paper) / paper * 100.0


def _report(params: BoatParams) -> dict[str, Any]:
    table5 = []
    for thrust_pct, paper_m_s in PAPER_SPEED_M_S_BY_THRUST_PCT.items():
        model_m_s = steady_speed_m_s(thrust_pct, params)
        table5.append(
            {
                "thrust_pct": thrust_pct,
                "paper_m_s": paper_m_s,
                "model_m_s": model_m_s,
                "error_pct": _relative_error_pct(model_m_s, paper_m_s),
            }
        )
    trace = turning_trace(params)
    turning = step_response_figures(trace.t_s, trace.heading_change_deg, trace.step_deg)
    table4 = [
        {"figure": key, "paper": paper, "model": turning[key], "error_pct": _relative_error_pct(turning[key], paper)}
        for key, paper in PAPER_TURNING_TEST.items()
    ]
    gps, reason = gps_figures()
    fig6: list[dict[str, Any]] | None = None
    if gps is not None:
        fig6 = []
        for key in ("raw_max_radius_m", "lpf_max_radius_m", "raw_rms_m", "lpf_rms_m"):
            paper = PAPER_GPS_FIGURES_M.get(key)
            model = float(gps[key])
            fig6.append(
                {
                    "figure": key,
                    "paper": paper,
                    "model": model,
                    "error_pct": None if paper is None else _relative_error_pct(model, paper),
                }
            )
    return {
        "table5": table5,
        "table4": table4,
        "table4_settling_margin_pct": settling_margin_pct(trace),
        "fig6": fig6,
        "fig6_skipped": reason or None,
    }


def _print_table(report: dict[str, Any]) -> None:
    print("Table 5 - steady speed against thrust (both sides), towing tank")
    print(f"  {'thrust %':>8}  {'paper m/s':>9}  {'model m/s':>9}  {'error %':>7}")
    for row in report["table5"]:
        print(f"  {row['thrust_pct']:8.0f}  {row['paper_m_s']:9.2f}  {row['model_m_s']:9.3f}  {row['error_pct']:+7.2f}")
    print()
    print("Table 4 - turning test in place, PID kp 0.45 ki 0.01 kd 0.2 at 10 Hz, 0 deg -> 90 deg")
    print(f"  {'figure':<18}  {'paper':>7}  {'model':>7}  {'error %':>7}")
    for row in report["table4"]:
        print(f"  {row['figure']:<18}  {row['paper']:7.2f}  {row['model']:7.2f}  {row['error_pct']:+7.2f}")
    margin = report["table4_settling_margin_pct"]
    print(f"  residual swings stay {margin:.2f} points of the step away from the 5 % band edge")
    print()
    print("Fig. 6 - stationary GPS, 15 min at 10 Hz, LPF alpha 0.8")
    if report["fig6"] is None:
        print(f"  skipped: {report['fig6_skipped']}")
        return
    print(f"  {'figure':<18}  {'paper':>7}  {'model':>7}  {'error %':>7}")
    for row in report["fig6"]:
        paper = "-" if row["paper"] is None else f"{row['paper']:.2f}"
        error = "-" if row["error_pct"] is None else f"{row['error_pct']:+.2f}"
        print(f"  {row['figure']:<18}  {paper:>7}  {row['model']:7.2f}  {error:>7}")


def main(argv: Sequence[str] | None = None) -> int:
    """Print the calibration table (or JSON, or redo the fit)."""
    parser = argparse.ArgumentParser(prog="python -m sitl.calibration", description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--fit", action="store_true", help="redo the fit from the shipped defaults (needs scipy)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    params = BoatParams()
    if args.fit:
        turning = fit_turning(params)
        fitted = replace(params, **turning)
        xu, xuu = fit_surge_drag(fitted)
        fitted = replace(fitted, surge_linear_drag_n_s_m=xu, surge_quadratic_drag_n_s2_m2=xuu)
        values = {**turning, "surge_linear_drag_n_s_m": xu, "surge_quadratic_drag_n_s2_m2": xuu}
        if args.json:
            print(json.dumps(_json_safe({"fitted": values, **_report(fitted)}), indent=2))
        else:
            print("Fitted coefficients (shipped defaults in brackets):")
            for name, value in values.items():
                print(f"  {name:<32} {value:9.4f}  [{getattr(params, name)}]")
            print()
            _print_table(_report(fitted))
        return 0
    report = _report(params)
    if args.json:
        print(json.dumps(_json_safe(report), indent=2))
    else:
        _print_table(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
