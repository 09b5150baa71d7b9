"""Heading PID (section 3.2, eq. 1-2, Table 2), in degrees and thrust percent.

::

    e = ψd - ψ                       # eq. 1, wrapped to [-180, 180)
    n = kp·e + ki·∫e dt + kd·ė       # eq. 2

The paper's gains (Table 2: kp = 0.45, ki = 0.01, kd = 0.2) take degrees of heading error
and give thrust percent, so this controller runs in degrees throughout and its gains
carry those units (STYLE.md §8).  Beyond the paper:

- the error is wrapped, so a target of 350° from 10° is -20°, not +340°;
- the integral is clamped (``integral_limit_pct`` bounds ki·∫e) and frozen while the
  output saturates in the direction of the error (anti-windup);
- by default the derivative acts on the measured heading (ė = -dψ/dt when ψd is
  constant), so a jump of the target gives no derivative kick; with a gyro the measured
  yaw rate is used directly.  ``derivative_on_measurement=False`` is the paper's form;
- the output is limited to ±``output_limit_pct``.

Two named gain sets (:data:`GAIN_PRESETS`, :func:`heading_gains_preset`):

- ``"paper"``: Table 2 exactly as the paper ran it, the derivative of the error (eq. 2
  as printed).  On the calibrated boat model it reproduces Table 4 (overshoot 25 %,
  settling about 15 s): with kd = 0.2 the loop is underdamped, ζ ≈ 0.3.
- ``"tuned"``: the companion's defaults in ``params/boat.toml``.  The derivative acts on
  the gyro's yaw rate, and kp = kd = 1.5 place the linearised loop at ωn ≈ 1.5 rad/s,
  ζ ≈ 0.8 (``docs/experiments.md``): about 1 % overshoot and a 5 % settling time under
  3 s for the same 90° turn.

Time comes in as an argument (``t_s``, from message time stamps); the first step has no
Δt and so no integral or derivative term.
"""
from __future__ import annotations

from dataclasses import dataclass
from math import isfinite

from companion.frames import wrap_180_deg
from companion.param_schema import ParamSet, param
from companion.types import clamp, frozen_constructor


class PidInputError(ValueError):
    """A non-finite input, or time going backwards."""


@dataclass(frozen=True, slots=True)
class HeadingGains(ParamSet):
    """Gains and limits of the heading PID (Table 2 defaults)."""

    kp_pct_per_deg: float = param(0.45, lo=0.0, hi=10.0, unit="%/deg", gcs="HDG_KP", cite="paper: Table 2 (eq. 2)",
                                  doc="proportional gain: thrust difference per degree of heading error")
    ki_pct_per_deg_s: float = param(0.01, lo=0.0, hi=10.0, unit="%/(deg s)", gcs="HDG_KI", cite="paper: Table 2 (eq. 2)",
                                    doc="integral gain")
    kd_pct_s_per_deg: float = param(0.2, lo=0.0, hi=10.0, unit="% s/deg", gcs="HDG_KD", cite="paper: Table 2 (eq. 2)",
                                    doc="derivative gain (on the yaw rate with derivative_on_measurement)")
    output_limit_pct: float = param(100.0, lo=0.0, hi=100.0, unit="%", gcs="HDG_OUT_MAX",
                                    doc="the PID output is limited to plus or minus this")
    integral_limit_pct: float = param(20.0, lo=0.0, hi=100.0, unit="%", gcs="HDG_I_MAX",
                                      doc="anti-windup: |ki * integral| never exceeds this")
    derivative_on_measurement: bool = param(True, gcs="HDG_D_ON_MEAS", cite="ours (false: paper, eq. 2)",
                                            doc="damping on the measured heading or yaw rate (no kick when the target jumps); "
                                                "false: the derivative of the error, as eq. 2")


#: Named gain sets: ``"paper"`` is Table 2 with eq. 2's derivative of the error, ``"tuned"``
#: the companion's defaults (``params/boat.toml``); see the module docstring.
GAIN_PRESETS: dict[str, HeadingGains] = {
    "paper": HeadingGains(kp_pct_per_deg=0.45, ki_pct_per_deg_s=0.01, kd_pct_s_per_deg=0.2,  # Table 2
                          derivative_on_measurement=False),  # eq. 2: kd·ė
    "tuned": HeadingGains(kp_pct_per_deg=1.5, ki_pct_per_deg_s=0.01, kd_pct_s_per_deg=1.5,
                          derivative_on_measurement=True),
}


def heading_gains_preset(name: str) -> HeadingGains:
    """The gain set registered under ``name`` in :data:`GAIN_PRESETS`.

    Raises
    ------
    PidInputError
        If ``name`` is not a preset.
    """
    try:
        return GAIN_PRESETS[name]
    except KeyError:
        raise PidInputError(f"unknown gain preset {name!r}; choose from {', '.join(GAIN_PRESETS)}") from None


@dataclass(frozen=True, slots=True)
class PidState:
    integral_deg_s: float = 0.0
    prev_t_s: float | None = None
    prev_error_deg: float | None = None
    prev_heading_deg: float | None = None


@dataclass(frozen=True, slots=True)
class PidOutput:
    """The controller's output and its terms (logged for tuning)."""

    output_pct: float
    error_deg: float
    p_pct: float
    i_pct: float
    d_pct: float
    saturated: bool


def heading_pid_step(
    state: PidState,
    target_deg: float,
    heading_deg: float,
    t_s: float,
    gains: HeadingGains,
    yaw_rate_deg_s: float | None = None,
) -> tuple[PidState, PidOutput]:
    """One step of the heading PID.

    Parameters
    ----------
    state : PidState
        The previous step's state (``PidState()`` to start).
    target_deg, heading_deg : float
        Desired heading ψd and measured heading ψ, clockwise from north.
    t_s : float
        Time of the measurement, seconds (monotonic; from message time stamps).
    gains : HeadingGains
    yaw_rate_deg_s : float, optional
        Measured yaw rate (clockwise positive), used for the derivative on measurement.

    Returns
    -------
    (PidState, PidOutput)
        ``output_pct`` > 0 asks for a clockwise turn (more port thrust, see the mixer).
    """
    if not (isfinite(target_deg) and isfinite(heading_deg) and isfinite(t_s)):
        for name, value in (("target_deg", target_deg), ("heading_deg", heading_deg), ("t_s", t_s)):
            if not isfinite(value):
                raise PidInputError(f"{name} must be finite, got {value}")
    error_deg = float(wrap_180_deg(target_deg - heading_deg))  # eq. 1
    dt_s = None
    prev_t_s = state.prev_t_s
    if prev_t_s is not None:
        dt_s = t_s - prev_t_s
        if dt_s < 0.0:
            raise PidInputError(f"time went backwards: dt = {dt_s} s")
        if dt_s == 0.0:
            dt_s = None

    p_pct = gains.kp_pct_per_deg * error_deg
    d_pct = 0.0
    if gains.derivative_on_measurement:
        if yaw_rate_deg_s is not None:
            d_pct = -gains.kd_pct_s_per_deg * yaw_rate_deg_s
        elif dt_s is not None and state.prev_heading_deg is not None:
            rate = float(wrap_180_deg(heading_deg - state.prev_heading_deg)) / dt_s
            d_pct = -gains.kd_pct_s_per_deg * rate
    elif dt_s is not None and state.prev_error_deg is not None:
        d_pct = gains.kd_pct_s_per_deg * float(wrap_180_deg(error_deg - state.prev_error_deg)) / dt_s

    integral = state.integral_deg_s
    ki = gains.ki_pct_per_deg_s
    limit_pct = gains.output_limit_pct
    if dt_s is not None and ki > 0.0:
        candidate = integral + error_deg * dt_s
        limit = gains.integral_limit_pct / ki
        candidate = clamp(candidate, -limit, limit)
        unsat = p_pct + ki * candidate + d_pct
        pushing_out = abs(unsat) > limit_pct and unsat * error_deg > 0.0
        if not pushing_out:
            integral = candidate
    i_pct = ki * integral

    total = p_pct + i_pct + d_pct  # eq. 2
    output = clamp(total, -limit_pct, limit_pct)
    return (_new_pid_state(integral, t_s, error_deg, heading_deg),
            _new_pid_output(output, error_deg, p_pct, i_pct, d_pct, output != total))


_new_pid_state = frozen_constructor(PidState)
_new_pid_output = frozen_constructor(PidOutput)
