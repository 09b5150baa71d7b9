"""Navigation filter: an extended Kalman filter fusing GPS with the IMU, in local NED.

The filter runs filterpy's :class:`~filterpy.kalman.ExtendedKalmanFilter` on the state::

    x = [north_m, east_m, vel_north_m_s, vel_east_m_s, heading_rad, yaw_rate_rad_s,
         accel_bias_fwd_m_s2, accel_bias_stbd_m_s2]

(local NED about home; heading clockwise from north, wrapped to [-π, π); the last two
are the accelerometer's horizontal bias in the body frame FRD).  Each message is one
cycle: **predict** from the filter time to the message's time stamp, then **update**
with the message.

The filter is brought up to date only when its output is used (an estimate, a GPS
update, the bias), as flight-controller EKFs run below the IMU rate: the IMU samples in
between (at most ``imu_window_s`` of them) are pre-integrated into **one** prediction
over the interval with their mean acceleration, and their headings and yaw rates into
**one** joint update at its end (:meth:`NavFilter.fuse_pending`).  A heading read at
``t_i``, ``Δ = t - t_i`` before the end ``t``, measures ``ψ(t) - r(t)·Δ``; a yaw rate
measures ``r(t)``; each has its own noise plus the process noise between ``t_i`` and
``t`` (``q_r·Δ³/3`` and ``q_r·Δ``, ``q_r = yaw_accel_noise_rad_s2²``), so the latest
readings weigh most, as they do in a filter that updates at every sample.  With a
diagonal R the joint update equals the sequential updates; ``imu_window_s = 0``
predicts at every sample.

Predict (:mod:`companion.estimation._kernels`: ``transition``, ``jacobian_and_noise``)
    The measured body-frame horizontal acceleration ``a = (a_fwd, a_stbd)``, less the
    estimated bias ``b``, is rotated into NED by the heading at the middle of the step,
    ``ψm = ψ + r·dt/2``::

        a_ned = R(ψm)·(a - b),   R(ψ) = [[cos ψ, -sin ψ], [sin ψ, cos ψ]]
        p' = p + v·dt + a_ned·dt²/2
        v' = v + a_ned·dt
        ψ' = wrap_pi(ψ + r·dt),  r' = r,  b' = exp(-dt/τ_b)·b

    The rotation makes the model nonlinear: its Jacobian couples heading (and yaw rate)
    uncertainty into velocity and position.  Without an acceleration (none given yet, or
    the last one older than ``max_predict_dt_s``) the model is constant velocity.
    Velocity is not tied to heading, so a boat that crabs in a current is modelled.
    Gaps longer than ``max_predict_dt_s`` are split into equal steps no longer than that.

Update
    - GPS position (north, east), gated by the chi-square test of its innovation; after
      ``gps_reset_s`` of nothing but rejected fixes the position is reset to GPS;
    - GPS velocity (north, east), gated the same way;
    - compass/AHRS heading, with the innovation wrapped to [-π, π);
    - gyro yaw rate.

Time comes only from the arguments (message time stamps, seconds, one clock for all
sensors).  A message older than the filter time is dropped and counted, since links
reorder; :meth:`NavFilter.predict_to` with an earlier time raises.

The model (Jacobian, process noise, state transition), the updates, the gating and the
collection of IMU samples (:meth:`NavFilter.feed_imu`) are compiled loops
(:mod:`companion.estimation._kernels`); the covariance propagation is filterpy's.

The paper's own estimator is the low-pass filter of eq. 6-7 in
:mod:`companion.estimation.lpf`; ``docs/estimation.md`` compares the two.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from companion.estimation import _kernels
from companion.frames import wrap_pi
from companion.param_schema import ParamSet, param

__all__ = [
    "KfInputError",
    "KfNotInitialisedError",
    "KfParams",
    "KfTimeError",
    "NavEstimate",
    "NavFilter",
]

# Indices into the state vector.
_N, _E, _VN, _VE, _PSI, _R, _BF, _BS = range(8)
_DIM_X = 8


class KfInputError(ValueError):
    """A non-finite measurement, sigma or acceleration."""


class KfTimeError(ValueError):
    """``predict_to`` was asked to go back in time."""


class KfNotInitialisedError(RuntimeError):
    """An estimate was asked for before the first GPS fix and heading."""


@dataclass(frozen=True, slots=True)
class KfParams(ParamSet):
    """Noise levels, gate and timing of the navigation filter.

    The defaults suit PASS Mk. I: GPS at 10 Hz with white noise of about 0.5-1 m plus a
    slowly wandering bias of 1-2 m, and an IMU/AHRS at 50 Hz.  ``docs/estimation.md``
    explains how they were chosen.

    Parameters
    ----------
    gps_sigma_m : float
        Standard deviation of a GPS fix, per axis, m (the default for
        :meth:`NavFilter.update_gps`).
    heading_sigma_rad : float
        Standard deviation of the compass/AHRS heading, rad.
    yaw_rate_sigma_rad_s : float
        Standard deviation of the gyro yaw rate, rad/s.
    accel_noise_m_s2 : float
        Unmodelled horizontal acceleration (accelerometer noise and bias, tilt, waves,
        thrust changes between samples), per axis, as white noise of spectral density
        ``accel_noise_m_s2**2 * 1 s``: the velocity random walk is ``accel_noise_m_s2``
        m/s after one second.
    yaw_accel_noise_rad_s2 : float
        Unmodelled yaw acceleration, as white noise of spectral density
        ``yaw_accel_noise_rad_s2**2 * 1 s``.
    gate_chi2 : float
        Innovation gate for GPS position and velocity: a measurement whose squared
        Mahalanobis distance exceeds this is rejected (13.8 is chi-square with 2 degrees
        of freedom at 99.9 %).
    max_predict_dt_s : float
        Longest single prediction step, s; longer gaps are split.  An acceleration older
        than this is no longer held (the model falls back to constant velocity).
    stale_gps_s : float
        A GPS fix older than this makes :attr:`NavEstimate.gps_stale` true, s.
    gps_reset_s : float
        When every fix has failed the gate for this long (s, since the first of them),
        the next failing fix resets the position to itself instead.  Without it a filter
        that has drifted (an accelerometer bias, a receiver that jumped) could reject
        GPS for ever.  A lone outlier, even right after a dropout, never resets.
    init_vel_sigma_m_s : float
        Standard deviation of the initial velocity (zero unless a GPS velocity arrived
        before initialisation), m/s per axis.
    init_yaw_rate_sigma_rad_s : float
        Standard deviation of the initial yaw rate when no gyro reading arrived before
        initialisation, rad/s.
    accel_bias_sigma_m_s2 : float
        Standard deviation of the accelerometer's horizontal bias, per body axis, m/s²
        (tilt left in after gravity removal: 1° is 0.17 m/s²).  It is estimated as a
        first-order Gauss-Markov process and starts at zero with this uncertainty.
    accel_bias_tau_s : float
        Correlation time of that bias, s.
    imu_window_s : float
        Longest interval of IMU samples pre-integrated into one prediction and one
        heading/yaw-rate update, s (0: predict and update at every sample).
    """

    gps_sigma_m: float = param(1.0, lo=0.0, lo_open=True, unit="m", doc="standard deviation of a GPS fix, per axis")
    heading_sigma_rad: float = param(math.radians(3.0), lo=0.0, lo_open=True, unit="rad",
                                     doc="standard deviation of the compass/AHRS heading")
    yaw_rate_sigma_rad_s: float = param(math.radians(1.0), lo=0.0, lo_open=True, unit="rad/s",
                                        doc="standard deviation of the gyro yaw rate")
    accel_noise_m_s2: float = param(0.3, lo=0.0, unit="m/s^2", doc="unmodelled horizontal acceleration (white noise)")
    yaw_accel_noise_rad_s2: float = param(0.5, lo=0.0, unit="rad/s^2", doc="unmodelled yaw acceleration (white noise)")
    gate_chi2: float = param(13.8, lo=0.0, lo_open=True, doc="innovation gate (chi-square, 2 dof at 99.9 %)")
    max_predict_dt_s: float = param(1.0, lo=0.0, lo_open=True, unit="s", doc="longest single prediction step")
    stale_gps_s: float = param(1.0, lo=0.0, lo_open=True, unit="s", doc="a GPS fix older than this is stale")
    gps_reset_s: float = param(5.0, lo=0.0, lo_open=True, unit="s", doc="every fix rejected this long: reset to the next")
    init_vel_sigma_m_s: float = param(1.0, lo=0.0, lo_open=True, unit="m/s", doc="standard deviation of the initial velocity")
    init_yaw_rate_sigma_rad_s: float = param(0.5, lo=0.0, lo_open=True, unit="rad/s",
                                             doc="standard deviation of the initial yaw rate without a gyro reading")
    accel_bias_sigma_m_s2: float = param(0.2, lo=0.0, lo_open=True, unit="m/s^2",
                                         doc="standard deviation of the accelerometer's horizontal bias")
    accel_bias_tau_s: float = param(3600.0, lo=0.0, lo_open=True, unit="s", doc="correlation time of that bias")
    imu_window_s: float = param(0.25, lo=0.0, unit="s", doc="longest interval of IMU samples pre-integrated into one prediction")


@dataclass(frozen=True, slots=True)
class NavEstimate:
    """The filter's estimate at ``t_s``, local NED about home.

    Attributes
    ----------
    t_s : float
        Time of the estimate (the filter time), s.
    north_m, east_m : float
        Position, m.
    vel_north_m_s, vel_east_m_s : float
        Velocity over ground, m/s.
    heading_rad : float
        Heading, clockwise from north, in [-π, π).
    yaw_rate_rad_s : float
        Yaw rate, clockwise positive, rad/s.
    pos_sigma_m : float
        Square root of the larger eigenvalue of the position covariance, m.
    gps_age_s : float or None
        Time since the last accepted GPS fix, s (``None`` before the first).
    gps_rejected : int
        GPS fixes rejected by the innovation gate so far.
    gps_stale : bool
        Whether ``gps_age_s`` exceeds ``KfParams.stale_gps_s`` (or no fix yet).
    position_reset_t_s : float or None
        When the position was last reset to a GPS it had been rejecting.
    gps_rejecting : bool
        Whether the newest fix was rejected (a run of rejections goes on).
    """

    t_s: float
    north_m: float
    east_m: float
    vel_north_m_s: float
    vel_east_m_s: float
    heading_rad: float
    yaw_rate_rad_s: float
    pos_sigma_m: float
    gps_age_s: float | None
    gps_rejected: int
    gps_stale: bool = False
    position_reset_t_s: float | None = None  # when the position was last reset to a GPS it had been rejecting
    gps_rejecting: bool = False  # the newest fix was rejected: the position and the GPS disagree now

    @property
    def speed_m_s(self) -> float:
        """Speed over ground, m/s."""
        return math.hypot(self.vel_north_m_s, self.vel_east_m_s)

    @property
    def course_rad(self) -> float:
        """Course over ground, clockwise from north in [-π, π) (not the heading)."""
        return float(wrap_pi(math.atan2(self.vel_east_m_s, self.vel_north_m_s)))

    def surge_m_s(self, heading_rad: float) -> float:
        """Signed speed along the bow (ahead > 0), m/s: the velocity over ground projected
        on the heading ``heading_rad`` (clockwise from north)."""
        return self.vel_north_m_s * math.cos(heading_rad) + self.vel_east_m_s * math.sin(heading_rad)


_new_object = object.__new__
(_set_t_s, _set_north_m, _set_east_m, _set_vel_north_m_s, _set_vel_east_m_s, _set_heading_rad, _set_yaw_rate_rad_s,
 _set_pos_sigma_m, _set_gps_age_s, _set_gps_rejected, _set_gps_stale, _set_position_reset_t_s, _set_gps_rejecting) = (
    getattr(NavEstimate, name).__set__ for name in (
        "t_s", "north_m", "east_m", "vel_north_m_s", "vel_east_m_s", "heading_rad", "yaw_rate_rad_s", "pos_sigma_m",
        "gps_age_s", "gps_rejected", "gps_stale", "position_reset_t_s", "gps_rejecting"))


def _new_estimate(t_s: float, north_m: float, east_m: float, vel_north_m_s: float, vel_east_m_s: float,
                  heading_rad: float, yaw_rate_rad_s: float, pos_sigma_m: float, gps_age_s: float | None,
                  gps_rejected: int, gps_stale: bool, position_reset_t_s: float | None = None,
                  gps_rejecting: bool = False) -> NavEstimate:
    """``NavEstimate(...)`` with these fields, set through the slots directly (the same
    object as the dataclass's ``__init__`` builds, which sets each one by name)."""
    estimate = _new_object(NavEstimate)
    _set_t_s(estimate, t_s)
    _set_north_m(estimate, north_m)
    _set_east_m(estimate, east_m)
    _set_vel_north_m_s(estimate, vel_north_m_s)
    _set_vel_east_m_s(estimate, vel_east_m_s)
    _set_heading_rad(estimate, heading_rad)
    _set_yaw_rate_rad_s(estimate, yaw_rate_rad_s)
    _set_pos_sigma_m(estimate, pos_sigma_m)
    _set_gps_age_s(estimate, gps_age_s)
    _set_gps_rejected(estimate, gps_rejected)
    _set_gps_stale(estimate, gps_stale)
    _set_position_reset_t_s(estimate, position_reset_t_s)
    _set_gps_rejecting(estimate, gps_rejecting)
    return estimate


# ---------------------------------------------------------------------------
# Model: pure functions of the state (textbook symbols, mapped in each docstring)
# ---------------------------------------------------------------------------


class _BoatEkf(ExtendedKalmanFilter):
    """filterpy's EKF with the boat's nonlinear prediction (:func:`transition`)."""

    def __init__(self, params: KfParams) -> None:
        super().__init__(dim_x=_DIM_X, dim_z=2)
        self.params = params
        self.dt_s = 0.0
        self.accel_frd_m_s2: tuple[float, float] | None = None
        self.x: np.ndarray
        self.P: np.ndarray

    def predict_x(self, u: object = 0) -> None:
        # filterpy's predict() calls this, then P = F·P·Fᵀ + Q with the F set beforehand.
        accel = self.accel_frd_m_s2
        a_fwd, a_stbd = (0.0, 0.0) if accel is None else accel
        self.x = _kernels.transition(self.x, a_fwd, a_stbd, accel is not None, self.dt_s,
                                        self.params.accel_bias_tau_s)

    def update_pair(self, i: int, z_i: float, z_j: float, var: float, gate_chi2: float) -> bool:
        """A linear update of the states ``i`` and ``i + 1`` measured directly (H picks
        them), R = ``var``·I, unless the innovation's squared Mahalanobis distance exceeds
        ``gate_chi2``.

        The same posterior as filterpy's :meth:`update` with that H and R (which
        deep-copies z, inverts S with scipy and uses the Joseph form): here S is 2 x 2 and
        inverted in closed form, and ``P - K·S·Kᵀ`` is written ``P - K·(H·P)``.
        """
        x, P = self.x.copy(), self.P.copy()
        if not _kernels.pair_update(x, P, i, z_i, z_j, var, gate_chi2, False):
            return False
        self.x, self.P = x, P
        return True

    def update_heading_yaw_rate(self, info: tuple[float, float, float], eta: tuple[float, float]) -> None:
        """The joint update of heading and yaw rate readings, given in information form.

        For readings ``z_k = a_kᵀ·s + v_k`` of ``s = (heading, yaw rate)`` with
        independent noise of variance ``R_k``, ``info = (Λ00, Λ01, Λ11)`` is
        ``Λ = Σ a_k·a_kᵀ/R_k`` and ``eta`` is ``η = Σ a_k·y_k/R_k`` with the innovations
        ``y_k = z_k - a_kᵀ·s``.  The Kalman update with all readings stacked (H = A·E,
        R = diag(R_k)) is, by the Woodbury identity, with ``P_s = P·Eᵀ`` (8 x 2) and
        ``P_ss = E·P·Eᵀ``::

            G = P_s·(I + Λ·P_ss)⁻¹,   x⁺ = x + G·η,   P⁺ = P - G·Λ·P_sᵀ

        the same posterior as filterpy's :meth:`update` with the stacked readings, or as
        one scalar update per reading in turn, without an n x n inverse.
        """
        x, P = self.x.copy(), self.P.copy()
        _kernels.heading_yaw_rate_update(x, P, *info, *eta, False)
        self.x, self.P = x, P


def _check_finite(what: str, *values: float) -> None:
    for value in values:
        if not math.isfinite(value):
            raise KfInputError(f"{what} must be finite, got {values}")


def _check_sigma(what: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise KfInputError(f"{what} must be finite and > 0, got {value}")


class NavFilter:
    """GPS + IMU navigation filter for the boat (see the module docstring).

    Every update first predicts to its own time stamp.  Before the filter is
    initialised (a GPS fix *and* a heading, neither older than ``stale_gps_s`` when the
    other arrives), measurements are held; the state is then built from the latest of
    each (velocity and yaw rate too, if they came), at the later of their times.

    IMU samples (predictions, headings, yaw rates) are collected and fused when the
    output is next used (:meth:`estimate`, a GPS update, :attr:`accel_bias_frd_m_s2`,
    or :meth:`fuse_pending`), or when they span ``imu_window_s``.

    Parameters
    ----------
    params : KfParams
        Noise levels, gate and timing.

    Attributes
    ----------
    initialised : bool
        Whether the filter has had a GPS fix and a heading.
    out_of_order_dropped : int
        Messages of any kind dropped because they were older than the filter time.
    gps_velocity_rejected : int
        GPS velocities rejected by the innovation gate.
    gps_resets : int
        Position resets to GPS after ``gps_reset_s`` of rejected fixes.
    """

    def __init__(self, params: KfParams = KfParams()) -> None:
        self.params = params
        self.initialised = False
        self.out_of_order_dropped = 0
        self.gps_velocity_rejected = 0
        self._gps_rejected = 0
        self.gps_resets = 0
        self.position_reset_t_s: float | None = None  # the newest of those resets
        self._first_rejected_t_s: float | None = None  # start of the current run of rejections
        self._ekf = _BoatEkf(params)
        self._t_s: float | None = None  # the filter time: the newest message's
        self._accel: tuple[float, float] | None = None
        self._accel_t_s: float | None = None
        self._last_gps_t_s: float | None = None
        # Held until initialisation: the latest of each, with its sigma or time.
        self._pending_gps: tuple[float, float, float] | None = None
        self._pending_heading: float | None = None
        self._pending_heading_t_s: float | None = None
        self._pending_yaw_rate: float | None = None
        self._pending_vel: tuple[float, float, float] | None = None
        # Collected since the state was last brought up to date (see fuse_pending):
        self._x_t_s: float | None = None  # time of the EKF's x and P
        self._win_accel: bool | None = None  # the interval to predict over is with (True) or without acceleration
        self._win_dv_fwd = 0.0  # ∫ a_fwd dt over the interval, m/s
        self._win_dv_stbd = 0.0
        self._headings: list[tuple[float, float]] = []  # (t_s, heading_rad)
        self._yaw_rates: list[tuple[float, float]] = []  # (t_s, yaw_rate_rad_s)
        self._estimate: NavEstimate | None = None  # of the current state, once built
        q = params.yaw_accel_noise_rad_s2**2
        self._q_yaw = q
        self._heading_var = params.heading_sigma_rad**2
        self._yaw_rate_var = params.yaw_rate_sigma_rad_s**2
        # τ_b and the squared noise levels, for the compiled jacobian and process noise
        self._model_consts = (params.accel_bias_tau_s, params.accel_noise_m_s2**2, q, params.accel_bias_sigma_m_s2**2)
        self._F_Q = (np.empty((_DIM_X, _DIM_X)), np.empty((_DIM_X, _DIM_X)))  # filled at each compiled prediction

    # -- time -------------------------------------------------------------

    @property
    def t_s(self) -> float | None:
        """The filter time, s (``None`` before the first message)."""
        return self._t_s

    def predict_to(self, t_s: float, accel_frd_m_s2: tuple[float, float] | None = None) -> None:
        """Propagate the estimate to ``t_s``.

        Parameters
        ----------
        t_s : float
            Target time, s; equal to the filter time is a no-op (apart from storing the
            acceleration).
        accel_frd_m_s2 : (float, float), optional
            Horizontal acceleration in the body frame, forward and starboard, m/s²,
            without gravity.  It is used over this interval and held for later
            predictions until a newer one arrives or it is older than
            ``max_predict_dt_s``.

        Raises
        ------
        KfTimeError
            If ``t_s`` is earlier than the filter time.
        KfInputError
            If ``t_s`` or the acceleration is not finite.
        """
        t_s = float(t_s)
        if not math.isfinite(t_s):
            raise KfInputError(f"t_s must be finite, got {(t_s,)}")
        if accel_frd_m_s2 is not None:
            a_fwd, a_stbd = accel_frd_m_s2
            a_fwd, a_stbd = float(a_fwd), float(a_stbd)
            if not (math.isfinite(a_fwd) and math.isfinite(a_stbd)):
                raise KfInputError(f"accel_frd_m_s2 must be finite, got {(a_fwd, a_stbd)}")
        now_s = self._t_s
        if now_s is not None and t_s < now_s:
            raise KfTimeError(f"t_s = {t_s} s is earlier than the filter time {now_s} s")
        if accel_frd_m_s2 is not None:
            self._accel = (a_fwd, a_stbd)
            self._accel_t_s = t_s
        if now_s is None or t_s > now_s:
            self._advance(t_s)

    def _advance(self, t_s: float) -> None:
        """Move the filter time to ``t_s``: add the step to the interval to predict over,
        or, when it does not fit (the window is full, or the held acceleration starts or
        stops), bring the state up to date first."""
        now_s = self._t_s
        if now_s is None or not self.initialised:
            self._t_s = t_s
            return
        gap_s = t_s - now_s
        if gap_s <= 0.0:
            return
        accel = self._accel
        p = self.params
        if accel is not None and t_s - self._accel_t_s > p.max_predict_dt_s:  # type: ignore[operator]
            accel = None
        window_s = p.imu_window_s
        with_accel = accel is not None
        win_accel = self._win_accel
        if not (t_s - self._x_t_s <= window_s and (win_accel is None or win_accel == with_accel)):  # type: ignore[operator]
            self.fuse_pending()
            if gap_s > window_s:  # a long step: predicted now, split as needed
                self._predict_steps(t_s)
                return
        if accel is not None:
            self._win_dv_fwd += accel[0] * gap_s
            self._win_dv_stbd += accel[1] * gap_s
        self._win_accel = with_accel
        self._t_s = t_s
        self._estimate = None

    def _predict_steps(self, t_s: float) -> None:
        """Predict the (up-to-date) state to ``t_s`` in steps of at most ``max_predict_dt_s``."""
        start_s = self._t_s
        gap_s = t_s - start_s  # type: ignore[operator]
        n_steps = max(1, math.ceil(gap_s / self.params.max_predict_dt_s))
        dt_s = gap_s / n_steps
        for k in range(n_steps):
            step_end_s = start_s + (k + 1) * dt_s  # type: ignore[operator]
            accel = self._accel
            if accel is not None and self._accel_t_s is not None:
                if step_end_s - self._accel_t_s > self.params.max_predict_dt_s:
                    accel = None
            self._predict(dt_s, accel)
        self._t_s = self._x_t_s = t_s
        self._estimate = None

    def _predict(self, dt_s: float, accel: tuple[float, float] | None) -> None:
        """One prediction of x and P over ``dt_s`` (filterpy's predict)."""
        ekf = self._ekf
        ekf.dt_s = dt_s
        ekf.accel_frd_m_s2 = accel
        a_fwd, a_stbd = (0.0, 0.0) if accel is None else accel
        F, Q = self._F_Q
        _kernels.jacobian_and_noise(F, Q, ekf.x, a_fwd, a_stbd, accel is not None, dt_s, *self._model_consts)
        ekf.F, ekf.Q = F, Q
        ekf.predict()  # filterpy's
        _kernels.symmetrize(ekf.P)  # filterpy's new P

    def fuse_pending(self) -> None:
        """Bring the state up to the filter time: one prediction over the collected
        interval with its mean acceleration, then one joint update with the collected
        headings and yaw rates (see the module docstring).  Called by every output."""
        if not self.initialised:
            return
        self._predict_pending()
        if self._headings or self._yaw_rates:
            self._fuse_heading_yaw_rate()

    def _predict_pending(self) -> None:
        """The prediction over the collected interval with its mean acceleration."""
        span_s = self._t_s - self._x_t_s  # type: ignore[operator]
        if span_s > 0.0:
            accel = None
            if self._win_accel:
                accel = (self._win_dv_fwd / span_s, self._win_dv_stbd / span_s)
            self._predict(span_s, accel)
            self._x_t_s = self._t_s
            self._win_dv_fwd = self._win_dv_stbd = 0.0
            self._estimate = None
        self._win_accel = None

    def _fuse_heading_yaw_rate(self, keep_posterior: bool = True) -> None:
        """The joint update of the collected headings and yaw rates at the state time
        (``keep_posterior`` false: the caller keeps it after its own update; compiled only)."""
        t_end = self._x_t_s
        ekf = self._ekf
        _kernels.fuse_heading_yaw_rate(ekf.x, ekf.P, self._headings, self._yaw_rates, t_end, self._q_yaw,
                                          self._heading_var, self._yaw_rate_var)
        self._headings.clear()
        self._yaw_rates.clear()
        if keep_posterior:
            self._keep_posterior()

    def _accept_time(self, t_s: float) -> bool:
        """Predict to a measurement's time, or count it as out of order."""
        if not math.isfinite(t_s):
            raise KfInputError(f"t_s must be finite, got {(t_s,)}")
        if self._t_s is not None and t_s < self._t_s:
            self.out_of_order_dropped += 1
            return False
        self._advance(float(t_s))
        return True

    # -- updates ----------------------------------------------------------

    def update_gps(self, t_s: float, north_m: float, east_m: float, sigma_m: float | None = None) -> bool:
        """Fuse a GPS position fix in local NED.

        Parameters
        ----------
        t_s : float
            Time of the fix, s.
        north_m, east_m : float
            Position, m.
        sigma_m : float, optional
            Standard deviation per axis, m (default ``params.gps_sigma_m``), e.g. from
            the receiver's HDOP or ``h_acc``.

        Returns
        -------
        bool
            ``False`` when the fix was rejected by the gate or dropped as out of order;
            ``True`` when it was fused or, before initialisation, held.
        """
        if not (math.isfinite(north_m) and math.isfinite(east_m)):
            _check_finite("GPS position", north_m, east_m)
        if sigma_m is None:
            sigma = self.params.gps_sigma_m  # checked by KfParams
        else:
            sigma = float(sigma_m)
            _check_sigma("sigma_m", sigma)
        if not self._accept_time(t_s):
            return False
        fix_t_s = float(t_s)
        if not self.initialised:
            self._pending_gps = (float(north_m), float(east_m), sigma)
            self._last_gps_t_s = fix_t_s
            self._try_initialise()
            return True
        north_m, east_m = float(north_m), float(east_m)
        accepted = self._fuse_pending_and_gps(north_m, east_m, sigma)
        if accepted:
            self._first_rejected_t_s = None
        elif self._first_rejected_t_s is not None and t_s - self._first_rejected_t_s >= self.params.gps_reset_s:
            self._reset_position(north_m, east_m, sigma)
            self._first_rejected_t_s = None
            self.position_reset_t_s = fix_t_s
        else:
            if self._first_rejected_t_s is None:
                self._first_rejected_t_s = fix_t_s
            self._gps_rejected += 1
            self._estimate = None
            return False
        self._last_gps_t_s = fix_t_s
        self._estimate = None
        return True

    def _fuse_pending_and_gps(self, north_m: float, east_m: float, sigma_m: float) -> bool:
        """:meth:`fuse_pending` then the gated GPS position update, keeping the posterior once: after the GPS update, or after the heading
        and yaw-rate update when the fix is gated out.

        Returns
        -------
        bool
            Whether the fix passed the gate and was fused.
        """
        self._predict_pending()
        fused = bool(self._headings or self._yaw_rates)
        if fused:
            self._fuse_heading_yaw_rate(keep_posterior=False)
        ekf = self._ekf
        accepted = _kernels.pair_update(ekf.x, ekf.P, _N, north_m, east_m, sigma_m * sigma_m, self.params.gate_chi2,
                                           True)
        if accepted or fused:  # a position reset after a rejection keeps its own
            self._keep_posterior()
        self._estimate = None
        return accepted

    def update_gps_velocity(self, t_s: float, vel_north_m_s: float, vel_east_m_s: float, sigma_m_s: float = 0.3) -> bool:
        """Fuse a GPS velocity over ground (from speed and course), local NED.

        The caller converts speed U and course χ as ``(U·cos χ, U·sin χ)``; at low speed
        the course is noise but these components stay well-behaved.

        Returns
        -------
        bool
            ``False`` when rejected by the gate or dropped as out of order.
        """
        _check_finite("GPS velocity", vel_north_m_s, vel_east_m_s)
        _check_sigma("sigma_m_s", sigma_m_s)
        if not self._accept_time(t_s):
            return False
        if not self.initialised:
            self._pending_vel = (float(vel_north_m_s), float(vel_east_m_s), float(sigma_m_s))
            return True
        self.fuse_pending()
        if not self._gated_update(_VN, float(vel_north_m_s), float(vel_east_m_s), float(sigma_m_s)):
            self.gps_velocity_rejected += 1
            return False
        return True

    def update_heading(self, t_s: float, heading_rad: float) -> None:
        """Fuse a compass/AHRS heading (clockwise from north, rad; wrapped here)."""
        heading_rad = float(heading_rad)
        if not math.isfinite(heading_rad):
            raise KfInputError(f"heading_rad must be finite, got {(heading_rad,)}")
        t_s = float(t_s)
        if self.initialised and self._t_s is not None and t_s == self._t_s:  # the common case: with its IMU sample
            self._headings.append((t_s, heading_rad))  # wrapped with the innovation
            self._estimate = None
            return
        if not self._accept_time(t_s):
            return
        if not self.initialised:
            self._pending_heading = float(wrap_pi(heading_rad))
            self._pending_heading_t_s = t_s
            self._try_initialise()
            return
        self._headings.append((t_s, heading_rad))
        self._estimate = None

    def update_yaw_rate(self, t_s: float, yaw_rate_rad_s: float) -> None:
        """Fuse a gyro yaw rate (clockwise positive, rad/s)."""
        yaw_rate_rad_s = float(yaw_rate_rad_s)
        if not math.isfinite(yaw_rate_rad_s):
            raise KfInputError(f"yaw_rate_rad_s must be finite, got {(yaw_rate_rad_s,)}")
        t_s = float(t_s)
        if self.initialised and self._t_s is not None and t_s == self._t_s:
            self._yaw_rates.append((t_s, yaw_rate_rad_s))
            self._estimate = None
            return
        if not self._accept_time(t_s):
            return
        if not self.initialised:
            self._pending_yaw_rate = yaw_rate_rad_s
            return
        self._yaw_rates.append((t_s, yaw_rate_rad_s))
        self._estimate = None

    def feed_imu(self, times_s: Sequence[float], accels_frd_m_s2: Sequence[Sequence[float]],
                 headings_rad: Sequence[float], yaw_rates_rad_s: Sequence[float]) -> None:
        """Feed IMU samples in one call: for each sample ``i`` in order, exactly::

            predict_to(times_s[i], accels_frd_m_s2[i][:2])
            update_heading(times_s[i], headings_rad[i])
            update_yaw_rate(times_s[i], yaw_rates_rad_s[i])

        with the same state, covariance, counters, held and collected readings, and the
        same error at the same sample (the samples before it fed, as by those calls).

        The samples of an initialised filter that only extend the interval to predict over (the common case: finite
        floats, in time order, within ``imu_window_s``) are checked and collected in one
        pass; every other sample goes through the three calls.

        Parameters
        ----------
        times_s : sequence of float
            Sample times, s.
        accels_frd_m_s2 : sequence of sequences of float
            Body-frame specific force per sample, forward and starboard first (m/s²); a
            third (down) component is ignored.
        headings_rad : sequence of float
            Compass/AHRS headings, clockwise from north, rad.
        yaw_rates_rad_s : sequence of float
            Gyro yaw rates, clockwise positive, rad/s.

        Raises
        ------
        KfInputError
            If the four sequences differ in length (before any sample is fed), or as the
            calls above raise.
        KfTimeError
            As :meth:`predict_to` raises.
        """
        n = len(times_s)
        if not len(accels_frd_m_s2) == len(headings_rad) == len(yaw_rates_rad_s) == n:
            raise KfInputError(f"times, accelerations, headings and yaw rates need one value per sample, got lengths "
                               f"{n}, {len(accels_frd_m_s2)}, {len(headings_rad)}, {len(yaw_rates_rad_s)}")
        i = 0
        while i < n:
            if self.initialised:
                win_accel = self._win_accel
                stop, now_s, self._win_dv_fwd, self._win_dv_stbd, extended = _kernels.extend_imu_window(
                    self._headings, self._yaw_rates, times_s, accels_frd_m_s2, headings_rad, yaw_rates_rad_s, i,
                    self._t_s, self._x_t_s, self.params.imu_window_s, win_accel is None or win_accel,
                    self._win_dv_fwd, self._win_dv_stbd)
                if stop > i:
                    accel = accels_frd_m_s2[stop - 1]
                    self._accel, self._accel_t_s = (float(accel[0]), float(accel[1])), float(times_s[stop - 1])
                    self._t_s = now_s
                    if extended:
                        self._win_accel = True
                    self._estimate = None
                    i = stop
                    if i == n:
                        return
            t_s = times_s[i]
            self.predict_to(t_s, accels_frd_m_s2[i][:2])  # type: ignore[arg-type]  # predict_to checks it
            self.update_heading(t_s, headings_rad[i])
            self.update_yaw_rate(t_s, yaw_rates_rad_s[i])
            i += 1

    def _gated_update(self, i: int, z_i: float, z_j: float, sigma: float) -> bool:
        """A linear update of states i, i + 1, unless its squared Mahalanobis distance exceeds the gate."""
        ekf = self._ekf
        if not _kernels.pair_update(ekf.x, ekf.P, i, z_i, z_j, sigma * sigma, self.params.gate_chi2, True):
            return False
        self._keep_posterior()
        return True

    def _reset_position(self, north_m: float, east_m: float, sigma: float) -> None:
        """Put the position on the fix; forget position and velocity correlations."""
        ekf = self._ekf
        pv = [_N, _E, _VN, _VE]
        vel_var = max(float(ekf.P[_VN, _VN]), float(ekf.P[_VE, _VE]), self.params.init_vel_sigma_m_s**2)
        ekf.P[pv, :] = 0.0
        ekf.P[:, pv] = 0.0
        ekf.P[_N, _N] = ekf.P[_E, _E] = sigma**2
        ekf.P[_VN, _VN] = ekf.P[_VE, _VE] = vel_var
        ekf.x[_N, 0], ekf.x[_E, 0] = north_m, east_m
        self.gps_resets += 1
        self._after_update()

    def _after_update(self) -> None:
        ekf = self._ekf
        ekf.x[_PSI, 0] = wrap_pi(float(ekf.x[_PSI, 0]))
        ekf.P = 0.5 * (ekf.P + ekf.P.T)
        self._keep_posterior()

    def _keep_posterior(self) -> None:
        ekf = self._ekf
        ekf.x_post = ekf.x.copy()
        ekf.P_post = ekf.P.copy()
        self._estimate = None

    def _try_initialise(self) -> None:
        if self._pending_gps is None or self._pending_heading is None or self._t_s is None:
            return
        p = self.params
        for held_t_s in (self._last_gps_t_s, self._pending_heading_t_s):
            if held_t_s is None or self._t_s - held_t_s > p.stale_gps_s:
                return  # too old to start from: wait for a fresh one
        north_m, east_m, gps_sigma = self._pending_gps
        x = np.zeros((_DIM_X, 1))
        P = np.zeros((_DIM_X, _DIM_X))
        x[_N, 0], x[_E, 0] = north_m, east_m
        P[_N, _N] = P[_E, _E] = gps_sigma**2
        if self._pending_vel is not None:
            x[_VN, 0], x[_VE, 0], vel_sigma = self._pending_vel
        else:
            vel_sigma = p.init_vel_sigma_m_s
        P[_VN, _VN] = P[_VE, _VE] = vel_sigma**2
        x[_PSI, 0] = self._pending_heading
        P[_PSI, _PSI] = p.heading_sigma_rad**2
        if self._pending_yaw_rate is not None:
            x[_R, 0] = self._pending_yaw_rate
            P[_R, _R] = p.yaw_rate_sigma_rad_s**2
        else:
            P[_R, _R] = p.init_yaw_rate_sigma_rad_s**2
        P[_BF, _BF] = P[_BS, _BS] = p.accel_bias_sigma_m_s2**2
        ekf = self._ekf
        ekf.x, ekf.P = x, P
        ekf.x_post, ekf.P_post = x.copy(), P.copy()
        self._pending_gps = self._pending_vel = None
        self._pending_heading = self._pending_yaw_rate = None
        self._x_t_s = self._t_s
        self._win_accel = None
        self._estimate = None
        self.initialised = True

    # -- output -----------------------------------------------------------

    @property
    def accel_bias_frd_m_s2(self) -> tuple[float, float]:
        """The estimated accelerometer bias (forward, starboard), m/s²."""
        self.fuse_pending()
        return float(self._ekf.x[_BF, 0]), float(self._ekf.x[_BS, 0])

    @property
    def gps_rejected(self) -> int:
        """GPS fixes rejected by the innovation gate so far."""
        return self._gps_rejected

    def estimate(self) -> NavEstimate:
        """The current estimate (at the filter time; call :meth:`predict_to` first for now).

        Raises
        ------
        KfNotInitialisedError
            Before the first GPS fix and heading.
        """
        now_s = self._t_s
        if not self.initialised or now_s is None:
            raise KfNotInitialisedError("no estimate before the first GPS fix and heading")
        if now_s - self._x_t_s > 0.0 or self._headings or self._yaw_rates:  # type: ignore[operator]
            self.fuse_pending()
        else:
            self._win_accel = None
        estimate = self._estimate
        if estimate is not None:
            return estimate
        x, P = self._ekf.x, self._ekf.P
        a, b, c = float(P[_N, _N]), float(P[_N, _E]), float(P[_E, _E])
        larger = 0.5 * (a + c) + math.hypot(0.5 * (a - c), b)  # the larger eigenvalue of [[a, b], [b, c]]
        pos_sigma_m = math.sqrt(max(0.0, larger))
        last_gps_t_s = self._last_gps_t_s
        gps_age_s = None if last_gps_t_s is None else now_s - last_gps_t_s
        stale = gps_age_s is None or gps_age_s > self.params.stale_gps_s
        north_m, east_m, vel_north_m_s, vel_east_m_s, heading_rad, yaw_rate_rad_s = x[:6, 0].tolist()
        estimate = self._estimate = _new_estimate(now_s, north_m, east_m, vel_north_m_s, vel_east_m_s, heading_rad,
                                                  yaw_rate_rad_s, pos_sigma_m, gps_age_s, self._gps_rejected, stale,
                                                  self.position_reset_t_s, self._first_rejected_t_s is not None)
        return estimate
