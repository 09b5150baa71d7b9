"""GPS filtering: the paper's stationary test (Fig. 6) and a run under way, LPF against EKF.

``boat-sitl experiment gps-stationary [--json] [--plot OUT.png] [--seed S] [--duration S]``
``boat-sitl experiment gps-moving [--json] [--plot OUT.png] [--seed S]``

Both run the SITL's sensor models on the SITL's boat model, and feed them to the
companion's own estimators, on fixed steps of simulated time (deterministic for a seed):

- physics 100 Hz (:func:`sitl.boat_model.boat_step`);
- IMU 50 Hz (:func:`sitl.sensors.imu_measure`): the EKF predicts with the horizontal
  acceleration and is updated with the AHRS heading and the gyro's yaw rate, as the
  companion does with SCALED_IMU and ATTITUDE;
- GPS 10 Hz (:func:`sitl.sensors.gps_error_step`, a wandering bias plus white noise): each
  fix goes to the paper's low-pass filter (:class:`companion.estimation.lpf.PositionLpf`,
  eq. 6-7, α = 0.8) and to the EKF (:class:`companion.estimation.kf.NavFilter`).

Raw, LPF and EKF positions are compared with the truth at every fix.  The receiver starts
warmed up (its bias drawn from the stationary distribution).

``gps-stationary``: 15 minutes at rest, thrusters off.  Keys ``raw_max_radius_m``,
``lpf_max_radius_m``, ``kf_max_radius_m`` (largest distance from the true point) and
``raw_rms_m``, ``lpf_rms_m``, ``kf_rms_m``.  The paper: raw within about 2.8 m, LPF
within about 2.3 m.  A bias that wanders over a minute cannot be told from a boat that
moves slowly, so no filter removes it: the goal at rest is the EKF no worse than the LPF.

``gps-moving``: from rest to 1.5 m/s (60 % thrust, Table 5), a straight leg, a U-turn at
10 °/s (radius about 8.6 m) and an equally long straight leg back; the companion's heading
PID (``"tuned"`` preset) steers on the AHRS heading.  Keys ``raw_rms_m``, ``lpf_rms_m``,
``kf_rms_m`` and ``lpf_lag_m``, ``kf_lag_m``: lag is minus the mean along-track error
against the truth (positive: behind the boat), from the end of the warm-up on.

The GPS bias (σ 0.7 m per axis, wandering over a minute) would add a random ±0.5 m to the
along-track mean of a single run, for raw fixes and both filters alike, and swamp a lag of
a few centimetres.  So the run is made twice with the same noise (same seed: the sensor
models draw the same numbers whatever the boat does), once heading north and once heading
south.  The boat, its sensors in body axes and the controller behave identically; the GPS
errors in NED are the same, but the direction of travel is reversed, so their along-track
part changes sign and cancels in the mean of the pair, leaving the filters' own lag.  The
figures are over both runs; ``raw_lag_m`` shows the cancellation (0 for the raw fixes).
The α = 0.8 LPF lags α/(1 - α) = 4 fixes, 0.4 s, 0.6 m at 1.5 m/s; the goal is the EKF
lagging at most a quarter of that, with a lower RMS error.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from companion.control.mixer import mix_thrust, thrust_for_speed_pct
from companion.control.pid import GAIN_PRESETS, HeadingGains, PidState, heading_pid_step
from companion.estimation.kf import KfParams, NavFilter
from companion.estimation.lpf import PositionLpf
from experiments.common import (
    PAPER_GPS_FIGURES_M,
    Experiment,
    ExperimentError,
    along_track_error_m,
    max_radius_m,
    print_table,
    public,
    rms_m,
)
from sitl.boat_model import BoatParams, BoatState, boat_step
from sitl.sensors import (
    GpsNoiseParams,
    ImuNoiseParams,
    ImuState,
    gps_error_step,
    gps_stationary_state,
    imu_measure,
)

__all__ = [
    "EXPERIMENTS",
    "GpsRun",
    "MovingPlan",
    "main",
    "moving_figures",
    "run_gps_moving",
    "run_gps_stationary",
    "simulate",
    "stationary_figures",
]

PHYSICS_DT_S = 0.01
IMU_EVERY = 2  # 50 Hz
GPS_EVERY = 10  # 10 Hz
CONTROL_EVERY = 10  # 10 Hz
LPF_ALPHA = 0.8  # section 3.3

#: A driver: (t_s, heading_deg, yaw_rate_deg_s, pid_state) -> (port_pct, stbd_pct, pid_state).
Driver = Callable[[float, float, float, PidState], tuple[float, float, PidState]]


@dataclass(frozen=True)
class GpsRun:
    """Truth and the three position estimates at every GPS fix, local NED, m.

    Attributes
    ----------
    t_s : np.ndarray, shape (n,)
        Time of each fix, s.
    true_north_m, true_east_m, true_vel_north_m_s, true_vel_east_m_s : np.ndarray
        The boat's true position (m) and velocity over ground (m/s).
    raw_north_m, raw_east_m : np.ndarray
        The fixes.
    lpf_north_m, lpf_east_m : np.ndarray
        The paper's low-pass filter after each fix.
    kf_north_m, kf_east_m : np.ndarray
        The EKF after each fix.
    kf_gps_rejected : int
        Fixes the EKF's innovation gate rejected.
    """

    t_s: np.ndarray = field(repr=False)
    true_north_m: np.ndarray = field(repr=False)
    true_east_m: np.ndarray = field(repr=False)
    true_vel_north_m_s: np.ndarray = field(repr=False)
    true_vel_east_m_s: np.ndarray = field(repr=False)
    raw_north_m: np.ndarray = field(repr=False)
    raw_east_m: np.ndarray = field(repr=False)
    lpf_north_m: np.ndarray = field(repr=False)
    lpf_east_m: np.ndarray = field(repr=False)
    kf_north_m: np.ndarray = field(repr=False)
    kf_east_m: np.ndarray = field(repr=False)
    kf_gps_rejected: int = 0

    def error(self, which: str) -> tuple[np.ndarray, np.ndarray]:
        """Estimate minus truth (north, east) of ``"raw"``, ``"lpf"`` or ``"kf"``, m."""
        if which not in ("raw", "lpf", "kf"):
            raise ExperimentError(f"which must be 'raw', 'lpf' or 'kf', got {which!r}")
        return getattr(self, f"{which}_north_m") - self.true_north_m, getattr(self, f"{which}_east_m") - self.true_east_m


def simulate(
    duration_s: float,
    seed: int = 0,
    driver: Driver | None = None,
    gps: GpsNoiseParams = GpsNoiseParams(),
    imu: ImuNoiseParams = ImuNoiseParams(),
    kf_params: KfParams = KfParams(),
    boat: BoatParams = BoatParams(),
    alpha: float = LPF_ALPHA,
    initial_heading_deg: float = 0.0,
) -> GpsRun:
    """Run the boat, its sensors and both estimators for ``duration_s`` (module docstring).

    Parameters
    ----------
    duration_s : float
        Simulated time, s (> 0).
    seed : int
        Seed of ``numpy.random.default_rng`` for all the sensor noise.
    driver : callable, optional
        Thrust commands every 0.1 s from the measured heading and yaw rate (see
        :data:`Driver`); ``None`` keeps the thrusters off (the boat stays at rest).
    gps, imu : GpsNoiseParams, ImuNoiseParams
        The SITL's error models.
    kf_params : KfParams
        The EKF's noise levels.
    boat : BoatParams
        The boat model.
    alpha : float
        The LPF constant (the paper: 0.8).
    initial_heading_deg : float
        Heading at the start, degrees clockwise from north.

    Returns
    -------
    GpsRun
    """
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ExperimentError(f"duration_s must be finite and > 0, got {duration_s}")
    if abs(gps.period_s - GPS_EVERY * PHYSICS_DT_S) > 1e-9:
        raise ExperimentError(f"the GPS model must run at 10 Hz here, got {gps.rate_hz} Hz")
    rng = np.random.default_rng(seed)
    gps_state = gps_stationary_state(gps, rng)
    imu_state = ImuState()
    lpf = PositionLpf(alpha)
    kf = NavFilter(kf_params)
    pid = PidState()
    state = BoatState(heading_rad=math.radians(((initial_heading_deg + 180.0) % 360.0) - 180.0))
    cmd_port = cmd_stbd = 0.0
    heading_meas_rad: float | None = None
    yaw_rate_meas_rad_s = 0.0
    n_steps = int(round(duration_s / PHYSICS_DT_S))
    rows: list[tuple[float, ...]] = []
    for k in range(1, n_steps + 1):
        if driver is not None or k == 1:
            state = boat_step(state, cmd_port, cmd_stbd, boat, PHYSICS_DT_S)
        # else: thrusters off and the boat at rest stays exactly where it is
        t_s = k * PHYSICS_DT_S
        if k % IMU_EVERY == 0:
            imu_state, reading = imu_measure(imu_state, imu, IMU_EVERY * PHYSICS_DT_S, rng, 0.0, 0.0, state.heading_rad,
                                             state.yaw_rate_rad_s, state.surge_accel_m_s2, state.sway_accel_m_s2)
            heading_meas_rad = reading.heading_rad
            yaw_rate_meas_rad_s = reading.gyro_frd_rad_s[2]
            if kf.initialised:
                kf.predict_to(t_s, reading.accel_frd_m_s2[:2])
                kf.update_heading(t_s, heading_meas_rad)
                kf.update_yaw_rate(t_s, yaw_rate_meas_rad_s)
        if k % GPS_EVERY == 0:
            gps_state, (err_n, err_e) = gps_error_step(gps_state, gps, gps.period_s, rng)
            raw_n, raw_e = state.north_m + err_n, state.east_m + err_e
            lpf_n, lpf_e = lpf.update(raw_n, raw_e)  # eq. 6-7
            kf.update_gps(t_s, raw_n, raw_e)
            if not kf.initialised and heading_meas_rad is not None:
                kf.update_heading(t_s, heading_meas_rad)
            if kf.initialised:
                est = kf.estimate()
                kf_n, kf_e = est.north_m, est.east_m
            else:  # pragma: no cover - the first fix comes after the first IMU sample
                kf_n, kf_e = raw_n, raw_e
            c, s = math.cos(state.heading_rad), math.sin(state.heading_rad)
            vel_n = state.surge_m_s * c - state.sway_m_s * s
            vel_e = state.surge_m_s * s + state.sway_m_s * c
            rows.append((t_s, state.north_m, state.east_m, vel_n, vel_e, raw_n, raw_e, lpf_n, lpf_e, kf_n, kf_e))
        if driver is not None and k % CONTROL_EVERY == 0 and heading_meas_rad is not None:
            cmd_port, cmd_stbd, pid = driver(t_s, math.degrees(heading_meas_rad) % 360.0,
                                             math.degrees(yaw_rate_meas_rad_s), pid)
    a = np.asarray(rows, dtype=float)
    return GpsRun(*(a[:, i].copy() for i in range(11)), kf_gps_rejected=kf.gps_rejected)  # type: ignore[misc, arg-type]


# -- at rest -------------------------------------------------------------------------------------------


def stationary_figures(run: GpsRun) -> dict[str, float]:
    """Fig. 6's figures: largest and RMS distance from the true point, raw, LPF and EKF."""
    out: dict[str, float] = {}
    for which in ("raw", "lpf", "kf"):
        out[f"{which}_max_radius_m"] = round(max_radius_m(*run.error(which)), 3)
    for which in ("raw", "lpf", "kf"):
        out[f"{which}_rms_m"] = round(rms_m(*run.error(which)), 3)
    return out


def run_gps_stationary(seed: int = 0, duration_s: float = 900.0) -> dict[str, Any]:
    """The paper's 15-minute stationary test (Fig. 6) with the LPF and the EKF.

    Returns
    -------
    dict
        The six figures of :func:`stationary_figures`; ``paper`` (Fig. 6), ``duration_s``,
        ``kf_no_worse_than_lpf`` (RMS), ``kf_gps_rejected``; ``_run`` for the plot.
    """
    run = simulate(duration_s, seed=seed)
    figures = stationary_figures(run)
    return {
        "seed": seed,
        "duration_s": duration_s,
        **figures,
        "paper": dict(PAPER_GPS_FIGURES_M),
        "kf_no_worse_than_lpf": bool(figures["kf_rms_m"] <= figures["lpf_rms_m"]),
        "kf_gps_rejected": run.kf_gps_rejected,
        "_run": run,
    }


# -- under way -----------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class MovingPlan:
    """The run under way: out, a U-turn, and back.

    Attributes
    ----------
    speed_m_s : float
        Cruise speed; the base thrust n0 comes from Table 5 (1.5 m/s: 60 %).
    warmup_s : float
        From rest to cruise, heading north; left out of the figures.
    leg_s : float
        Each straight leg, s.
    turn_rate_deg_s : float
        Rate of the desired heading during the U-turn, °/s.
    turn_deg : float
        Size of the turn, degrees clockwise.
    initial_heading_deg : float
        Heading of the first leg, degrees clockwise from north.
    """

    speed_m_s: float = 1.5
    warmup_s: float = 10.0
    leg_s: float = 30.0
    turn_rate_deg_s: float = 10.0
    turn_deg: float = 180.0
    initial_heading_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("speed_m_s", "warmup_s", "leg_s", "turn_rate_deg_s", "turn_deg"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ExperimentError(f"MovingPlan.{name} must be finite and > 0, got {value}")
        if not math.isfinite(self.initial_heading_deg):
            raise ExperimentError(f"MovingPlan.initial_heading_deg must be finite, got {self.initial_heading_deg}")

    @property
    def turn_start_s(self) -> float:
        """When the U-turn starts, s."""
        return self.warmup_s + self.leg_s

    @property
    def turn_end_s(self) -> float:
        """When the desired heading reaches its final value, s."""
        return self.turn_start_s + self.turn_deg / self.turn_rate_deg_s

    @property
    def duration_s(self) -> float:
        """Warm-up, leg, turn and the leg back, s."""
        return self.turn_end_s + self.leg_s

    def desired_heading_deg(self, t_s: float) -> float:
        """The desired heading at ``t_s``: the first leg's, then ramping by ``turn_deg``."""
        ramp = min(max(t_s - self.turn_start_s, 0.0) * self.turn_rate_deg_s, self.turn_deg)
        return (self.initial_heading_deg + ramp) % 360.0

    def segment(self, t_s: np.ndarray) -> np.ndarray:
        """Label of each time: ``"warmup"``, ``"straight"`` or ``"turn"`` (the turn plus 5 s)."""
        t = np.asarray(t_s, dtype=float)
        label = np.full(t.shape, "straight", dtype=object)
        label[(t >= self.turn_start_s) & (t < self.turn_end_s + 5.0)] = "turn"
        label[t < self.warmup_s] = "warmup"
        return label


def heading_driver(plan: MovingPlan, gains: HeadingGains) -> Driver:
    """The companion's heading PID and mixer following ``plan`` at its cruise thrust."""
    n0_pct = thrust_for_speed_pct(plan.speed_m_s)  # Table 5

    def drive(t_s: float, heading_deg: float, yaw_rate_deg_s: float, pid: PidState) -> tuple[float, float, PidState]:
        pid, out = heading_pid_step(pid, plan.desired_heading_deg(t_s), heading_deg, t_s, gains,
                                    yaw_rate_deg_s if gains.derivative_on_measurement else None)
        cmd = mix_thrust(n0_pct, out.output_pct)  # eq. 3-4
        return cmd.port_pct, cmd.stbd_pct, pid

    return drive


def moving_figures(runs: Sequence[GpsRun], masks: Sequence[np.ndarray] | None = None) -> dict[str, float]:
    """RMS error and lag (minus the mean along-track error, m) of raw, LPF and EKF.

    Parameters
    ----------
    runs : sequence of GpsRun
        The samples of all runs are pooled (the antithetic pair of :func:`run_gps_moving`).
    masks : sequence of np.ndarray of bool, optional
        Which samples of each run to use (default all).
    """
    if masks is None:
        masks = [np.ones(r.t_s.size, dtype=bool) for r in runs]
    if len(masks) != len(runs) or not any(np.any(m) for m in masks):
        raise ExperimentError("no samples to measure")
    out: dict[str, float] = {}
    for which in ("raw", "lpf", "kf"):
        dn = np.concatenate([r.error(which)[0][m] for r, m in zip(runs, masks)])
        de = np.concatenate([r.error(which)[1][m] for r, m in zip(runs, masks)])
        out[f"{which}_rms_m"] = round(rms_m(dn, de), 3)
    for which in ("raw", "lpf", "kf"):
        along = np.concatenate([
            along_track_error_m(getattr(r, f"{which}_north_m")[m], getattr(r, f"{which}_east_m")[m], r.true_north_m[m],
                                r.true_east_m[m], r.true_vel_north_m_s[m], r.true_vel_east_m_s[m])
            for r, m in zip(runs, masks)])
        out[f"{which}_lag_m"] = round(-float(np.nanmean(along)), 3) + 0.0  # no "-0.0"
    return out


def run_gps_moving(seed: int = 0, plan: MovingPlan = MovingPlan()) -> dict[str, Any]:
    """Out, a U-turn and back at 1.5 m/s, the LPF against the EKF (module docstring).

    The plan is run with ``plan.initial_heading_deg`` and with the opposite heading, both
    with ``seed``; the figures pool the two.

    Returns
    -------
    dict
        ``raw_rms_m``, ``lpf_rms_m``, ``kf_rms_m``, ``raw_lag_m``, ``lpf_lag_m``,
        ``kf_lag_m`` after the warm-up; the same for the ``straight`` and ``turn``
        segments; ``mean_speed_m_s``; ``goals`` and whether they are met; ``_runs``.
    """
    runs = []
    plans = (plan, replace(plan, initial_heading_deg=plan.initial_heading_deg + 180.0))
    for p in plans:
        runs.append(simulate(p.duration_s, seed=seed, driver=heading_driver(p, GAIN_PRESETS["tuned"]),
                             initial_heading_deg=p.initial_heading_deg))
    labels = [plan.segment(r.t_s) for r in runs]
    figures = moving_figures(runs, [lab != "warmup" for lab in labels])
    speed = np.concatenate([np.hypot(r.true_vel_north_m_s, r.true_vel_east_m_s)[lab != "warmup"]
                            for r, lab in zip(runs, labels)])
    met_lag = abs(figures["kf_lag_m"]) <= 0.25 * figures["lpf_lag_m"]
    met_rms = figures["kf_rms_m"] < figures["lpf_rms_m"]
    return {
        "seed": seed,
        **figures,
        "straight": moving_figures(runs, [lab == "straight" for lab in labels]),
        "turn": moving_figures(runs, [lab == "turn" for lab in labels]),
        "mean_speed_m_s": round(float(np.mean(speed)), 3),
        "goals": {"kf_lag_le_quarter_lpf": bool(met_lag), "kf_rms_below_lpf": bool(met_rms)},
        "kf_gps_rejected": sum(r.kf_gps_rejected for r in runs),
        "_runs": runs,
        "_plan": plan,
    }


# -- the experiments -----------------------------------------------------------------------------------


def _add_stationary_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=900.0, metavar="S", help="simulated seconds at rest (default 900)")


def _run_stationary(args: argparse.Namespace) -> dict[str, Any]:
    return run_gps_stationary(seed=args.seed, duration_s=getattr(args, "duration", 900.0))


def _run_moving(args: argparse.Namespace) -> dict[str, Any]:
    return run_gps_moving(seed=args.seed)


def print_stationary(result: dict[str, Any]) -> None:
    """Our Fig. 6 figures next to the paper's."""
    paper = result["paper"]
    rows = [[f"{which} {what}", paper.get(f"{which}_{key}"), result[f"{which}_{key}"]]
            for key, what in (("max_radius_m", "max radius m"), ("rms_m", "rms m")) for which in ("raw", "lpf", "kf")]
    print_table(f"GPS at rest, {result['duration_s'] / 60.0:g} min at 10 Hz (cf. Fig. 6; seed {result['seed']})",
                ["figure", "paper (Fig. 6)", "ours"], rows)
    verdict = "met" if result["kf_no_worse_than_lpf"] else "NOT MET"
    print(f"  goal: EKF RMS no worse than the LPF's ({result['kf_rms_m']:.2f} vs {result['lpf_rms_m']:.2f} m): {verdict}")
    print("  a bias that wanders over a minute cannot be filtered away at rest, by either filter")


def print_moving(result: dict[str, Any]) -> None:
    """Raw, LPF and EKF under way: RMS and lag, overall and per segment."""
    rows = []
    for label, fig in (("all (after warm-up)", result), ("straight legs", result["straight"]), ("U-turn", result["turn"])):
        rows.append([label, fig["raw_rms_m"], fig["lpf_rms_m"], fig["kf_rms_m"], fig["raw_lag_m"], fig["lpf_lag_m"],
                     fig["kf_lag_m"]])
    print_table(f"GPS under way at {result['mean_speed_m_s']:.2f} m/s: out, U-turn, back; north-first and "
                f"south-first runs with the same noise (seed {result['seed']})",
                ["segment", "raw rms m", "LPF rms m", "EKF rms m", "raw lag m", "LPF lag m", "EKF lag m"], rows)
    goals = result["goals"]
    print("  paper: no figure under way; the alpha 0.8 LPF lags 0.4 s, 0.6 m at 1.5 m/s")
    print(f"  goal: EKF lag <= LPF lag / 4 ({result['kf_lag_m']:.3f} vs {0.25 * result['lpf_lag_m']:.3f} m): "
          + ("met" if goals["kf_lag_le_quarter_lpf"] else "NOT MET"))
    print(f"  goal: EKF RMS < LPF RMS ({result['kf_rms_m']:.3f} vs {result['lpf_rms_m']:.3f} m): "
          + ("met" if goals["kf_rms_below_lpf"] else "NOT MET"))


def _save(fig: Any, out_path: Path) -> list[Path]:
    import matplotlib.pyplot as plt

    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out_path, dpi=100)
    plt.close(fig)
    return [out_path]


def plot_stationary(result: dict[str, Any], out_path: Path) -> list[Path]:
    """Fig. 6-like scatter: raw fixes, LPF and EKF around the true point, with their circles."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run: GpsRun = result["_run"]
    fig, ax = plt.subplots(figsize=(7, 7))
    styles = (("raw", "0.6", 2.0, "raw fixes"), ("lpf", "C0", 1.0, "LPF (paper, alpha 0.8)"), ("kf", "C3", 1.0, "EKF"))
    for which, colour, size, label in styles:
        dn, de = run.error(which)
        ax.scatter(de, dn, s=size, color=colour, alpha=0.5 if which == "raw" else 0.8, label=label, rasterized=True)
        radius = result[f"{which}_max_radius_m"]
        ax.add_patch(plt.Circle((0.0, 0.0), radius, fill=False, color=colour, ls="--", lw=1.0))
    for key, colour in (("raw_max_radius_m", "k"), ("lpf_max_radius_m", "C0")):
        paper = result["paper"].get(key)
        if paper:
            ax.add_patch(plt.Circle((0.0, 0.0), paper, fill=False, color=colour, ls=":", lw=1.0))
    ax.plot([0.0], [0.0], "k+", ms=4, mew=1.5, label="true position")
    ax.set_aspect("equal")
    lim = 1.1 * max(result["raw_max_radius_m"], result["paper"].get("raw_max_radius_m", 0.0))
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_xlabel("east error (m)")
    ax.set_ylabel("north error (m)")
    ax.set_title(f"GPS at rest, {result['duration_s'] / 60.0:g} min (cf. Fig. 6)\n"
                 "dashed: largest distance, ours; dotted: the paper's")
    ax.legend(loc="upper right", fontsize=8, markerscale=3)
    ax.grid(True, alpha=0.3)
    return _save(fig, out_path)


def plot_moving(result: dict[str, Any], out_path: Path) -> list[Path]:
    """The run under way: track of truth, raw, LPF and EKF, and the along-track error in time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run: GpsRun = result["_runs"][0]
    plan: MovingPlan = result["_plan"]
    fig, (ax_map, ax_err) = plt.subplots(1, 2, figsize=(13, 6), gridspec_kw={"width_ratios": [1, 1.4]})
    ax_map.plot(run.raw_east_m, run.raw_north_m, ".", color="0.6", ms=2, label="raw fixes")
    ax_map.plot(run.lpf_east_m, run.lpf_north_m, color="C0", lw=1.0, label="LPF")
    ax_map.plot(run.kf_east_m, run.kf_north_m, color="C3", lw=1.0, label="EKF")
    ax_map.plot(run.true_east_m, run.true_north_m, "k", lw=1.0, label="truth")
    ax_map.set_aspect("equal")
    ax_map.set_xlabel("east (m)")
    ax_map.set_ylabel("north (m)")
    ax_map.legend(fontsize=8)
    ax_map.grid(True, alpha=0.3)
    ax_map.set_title("track")
    for which, colour in (("raw", "0.6"), ("lpf", "C0"), ("kf", "C3")):
        along = along_track_error_m(getattr(run, f"{which}_north_m"), getattr(run, f"{which}_east_m"), run.true_north_m,
                                    run.true_east_m, run.true_vel_north_m_s, run.true_vel_east_m_s)
        ax_err.plot(run.t_s, along, color=colour, lw=0.8 if which == "raw" else 1.2,
                    label=which)
    ax_err.axvspan(plan.turn_start_s, plan.turn_end_s, color="0.9", label="U-turn")
    ax_err.axvspan(0.0, plan.warmup_s, color="0.95")
    ax_err.axhline(0.0, color="k", lw=0.6)
    ax_err.set_xlabel("time (s)")
    ax_err.set_ylabel("along-track error (m, + ahead)")
    ax_err.legend(fontsize=8)
    ax_err.grid(True, alpha=0.3)
    ax_err.set_title(f"along-track error, first run (lag over the pair: LPF {result['lpf_lag_m']:.2f} m, "
                     f"EKF {result['kf_lag_m']:.2f} m)")
    return _save(fig, out_path)


EXPERIMENTS: dict[str, Experiment] = {
    "gps-stationary": Experiment(_run_stationary, print_stationary, plot_stationary, _add_stationary_arguments,
                                 "15 minutes at rest (Fig. 6): raw, LPF and EKF"),
    "gps-moving": Experiment(_run_moving, print_moving, plot_moving, None,
                             "a straight run and a U-turn at 1.5 m/s: RMS and lag of LPF and EKF"),
}


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m experiments.gps stationary|moving [--json] [--plot OUT] [--seed S]``."""
    parser = argparse.ArgumentParser(prog="python -m experiments.gps", description=__doc__.splitlines()[0])
    parser.add_argument("which", choices=("stationary", "moving"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--plot", metavar="OUT")
    parser.add_argument("--duration", type=float, default=900.0, metavar="S", help="stationary only (default 900)")
    args = parser.parse_args(argv)
    exp = EXPERIMENTS[f"gps-{args.which}"]
    result = exp.run(args)
    if args.json:
        print(json.dumps(public(result)))
    else:
        exp.print_table(result)
    if args.plot and exp.plot is not None:
        for path in exp.plot(result, Path(args.plot)):
            print(f"plot: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
