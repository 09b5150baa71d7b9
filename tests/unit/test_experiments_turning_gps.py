"""The turning-test and GPS experiments, their metrics on signals with known answers, the CLI."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from companion.control.pid import GAIN_PRESETS, PidInputError, heading_gains_preset
from experiments import cli
from experiments.common import (
    Experiment,
    ExperimentError,
    along_track_error_m,
    max_radius_m,
    public,
    rms_m,
    step_response_figures,
)
from experiments.gps import GpsRun, MovingPlan, moving_figures, run_gps_moving, run_gps_stationary
from experiments.turning import GOALS, run_turning_test, simulate_turn, turning_figures
from sitl.calibration import PAPER_GPS_FIGURES_M, PAPER_TURNING_TEST

# -- metrics on signals whose answers are known --------------------------------------------------------


def _ramp_overshoot_signal() -> tuple[np.ndarray, np.ndarray]:
    """Up at 1/s to 1.2, down at 0.2/s to 1.0 (reached at t = 2.2 s), then flat."""
    t = np.round(np.arange(0.0, 10.0 + 1e-9, 0.01), 10)
    y = np.where(t <= 1.2, t, np.maximum(1.2 - 0.2 * (t - 1.2), 1.0))
    return t, y


@pytest.mark.parametrize("step", [1.0, 90.0, -90.0])
def test_step_figures_of_a_hand_computed_response(step):
    t, y = _ramp_overshoot_signal()
    f = step_response_figures(t, y * step, step)
    # Peak 1.2: 20 % overshoot.  10 % at t = 0.1, 90 % at t = 0.9: rise 0.8 s.  Last exit from
    # the 5 % band: 1.2 - 0.2 (t - 1.2) = 1.05 at t = 1.95 s.
    assert_allclose([f["overshoot_pct"], f["rise_time_s"], f["settling_time_s"]], [20.0, 0.8, 1.95], atol=1e-6)


def test_step_figures_of_a_second_order_system():
    zeta, wn = 0.5, 2.0
    wd = wn * math.sqrt(1.0 - zeta**2)
    t = np.arange(0.0, 20.0, 0.001)
    y = 1.0 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1.0 - zeta**2) * np.sin(wd * t))
    f = step_response_figures(t, y, 1.0)
    assert f["overshoot_pct"] == pytest.approx(100.0 * math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta**2)), abs=0.01)
    assert f["overshoot_pct"] == pytest.approx(16.30, abs=0.01)


def test_rms_and_max_radius():
    dn, de = [3.0, 0.0, -3.0, 0.0], [4.0, 0.0, -4.0, 0.0]
    assert rms_m(dn, de) == pytest.approx(math.sqrt(50.0 / 4.0))
    assert max_radius_m(dn, de) == pytest.approx(5.0)
    with pytest.raises(ExperimentError):
        rms_m([], [])
    with pytest.raises(ExperimentError):
        max_radius_m([1.0], [1.0, 2.0])


def test_along_track_error_sign_and_slow_samples():
    truth_e = np.array([0.0, 1.0, 2.0, 2.0])
    est_n = np.array([0.3, 0.3, 0.3, 0.0])
    est_e = truth_e - 0.6  # 0.6 m behind a boat going east, 0.3 m off to the north
    vel_e = np.array([1.0, 1.0, 1.0, 0.0])  # the last sample at rest: no direction of travel
    along = along_track_error_m(est_n, est_e, np.zeros(4), truth_e, np.zeros(4), vel_e)
    assert_allclose(along[:3], [-0.6, -0.6, -0.6])
    assert math.isnan(along[3])


def test_lag_of_the_paper_lpf_on_a_noise_free_straight_run():
    # x_k = 0.8 x_{k-1} + 0.2 z_k behind a point moving at 1.5 m/s, fixes at 10 Hz: in steady
    # state the filter trails by alpha / (1 - alpha) fixes, 4 x 0.1 s x 1.5 m/s = 0.6 m.
    t = np.arange(1, 601) * 0.1
    north = 1.5 * t
    lpf = np.empty_like(north)
    est = north[0]
    for k, z in enumerate(north):
        est = 0.8 * est + 0.2 * z
        lpf[k] = est
    z0 = np.zeros_like(t)
    run = GpsRun(t, north, z0, np.full_like(t, 1.5), z0, north, z0, lpf, z0, north, z0)
    fig = moving_figures([run], [t > 10.0])
    assert fig["lpf_lag_m"] == pytest.approx(0.6, abs=1e-9)
    assert fig["lpf_rms_m"] == pytest.approx(0.6, abs=1e-9)
    assert fig["raw_lag_m"] == 0.0 and fig["kf_rms_m"] == 0.0


def test_public_drops_private_keys_and_non_finite_numbers():
    result = {"a": 1.0, "b": math.inf, "_run": object(), "c": {"d": math.nan, "_e": 2, "f": np.float64(3.5)}}
    assert public(result) == {"a": 1.0, "b": None, "c": {"d": None, "f": 3.5}}
    json.dumps(public(result))


# -- gain presets ----------------------------------------------------------------------------------------


def test_gain_presets():
    paper = heading_gains_preset("paper")
    assert (paper.kp_pct_per_deg, paper.ki_pct_per_deg_s, paper.kd_pct_s_per_deg) == (0.45, 0.01, 0.2)  # Table 2
    assert paper.derivative_on_measurement is False  # eq. 2: kd on the derivative of the error
    tuned = heading_gains_preset("tuned")
    assert (tuned.kp_pct_per_deg, tuned.kd_pct_s_per_deg, tuned.derivative_on_measurement) == (1.5, 1.5, True)
    with pytest.raises(PidInputError, match="unknown gain preset 'fast'"):
        heading_gains_preset("fast")


# -- the turning test ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def turning():
    return run_turning_test(seed=0)


@pytest.mark.parametrize("key", ["overshoot_pct", "rise_time_s", "settling_time_s"])
def test_turning_test_with_the_paper_gains_reproduces_table_4(turning, key):
    assert turning["paper_gains"][key] == pytest.approx(PAPER_TURNING_TEST[key], rel=0.20)


def test_turning_test_tuned_meets_its_goals(turning):
    tuned = turning["tuned"]
    assert tuned["overshoot_pct"] <= GOALS["overshoot_pct"] == 5.0
    assert tuned["settling_time_s"] <= GOALS["settling_time_s"] == 5.0
    assert tuned["settling_time_s"] < turning["paper_gains"]["settling_time_s"] / 3.0  # three times faster
    assert turning["tuned_meets_goals"] is True
    assert set(public(turning)) >= {"paper_gains", "tuned", "paper"}


@pytest.mark.parametrize("seed", [1, 2])
def test_tuned_meets_its_goals_for_other_noise(seed):
    f = turning_figures(simulate_turn(GAIN_PRESETS["tuned"], seed=seed, duration_s=20.0))
    assert f["overshoot_pct"] <= 5.0 and f["settling_time_s"] <= 5.0


def test_turning_test_is_deterministic_for_a_seed():
    a = simulate_turn(GAIN_PRESETS["tuned"], seed=3, duration_s=5.0)
    b = simulate_turn(GAIN_PRESETS["tuned"], seed=3, duration_s=5.0)
    assert np.array_equal(a.heading_change_deg, b.heading_change_deg)
    assert a.step_deg == 90.0


def test_turning_test_rejects_bad_input():
    with pytest.raises(ExperimentError, match="duration_s"):
        simulate_turn(GAIN_PRESETS["tuned"], duration_s=0.0)
    with pytest.raises(ExperimentError, match="unknown gain preset"):
        run_turning_test(gains=("nope",))


# -- GPS -------------------------------------------------------------------------------------------------


def test_gps_stationary_reproduces_fig_6_and_the_ekf_is_no_better_than_honest():
    r = run_gps_stationary(seed=0)
    assert r["raw_max_radius_m"] == pytest.approx(PAPER_GPS_FIGURES_M["raw_max_radius_m"], rel=0.15)
    assert r["lpf_max_radius_m"] == pytest.approx(PAPER_GPS_FIGURES_M["lpf_max_radius_m"], rel=0.15)
    assert r["lpf_rms_m"] < r["raw_rms_m"]
    # The bias wanders over a minute: at rest neither filter removes it.  The EKF stays
    # within 3 % of the LPF (it is 1 % worse on this seed: reported, not hidden).
    assert r["kf_rms_m"] == pytest.approx(r["lpf_rms_m"], rel=0.03)
    assert r["kf_max_radius_m"] == pytest.approx(r["lpf_max_radius_m"], rel=0.05)
    assert r["kf_gps_rejected"] == 0
    assert set(public(r)) >= {"raw_max_radius_m", "lpf_max_radius_m", "kf_max_radius_m", "raw_rms_m", "lpf_rms_m",
                              "kf_rms_m"}


@pytest.fixture(scope="module")
def moving():
    return run_gps_moving(seed=0)


def test_gps_moving_lags_and_errors(moving):
    assert moving["mean_speed_m_s"] == pytest.approx(1.5, abs=0.05)
    assert moving["raw_lag_m"] == pytest.approx(0.0, abs=0.005)  # the pair cancels the GPS bias exactly
    assert moving["lpf_lag_m"] == pytest.approx(0.6, abs=0.05)  # 4 fixes at 1.5 m/s
    assert abs(moving["kf_lag_m"]) <= 0.25 * moving["lpf_lag_m"]
    assert moving["kf_rms_m"] < moving["lpf_rms_m"]
    assert moving["goals"] == {"kf_lag_le_quarter_lpf": True, "kf_rms_below_lpf": True}
    assert set(public(moving)) >= {"raw_rms_m", "lpf_rms_m", "kf_rms_m", "lpf_lag_m", "kf_lag_m"}


def test_moving_plan_segments():
    plan = MovingPlan()
    assert plan.duration_s == pytest.approx(10.0 + 30.0 + 18.0 + 30.0)
    assert plan.desired_heading_deg(0.0) == 0.0
    assert plan.desired_heading_deg(plan.turn_start_s + 4.5) == pytest.approx(45.0)
    assert plan.desired_heading_deg(1000.0) == pytest.approx(180.0)
    assert list(plan.segment(np.array([5.0, 20.0, 45.0, 80.0]))) == ["warmup", "straight", "turn", "straight"]
    with pytest.raises(ExperimentError):
        MovingPlan(speed_m_s=0.0)


# -- the command line ------------------------------------------------------------------------------------


def test_registry_has_the_experiments_and_refuses_duplicates():
    registry = cli.load_experiments()
    assert {"turning-test", "gps-stationary", "gps-moving"} <= set(registry)
    assert all(isinstance(e, Experiment) for e in registry.values())
    with pytest.raises(ExperimentError, match="already registered"):
        cli.register("turning-test", Experiment(lambda a: {}, lambda r: None))


def test_experiment_json(capsys):
    assert cli.main(["experiment", "turning-test", "--json", "--gains", "tuned", "--duration", "20"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["tuned"]) == {"overshoot_pct", "rise_time_s", "settling_time_s"}
    assert out["paper"] == PAPER_TURNING_TEST and "paper_gains" not in out


def test_experiment_table_and_plot(capsys, tmp_path):
    png = tmp_path / "turn.png"
    assert cli.main(["experiment", "turning-test", "--duration", "20", "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "paper (Table 4)" in text and "25.37" in text and f"plot: {png}" in text
    assert png.stat().st_size > 10_000


def test_unknown_experiment_and_list(capsys):
    assert cli.main(["experiment", "nope"]) == 2
    assert "unknown experiment 'nope'" in capsys.readouterr().err
    assert cli.main(["experiment", "--list"]) == 0
    assert "gps-moving" in capsys.readouterr().out


def test_other_command_lines_go_to_the_sitl_unchanged(monkeypatch):
    import sitl.cli

    seen = []
    views = []
    monkeypatch.setattr(sitl.cli, "main", lambda argv, view_factory=None: seen.append(list(argv)) or views.append(view_factory) or 7)
    argv = ["--scenario", "towing-tank-1", "--duration", "5"]
    assert cli.main(argv) == 7
    assert cli.main(["run", "--fast"]) == 7
    assert seen == [argv, ["run", "--fast"]]
    assert all(callable(v) for v in views)  # the ground-truth view (boat-sitl --view), handed in
