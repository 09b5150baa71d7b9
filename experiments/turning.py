"""The paper's turning test in place (Fig. 11, Table 4), with the paper's gains and ours.

``boat-sitl experiment turning-test [--json] [--plot OUT.png] [--seed S] [--on-the-move]``
or ``python -m experiments.turning [--gains paper|tuned|both] ...``.

The cycle, on fixed steps of simulated time (deterministic for a seed):

- physics 100 Hz: :func:`sitl.boat_model.boat_step` on the calibrated boat;
- IMU 50 Hz: :func:`sitl.sensors.imu_measure` gives the AHRS heading and the gyro's yaw
  rate with their noise and biases (what the flight controller's ATTITUDE carries);
- control 10 Hz: the companion's own :func:`companion.control.pid.heading_pid_step` on the
  newest IMU sample, then :func:`companion.control.mixer.mix_thrust` with n0 = 0 (eq. 3-4),
  held until the next step.

The heading starts at 0° and the target is 90°.  The figures are measured on the true
heading, as Table 4: overshoot, 10-90 % rise time and the 5 % settling time
(:func:`sitl.calibration.step_response_figures`).

``"paper_gains"`` is the ``"paper"`` preset (Table 2, derivative of the error as eq. 2);
``"tuned"`` is the ``"tuned"`` preset, the companion's defaults: the derivative on the
gyro's yaw rate and kp = kd = 1.5 (``docs/experiments.md`` explains the design).
``--on-the-move`` adds a check of both gain sets under way, on the ``open-water`` and
``towing-tank-1`` scenarios of :func:`experiments.harness.run_scenario`.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from companion.control.mixer import mix_thrust
from companion.control.pid import GAIN_PRESETS, HeadingGains, PidState, heading_pid_step
from companion.frames import wrap_180_deg
from experiments.common import (
    PAPER_TURNING_TEST,
    Experiment,
    ExperimentError,
    print_table,
    public,
    step_response_figures,
)
from sitl.boat_model import BoatParams, BoatState, boat_step
from sitl.sensors import ImuNoiseParams, ImuState, imu_measure

__all__ = [
    "EXPERIMENTS",
    "GOALS",
    "TurningRun",
    "main",
    "on_the_move",
    "run_turning_test",
    "simulate_turn",
    "turning_figures",
]

PHYSICS_DT_S = 0.01
IMU_EVERY = 2  # 50 Hz
CONTROL_EVERY = 10  # 10 Hz, the paper's loop rate
#: Goals for the tuned controller: at most this overshoot and settling time.
GOALS: dict[str, float] = {"overshoot_pct": 5.0, "settling_time_s": 5.0}
FIGURE_KEYS = ("overshoot_pct", "rise_time_s", "settling_time_s")


@dataclass(frozen=True)
class TurningRun:
    """Time history of one turning test in place.

    Attributes
    ----------
    gains : HeadingGains
    step_deg : float
        Commanded change of heading (target minus start, wrapped), degrees.
    t_s : np.ndarray, shape (n,)
        Time of each physics step from the start, s (the first entry is 0).
    heading_change_deg : np.ndarray, shape (n,)
        True heading minus the start heading, unwrapped, degrees (clockwise positive).
    measured_change_deg : np.ndarray, shape (n,)
        The heading the controller last read, minus the start heading, unwrapped, degrees.
    thrust_port_pct, thrust_stbd_pct : np.ndarray, shape (n,)
        Thrust each side actually gives, percent.
    """

    gains: HeadingGains
    step_deg: float
    t_s: np.ndarray = field(repr=False)
    heading_change_deg: np.ndarray = field(repr=False)
    measured_change_deg: np.ndarray = field(repr=False)
    thrust_port_pct: np.ndarray = field(repr=False)
    thrust_stbd_pct: np.ndarray = field(repr=False)


def simulate_turn(
    gains: HeadingGains,
    seed: int = 0,
    target_deg: float = 90.0,
    initial_heading_deg: float = 0.0,
    duration_s: float = 60.0,
    boat: BoatParams = BoatParams(),
    imu: ImuNoiseParams = ImuNoiseParams(),
    disturbance_yaw_moment_n_m: float = 0.0,
) -> TurningRun:
    """Run the turning test in place with the companion's PID and mixer (module docstring).

    Parameters
    ----------
    gains : HeadingGains
        Heading PID gains; with ``derivative_on_measurement`` the gyro's yaw rate is passed.
    seed : int
        Seed of the IMU noise (``numpy.random.default_rng``).
    target_deg, initial_heading_deg : float
        Target and start heading, degrees clockwise from north (paper: 90 and 0).
    duration_s : float
        Length of the run, s (> 0).
    boat : BoatParams
        The boat model (default: the calibrated PASS Mk. I).
    imu : ImuNoiseParams
        The IMU error model.
    disturbance_yaw_moment_n_m : float
        Constant extra yaw moment, N·m, clockwise positive (0: the paper's calm tank).

    Returns
    -------
    TurningRun

    Raises
    ------
    ExperimentError
        If ``duration_s`` is not positive or an angle is not finite.
    """
    for name, value in (("target_deg", target_deg), ("initial_heading_deg", initial_heading_deg)):
        if not math.isfinite(value):
            raise ExperimentError(f"{name} must be finite, got {value}")
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ExperimentError(f"duration_s must be finite and > 0, got {duration_s}")
    rng = np.random.default_rng(seed)
    state = BoatState(heading_rad=math.radians(float(wrap_180_deg(initial_heading_deg))))
    imu_state = ImuState()
    pid = PidState()
    cmd_port = cmd_stbd = 0.0
    n_steps = int(round(duration_s / PHYSICS_DT_S))
    t = np.zeros(n_steps + 1)
    change = np.zeros(n_steps + 1)
    measured = np.zeros(n_steps + 1)
    port = np.zeros(n_steps + 1)
    stbd = np.zeros(n_steps + 1)
    start_deg = math.degrees(state.heading_rad)
    prev_deg = start_deg
    heading_meas_deg = start_deg
    meas_change = 0.0
    yaw_rate_meas_deg_s = 0.0
    total = 0.0
    for k in range(1, n_steps + 1):
        state = boat_step(state, cmd_port, cmd_stbd, boat, PHYSICS_DT_S, disturbance_yaw_moment_n_m=disturbance_yaw_moment_n_m)
        now_deg = math.degrees(state.heading_rad)
        total += float(wrap_180_deg(now_deg - prev_deg))
        prev_deg = now_deg
        t_s = k * PHYSICS_DT_S
        if k % IMU_EVERY == 0:
            imu_state, reading = imu_measure(imu_state, imu, IMU_EVERY * PHYSICS_DT_S, rng, 0.0, 0.0, state.heading_rad,
                                             state.yaw_rate_rad_s, state.surge_accel_m_s2, state.sway_accel_m_s2)
            new_meas_deg = math.degrees(reading.heading_rad)
            meas_change += float(wrap_180_deg(new_meas_deg - heading_meas_deg))
            heading_meas_deg = new_meas_deg
            yaw_rate_meas_deg_s = math.degrees(reading.gyro_frd_rad_s[2])
        if k % CONTROL_EVERY == 0:
            rate = yaw_rate_meas_deg_s if gains.derivative_on_measurement else None
            pid, out = heading_pid_step(pid, target_deg, heading_meas_deg % 360.0, t_s, gains, rate)
            cmd = mix_thrust(0.0, out.output_pct)  # eq. 3-4 with n0 = 0: in place
            cmd_port, cmd_stbd = cmd.port_pct, cmd.stbd_pct
        t[k], change[k], measured[k] = t_s, total, meas_change
        port[k], stbd[k] = state.thrust_port_pct, state.thrust_stbd_pct
    step = float(wrap_180_deg(target_deg - initial_heading_deg))
    return TurningRun(gains, step, t, change, measured, port, stbd)


def turning_figures(run: TurningRun) -> dict[str, float]:
    """Table 4's figures of a run, on the true heading: overshoot %, rise and settling s."""
    if run.step_deg == 0.0:
        raise ExperimentError("a turning test needs a non-zero step")
    return step_response_figures(run.t_s, run.heading_change_deg, run.step_deg)


def _rounded(figures: dict[str, float]) -> dict[str, float]:
    return {k: round(float(figures[k]), 3) if math.isfinite(figures[k]) else figures[k] for k in FIGURE_KEYS}


def run_turning_test(seed: int = 0, duration_s: float = 60.0, gains: Sequence[str] = ("paper", "tuned")) -> dict[str, Any]:
    """Both controllers on the turning test; the figures next to Table 4's.

    Parameters
    ----------
    seed : int
        Seed of the IMU noise.
    duration_s : float
        Length of each run, s (60 s: four times the paper's settling time).
    gains : sequence of str
        Which of the presets to run (``"paper"``, ``"tuned"``).

    Returns
    -------
    dict
        ``paper_gains`` and ``tuned`` (each present when run): ``{overshoot_pct,
        rise_time_s, settling_time_s}``; ``paper``: Table 4; ``goals`` and
        ``tuned_meets_goals``; ``_runs``: the :class:`TurningRun` of each, for the plot.
    """
    result: dict[str, Any] = {"seed": seed, "paper": dict(PAPER_TURNING_TEST), "goals": dict(GOALS)}
    runs: dict[str, TurningRun] = {}
    for name in gains:
        if name not in GAIN_PRESETS:
            raise ExperimentError(f"unknown gain preset {name!r}; choose from {', '.join(GAIN_PRESETS)}")
        run = simulate_turn(GAIN_PRESETS[name], seed=seed, duration_s=duration_s)
        runs[name] = run
        result["paper_gains" if name == "paper" else name] = _rounded(turning_figures(run))
    if "tuned" in result:
        tuned = result["tuned"]
        result["tuned_meets_goals"] = bool(all(tuned[k] <= v for k, v in GOALS.items()))
    result["_runs"] = runs
    return result


# -- on the move ---------------------------------------------------------------------------------------


def on_the_move(gains: HeadingGains, scenario: str, seed: int = 0, jump_deg: float = 30.0, window_s: float = 10.0) -> dict[str, Any]:
    """How a gain set holds the heading under way, on a scenario of the in-process harness.

    After every jump of the desired heading larger than ``jump_deg`` (a new waypoint, a
    new safety zone), the response is a step: its overshoot past the new desired heading is
    measured over the next ``window_s``.  Outside those windows the desired heading changes
    slowly, and the RMS heading error measures how well it is tracked.

    Returns
    -------
    dict
        ``reached``, ``collisions``, ``min_clearance_m``, ``time_s``,
        ``turn_overshoot_deg`` (largest overshoot past a new desired heading, 0 without a
        jump), ``tracking_rms_deg`` (RMS heading error outside the windows) and
        ``tracking_max_1s_deg`` (the largest 1-s mean of the heading error outside the
        windows: the sensor noise averages out, a slow oscillation does not).
    """
    from companion.io.params import load_params
    from experiments.harness import run_scenario

    params = load_params()
    res = run_scenario(scenario, replace(params, heading_pid=gains), seed=seed)
    t, err, desired = res.t_s, res.error_deg, res.desired_deg
    ok = np.isfinite(err) & np.isfinite(desired)
    t, err, desired = t[ok], err[ok], desired[ok]
    in_window = np.zeros(t.size, dtype=bool)
    overshoot = 0.0
    if t.size > 1:
        jumps = np.flatnonzero(np.abs(wrap_180_deg(np.diff(desired))) > jump_deg) + 1
        for j in jumps:
            sign = math.copysign(1.0, float(wrap_180_deg(desired[j] - desired[j - 1])))
            win = (t >= t[j]) & (t < t[j] + window_s)
            in_window |= win
            # error = desired - heading: past the target is an error of the opposite sign.
            overshoot = max(overshoot, float(np.max(-sign * err[win], initial=0.0)))
    calm = ~in_window
    rms = float(np.sqrt(np.mean(err[calm] ** 2))) if calm.any() else math.nan
    n_avg = 10  # control steps in 1 s (one per scan, 10 Hz)
    max_1s = math.nan
    if err.size >= n_avg:
        kernel = np.ones(n_avg) / n_avg
        smooth = np.convolve(err, kernel, mode="valid")  # mean of samples i .. i + n_avg - 1
        whole_calm = np.convolve(calm.astype(float), kernel, mode="valid") > 1.0 - 1e-9
        if whole_calm.any():
            max_1s = float(np.max(np.abs(smooth[whole_calm])))
    return {
        "reached": bool(res.reached),
        "collisions": int(res.collisions),
        "min_clearance_m": round(float(res.min_clearance_m), 3) if math.isfinite(res.min_clearance_m) else None,
        "time_s": round(float(res.time_s), 2),
        "turn_overshoot_deg": round(overshoot, 2),
        "tracking_rms_deg": round(rms, 2),
        "tracking_max_1s_deg": round(max_1s, 2),
        "_run": res,
    }


# -- the experiment ------------------------------------------------------------------------------------


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--gains", choices=("both", *GAIN_PRESETS), default="both",
                        help="which gain set to run (default both)")
    parser.add_argument("--duration", type=float, default=60.0, metavar="S", help="length of each run, s (default 60)")
    parser.add_argument("--on-the-move", action="store_true",
                        help="also check both gain sets under way (open-water, towing-tank-1)")


def run(args: argparse.Namespace) -> dict[str, Any]:
    """``run(args)`` of the registry: the turning test, optionally the on-the-move check."""
    choice = getattr(args, "gains", "both")
    names = tuple(GAIN_PRESETS) if choice == "both" else (choice,)
    result = run_turning_test(seed=args.seed, duration_s=getattr(args, "duration", 60.0), gains=names)
    if getattr(args, "on_the_move", False):
        result["on_the_move"] = {
            scenario: {name: on_the_move(GAIN_PRESETS[name], scenario, seed=args.seed) for name in names}
            for scenario in ("open-water", "towing-tank-1")
        }
    return result


def print_result(result: dict[str, Any]) -> None:
    """Our figures next to Table 4's."""
    paper = result["paper"]
    header = ["figure", "paper (Table 4)"]
    columns = []
    if "paper_gains" in result:
        header.append("paper gains")
        columns.append(result["paper_gains"])
    if "tuned" in result:
        header += ["tuned", "goal"]
        columns.append(result["tuned"])
    rows = []
    for key in FIGURE_KEYS:
        row: list[Any] = [key, paper[key], *[c[key] for c in columns]]
        if "tuned" in result:
            goal = GOALS.get(key)
            row.append("-" if goal is None else f"<= {goal:g} " + ("met" if result["tuned"][key] <= goal else "NOT MET"))
        rows.append(row)
    print_table(f"Turning test in place, 0 -> 90 deg, 10 Hz, calibrated boat, IMU noise (seed {result['seed']})",
                header, rows)
    gains_line = "  paper gains: kp 0.45, ki 0.01, kd 0.2 on d(error)/dt (Table 2, eq. 2)"
    tuned = GAIN_PRESETS["tuned"]
    tuned_line = (f"  tuned: kp {tuned.kp_pct_per_deg:g}, ki {tuned.ki_pct_per_deg_s:g}, kd {tuned.kd_pct_s_per_deg:g} "
                  f"on the gyro's yaw rate, integral clamp {tuned.integral_limit_pct:g} %")
    print(gains_line)
    print(tuned_line)
    if "on_the_move" in result:
        print()
        rows = []
        for scenario, by_gains in result["on_the_move"].items():
            for name, fig in by_gains.items():
                rows.append([scenario, name, fig["reached"], fig["collisions"], fig["time_s"], fig["turn_overshoot_deg"],
                             fig["tracking_rms_deg"], fig["tracking_max_1s_deg"]])
        print_table("On the move (in-process harness)",
                    ["scenario", "gains", "reached", "collisions", "time s", "turn overshoot deg", "tracking rms deg",
                     "tracking max (1 s mean) deg"], rows)


def plot(result: dict[str, Any], out_path: Path) -> list[Path]:
    """Fig. 11-like panels: heading against time for each controller, and the thrust."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs: dict[str, TurningRun] = result["_runs"]
    fig, (ax_h, ax_t) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    labels = {"paper": "paper gains (Table 2)", "tuned": "tuned"}
    step = next(iter(runs.values())).step_deg
    t_end = 20.0
    ax_h.axhline(step, color="k", lw=0.8, label="target")
    ax_h.axhspan(0.95 * step, 1.05 * step, color="0.85", label="5 % band")
    for k, (name, run) in enumerate(runs.items()):
        colour = f"C{k}"
        ax_h.plot(run.t_s, run.heading_change_deg, colour, label=labels.get(name, name))
        ax_t.plot(run.t_s, run.thrust_port_pct, colour, label=f"{name}: port")
        ax_t.plot(run.t_s, run.thrust_stbd_pct, colour, ls="--", label=f"{name}: starboard")
        t_end = max(t_end, min(float(run.t_s[-1]), 1.2 * float(result.get("paper_gains", {}).get("settling_time_s", 0.0))))
    ax_h.set_ylabel("heading change (deg)")
    ax_h.set_title("Turning test in place, 0 -> 90 deg (cf. Fig. 11)")
    ax_h.legend(loc="lower right", fontsize=8)
    ax_h.grid(True, alpha=0.3)
    ax_t.set_ylabel("thrust (%)")
    ax_t.set_xlabel("time (s)")
    ax_t.set_xlim(0.0, t_end)
    ax_t.legend(loc="upper right", fontsize=8, ncol=2)
    ax_t.grid(True, alpha=0.3)
    fig.tight_layout()
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=100)
    plt.close(fig)
    return [out_path]


EXPERIMENTS: dict[str, Experiment] = {
    "turning-test": Experiment(run, print_result, plot, _add_arguments,
                               "the paper's turning test in place (Table 4), paper gains and tuned"),
}


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m experiments.turning``: the same as ``boat-sitl experiment turning-test``."""
    parser = argparse.ArgumentParser(prog="python -m experiments.turning", description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--plot", metavar="OUT")
    _add_arguments(parser)
    args = parser.parse_args(argv)
    result = run(args)
    if args.json:
        print(json.dumps(public(result)))
    else:
        print_result(result)
    if args.plot:
        for path in plot(result, Path(args.plot)):
            print(f"plot: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
