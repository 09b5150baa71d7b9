"""The compiled navigation-filter kernels (companion._kf_kernels) give exactly the NumPy code's answers.

Every comparison runs the same inputs twice, once with the compiled module and once with
``COMPILED`` switched off (the code a machine without a C compiler runs, which is the
filter's NumPy code), and asks for the same floats to the last bit: states, covariances,
posteriors, estimates, counters and errors.  ``NavFilter.feed_imu`` is held, both ways,
to the per-sample calls it stands for, and two harness runs to their recorded results.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion import _kf_kernels
from companion.estimation import kf as kf_module
from companion.estimation.kf import KfParams, NavFilter, process_noise, transition, transition_jacobian
from tests.kernel_paths import both_paths, needs_compiled

pytestmark = needs_compiled(_kf_kernels)


def _both(monkeypatch, fn):
    return both_paths(monkeypatch, _kf_kernels, fn)


def _bits(*arrays: np.ndarray) -> tuple:
    return tuple((a.shape, a.tobytes()) for a in arrays)


def test_the_build_compiled_the_kernels_and_they_agree_with_numpy_here():
    # Otherwise the filter would quietly run its NumPy code and the tests below compare it with itself.
    assert _kf_kernels.__file__.endswith((".so", ".pyd"))
    assert kf_module._KERNELS_AGREE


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


def test_model_and_updates_match_numpy_on_random_states(monkeypatch):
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
        assert _bits(F, Q) == _bits(transition_jacobian(x, accel, dt_s, params), process_noise(dt_s, params))

        def predicted():
            ekf.x = x
            ekf.predict_x()
            return _bits(ekf.x)

        assert _both(monkeypatch, predicted)[1] == _bits(transition(x, accel, dt_s, params))
        i = int(rng.choice([0, 2]))
        z = (float(x[i, 0] + rng.normal() * rng.choice([0.1, 1.0, 10.0])), float(x[i + 1, 0] + rng.normal()))
        var = float(rng.choice([1.0, 0.09, rng.uniform(0.01, 4.0)]))
        info = (float(rng.uniform(0, 1e4)), float(rng.normal() * 100), float(rng.uniform(0, 1e4)))
        eta = (float(rng.normal() * 10), float(rng.normal() * 10))

        def updated():
            ekf.x, ekf.P = x.copy(), P.copy()
            accepted = ekf.update_pair(i, z[0], z[1], var, 13.8)
            after_pair = _bits(ekf.x, ekf.P)
            ekf.update_heading_yaw_rate(info, eta)
            return accepted, after_pair, _bits(ekf.x, ekf.P)

        a, b = _both(monkeypatch, updated)
        assert a == b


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


def test_random_message_sequences_give_the_same_filter(monkeypatch):
    rng = np.random.default_rng(99)
    seen = np.zeros(4, dtype=int)
    for i in range(120):
        overrides, events = _events(rng)
        a, b = _both(monkeypatch, lambda: _replay(overrides, events))
        assert a == b, i
        seen += [a[-1][3] > 0, a[-1][4] > 0, a[-1][5] > 0, a[-1][6] > 0]
    assert seen.min() > 0  # fixes and velocities gated out, position resets, late messages all occurred


def test_a_harness_run_gives_the_same_estimates(monkeypatch):
    # towing-tank-1: IMU at 50 Hz, GPS and LiDAR at 10 Hz, the planner driving on the EKF's position.
    from experiments.harness import run_scenario

    a, b = _both(monkeypatch, lambda: run_scenario("towing-tank-1", seed=0, record=True))
    for name in ("t_s", "north_m", "east_m", "est_north_m", "est_east_m"):
        assert _bits(getattr(a, name)) == _bits(getattr(b, name)), name
    assert a.time_s == b.time_s == 34.2 and a.est_north_m.size == 342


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


@pytest.mark.parametrize("compiled", [True, False])
def test_feed_imu_is_the_per_sample_calls(monkeypatch, compiled):
    # Same state, covariance, priors and posteriors, counters, held and collected readings
    # and errors after every message, the filter left by a failing batch included.
    monkeypatch.setattr(_kf_kernels, "COMPILED", compiled)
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
    assert (sum(taken) > 10000) if compiled else not taken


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


# SHA-256 of t_s, north_m and est_north_m of run_scenario(name, seed=0), with time_s and min_clearance_m.
_HARNESS_RUNS = {
    "towing-tank-1": (34.2, 0.39633046078736317,
                      "c41f3c7593cb9bc71a588e2289341235d65c730b356b88be218718a986b36139",
                      "3d5e4db06c96cc6bc93efae180db19d5f7a6d42a266fb07b1ef5bfe665461a5b",
                      "ee14d97eafeec4086d16ab2efe741a9eb2a87d64368663ddc386dc2342996e60"),
    "kaboat": (34.800000000000004, 0.35370716274034697,
               "201f37256517c7cab459fb803ed16aede37b4a723247673d7ef117b169544005",
               "3430cff34cd001313fb171fe73f30f74b06bb8ccd3b2603b137259774613df90",
               "4d3caadd8841cd4531a2972b940a65202ff0673a8ddcc6c79b72d1e0502d50c2"),
}


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("scenario", sorted(_HARNESS_RUNS))
def test_harness_runs_are_unchanged(monkeypatch, scenario, compiled):
    import hashlib

    from experiments.harness import run_scenario

    monkeypatch.setattr(_kf_kernels, "COMPILED", compiled)
    r = run_scenario(scenario, seed=0, record=True)
    digests = tuple(hashlib.sha256(np.ascontiguousarray(getattr(r, name)).tobytes()).hexdigest()
                    for name in ("t_s", "north_m", "est_north_m"))
    assert (r.time_s, r.min_clearance_m, *digests) == _HARNESS_RUNS[scenario]


def test_an_estimate_is_the_dataclass_built_by_its_constructor():
    fields = (1.5, 2.0, -3.0, 0.25, -0.5, 3.0, -0.01, 0.7, None, 4, True)
    built, constructed = kf_module._new_estimate(*fields), kf_module.NavEstimate(*fields)
    assert type(built) is type(constructed)
    assert built == constructed and hash(built) == hash(constructed) and repr(built) == repr(constructed)
    assert dataclasses.astuple(built) == fields
    with pytest.raises(dataclasses.FrozenInstanceError):
        built.t_s = 0.0  # type: ignore[misc]


@pytest.mark.parametrize("compiled", [True, False])
def test_a_gated_out_fix_keeps_the_posterior_of_the_heading_update(monkeypatch, compiled):
    monkeypatch.setattr(_kf_kernels, "COMPILED", compiled)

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
