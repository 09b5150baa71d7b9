"""The compiled navigation-filter kernels (companion.estimation._kernels) against NumPy references.

The model (transition, Jacobian, process noise) is compared with the plain-float model
of ``tests/kf_reference.py`` and the updates with filterpy-style NumPy formulas, within
floating-point tolerance; ``NavFilter.feed_imu`` is held to the per-sample calls it
stands for, exactly, and harness runs to their recorded outcomes.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from companion.estimation import _kernels as _kf_kernels
from companion.estimation import kf as kf_module
from companion.estimation.kf import KfParams, NavFilter
from tests.kf_reference import process_noise, transition, transition_jacobian

TOL = {"rtol": 1e-9, "atol": 1e-12}


def _bits(*arrays: np.ndarray) -> tuple:
    return tuple((a.shape, a.tobytes()) for a in arrays)


def test_the_install_compiled_the_kernels():
    assert _kf_kernels.__file__.endswith((".so", ".pyd"))


def _pair_update_reference(x, P, i, z_i, z_j, var, gate_chi2):
    """The gated update of states i, i + 1 measured directly, R = var·I (Kalman, NumPy)."""
    H = np.zeros((2, 8))
    H[0, i] = H[1, i + 1] = 1.0
    y = np.array([[z_i], [z_j]]) - H @ x
    S = H @ P @ H.T + var * np.eye(2)
    if not (y.T @ np.linalg.solve(S, y)).item() <= gate_chi2:
        return False, x, P
    K = P @ H.T @ np.linalg.inv(S)
    return True, x + K @ y, P - K @ H @ P


def _heading_yaw_rate_reference(x, P, info, eta):
    """The information-form joint update of heading and yaw rate (Woodbury, NumPy)."""
    lam = np.array([[info[0], info[1]], [info[1], info[2]]])
    Ps = P[:, 4:6]
    G = Ps @ np.linalg.inv(np.eye(2) + lam @ P[4:6, 4:6])
    return x + G @ np.array([[eta[0]], [eta[1]]]), P - G @ lam @ Ps.T


def _random_state(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A state and covariance over many scales, with exact zeros of both signs (as after initialisation)."""
    x = rng.normal(size=(8, 1)) * rng.choice([0.01, 1.0, 100.0])
    x[4, 0] = rng.uniform(-3.5, 3.5)
    a = rng.normal(size=(8, 8)) * rng.choice([1e-3, 1.0, 30.0])
    P = a @ a.T + np.eye(8) * 0.01
    if rng.random() < 0.4:
        zero = rng.random((8, 8)) < 0.3
        zero = (zero | zero.T) & ~np.eye(8, dtype=bool)
        P[zero] = rng.choice([0.0, -0.0])
        x[rng.random((8, 1)) < 0.3] = rng.choice([0.0, -0.0])
    return x, P


def test_model_and_updates_match_numpy_on_random_states():
    rng = np.random.default_rng(2024)
    params = KfParams()
    for _ in range(3000):
        x, P = _random_state(rng)
        dt_s = float(rng.choice([0.1, 0.02, rng.uniform(0.0, 1.0), 0.30000000000000004 - 0.2]))
        accel = None if rng.random() < 0.2 else (float(rng.normal()), float(rng.normal()))
        ekf = kf_module._BoatEkf(params)
        ekf.dt_s, ekf.accel_frd_m_s2 = dt_s, accel
        F, Q = np.empty((8, 8)), np.empty((8, 8))
        a_fwd, a_stbd = accel or (0.0, 0.0)
        _kf_kernels.jacobian_and_noise(F, Q, x, a_fwd, a_stbd, accel is not None, dt_s, params.accel_bias_tau_s,
                                       params.accel_noise_m_s2**2, params.yaw_accel_noise_rad_s2**2,
                                       params.accel_bias_sigma_m_s2**2)
        assert_allclose(F, transition_jacobian(x, accel, dt_s, params), **TOL)
        assert_allclose(Q, process_noise(dt_s, params), **TOL)
        ekf.x = x
        ekf.predict_x()
        assert_allclose(ekf.x, transition(x, accel, dt_s, params), **TOL)
        i = int(rng.choice([0, 2]))
        z = (float(x[i, 0] + rng.normal() * rng.choice([0.1, 1.0, 10.0])), float(x[i + 1, 0] + rng.normal()))
        var = float(rng.choice([1.0, 0.09, rng.uniform(0.01, 4.0)]))
        info = (float(rng.uniform(0, 1e4)), float(rng.normal() * 100), float(rng.uniform(0, 1e4)))
        eta = (float(rng.normal() * 10), float(rng.normal() * 10))
        ekf.x, ekf.P = x.copy(), P.copy()
        accepted = ekf.update_pair(i, z[0], z[1], var, 13.8)
        want_accepted, want_x, want_P = _pair_update_reference(x, P, i, z[0], z[1], var, 13.8)
        assert accepted == want_accepted
        scale = np.abs(P).max()
        assert_allclose(ekf.x, want_x, rtol=1e-7, atol=1e-9 * max(1.0, np.abs(x).max()))
        assert_allclose(ekf.P, want_P, rtol=1e-7, atol=1e-9 * scale)
        before_x, before_P = ekf.x.copy(), ekf.P.copy()
        ekf.update_heading_yaw_rate(info, eta)
        want_x, want_P = _heading_yaw_rate_reference(before_x, before_P, info, eta)
        assert_allclose(ekf.x, want_x, rtol=1e-6, atol=1e-8 * max(1.0, np.abs(before_x).max()))
        assert_allclose(ekf.P, want_P, rtol=1e-6, atol=1e-8 * scale)


def _random_start(rng: np.random.Generator) -> tuple[dict, float, float, float]:
    """Random filter parameter overrides, then a start time, heading and yaw rate."""
    overrides = {}
    if rng.random() < 0.3:
        overrides["imu_window_s"] = float(rng.choice([0.0, 0.05, 0.5]))
    if rng.random() < 0.3:
        overrides["max_predict_dt_s"] = float(rng.choice([0.1, 0.35]))
    if rng.random() < 0.3:
        overrides["gps_reset_s"] = float(rng.choice([0.5, 2.0]))
    t_s = float(rng.uniform(0, 5))
    return overrides, t_s, float(rng.uniform(-3.1, 3.1)), float(rng.normal(0, 0.3))


def _events(rng: np.random.Generator) -> tuple[dict, list]:
    """Random filter parameters and a random message sequence: IMU samples at 50 Hz with
    jumps, repeats and long gaps, dropped accelerations, GPS with outliers (gated out, then
    resets), GPS velocities, late messages, the initialisation in any order."""
    overrides, t_s, psi_rad, rate_rad_s = _random_start(rng)
    events = []
    north_m, east_m = 0.0, 0.0
    for k in range(int(rng.integers(50, 300))):
        u = rng.random()
        if u < 0.03:
            t_s += float(rng.choice([0.26, 0.3, 1.5, 3.7]))
        elif u > 0.05:
            t_s = round(t_s + 0.02, 10) if rng.random() < 0.5 else t_s + 0.02
        psi_rad = (psi_rad + rate_rad_s * 0.02 + math.pi) % (2 * math.pi) - math.pi
        north_m, east_m = north_m + 0.02 * math.cos(psi_rad), east_m + 0.02 * math.sin(psi_rad)
        accel = None if rng.random() < 0.1 else (float(rng.normal(0, 0.3)), float(rng.normal(0, 0.3)))
        events.append(("predict_to", (t_s, accel)))
        if rng.random() < 0.9:
            events.append(("update_heading", (t_s, psi_rad + float(rng.normal(0, 0.05)))))
        if rng.random() < 0.9:
            events.append(("update_yaw_rate", (t_s, rate_rad_s + float(rng.normal(0, 0.02)))))
        if k % 5 == 0 or rng.random() < 0.05:
            fix_t_s = t_s - 0.05 if rng.random() < 0.03 else t_s
            outlier_m = float(rng.choice([0.0, 0.0, 0.0, 0.0, 8.0, 50.0]))
            sigma_m = None if rng.random() < 0.7 else float(rng.uniform(0.3, 3.0))
            events.append(("update_gps", (fix_t_s, north_m + outlier_m + float(rng.normal(0, 0.7)),
                                          east_m + float(rng.normal(0, 0.7)), sigma_m)))
            if rng.random() < 0.2:
                events.append(("update_gps_velocity", (fix_t_s, float(rng.normal(0, 1)),
                                                       float(rng.normal(0, 1) + rng.choice([0.0, 20.0])))))
            if rng.random() < 0.05:
                events.append(("update_heading", (t_s - 0.01, psi_rad)))
            events.append(("estimate", ()))
        if rng.random() < 0.02:
            events.append(("accel_bias_frd_m_s2", None))
    return overrides, events


def _replay(overrides: dict, events: list) -> list:
    kf = NavFilter(KfParams(**overrides))
    out = []
    for name, args in events:
        try:
            result = getattr(kf, name) if args is None else getattr(kf, name)(*args)
        except (ValueError, RuntimeError) as exc:
            result = type(exc).__name__
        if dataclasses.is_dataclass(result):
            result = dataclasses.astuple(result)
        e = kf._ekf
        out.append((name, result, _bits(e.x, e.P, e.x_post, e.P_post), kf.gps_rejected, kf.gps_resets,
                    kf.gps_velocity_rejected, kf.out_of_order_dropped, kf.initialised))
    return out


def _exact(value):
    """A value comparable to the last bit: floats by their hex form, arrays by their bytes."""
    if isinstance(value, float):
        return float.hex(value)
    if isinstance(value, np.ndarray):
        return _bits(value)
    if isinstance(value, (tuple, list)):
        return type(value).__name__, tuple(_exact(v) for v in value)
    if dataclasses.is_dataclass(value):
        return _exact(dataclasses.astuple(value))
    return value


def _filter_state(kf: NavFilter) -> tuple:
    """Everything the filter holds, its filterpy EKF's arrays included."""
    e = kf._ekf
    arrays = (e.x, e.P, e.x_post, e.P_post, e.x_prior, e.P_prior)
    return _exact((arrays, sorted((k, v) for k, v in vars(kf).items() if k not in ("_ekf", "_F_Q", "params"))))


def _feed_by_calls(kf: NavFilter, times_s, accels, headings_rad, yaw_rates_rad_s) -> None:
    """What NavFilter.feed_imu is documented to be."""
    if not len(accels) == len(headings_rad) == len(yaw_rates_rad_s) == len(times_s):
        raise kf_module.KfInputError("lengths")
    for t_s, accel, heading_rad, yaw_rate_rad_s in zip(times_s, accels, headings_rad, yaw_rates_rad_s):
        kf.predict_to(t_s, accel[:2])
        kf.update_heading(t_s, heading_rad)
        kf.update_yaw_rate(t_s, yaw_rate_rad_s)


def _imu_batches(rng: np.random.Generator) -> tuple[dict, list]:
    """Random parameters and messages with the IMU samples in batches of 0-12: in time
    order at 50 Hz with repeats and gaps of every length, between GPS fixes, estimates and
    predictions without acceleration; sometimes with a non-finite, late or malformed value, other element types (NumPy
    scalars and arrays, ints, lists, rows of three), or sequences of different lengths."""
    overrides, t_s, psi_rad, rate_rad_s = _random_start(rng)
    events = []
    north_m, east_m = 0.0, 0.0
    for _ in range(int(rng.integers(10, 60))):
        n = int(rng.choice([0, 1, 5, 5, 5, rng.integers(2, 13)]))
        times, accels, headings, yaw_rates = [], [], [], []
        for _ in range(n):
            u = rng.random()
            if u < 0.04:
                t_s += float(rng.choice([0.07, 0.26, 0.3, 1.5, 3.7]))
            elif u > 0.08:
                t_s = round(t_s + 0.02, 10) if rng.random() < 0.5 else t_s + 0.02
            psi_rad = (psi_rad + rate_rad_s * 0.02 + math.pi) % (2 * math.pi) - math.pi
            north_m, east_m = north_m + 0.02 * math.cos(psi_rad), east_m + 0.02 * math.sin(psi_rad)
            times.append(t_s)
            accels.append((float(rng.normal(0, 0.3)), float(rng.normal(0, 0.3)), -9.81))
            headings.append(psi_rad + float(rng.normal(0, 0.05)))
            yaw_rates.append(rate_rad_s + float(rng.normal(0, 0.02)))
        if n and rng.random() < 0.25:  # one bad or unusual value
            i, kind = int(rng.integers(n)), int(rng.integers(11))
            bad = float(rng.choice([math.nan, math.inf, -math.inf]))
            if kind == 0:
                times[i] = bad
            elif kind == 1:
                accels[i] = (accels[i][0], bad)
            elif kind == 2:
                headings[i] = bad
            elif kind == 3:
                yaw_rates[i] = bad
            elif kind == 4:
                times[i] -= float(rng.choice([0.01, 1.0]))  # late: predict_to raises
            elif kind == 5:
                accels[i] = [(0.1,), (0.1,), None, "ab", (0.1, "x")][int(rng.integers(5))]
            elif kind == 6:
                times = np.array(times)
                headings = [np.float64(h) for h in headings]
            elif kind == 7:
                accels = np.array(accels)
            elif kind == 8:
                accels = [list(a[:2]) for a in accels]
                times[i] = int(math.ceil(times[i])) if i == n - 1 else times[i]
            elif kind == 9:
                yaw_rates = yaw_rates[:-1]
            else:
                headings[i] = True  # a bool is an int: the calls take it as 1.0
        events.append(("feed", (times, accels, headings, yaw_rates)))
        if rng.random() < 0.8:
            outlier_m = float(rng.choice([0.0, 0.0, 0.0, 0.0, 8.0, 50.0]))
            events.append(("update_gps", (t_s, north_m + outlier_m + float(rng.normal(0, 0.7)),
                                          east_m + float(rng.normal(0, 0.7)))))
            if rng.random() < 0.1:
                events.append(("update_heading", (t_s, psi_rad)))
            if rng.random() < 0.7:
                events.append(("estimate", ()))
        if rng.random() < 0.15:  # an interval without acceleration
            t_s += 0.01
            events.append(("predict_to", (t_s,)))
    return overrides, events


def _replay_batches(overrides: dict, events: list, batched: bool) -> list:
    kf = NavFilter(KfParams(**overrides))
    out = []
    for name, args in events:
        try:
            if name == "feed":
                result = kf.feed_imu(*args) if batched else _feed_by_calls(kf, *args)
            else:
                result = getattr(kf, name)(*args)
        except (ValueError, RuntimeError, TypeError) as exc:
            result = type(exc).__name__, str(exc) if name != "feed" or not str(exc).startswith(
                ("times, accelerations", "lengths")) else "lengths"
        out.append((name, _exact(result), _filter_state(kf)))
    return out


def test_feed_imu_is_the_per_sample_calls(monkeypatch):
    # Same state, covariance, priors and posteriors, counters, held and collected readings
    # and errors after every message, the filter left by a failing batch included.
    kernel, taken = _kf_kernels.extend_imu_window, []

    def counted(*args):
        out = kernel(*args)
        taken.append(out[0] - args[6])  # samples collected in one pass
        return out

    monkeypatch.setattr(_kf_kernels, "extend_imu_window", counted)
    rng = np.random.default_rng(31)
    seen = set()
    for i in range(150):
        overrides, events = _imu_batches(rng)
        a = _replay_batches(overrides, events, batched=False)
        assert _replay_batches(overrides, events, batched=True) == a, i
        seen.update(r[1][1][0] for r in a if r[0] == "feed" and r[1] is not None)  # ("tuple", (name, message))
        seen.update(("gated out",) for r in a if r[0] == "update_gps" and r[1] is False)
    assert {"KfInputError", "KfTimeError", "ValueError", "TypeError", ("gated out",)} <= seen
    assert sum(taken) > 10000


def test_feed_imu_before_initialisation_and_empty():
    kf, ref = NavFilter(), NavFilter()
    early = [0.02, 0.04], [(0.3, 0.0)] * 2, [0.4, 0.45], [0.02] * 2  # held: no GPS yet, then too old for the fix
    times, accels, headings, yaw_rates = [1.5, 1.52, 1.54], [(0.1, 0.0)] * 3, [0.5, 0.51, 0.52], [0.01] * 3
    kf.feed_imu(*early)
    _feed_by_calls(ref, *early)
    for f in (kf, ref):
        f.update_gps(1.5, 1.0, 2.0)
        f.feed_imu([], [], [], [])
    assert not kf.initialised and _filter_state(kf) == _filter_state(ref)
    kf.feed_imu(times, accels, headings, yaw_rates)  # initialised by the first heading, the rest collected
    _feed_by_calls(ref, times, accels, headings, yaw_rates)
    assert kf.initialised and len(kf._headings) == 2 and _filter_state(kf) == _filter_state(ref)
    with pytest.raises(kf_module.KfInputError):
        kf.feed_imu([0.2], [], [0.5], [0.0])
    assert _filter_state(kf) == _filter_state(ref)


# (time_s, min_clearance_m, RMS position error of the estimate in m: 0.031 and 0.649 recorded)
# of run_scenario(name, seed=0); the KABOAT course's GPS has a slow error the filter follows
_HARNESS_RUNS = {"towing-tank-1": (34.2, 0.396, 0.1), "kaboat": (34.8, 0.354, 0.8)}


@pytest.mark.parametrize("scenario", sorted(_HARNESS_RUNS))
def test_harness_runs_keep_their_outcome_and_the_estimate_follows_the_boat(scenario):
    from experiments.harness import run_scenario

    r = run_scenario(scenario, seed=0, record=True)
    time_s, clearance_m, rms_m = _HARNESS_RUNS[scenario]
    assert r.reached and r.collisions == 0
    assert r.time_s == pytest.approx(time_s, abs=1.0) and r.min_clearance_m == pytest.approx(clearance_m, abs=0.05)
    # The EKF's position at each recorded step against the true one.
    assert r.est_north_m.size == r.north_m.size == round(r.time_s * 10)
    err = np.hypot(r.est_north_m - r.north_m, r.est_east_m - r.east_m)
    assert float(np.sqrt(np.mean(err**2))) < rms_m


def test_an_estimate_is_the_dataclass_built_by_its_constructor():
    fields = (1.5, 2.0, -3.0, 0.25, -0.5, 3.0, -0.01, 0.7, None, 4, True, 12.5, True)
    built, constructed = kf_module._new_estimate(*fields), kf_module.NavEstimate(*fields)
    assert type(built) is type(constructed)
    assert built == constructed and hash(built) == hash(constructed) and repr(built) == repr(constructed)
    assert dataclasses.astuple(built) == fields
    with pytest.raises(dataclasses.FrozenInstanceError):
        built.t_s = 0.0  # type: ignore[misc]


def test_a_gated_out_fix_keeps_the_posterior_of_the_heading_update():

    def run(fuse_first: bool) -> tuple:
        kf = NavFilter()
        kf.update_gps(0.0, 0.0, 0.0)
        kf.update_heading(0.0, 0.3)
        for k in range(1, 6):
            kf.predict_to(0.02 * k, (0.1, -0.05))
            kf.update_heading(0.02 * k, 0.3 + 0.01 * k)
            kf.update_yaw_rate(0.02 * k, 0.05)
        if fuse_first:
            kf.fuse_pending()
        accepted = kf.update_gps(0.1, 500.0, -400.0)  # far outside the gate
        e = kf._ekf
        return accepted, kf.gps_rejected, _bits(e.x, e.P, e.x_post, e.P_post), dataclasses.astuple(kf.estimate())

    together, fused_first = run(False), run(True)
    assert together == fused_first
    assert together[:2] == (False, 1)
    assert together[2][0] == together[2][2] and together[2][1] == together[2][3]  # x_post, P_post are x, P
