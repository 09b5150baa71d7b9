"""The GPS + IMU navigation filter (companion/estimation/kf.py) against the paper's LPF.

Truth is simulated here with numpy, seeded: a boat on a straight line or a circle, an
IMU/AHRS at 50 Hz (heading, yaw rate, body-frame acceleration) and GPS at 10 Hz whose
error per axis is white noise plus a first-order Gauss-Markov bias (a bounded random walk):

    b_k = φ·b_{k-1} + σ_b·sqrt(1 - φ²)·w_k,   φ = exp(-0.1 s / τ_b),   e_k = b_k + σ_w·v_k

Two error measures are used.  "vs truth" is what a chart would show.  "vs signal" is the
error against truth + GPS bias: the bias is common to GPS, LPF and KF and no filter of
GPS can see it, so this is the part of the error a filter can act on.  On one run the
LPF's lag can happen to cancel part of the bias (when the bias points ahead), so the
straight-run comparison vs truth pools a northbound run with its southbound twin driven
through the same error draws (antithetic pair), where that cancellation averages out.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from numpy.testing import assert_allclose

from companion.estimation import _kernels as _kf_kernels
from companion.estimation.kf import (
    KfInputError,
    KfNotInitialisedError,
    KfParams,
    KfTimeError,
    NavEstimate,
    NavFilter,
)
from companion.estimation.lpf import PositionLpf
from companion.frames import wrap_pi
from companion.param_schema import ParamError



def transition(x: np.ndarray, accel: tuple[float, float] | None, dt_s: float, p: KfParams) -> np.ndarray:
    """The filter's compiled state transition."""
    a_fwd, a_stbd = accel or (0.0, 0.0)
    return _kf_kernels.transition(np.array(x, dtype=float), a_fwd, a_stbd, accel is not None, dt_s, p.accel_bias_tau_s)


def transition_jacobian(x: np.ndarray, accel: tuple[float, float] | None, dt_s: float, p: KfParams) -> np.ndarray:
    """The filter's compiled Jacobian of :func:`transition`."""
    F, Q = np.empty((8, 8)), np.empty((8, 8))
    a_fwd, a_stbd = accel or (0.0, 0.0)
    _kf_kernels.jacobian_and_noise(F, Q, np.array(x, dtype=float), a_fwd, a_stbd, accel is not None, dt_s,
                                   p.accel_bias_tau_s, p.accel_noise_m_s2**2, p.yaw_accel_noise_rad_s2**2,
                                   p.accel_bias_sigma_m_s2**2)
    return F


GPS_DT_S = 0.1
WARMUP_S = 10.0  # excluded from the statistics: the initial velocity is unknown


@dataclass(frozen=True)
class Sim:
    """Truth and sensor readings; GPS arrays are indexed by fix, the rest by IMU sample."""

    t_s: np.ndarray
    truth_ne_m: np.ndarray  # (n, 2)
    heading_rad: np.ndarray
    yaw_rate_rad_s: np.ndarray
    accel_frd_m_s2: np.ndarray  # (n, 2) measured
    heading_meas_rad: np.ndarray
    yaw_rate_meas_rad_s: np.ndarray
    gps_index: np.ndarray  # IMU sample index of each fix
    gps_ne_m: np.ndarray  # (m, 2) measured
    gps_bias_ne_m: np.ndarray  # (m, 2)


def simulate(
    seed: int,
    duration_s: float,
    speed_m_s: float,
    yaw_rate_rad_s: float = 0.0,
    heading0_rad: float = 0.0,
    imu_dt_s: float = 0.02,
    gps_white_m: float = 0.8,
    gps_bias_m: float = 1.0,
    gps_bias_tau_s: float = 300.0,
) -> Sim:
    """A boat at constant speed and yaw rate (straight line when the rate is zero)."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s / imu_dt_s)) + 1
    t = np.arange(n) * imu_dt_s
    psi = heading0_rad + yaw_rate_rad_s * t
    if yaw_rate_rad_s == 0.0:
        truth = np.stack([speed_m_s * math.cos(heading0_rad) * t, speed_m_s * math.sin(heading0_rad) * t], 1)
    else:
        radius_m = speed_m_s / yaw_rate_rad_s
        truth = radius_m * np.stack([np.sin(psi) - math.sin(heading0_rad), math.cos(heading0_rad) - np.cos(psi)], 1)
    # IMU: centripetal acceleration to starboard, a small tilt-like bias, white noise.
    accel_true = np.stack([np.zeros(n), np.full(n, speed_m_s * yaw_rate_rad_s)], 1)
    accel = accel_true + np.array([0.05, -0.03]) + rng.normal(0.0, 0.1, (n, 2))
    heading_meas = wrap_pi(psi + rng.normal(0.0, math.radians(2.0), n))
    gyro = yaw_rate_rad_s + rng.normal(0.0, 0.01, n)
    # GPS at 10 Hz
    every = int(round(GPS_DT_S / imu_dt_s))
    gps_index = np.arange(0, n, every)
    phi = math.exp(-GPS_DT_S / gps_bias_tau_s)
    step = gps_bias_m * math.sqrt(1.0 - phi * phi)
    bias = np.empty((len(gps_index), 2))
    b = rng.normal(0.0, gps_bias_m, 2)  # a receiver already warmed up
    for k in range(len(gps_index)):
        if k:
            b = phi * b + step * rng.normal(0.0, 1.0, 2)
        bias[k] = b
    gps = truth[gps_index] + bias + rng.normal(0.0, gps_white_m, (len(gps_index), 2))
    return Sim(
        t, truth, wrap_pi(psi), np.full(n, yaw_rate_rad_s), accel, heading_meas, gyro, gps_index, gps, bias
    )


@dataclass
class Result:
    """Filter outputs at each GPS epoch (whether or not a fix was delivered)."""

    est: list[NavEstimate] = field(default_factory=list)  # after the epoch's GPS update
    before: list[NavEstimate | None] = field(default_factory=list)  # just before it
    accepted: list[bool | None] = field(default_factory=list)  # None: no fix delivered
    lpf_ne_m: list[tuple[float, float]] = field(default_factory=list)
    kf: NavFilter | None = None

    @property
    def kf_ne_m(self) -> np.ndarray:
        return np.array([[e.north_m, e.east_m] for e in self.est])


def run_filters(
    sim: Sim,
    params: KfParams = KfParams(),
    *,
    use_accel: bool = True,
    gps_missing: np.ndarray | None = None,
    gps_replace: dict[int, tuple[float, float]] | None = None,
    t_offset_s: float = 0.0,
) -> Result:
    """Feed the messages in time order, as the runtime does; the LPF gets every fix."""
    kf = NavFilter(params)
    lpf = PositionLpf(0.8)
    out = Result(kf=kf)
    fix_at = {int(i): k for k, i in enumerate(sim.gps_index)}
    for i, t in enumerate(sim.t_s):
        t_s = float(t) + t_offset_s
        kf.predict_to(t_s, tuple(float(a) for a in sim.accel_frd_m_s2[i]) if use_accel else None)
        kf.update_heading(t_s, float(sim.heading_meas_rad[i]))
        kf.update_yaw_rate(t_s, float(sim.yaw_rate_meas_rad_s[i]))
        k = fix_at.get(i)
        if k is None:
            continue
        out.before.append(kf.estimate() if kf.initialised else None)
        north_m, east_m = (float(v) for v in sim.gps_ne_m[k])
        if gps_replace and k in gps_replace:
            north_m, east_m = gps_replace[k]
        if gps_missing is not None and gps_missing[k]:
            out.accepted.append(None)
        else:
            out.accepted.append(kf.update_gps(t_s, north_m, east_m))
            out.lpf_ne_m.append(lpf.update(north_m, east_m))
        out.est.append(kf.estimate())
    return out


def _rms(err_ne_m: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(err_ne_m**2, axis=1))))


def _figures(sim: Sim, res: Result) -> dict[str, float]:
    """RMS errors (vs truth and vs signal) and along-track lags after the warm-up."""
    keep = sim.t_s[sim.gps_index] >= WARMUP_S
    truth = sim.truth_ne_m[sim.gps_index][keep]
    signal = truth + sim.gps_bias_ne_m[keep]
    psi = sim.heading_rad[sim.gps_index][keep]
    along = np.stack([np.cos(psi), np.sin(psi)], 1)
    out: dict[str, float] = {}
    for name, pos in (("raw", sim.gps_ne_m[keep]), ("lpf", np.array(res.lpf_ne_m)[keep]), ("kf", res.kf_ne_m[keep])):
        out[f"{name}_rms_truth_m"] = _rms(pos - truth)
        out[f"{name}_rms_signal_m"] = _rms(pos - signal)
        out[f"{name}_lag_m"] = float(np.mean(np.sum((signal - pos) * along, axis=1)))
    out["bias_rms_m"] = _rms(sim.gps_bias_ne_m[keep])
    return out


# ---------------------------------------------------------------------------
# Behaviour against the LPF
# ---------------------------------------------------------------------------


def test_straight_run_beats_raw_gps_and_the_lpf() -> None:
    north = simulate(seed=7, duration_s=60.0, speed_m_s=1.5, heading0_rad=0.0)
    south = simulate(seed=7, duration_s=60.0, speed_m_s=1.5, heading0_rad=-math.pi)  # same error draws
    f_n = _figures(north, run_filters(north))
    f_s = _figures(south, run_filters(south))
    print("northbound", {k: round(v, 3) for k, v in f_n.items()})
    print("southbound", {k: round(v, 3) for k, v in f_s.items()})

    # The paper's LPF lags α/(1-α) = 4 fixes = 0.4 s, 0.6 m at 1.5 m/s; the KF does not.
    assert_allclose(f_n["lpf_lag_m"], 0.6, atol=0.1)
    assert abs(f_n["kf_lag_m"]) <= 0.25 * f_n["lpf_lag_m"]
    assert abs(f_s["kf_lag_m"]) <= 0.25 * f_s["lpf_lag_m"]

    # vs signal (the part a filter can act on): KF well below the LPF, LPF below raw.
    assert f_n["kf_rms_signal_m"] < 0.7 * f_n["lpf_rms_signal_m"] < 0.7 * f_n["raw_rms_signal_m"]

    # vs truth, pooled over the antithetic pair: KF < LPF < raw.
    pooled = {
        name: math.sqrt(0.5 * (f_n[f"{name}_rms_truth_m"] ** 2 + f_s[f"{name}_rms_truth_m"] ** 2))
        for name in ("raw", "lpf", "kf")
    }
    print("pooled vs truth", {k: round(v, 3) for k, v in pooled.items()})
    assert pooled["kf"] < pooled["lpf"] < pooled["raw"]
    # ... and the bias, which no filter of GPS sees, stays in all three.
    assert pooled["kf"] > 0.95 * f_n["bias_rms_m"]


def test_turn_holds_heading_and_position() -> None:
    yaw_rate = math.radians(20.0)  # a 3.4 m radius at 1.2 m/s
    sim = simulate(seed=11, duration_s=60.0, speed_m_s=1.2, yaw_rate_rad_s=yaw_rate, heading0_rad=math.radians(170))
    res = run_filters(sim)
    f = _figures(sim, res)
    keep = sim.t_s[sim.gps_index] >= WARMUP_S
    heading_err_deg = np.degrees(np.abs(wrap_pi(np.array([e.heading_rad for e in res.est]) - sim.heading_rad[sim.gps_index])))
    yaw_rate_err = np.array([e.yaw_rate_rad_s for e in res.est]) - yaw_rate
    signal = sim.truth_ne_m[sim.gps_index] + sim.gps_bias_ne_m
    pos_err_m = np.hypot(*(res.kf_ne_m - signal).T)
    print({k: round(v, 3) for k, v in f.items()}, "max heading error deg", heading_err_deg[keep].max())

    assert heading_err_deg[keep].max() < 2.0
    # The filter follows the gyro closely (the heading PID's derivative wants its
    # bandwidth): the yaw rate error is the gyro's noise, 0.57 °/s (1σ) per reading.
    assert np.abs(yaw_rate_err[keep]).max() < math.radians(2.5)
    assert pos_err_m[keep].max() < 1.5
    assert f["kf_rms_signal_m"] < f["lpf_rms_signal_m"]
    assert f["kf_rms_truth_m"] < f["raw_rms_truth_m"]
    # The rotated acceleration is what keeps the KF on the circle: without it the
    # constant-velocity model cuts inside and lags.
    f_no_accel = _figures(sim, run_filters(sim, use_accel=False))
    print("without acceleration", {k: round(v, 3) for k, v in f_no_accel.items()})
    assert f["kf_rms_signal_m"] < 0.85 * f_no_accel["kf_rms_signal_m"]
    assert abs(f["kf_lag_m"]) <= 0.25 * f["lpf_lag_m"]
    assert f_no_accel["kf_lag_m"] > 0.1


def test_stationary_15_minutes_is_no_better_than_the_bias() -> None:
    # IMU at 10 Hz here (with each fix) to keep the test short; at rest it carries no
    # information about position.
    sim = simulate(seed=3, duration_s=900.0, speed_m_s=0.0, imu_dt_s=0.1)
    res = run_filters(sim)
    f = _figures(sim, res)
    kf_dev_m = np.hypot(*(res.kf_ne_m - res.kf_ne_m[0]).T).max()
    lpf = np.array(res.lpf_ne_m)
    lpf_dev_m = np.hypot(*(lpf - lpf[0]).T).max()
    raw_dev_m = np.hypot(*(sim.gps_ne_m - sim.gps_ne_m[0]).T).max()
    print({k: round(v, 3) for k, v in f.items()}, "max deviation raw/lpf/kf", raw_dev_m, lpf_dev_m, kf_dev_m)

    # At rest the LPF has no lag, and both are dominated by the same wandering bias:
    # the KF is no worse than the LPF (to within 1 %) ...
    assert f["kf_rms_truth_m"] <= 1.01 * f["lpf_rms_truth_m"]
    assert f["kf_rms_signal_m"] <= f["lpf_rms_signal_m"]
    # ... and neither filter removes the bias.
    assert f["kf_rms_truth_m"] >= 0.95 * f["bias_rms_m"]
    assert f["lpf_rms_truth_m"] >= 0.95 * f["bias_rms_m"]
    assert kf_dev_m < raw_dev_m


def test_gps_dropout_of_5_s_predicts_grows_sigma_and_recovers() -> None:
    sim = simulate(seed=5, duration_s=60.0, speed_m_s=1.5)
    t_fix = sim.t_s[sim.gps_index]
    missing = (t_fix > 30.0 + 1e-9) & (t_fix < 35.0 - 1e-9)  # last fix at 30.0 s, next at 35.0 s
    res = run_filters(sim, gps_missing=missing)
    gap = np.flatnonzero(missing)
    sigma = np.array([res.est[k].pos_sigma_m for k in gap])
    ages = np.array([res.est[k].gps_age_s for k in gap])
    signal = sim.truth_ne_m[sim.gps_index] + sim.gps_bias_ne_m
    err_m = np.hypot(*(res.kf_ne_m - signal).T)
    before = res.est[gap[0] - 1]

    assert np.all(np.diff(sigma) > 0.0)
    assert sigma[-1] > 3.0 * before.pos_sigma_m
    assert_allclose(ages, t_fix[gap] - 30.0, atol=1e-9)
    stale = np.array([res.est[k].gps_stale for k in gap])
    assert not stale[ages < 0.95].any() and stale[ages > 1.05].all()
    # Dead reckoning for 5 s on a velocity known to about 0.1-0.2 m/s: the error grows,
    # and the reported sigma covers it.
    print("dead-reckoning error in the gap, m: max", err_m[gap].max(), "at the end", err_m[gap[-1]], "sigma", sigma[-1])
    assert np.all(err_m[gap] < 2.5 * sigma)
    # The first fix after the gap passes the gate; 5 s later all is back to normal.
    back = gap[-1] + 1
    assert res.accepted[back] is True
    assert res.est[back].gps_age_s == 0.0 and not res.est[back].gps_stale
    later = back + 50
    assert_allclose(res.est[later].pos_sigma_m, before.pos_sigma_m, rtol=0.05)
    assert float(np.sqrt(np.mean(err_m[later:] ** 2))) < 0.5  # as before the gap
    assert res.est[-1].gps_rejected == 0


def test_outlier_30_m_off_is_rejected_without_a_jump() -> None:
    sim = simulate(seed=9, duration_s=40.0, speed_m_s=1.5)
    k = int(np.searchsorted(sim.t_s[sim.gps_index], 30.0))
    n, e = sim.truth_ne_m[sim.gps_index[k]]
    res = run_filters(sim, gps_replace={k: (float(n), float(e) + 30.0)})
    assert res.accepted[k] is False
    assert res.est[k].gps_rejected == 1
    assert res.est[k - 1].gps_rejected == 0
    # the estimate says it disagrees with the GPS just while the rejection stands
    assert (res.est[k - 1].gps_rejecting, res.est[k].gps_rejecting, res.est[k + 1].gps_rejecting) == (False, True, False)
    # A rejected fix leaves the state untouched.
    prior = res.before[k]
    assert prior is not None
    assert (res.est[k].north_m, res.est[k].east_m) == (prior.north_m, prior.east_m)
    step_m = math.hypot(res.est[k + 1].north_m - res.est[k].north_m, res.est[k + 1].east_m - res.est[k].east_m)
    assert step_m < 0.5  # the next good fix: an ordinary 0.15 m step plus noise
    assert all(a for j, a in enumerate(res.accepted) if j != k)
    assert res.est[-1].gps_rejected == 1


@pytest.mark.parametrize(("offset_m", "resets"), [(6.0, 0), (30.0, 1)])
def test_persistent_offset_is_taken_by_the_gate_or_a_reset(offset_m: float, resets: int) -> None:
    # A receiver that jumps and stays there (a new bias, not an outlier).  The estimate
    # coasts while pos_sigma_m grows; a 6 m jump then passes the widened gate (a fix or
    # two at a time), a 30 m one does not, and after gps_reset_s = 5 s of rejections
    # the position is reset to the fix.
    sim = simulate(seed=9, duration_s=50.0, speed_m_s=1.5)
    t_fix = sim.t_s[sim.gps_index]
    jumped = np.flatnonzero(t_fix >= 30.0)
    replace = {int(k): (float(sim.gps_ne_m[k, 0]), float(sim.gps_ne_m[k, 1]) + offset_m) for k in jumped}
    res = run_filters(sim, gps_replace=replace)
    settled = next(int(k) for k in jumped if all(res.accepted[k:]))  # every fix passes from here on
    wait_s = float(t_fix[settled] - t_fix[jumped[0]])
    print(f"a {offset_m} m offset is taken for good after {wait_s:.1f} s")
    assert res.kf is not None and res.kf.gps_resets == resets
    assert 0.5 < wait_s <= 5.0 + 1e-9
    if resets:
        assert all(res.est[k].gps_stale for k in jumped if 1.05 < t_fix[k] - t_fix[jumped[0]] < 5.0)
        assert all(res.est[k].gps_rejecting for k in jumped if t_fix[k] < t_fix[settled])
        assert not any(res.est[k].gps_rejecting for k in jumped if t_fix[k] >= t_fix[settled])
        # the estimate says when it jumped: the fix 5 s into the run of rejections
        assert res.est[-1].position_reset_t_s == pytest.approx(float(t_fix[settled]))
    else:
        assert res.est[-1].position_reset_t_s is None
    final_east_m = sim.truth_ne_m[-1, 1] + sim.gps_bias_ne_m[-1, 1] + offset_m
    assert abs(res.est[-1].east_m - final_east_m) < 1.0


def test_accelerometer_bias_is_learned() -> None:
    # 0.3 m/s² forward (1.7° of pitch left in after gravity removal) on top of the
    # simulated (0.05, -0.03): without the bias states the speed would settle about
    # 1.45 s · 0.35 m/s² = 0.5 m/s high, and the filter would lead GPS.
    sim = simulate(seed=1, duration_s=120.0, speed_m_s=1.5)
    biased = Sim(**{**sim.__dict__, "accel_frd_m_s2": sim.accel_frd_m_s2 + np.array([0.3, 0.0])})
    res = run_filters(biased)
    assert res.kf is not None
    assert_allclose(res.kf.accel_bias_frd_m_s2, (0.35, -0.03), atol=0.05)
    late = sim.t_s[sim.gps_index] >= 60.0
    vel_err = np.array([e.vel_north_m_s for e in res.est])[late] - 1.5
    assert abs(float(np.mean(vel_err))) < 0.05
    f = _figures(sim, res)
    assert abs(f["kf_lag_m"]) < 0.1
    assert res.kf.gps_rejected == 0


def test_outlier_right_after_a_dropout_is_rejected() -> None:
    # After a 5 s dropout the gate is wide (pos_sigma_m about 2.7 m), yet 30 m is outside it.
    sim = simulate(seed=9, duration_s=45.0, speed_m_s=1.5)
    t_fix = sim.t_s[sim.gps_index]
    missing = (t_fix > 30.0 + 1e-9) & (t_fix < 35.0 - 1e-9)
    k = int(np.flatnonzero(missing)[-1]) + 1
    n, e = sim.truth_ne_m[sim.gps_index[k]]
    res = run_filters(sim, gps_missing=missing, gps_replace={k: (float(n) + 30.0, float(e))})
    assert res.accepted[k] is False
    assert res.accepted[k + 1] is True
    assert res.kf is not None and (res.kf.gps_rejected, res.kf.gps_resets) == (1, 0)


# ---------------------------------------------------------------------------
# Heading and the ±π seam
# ---------------------------------------------------------------------------


def test_heading_across_the_seam_does_not_spin() -> None:
    # Truth from 176° through 180° to -176° at 1 °/s, boat moving at 1 m/s.
    sim = simulate(seed=2, duration_s=8.0, speed_m_s=1.0, yaw_rate_rad_s=math.radians(1.0), heading0_rad=math.radians(176.0))
    res = run_filters(sim)
    settled = sim.t_s[sim.gps_index] >= 2.0  # the first heading reading has 2° of noise
    heading = np.array([e.heading_rad for e in res.est])
    err_deg = np.degrees(np.abs(wrap_pi(heading - sim.heading_rad[sim.gps_index])))
    yaw_rate = np.array([e.yaw_rate_rad_s for e in res.est])
    assert np.all((heading >= -math.pi) & (heading < math.pi))
    assert err_deg[settled].max() < 1.0
    assert np.abs(yaw_rate - math.radians(1.0)).max() < math.radians(2.5)  # gyro noise, no spin
    assert heading[settled].min() < math.radians(-179.0) and heading[settled].max() > math.radians(179.0)


@pytest.mark.parametrize(("state_deg", "meas_deg", "step_deg"), [(179.0, -179.0, 1.0), (-179.0, 179.0, -1.0), (10.0, 14.0, 2.0)])
def test_heading_innovation_is_wrapped(state_deg: float, meas_deg: float, step_deg: float) -> None:
    kf = NavFilter()
    kf.update_gps(0.0, 0.0, 0.0)
    kf.update_heading(0.0, math.radians(state_deg))  # initialises, variance heading_sigma²
    kf.update_heading(0.0, math.radians(meas_deg))  # same variance: halfway, the short way
    moved_deg = math.degrees(wrap_pi(kf.estimate().heading_rad - math.radians(state_deg)))
    assert_allclose(moved_deg, step_deg, atol=1e-9)


# ---------------------------------------------------------------------------
# Time, ordering, initialisation
# ---------------------------------------------------------------------------


def _initialised(t_s: float = 0.0) -> NavFilter:
    kf = NavFilter()
    kf.update_heading(t_s, 0.0)
    kf.update_gps(t_s, 10.0, -5.0)
    return kf


def test_initialisation_needs_gps_and_heading() -> None:
    kf = NavFilter()
    with pytest.raises(KfNotInitialisedError):
        kf.estimate()
    kf.update_gps_velocity(0.9, 1.0, 0.5)
    assert kf.update_gps(1.0, 10.0, -5.0) is True
    assert not kf.initialised
    kf.update_yaw_rate(1.02, 0.1)
    kf.update_heading(1.04, math.radians(30.0))
    assert kf.initialised
    est = kf.estimate()
    assert (est.t_s, est.north_m, est.east_m) == (1.04, 10.0, -5.0)
    assert (est.vel_north_m_s, est.vel_east_m_s, est.yaw_rate_rad_s) == (1.0, 0.5, 0.1)
    assert_allclose(est.heading_rad, math.radians(30.0))
    assert_allclose(est.pos_sigma_m, KfParams().gps_sigma_m)
    assert_allclose(est.gps_age_s, 0.04)
    assert (est.gps_rejected, est.gps_stale) == (0, False)
    assert_allclose((est.speed_m_s, est.course_rad), (math.hypot(1.0, 0.5), math.atan2(0.5, 1.0)))


def test_initialisation_waits_for_a_fresh_partner() -> None:
    # A fix at 0 s and the first heading 5 s later: the fix is too old to start from.
    kf = NavFilter()
    kf.update_gps(0.0, 1.0, 2.0)
    kf.update_heading(5.0, 0.5)
    assert not kf.initialised
    kf.update_gps(5.1, 8.0, 2.0)
    assert kf.initialised
    est = kf.estimate()
    assert (est.t_s, est.north_m, est.east_m, est.heading_rad) == (5.1, 8.0, 2.0, 0.5)


def test_predict_to_backwards_raises_and_equal_is_a_no_op() -> None:
    kf = _initialised(5.0)
    kf.predict_to(6.0, (0.2, 0.0))
    est = kf.estimate()
    kf.predict_to(6.0)
    assert kf.estimate() == est
    with pytest.raises(KfTimeError, match="5.5"):
        kf.predict_to(5.5)
    assert issubclass(KfTimeError, ValueError)
    assert kf.estimate() == est


def test_out_of_order_messages_are_dropped_and_counted() -> None:
    kf = _initialised(0.0)
    for k in range(1, 11):
        kf.update_gps(0.1 * k, 10.0, -5.0)
    est = kf.estimate()
    assert kf.update_gps(0.95, 50.0, 50.0) is False
    assert kf.update_gps_velocity(0.95, 3.0, 3.0) is False
    kf.update_heading(0.5, 1.0)
    kf.update_yaw_rate(0.5, 1.0)
    assert kf.out_of_order_dropped == 4
    assert kf.estimate() == est  # nothing changed, not even the gate's count


def test_time_comes_only_from_the_arguments() -> None:
    sim = simulate(seed=4, duration_s=15.0, speed_m_s=1.5, yaw_rate_rad_s=0.1)
    a = run_filters(sim)
    b = run_filters(sim, t_offset_s=1.0e4)
    assert_allclose(b.kf_ne_m, a.kf_ne_m, atol=1e-6)
    assert_allclose([e.t_s for e in b.est], [e.t_s + 1.0e4 for e in a.est])


def test_same_inputs_give_identical_estimates() -> None:
    sim = simulate(seed=6, duration_s=15.0, speed_m_s=1.2, yaw_rate_rad_s=0.2)
    assert run_filters(sim).est == run_filters(sim).est


def test_long_gap_is_split_and_a_stale_acceleration_is_not_held() -> None:
    one, many = _initialised(), _initialised()
    one.predict_to(0.0, (0.5, 0.0))
    many.predict_to(0.0, (0.5, 0.0))
    one.predict_to(5.0)
    for k in range(1, 6):
        many.predict_to(float(k))
    assert_allclose(
        [one.estimate().north_m, one.estimate().vel_north_m_s, one.estimate().pos_sigma_m],
        [many.estimate().north_m, many.estimate().vel_north_m_s, many.estimate().pos_sigma_m],
        rtol=1e-12,
    )
    # 0.5 m/s² forward at heading 0 is held for max_predict_dt_s = 1 s only: 0.5 m/s,
    # and 0.25 m + 4 s · 0.5 m/s = 2.25 m north of the start.
    assert_allclose(one.estimate().vel_north_m_s, 0.5)
    assert_allclose(one.estimate().north_m, 10.0 + 2.25)


def test_gps_velocity_update_and_gate() -> None:
    kf = _initialised()
    for k in range(1, 21):
        assert kf.update_gps_velocity(0.1 * k, 1.0, 1.0, sigma_m_s=0.2)
    est = kf.estimate()
    assert_allclose((est.vel_north_m_s, est.vel_east_m_s), (1.0, 1.0), atol=0.05)
    assert_allclose(est.course_rad, math.pi / 4.0, atol=0.05)
    assert kf.update_gps_velocity(2.1, 20.0, -20.0) is False
    assert kf.gps_velocity_rejected == 1


# ---------------------------------------------------------------------------
# The model and validation
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("heading_deg", [0.0, 45.0, 179.9, -120.0])
@pytest.mark.parametrize("accel", [(0.4, -0.3), None])
def test_jacobian_matches_finite_differences(heading_deg: float, accel: tuple[float, float] | None) -> None:
    p = KfParams()
    x = np.array([[3.0], [-2.0], [1.2], [-0.4], [math.radians(heading_deg)], [0.3], [0.05], [-0.08]])
    dt_s = 0.2
    F = transition_jacobian(x, accel, dt_s, p)
    num = np.zeros((8, 8))
    h = 1e-6
    for j in range(8):
        dx = np.zeros((8, 1))
        dx[j, 0] = h
        diff = transition(x + dx, accel, dt_s, p) - transition(x - dx, accel, dt_s, p)
        diff[4, 0] = wrap_pi(diff[4, 0])
        num[:, j] = diff[:, 0] / (2.0 * h)
    assert_allclose(F, num, atol=1e-7)


def test_transition_rotates_body_acceleration_into_ned() -> None:
    # Heading east (90°), 1 m/s² to starboard is 1 m/s² south; 1 s from rest.
    # A 0.1 m/s² forward bias is taken off first (heading east: 0.1 m/s² less east).
    x = np.array([[0.0], [0.0], [0.0], [0.0], [math.pi / 2.0], [0.0], [0.1], [0.0]])
    out = transition(x, (0.1, 1.0), 1.0, KfParams())
    assert_allclose(out[:4, 0], [-0.5, 0.0, -1.0, 0.0], atol=1e-12)


@pytest.mark.parametrize(
    "field_name, value",
    [("gps_sigma_m", 0.0), ("heading_sigma_rad", -1.0), ("accel_noise_m_s2", float("nan")), ("gate_chi2", 0.0), ("max_predict_dt_s", float("inf"))],
)
def test_bad_params_raise(field_name: str, value: float) -> None:
    with pytest.raises(ParamError, match=f"KfParams.{field_name}: "):
        KfParams(**{field_name: value})


def test_non_finite_inputs_raise() -> None:
    kf = _initialised()
    with pytest.raises(KfInputError, match="nan"):
        kf.update_gps(1.0, float("nan"), 0.0)
    with pytest.raises(KfInputError, match="sigma_m"):
        kf.update_gps(1.0, 0.0, 0.0, sigma_m=0.0)
    with pytest.raises(KfInputError):
        kf.update_heading(1.0, float("inf"))
    with pytest.raises(KfInputError):
        kf.predict_to(1.0, (float("nan"), 0.0))
    assert kf.estimate().t_s == 0.0


# ---------------------------------------------------------------------------
# Pre-integration and the fast updates (same posterior as filterpy's generic update)
# ---------------------------------------------------------------------------


def _random_filter(seed: int) -> NavFilter:
    """An initialised filter with a full, random, positive-definite covariance."""
    rng = np.random.default_rng(seed)
    kf = _initialised()
    ekf = kf._ekf
    a = rng.normal(size=(8, 8))
    ekf.P = a @ a.T * 0.05 + np.eye(8) * 0.01
    ekf.x = rng.normal(size=(8, 1))
    ekf.x[4, 0] = 3.0  # near the seam
    return kf


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_joint_heading_yaw_rate_update_equals_filterpys_stacked_update(seed: int) -> None:
    from filterpy.kalman import ExtendedKalmanFilter

    kf = _random_filter(seed)
    x0, P0 = kf._ekf.x.copy(), kf._ekf.P.copy()
    # Readings taken before the state time t = 0: heading at -0.04 s, -0.02 s and 0 s
    # (measuring ψ - r·Δ), yaw rate at -0.02 s and 0 s.
    d_h, z_h, d_r, z_r = [0.04, 0.02, 0.0], [3.05, -3.1, 3.12], [0.02, 0.0], [0.3, 0.25]
    kf._headings = [(-d, z) for d, z in zip(d_h, z_h)]
    kf._yaw_rates = [(-d, z) for d, z in zip(d_r, z_r)]
    kf.fuse_pending()
    p = kf.params
    q = p.yaw_accel_noise_rad_s2**2
    H = np.zeros((5, 8))
    R = np.zeros((5, 5))
    for i, d in enumerate(d_h):
        H[i, 4], H[i, 5] = 1.0, -d
        R[i, i] = p.heading_sigma_rad**2 + q * d**3 / 3.0
    for i, d in enumerate(d_r, start=3):
        H[i, 5] = 1.0
        R[i, i] = p.yaw_rate_sigma_rad_s**2 + q * d
    ref = ExtendedKalmanFilter(dim_x=8, dim_z=5)
    ref.x, ref.P = x0, P0

    def residual(z: np.ndarray, hx: np.ndarray) -> np.ndarray:
        y = z - hx
        y[:3] = wrap_pi(y[:3])
        return y

    ref.update(np.array([z_h + z_r]).T, lambda x: H, lambda x: H @ x, R=R, residual=residual)
    ref.x[4, 0] = wrap_pi(ref.x[4, 0])
    assert_allclose(kf._ekf.x, ref.x, atol=1e-9)
    assert_allclose(kf._ekf.P, 0.5 * (ref.P + ref.P.T), atol=1e-9)


def test_joint_update_equals_sequential_scalar_updates() -> None:
    # Readings at the state time: the joint update is one scalar update after another.
    joint, seq = _random_filter(4), _random_filter(4)
    readings = [("h", 2.9), ("r", 0.31), ("h", 3.0), ("r", 0.29)]
    for kind, z in readings:
        (joint._headings if kind == "h" else joint._yaw_rates).append((0.0, z))
    joint.fuse_pending()
    p = seq.params
    for kind, z in readings:
        ekf = seq._ekf
        i = 4 if kind == "h" else 5
        var = p.heading_sigma_rad**2 if kind == "h" else p.yaw_rate_sigma_rad_s**2
        y = float(wrap_pi(z - ekf.x[i, 0])) if kind == "h" else z - ekf.x[i, 0]
        k = ekf.P[:, i:i + 1] / (ekf.P[i, i] + var)
        ekf.x = ekf.x + k * y
        ekf.P = ekf.P - k @ ekf.P[i:i + 1, :]
    assert_allclose(joint._ekf.x, seq._ekf.x, atol=1e-9)
    assert_allclose(joint._ekf.P, seq._ekf.P, atol=1e-9)


@pytest.mark.parametrize(("state", "z", "accepted"), [(0, (10.4, -4.7), True), (0, (40.0, -5.0), False), (2, (0.3, -0.2), True)])
def test_pair_update_equals_filterpys_update(state: int, z: tuple[float, float], accepted: bool) -> None:
    from filterpy.kalman import ExtendedKalmanFilter

    kf = _random_filter(7)
    x0, P0 = kf._ekf.x.copy(), kf._ekf.P.copy()
    x0[0, 0], x0[1, 0] = 10.0, -5.0
    kf._ekf.x = x0.copy()
    assert kf._ekf.update_pair(state, z[0], z[1], 0.8**2, 13.8) is accepted
    H = np.zeros((2, 8))
    H[0, state] = H[1, state + 1] = 1.0
    R = np.eye(2) * 0.8**2
    y = np.array([z]).T - H @ x0
    d2 = (y.T @ np.linalg.solve(H @ P0 @ H.T + R, y)).item()
    assert (d2 <= 13.8) is accepted
    ref = ExtendedKalmanFilter(dim_x=8, dim_z=2)
    ref.x, ref.P = x0, P0
    if accepted:
        ref.update(np.array([z]).T, lambda x: H, lambda x: H @ x, R=R)
    assert_allclose(kf._ekf.x, ref.x, atol=1e-12)
    assert_allclose(kf._ekf.P, ref.P, atol=1e-12)


def test_preintegrated_filter_agrees_with_the_per_sample_filter() -> None:
    # A 2 m radius turn at 1.2 m/s (34 °/s), IMU at 50 Hz, GPS at 10 Hz: the default
    # pre-integrates 5 IMU samples per fix; imu_window_s = 0 predicts and updates at
    # every sample.  Agreement after the warm-up: 2 cm, 2 cm/s, 1° and 0.5 °/s (the
    # heading is the loosest: inside a window the gyro no longer narrows the heading's
    # process noise sample by sample; here 0.6° at most, 0.9° from the truth against 0.4°).
    sim = simulate(seed=12, duration_s=40.0, speed_m_s=1.2, yaw_rate_rad_s=0.6, heading0_rad=1.0)
    fast = run_filters(sim)
    each = run_filters(sim, KfParams(imu_window_s=0.0))
    keep = sim.t_s[sim.gps_index] >= WARMUP_S
    a = np.array([[e.north_m, e.east_m, e.vel_north_m_s, e.vel_east_m_s, e.heading_rad, e.yaw_rate_rad_s] for e in fast.est])[keep]
    b = np.array([[e.north_m, e.east_m, e.vel_north_m_s, e.vel_east_m_s, e.heading_rad, e.yaw_rate_rad_s] for e in each.est])[keep]
    assert np.hypot(*(a[:, :2] - b[:, :2]).T).max() < 0.02
    assert np.hypot(*(a[:, 2:4] - b[:, 2:4]).T).max() < 0.02
    assert np.abs(wrap_pi(a[:, 4] - b[:, 4])).max() < math.radians(1.0)
    assert np.abs(a[:, 5] - b[:, 5]).max() < math.radians(0.5)
    # ... and each estimate still comes at the fix's time with the same bookkeeping.
    assert [e.t_s for e in fast.est] == [e.t_s for e in each.est]
    assert [e.gps_age_s for e in fast.est] == [e.gps_age_s for e in each.est]


def test_samples_are_held_until_the_output_is_used() -> None:
    kf = _initialised()
    kf.predict_to(0.02, (0.1, 0.0))
    kf.update_heading(0.02, 0.01)
    kf.update_yaw_rate(0.02, 0.05)
    assert kf.t_s == 0.02 and kf._x_t_s == 0.0  # nothing computed yet
    est = kf.estimate()
    assert kf._x_t_s == 0.02 and est.t_s == 0.02
    assert kf.estimate() is est  # no new data: the same estimate
    # A window full: the state is brought up to date before the next sample is added.
    kf.predict_to(0.30, (0.1, 0.0))
    assert kf._x_t_s == 0.30  # 0.28 s > imu_window_s = 0.25 s: predicted at once


def test_imu_window_must_not_be_negative() -> None:
    with pytest.raises(ParamError, match=r"^KfParams.imu_window_s: must be >= 0.0, got -0.1$"):
        KfParams(imu_window_s=-0.1)
