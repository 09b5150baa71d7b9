"""The compiled loop of the boat model (sitl._boat_kernels) gives exactly the Python loop's numbers.

Every comparison runs the same steps twice, once with the compiled module and once with
``COMPILED`` switched off (the Python loop a machine without a C compiler runs), and asks
for identical results: the same state and track, the same floats to the last bit.
"""
import math
from dataclasses import astuple

import numpy as np
import pytest

from sitl import _boat_kernels
from sitl.boat_model import BoatParams, BoatState, BoatTrack, boat_step, boat_steps
from tests.kernel_paths import both_paths, needs_compiled

pytestmark = needs_compiled(_boat_kernels)

PARAMS = BoatParams()
#: Astern thrust weaker, no thruster lag, no dead band, finer sub-steps.
VARIANTS = (
    PARAMS,
    BoatParams(reverse_thrust_ratio=0.6, thruster_time_constant_s=0.0, dead_band_pct=0.0),
    BoatParams(max_step_s=0.007, dead_band_pct=3.0, surge_linear_drag_n_s_m=0.0, yaw_quadratic_drag_n_m_s2_rad2=0.0),
)


def _both(monkeypatch, fn):
    return both_paths(monkeypatch, _boat_kernels, fn)


def _assert_same(a, b, what):
    (sa, ta), (sb, tb) = a, b
    assert type(sb) is BoatState and type(tb) is BoatTrack, what
    assert astuple(sa) == astuple(sb), what
    assert [type(x) for x in astuple(sa)] == [type(x) for x in astuple(sb)], what
    for xa, xb in zip(ta, tb):
        assert type(xb) is list and xa == xb, what
        assert all(type(x) is float for x in xb), what


def _random_state(rng):
    return BoatState(*rng.uniform(-50.0, 50.0, 2).tolist(), float(rng.uniform(-4.0, 4.0)),
                     float(rng.uniform(-1.0, 2.0)), float(rng.uniform(-0.4, 0.4)), float(rng.uniform(-1.5, 1.5)),
                     *rng.uniform(-2.0, 2.0, 2).tolist(), *rng.uniform(-100.0, 100.0, 2).tolist())


def test_the_build_compiled_the_kernel():
    # In this environment the build made the extension: the tests below run both paths.
    assert _boat_kernels.COMPILED and _boat_kernels.__file__.endswith((".so", ".pyd"))


def test_random_states_and_commands_step_identically(monkeypatch):
    # Commands either way (thrust reversals), with and without a current and a yaw moment,
    # one step and many, dt_s within a sub-step and cut into several.
    rng = np.random.default_rng(2024)
    for i in range(600):
        params = VARIANTS[i % len(VARIANTS)]
        state = _random_state(rng)
        port, stbd = rng.uniform(-130.0, 130.0, 2).tolist()
        current = (0.0, 0.0) if i % 2 else tuple(rng.uniform(-0.5, 0.5, 2).tolist())
        moment = 0.0 if i % 3 else float(rng.uniform(-1.0, 1.0))
        dt_s = (0.01, 0.02, 0.013, 0.05, 0.1, 0.0371)[i % 6]
        n_steps = (1, 10, 37, 2)[i % 4]
        sample_every = (1, 2, 5, 10, 40)[i % 5]
        res = _both(monkeypatch, lambda: boat_steps(state, port, stbd, params, dt_s, n_steps, current, moment,
                                                     sample_every))
        _assert_same(*res, i)


def test_a_long_run_with_reversals_stays_identical(monkeypatch):
    # 300 blocks of 10 steps, each from the last block's end: commands flip ahead/astern,
    # the heading wraps through +-pi many times, a current and a moment come and go.
    rng = np.random.default_rng(5)
    blocks = [(*rng.uniform(-100.0, 100.0, 2).tolist(), (0.2, -0.1) if k % 50 < 25 else (0.0, 0.0),
               0.3 if k % 70 < 20 else 0.0) for k in range(300)]

    def run():
        state, tracks = BoatState(heading_rad=3.0, surge_m_s=0.5), []
        for port, stbd, current, moment in blocks:
            state, track = boat_steps(state, port, stbd, PARAMS, 0.01, 10, current, moment, sample_every=2)
            tracks.append(track)
        return state, tracks

    (sa, ta), (sb, tb) = _both(monkeypatch, run)
    assert astuple(sa) == astuple(sb)
    assert ta == tb
    assert max(abs(h) for t in tb for h in t.heading_rad) > 3.1  # it did cross north


def test_one_step_and_dt_sub_steps(monkeypatch):
    # boat_step (one step) with dt_s from a fraction of a sub-step to many of them.
    state = BoatState(1.0, -2.0, -3.1, 1.2, 0.1, -0.6, 0.0, 0.0, -40.0, 70.0)
    for dt_s in (1e-4, 0.01, 0.02, 0.020001, 0.07, 0.25, 1.0):
        for port, stbd in ((80.0, -80.0), (-100.0, -30.0), (0.3, -0.2), (150.0, 60.0)):
            a, b = _both(monkeypatch, lambda: boat_step(state, port, stbd, PARAMS, dt_s, (0.1, 0.3), -0.2))
            assert astuple(a) == astuple(b), (dt_s, port, stbd)


def test_non_float_inputs_give_the_same_numbers(monkeypatch):
    # Ints in the state and the commands, numpy floats: the same values either way.
    state = BoatState(north_m=3, east_m=-1, heading_rad=2)
    a, b = _both(monkeypatch, lambda: boat_steps(state, 40, np.float64(-55.5), PARAMS, 0.01, 12, (0, 0.25), 1))
    _assert_same(a, b, "ints")
    rng = np.random.default_rng(3)
    state = BoatState(*rng.uniform(-1.0, 1.0, 10))  # numpy float64 fields
    (sa, ta), (sb, tb) = _both(monkeypatch, lambda: boat_steps(state, 30.0, -30.0, PARAMS, 0.01, 8))
    assert astuple(sa) == astuple(sb) and tuple(ta) == tuple(tb)


def test_a_harness_run_is_the_same_run(monkeypatch):
    # The companion's code on the SITL's towing tank, step by step: the same trajectory.
    from experiments.harness import run_scenario

    a, b = _both(monkeypatch, lambda: run_scenario("towing-tank-1", seed=0, record=True))
    assert a.reached and b.reached and a.collisions == b.collisions == 0
    assert a.time_s == b.time_s and a.min_clearance_m == b.min_clearance_m
    assert np.array_equal(a.north_m, b.north_m) and np.array_equal(a.heading_deg, b.heading_deg)
    assert not math.isnan(b.min_clearance_m)
