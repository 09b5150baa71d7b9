"""Sensor error models of the simulated boat: GPS, IMU/compass and a 2D LiDAR.

Each model is a pure step ``(state, params, dt_s, rng, truth...) -> (new state, reading)``:
nothing is stored between calls, nothing reads a clock, and all randomness comes from the
``numpy.random.Generator`` passed in.  Each call draws a fixed number of variates whatever
the inputs, so a seeded run is reproducible exactly and one sensor's geometry cannot shift
another sensor's random stream.  The IMU's sample loop and the LiDAR's noise, dropouts
and range limits run in the compiled :mod:`sitl._sensor_kernels`.

GPS (paper section 3.3, Fig. 6)
    A fix's horizontal error is a slowly wandering bias plus white noise, per axis (north
    and east independent)::

        b_k = phi * b_{k-1} + bias_sigma * sqrt(1 - phi**2) * w1_k,  phi = exp(-dt / tau)
        e_k = b_k + white_sigma * w2_k

    with ``w1, w2`` standard normal: the bias is a first-order Gauss-Markov process whose
    stationary standard deviation is ``bias_sigma``.  The defaults were fitted so that a
    15-minute stationary run reproduces the paper's figures (raw fixes within about 2.8 m,
    the alpha = 0.8 low-pass filter within about 2.3 m); ``docs/scenarios.md`` describes
    the fit and :func:`stationary_gps_figures` recomputes it.

IMU and compass
    Gyro and accelerometer readings in the body frame FRD with Gauss-Markov biases and
    white noise; the accelerometer measures specific force, so a level boat at rest reads
    ``(0, 0, -g)``.  The attitude (roll, pitch, heading) is an AHRS output with white
    noise; the compass heading adds a slowly wandering bias (residual hard/soft iron).

LiDAR
    :func:`lidar_scan` ray-casts the world (:func:`sitl.raycast.raycast_scan`: the numbers of
    :func:`sitl.raycast.raycast` for a revolution's beams, fast when level) and adds
    range noise, random dropouts, the minimum and maximum range, and optional returns from
    the water surface when a tilted scan plane dips into it.  Beams follow the paper's
    convention (section 2.2, eq. 8): beam ``i`` points ``i * 360 / N`` degrees
    counter-clockwise from the bow.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from sitl import _sensor_kernels
from sitl.geometry import World
from sitl.raycast import raycast_scan

__all__ = [
    "GPS_NORMALS_PER_FIX",
    "GRAVITY_M_S2",
    "IMU_NORMALS_PER_SAMPLE",
    "GpsErrorState",
    "GpsNoiseParams",
    "ImuNoiseParams",
    "ImuReading",
    "ImuSeries",
    "ImuState",
    "LidarParams",
    "SensorError",
    "gps_error_from_normals",
    "gps_error_step",
    "gps_stationary_state",
    "imu_measure",
    "imu_measure_series",
    "lidar_beam_angles_ccw_deg",
    "lidar_scan",
    "lidar_scan_from_variates",
    "lidar_skip_scan",
    "stationary_gps_figures",
]

GRAVITY_M_S2 = 9.80665
"""Standard gravity, m/s^2 (the magnitude an accelerometer at rest reads)."""

MAX_LIDAR_BEAMS = 8000

IMU_NORMALS_PER_SAMPLE = 17
"""Standard normals :func:`imu_measure` draws per sample."""

GPS_NORMALS_PER_FIX = 4
"""Standard normals :func:`gps_error_step` draws per fix."""


class SensorError(ValueError):
    """A sensor parameter or input is out of range or not finite."""


def _check_finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise SensorError(f"{name} must be finite, got {value!r}")


def _check_nonneg(name: str, value: float) -> None:
    if not (math.isfinite(value) and value >= 0.0):
        raise SensorError(f"{name} must be finite and >= 0, got {value!r}")


def _check_pos(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise SensorError(f"{name} must be finite and > 0, got {value!r}")


def _check_dt(dt_s: float) -> None:
    if not (math.isfinite(dt_s) and dt_s >= 0.0):
        raise SensorError(f"dt_s must be finite and >= 0, got {dt_s!r}")


def _triple(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


@functools.lru_cache(maxsize=64)
def _gauss_markov_coeffs(dt_s: float, tau_s: float, sigma: float) -> tuple[float, float]:
    """Return ``(phi, q)`` so that ``b' = phi*b + q*w`` keeps the variance ``sigma**2``."""
    phi = math.exp(-dt_s / tau_s)
    return phi, sigma * math.sqrt(max(0.0, 1.0 - phi * phi))


# --------------------------------------------------------------------------------------
# GPS
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class GpsNoiseParams:
    """Horizontal GPS error model: Gauss-Markov bias plus white noise, per axis.

    Parameters
    ----------
    white_sigma_m : float
        Standard deviation of the white part of each fix, per axis (north, east), m.
    bias_sigma_m : float
        Stationary standard deviation of the wandering bias, per axis, m.
    bias_tau_s : float
        Correlation time of the bias, s (> 0).
    rate_hz : float
        Fix rate, Hz (the paper's receiver: 10 Hz).
    """

    white_sigma_m: float = 0.275
    bias_sigma_m: float = 0.695
    bias_tau_s: float = 60.0
    rate_hz: float = 10.0

    def __post_init__(self) -> None:
        _check_nonneg("white_sigma_m", self.white_sigma_m)
        _check_nonneg("bias_sigma_m", self.bias_sigma_m)
        _check_pos("bias_tau_s", self.bias_tau_s)
        _check_pos("rate_hz", self.rate_hz)

    @property
    def period_s(self) -> float:
        """Time between fixes, s."""
        return 1.0 / self.rate_hz


@dataclass(frozen=True, slots=True)
class GpsErrorState:
    """The GPS bias carried from fix to fix, m (north and east)."""

    bias_north_m: float = 0.0
    bias_east_m: float = 0.0


def gps_stationary_state(params: GpsNoiseParams, rng: np.random.Generator) -> GpsErrorState:
    """Draw a bias from the model's stationary distribution (a receiver already warmed up).

    Parameters
    ----------
    params : GpsNoiseParams
        The error model.
    rng : numpy.random.Generator
        Source of randomness; two standard normals are drawn.

    Returns
    -------
    GpsErrorState
        Bias with per-axis standard deviation ``params.bias_sigma_m``.
    """
    w = rng.standard_normal(2)
    return GpsErrorState(float(params.bias_sigma_m * w[0]), float(params.bias_sigma_m * w[1]))


def gps_error_step(
    state: GpsErrorState, params: GpsNoiseParams, dt_s: float, rng: np.random.Generator
) -> tuple[GpsErrorState, tuple[float, float]]:
    """Advance the GPS bias by ``dt_s`` and return this fix's horizontal error.

    Parameters
    ----------
    state : GpsErrorState
        Bias at the previous fix, m.
    params : GpsNoiseParams
        The error model.
    dt_s : float
        Time since the previous fix, s (>= 0; normally ``params.period_s``).
    rng : numpy.random.Generator
        Source of randomness; exactly four standard normals are drawn per call.

    Returns
    -------
    state : GpsErrorState
        Bias at this fix.
    error_ned_m : tuple of float
        ``(north, east)`` error of this fix, m: the reported position is truth plus this.
    """
    _check_dt(dt_s)
    return gps_error_from_normals(state, params, dt_s, rng.standard_normal(GPS_NORMALS_PER_FIX).tolist())


def gps_error_from_normals(
    state: GpsErrorState, params: GpsNoiseParams, dt_s: float, w: Sequence[float]
) -> tuple[GpsErrorState, tuple[float, float]]:
    """:func:`gps_error_step` with its four standard normals given.

    ``w`` holds, in order, the normals that :func:`gps_error_step` would draw (bias north,
    bias east, white north, white east); with them the result is the same.
    """
    _check_dt(dt_s)
    phi, q = _gauss_markov_coeffs(dt_s, params.bias_tau_s, params.bias_sigma_m)
    bias_n = phi * state.bias_north_m + q * float(w[0])
    bias_e = phi * state.bias_east_m + q * float(w[1])
    err_n = bias_n + params.white_sigma_m * float(w[2])
    err_e = bias_e + params.white_sigma_m * float(w[3])
    return GpsErrorState(bias_n, bias_e), (err_n, err_e)


def stationary_gps_figures(
    params: GpsNoiseParams = GpsNoiseParams(),
    duration_s: float = 900.0,
    seed: int = 0,
    alpha: float = 0.8,
) -> dict[str, float]:
    """Repeat the paper's stationary GPS test (Fig. 6) on the error model.

    A receiver sits still at the true point for ``duration_s``, reporting at
    ``params.rate_hz`` with a bias drawn from the stationary distribution at the start.
    The fixes go through the paper's low-pass filter (eq. 6-7),
    ``x_hat_k = alpha * x_hat_{k-1} + (1 - alpha) * x_k``, started at the first fix.

    Parameters
    ----------
    params : GpsNoiseParams
        The error model (defaults: the calibrated values).
    duration_s : float
        Length of the run, s (the paper: about 15 min).
    seed : int
        Seed of ``numpy.random.default_rng``.
    alpha : float
        Filter constant in [0, 1) (the paper: 0.8).

    Returns
    -------
    dict
        ``raw_max_radius_m``, ``lpf_max_radius_m``: largest distance of a raw / filtered
        fix from the true point, m; ``raw_rms_m``, ``lpf_rms_m``: root-mean-square of
        those distances, m.
    """
    _check_pos("duration_s", duration_s)
    if not (math.isfinite(alpha) and 0.0 <= alpha < 1.0):
        raise SensorError(f"alpha must be in [0, 1), got {alpha!r}")
    n = round(duration_s * params.rate_hz)
    if n < 1:
        raise SensorError(f"duration_s {duration_s!r} gives no fix at {params.rate_hz!r} Hz")
    rng = np.random.default_rng(seed)
    state = gps_stationary_state(params, rng)
    dt_s = params.period_s
    raw = np.empty((n, 2))
    for k in range(n):
        state, err = gps_error_step(state, params, dt_s, rng)
        raw[k] = err
    lpf = np.empty_like(raw)
    est = raw[0].copy()
    for k in range(n):
        est = alpha * est + (1.0 - alpha) * raw[k]  # eq. 6-7
        lpf[k] = est
    raw_r = np.hypot(raw[:, 0], raw[:, 1])
    lpf_r = np.hypot(lpf[:, 0], lpf[:, 1])
    return {
        "raw_max_radius_m": float(raw_r.max()),
        "lpf_max_radius_m": float(lpf_r.max()),
        "raw_rms_m": float(np.sqrt(np.mean(raw_r**2))),
        "lpf_rms_m": float(np.sqrt(np.mean(lpf_r**2))),
    }


# --------------------------------------------------------------------------------------
# IMU and compass
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ImuNoiseParams:
    """Error model of a Pixhawk-class IMU, its AHRS attitude and the compass.

    Biases are first-order Gauss-Markov processes with the given stationary standard
    deviation and correlation time; ``*_noise_sigma_*`` are white, per sample and axis.

    Parameters
    ----------
    gyro_noise_sigma_rad_s, gyro_bias_sigma_rad_s, gyro_bias_tau_s : float
        Gyro white noise and bias, rad/s, and the bias correlation time, s.
    accel_noise_sigma_m_s2, accel_bias_sigma_m_s2, accel_bias_tau_s : float
        Accelerometer white noise and bias, m/s^2, and the bias correlation time, s.
    attitude_noise_sigma_rad : float
        White noise on the AHRS roll, pitch and heading, rad.
    compass_noise_sigma_rad, compass_bias_sigma_rad, compass_bias_tau_s : float
        Compass heading white noise and bias, rad, and the bias correlation time, s.
    gravity_m_s2 : float
        Local gravity, m/s^2.
    """

    gyro_noise_sigma_rad_s: float = 0.003
    gyro_bias_sigma_rad_s: float = 0.002
    gyro_bias_tau_s: float = 300.0
    accel_noise_sigma_m_s2: float = 0.05
    accel_bias_sigma_m_s2: float = 0.03
    accel_bias_tau_s: float = 300.0
    attitude_noise_sigma_rad: float = 0.005
    compass_noise_sigma_rad: float = 0.02
    compass_bias_sigma_rad: float = 0.035
    compass_bias_tau_s: float = 600.0
    gravity_m_s2: float = GRAVITY_M_S2

    def __post_init__(self) -> None:
        for name in (
            "gyro_noise_sigma_rad_s",
            "gyro_bias_sigma_rad_s",
            "accel_noise_sigma_m_s2",
            "accel_bias_sigma_m_s2",
            "attitude_noise_sigma_rad",
            "compass_noise_sigma_rad",
            "compass_bias_sigma_rad",
        ):
            _check_nonneg(name, getattr(self, name))
        for name in ("gyro_bias_tau_s", "accel_bias_tau_s", "compass_bias_tau_s", "gravity_m_s2"):
            _check_pos(name, getattr(self, name))


@dataclass(frozen=True, slots=True)
class ImuState:
    """The slowly wandering IMU and compass biases carried between samples."""

    gyro_bias_frd_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_bias_frd_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    compass_bias_rad: float = 0.0


@dataclass(frozen=True, slots=True)
class ImuReading:
    """One IMU sample.

    Attributes
    ----------
    roll_rad, pitch_rad : float
        AHRS roll (starboard down positive) and pitch (bow up positive), rad.
    heading_rad : float
        AHRS heading, clockwise from north, in [-pi, pi), rad.
    gyro_frd_rad_s : tuple of float
        Body rates about forward, right, down, rad/s.
    accel_frd_m_s2 : tuple of float
        Specific force along forward, right, down, m/s^2 (level at rest: ``(0, 0, -g)``).
    compass_heading_rad : float
        Magnetometer heading, clockwise from north, in [-pi, pi), rad.
    """

    roll_rad: float
    pitch_rad: float
    heading_rad: float
    gyro_frd_rad_s: tuple[float, float, float]
    accel_frd_m_s2: tuple[float, float, float]
    compass_heading_rad: float


def imu_measure(
    state: ImuState,
    params: ImuNoiseParams,
    dt_s: float,
    rng: np.random.Generator,
    roll_rad: float,
    pitch_rad: float,
    heading_rad: float,
    yaw_rate_rad_s: float,
    surge_accel_m_s2: float,
    sway_accel_m_s2: float,
) -> tuple[ImuState, ImuReading]:
    """Advance the biases by ``dt_s`` and measure the boat's true motion.

    The true motion is the attitude (ZYX Euler: heading, pitch, roll), the heading rate
    and the hull's horizontal acceleration in body axes.  Roll and pitch rates are taken as
    zero, and so is the heave acceleration.  The gyro measures the body rates that the
    heading rate gives at this attitude, ``(-sin(pitch), sin(roll)cos(pitch),
    cos(roll)cos(pitch)) * yaw_rate``; the accelerometer measures specific force,
    ``a_frd - R^T (0, 0, g)``, that is ``(surge + g sin(pitch), sway - g sin(roll)cos(pitch),
    -g cos(roll)cos(pitch))``.

    Parameters
    ----------
    state : ImuState
        Biases at the previous sample.
    params : ImuNoiseParams
        The error model.
    dt_s : float
        Time since the previous sample, s (>= 0).
    rng : numpy.random.Generator
        Source of randomness; exactly 17 standard normals are drawn per call.
    roll_rad, pitch_rad, heading_rad : float
        True attitude, rad (heading clockwise from north).
    yaw_rate_rad_s : float
        True heading rate, rad/s (clockwise positive).
    surge_accel_m_s2, sway_accel_m_s2 : float
        True acceleration of the hull along its forward and right axes, m/s^2, including
        the centripetal part of a turn (a boat turning at ``r`` with speed ``u`` has a sway
        acceleration of about ``u * r``).

    Returns
    -------
    state : ImuState
        Biases at this sample.
    reading : ImuReading
        The measured values.
    """
    _check_dt(dt_s)
    for name, value in (
        ("roll_rad", roll_rad),
        ("pitch_rad", pitch_rad),
        ("heading_rad", heading_rad),
        ("yaw_rate_rad_s", yaw_rate_rad_s),
        ("surge_accel_m_s2", surge_accel_m_s2),
        ("sway_accel_m_s2", sway_accel_m_s2),
    ):
        _check_finite(name, value)
    w = rng.standard_normal(IMU_NORMALS_PER_SAMPLE).tolist()
    state, series = imu_measure_series(state, params, dt_s, w, roll_rad, pitch_rad, (heading_rad,),
                                       (yaw_rate_rad_s,), (surge_accel_m_s2,), (sway_accel_m_s2,))
    reading = ImuReading(
        roll_rad=series.roll_rad[0],
        pitch_rad=series.pitch_rad[0],
        heading_rad=series.heading_rad[0],
        gyro_frd_rad_s=series.gyro_frd_rad_s[0],
        accel_frd_m_s2=series.accel_frd_m_s2[0],
        compass_heading_rad=series.compass_heading_rad[0],
    )
    return state, reading


class ImuSeries(NamedTuple):
    """Consecutive IMU samples, one list entry per sample (fields as in :class:`ImuReading`).

    A named tuple of lists rather than one frozen dataclass per sample: it is built in
    the harness's inner loop, where a dataclass per sample would cost more than the model.
    """

    roll_rad: list[float]
    pitch_rad: list[float]
    heading_rad: list[float]
    gyro_frd_rad_s: list[tuple[float, float, float]]
    accel_frd_m_s2: list[tuple[float, float, float]]
    compass_heading_rad: list[float]


def imu_measure_series(
    state: ImuState,
    params: ImuNoiseParams,
    dt_s: float,
    normals: Sequence[float] | np.ndarray,
    roll_rad: float,
    pitch_rad: float,
    heading_rad: Sequence[float],
    yaw_rate_rad_s: Sequence[float],
    surge_accel_m_s2: Sequence[float],
    sway_accel_m_s2: Sequence[float],
) -> tuple[ImuState, ImuSeries]:
    """Consecutive :func:`imu_measure` samples ``dt_s`` apart, with their normals given.

    Sample ``i`` uses ``normals[17 * i : 17 * (i + 1)]``, the 17 standard normals that
    :func:`imu_measure` would draw for it, and the true motion at index ``i`` of each
    sequence; roll and pitch are the same for all.  The results are those of the
    equivalent :func:`imu_measure` calls (which are this function with one sample).

    Parameters
    ----------
    state : ImuState
        Biases before the first sample.
    params : ImuNoiseParams
    dt_s : float
        Time between samples (and from ``state`` to the first), s (>= 0).
    normals : sequence of float
        ``17 * n`` standard normals, in the order :func:`imu_measure` draws them.
    roll_rad, pitch_rad : float
        True roll and pitch, rad.
    heading_rad, yaw_rate_rad_s, surge_accel_m_s2, sway_accel_m_s2 : sequence of float
        True motion at each sample (``n`` each), as in :func:`imu_measure`.

    Returns
    -------
    state : ImuState
        Biases after the last sample.
    series : ImuSeries
        The ``n`` readings.
    """
    _check_dt(dt_s)
    coeffs = _imu_coeffs(params, dt_s)
    n = len(heading_rad)
    if n <= _sensor_kernels.MAX_SAMPLES:
        out = _sensor_kernels.imu_series(ImuState, ImuSeries, state, coeffs, normals, roll_rad, pitch_rad, heading_rad,
                                         yaw_rate_rad_s, surge_accel_m_s2, sway_accel_m_s2)
        if out is not None:
            return out
    # Not plain floats, too long for one call, or a bad value: convert and check, in chunks.
    if not len(yaw_rate_rad_s) == len(surge_accel_m_s2) == len(sway_accel_m_s2) == n:
        raise SensorError(
            f"heading, yaw rate and accelerations need one value per sample, got lengths {n}, "
            f"{len(yaw_rate_rad_s)}, {len(surge_accel_m_s2)}, {len(sway_accel_m_s2)}"
        )
    if len(normals) != IMU_NORMALS_PER_SAMPLE * n:
        raise SensorError(f"normals must hold {IMU_NORMALS_PER_SAMPLE} per sample ({IMU_NORMALS_PER_SAMPLE * n}), got {len(normals)}")
    _check_finite("roll_rad", roll_rad)
    _check_finite("pitch_rad", pitch_rad)
    roll, pitch = float(roll_rad), float(pitch_rad)
    motion = []
    for name, values in (
        ("heading_rad", heading_rad),
        ("yaw_rate_rad_s", yaw_rate_rad_s),
        ("surge_accel_m_s2", surge_accel_m_s2),
        ("sway_accel_m_s2", sway_accel_m_s2),
    ):
        floats = [float(v) for v in values]
        if not all(map(math.isfinite, floats)):
            raise SensorError(f"{name} must be finite, got {list(values)!r}")
        motion.append(floats)
    w_all = [float(v) for v in normals]
    state = ImuState(tuple(float(v) for v in state.gyro_bias_frd_rad_s),  # type: ignore[arg-type]
                     tuple(float(v) for v in state.accel_bias_frd_m_s2),  # type: ignore[arg-type]
                     float(state.compass_bias_rad))
    series = ImuSeries([], [], [], [], [], [])
    chunk = _sensor_kernels.MAX_SAMPLES
    for i in range(0, n, chunk):
        j = min(n, i + chunk)
        out = _sensor_kernels.imu_series(ImuState, ImuSeries, state, coeffs,
                                         w_all[IMU_NORMALS_PER_SAMPLE * i: IMU_NORMALS_PER_SAMPLE * j], roll, pitch,
                                         *(m[i:j] for m in motion))
        if out is None:
            raise SensorError(f"the IMU state or parameters hold a value that is not a finite number: {state!r}")
        state, part = out
        for whole, piece in zip(series, part, strict=True):
            whole.extend(piece)  # type: ignore[attr-defined]
    return state, series


_last_imu_coeffs: list = [None, None, ()]  # params, dt_s, coefficients of the last call


def _imu_coeffs(params: ImuNoiseParams, dt_s: float) -> tuple[float, ...]:
    """The constants of :func:`imu_measure_series` for one ``(params, dt_s)``, as the kernel takes them.

    The last ``(params, dt_s)`` is remembered by identity (the parameters are frozen).
    """
    last = _last_imu_coeffs
    if last[0] is params and last[1] == dt_s:
        return last[2]
    coeffs = tuple(float(c) for c in (
        *_gauss_markov_coeffs(dt_s, params.gyro_bias_tau_s, params.gyro_bias_sigma_rad_s),
        *_gauss_markov_coeffs(dt_s, params.accel_bias_tau_s, params.accel_bias_sigma_m_s2),
        *_gauss_markov_coeffs(dt_s, params.compass_bias_tau_s, params.compass_bias_sigma_rad),
        params.gyro_noise_sigma_rad_s, params.accel_noise_sigma_m_s2, params.attitude_noise_sigma_rad,
        params.compass_noise_sigma_rad, params.gravity_m_s2,
    ))
    last[0], last[1], last[2] = params, dt_s, coeffs
    return coeffs


# --------------------------------------------------------------------------------------
# LiDAR
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class LidarParams:
    """A 360-degree 2D scanning LiDAR.

    Parameters
    ----------
    n_beams : int
        Beams per revolution, 1 .. 8000.
    range_max_m, range_min_m : float
        Ranges beyond ``range_max_m`` or below ``range_min_m`` give no return, m.
    range_sigma_m : float
        Standard deviation of the range noise, m.
    dropout_prob : float
        Probability that a beam gives no return whatever it hits, in [0, 1].
    mount_height_m : float
        Height of the scan centre above the water, m (> 0).
    water_return_prob : float
        Probability that a beam that meets the water surface reports it, in [0, 1]
        (water mostly scatters a LiDAR's beam away; 0 means never).
    """

    n_beams: int = 360
    range_max_m: float = 12.0
    range_min_m: float = 0.15
    range_sigma_m: float = 0.02
    dropout_prob: float = 0.01
    mount_height_m: float = 0.3
    water_return_prob: float = 0.0

    def __post_init__(self) -> None:
        if isinstance(self.n_beams, bool) or not isinstance(self.n_beams, (int, np.integer)):
            raise SensorError(f"n_beams must be an int, got {self.n_beams!r}")
        if not 1 <= self.n_beams <= MAX_LIDAR_BEAMS:
            raise SensorError(f"n_beams must be in 1..{MAX_LIDAR_BEAMS}, got {self.n_beams!r}")
        _check_pos("range_max_m", self.range_max_m)
        _check_nonneg("range_min_m", self.range_min_m)
        if self.range_min_m >= self.range_max_m:
            raise SensorError(
                f"range_min_m {self.range_min_m!r} must be below range_max_m {self.range_max_m!r}"
            )
        _check_nonneg("range_sigma_m", self.range_sigma_m)
        _check_pos("mount_height_m", self.mount_height_m)
        for name in ("dropout_prob", "water_return_prob"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise SensorError(f"{name} must be in [0, 1], got {value!r}")


def lidar_beam_angles_ccw_deg(n_beams: int) -> np.ndarray:
    """Beam angles of an ``n_beams`` scan: ``i * 360 / n_beams`` degrees CCW from the bow.

    Parameters
    ----------
    n_beams : int
        Beams per revolution (>= 1).

    Returns
    -------
    np.ndarray, shape (n_beams,)
        Ascending angles in [0, 360), degrees counter-clockwise from the bow.
    """
    if n_beams < 1:
        raise SensorError(f"n_beams must be >= 1, got {n_beams!r}")
    return np.arange(n_beams, dtype=float) * (360.0 / n_beams)


def lidar_scan(
    world: World,
    t_s: float,
    north_m: float,
    east_m: float,
    heading_rad: float,
    params: LidarParams,
    rng: np.random.Generator,
    roll_rad: float = 0.0,
    pitch_rad: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """One LiDAR revolution from the boat's pose at time ``t_s``.

    The whole revolution is taken at ``t_s`` (no motion during the scan).  A beam gives no
    return (``nan``) if nothing is hit within ``range_max_m``, if the measured range is
    below ``range_min_m`` or above ``range_max_m``, if it drops out (probability
    ``dropout_prob``), or if it meets the water and the water does not return it
    (probability ``1 - water_return_prob``).  Returned ranges carry Gaussian noise.

    Parameters
    ----------
    world : World
        Walls and obstacles.
    t_s : float
        Time of the scan, s (moving obstacles are placed at this time).
    north_m, east_m : float
        Position of the scan centre in local NED, m.
    heading_rad : float
        Heading of the bow, clockwise from north, rad.
    params : LidarParams
        The sensor.
    rng : numpy.random.Generator
        Source of randomness; exactly ``3 * n_beams`` variates are drawn per call.
    roll_rad, pitch_rad : float
        Attitude of the scan plane, rad (starboard down and bow up positive).

    Returns
    -------
    angles_ccw_deg : np.ndarray, shape (n_beams,)
        Beam angles in [0, 360), ascending, degrees counter-clockwise from the bow.
    ranges_m : np.ndarray, shape (n_beams,)
        Measured range per beam, m, ``nan`` where there is no return.
    """
    noise, u_drop, u_water = _lidar_variates(params.n_beams, rng)
    return lidar_scan_from_variates(world, t_s, north_m, east_m, heading_rad, params, noise, u_drop, u_water,
                                    roll_rad, pitch_rad)


def lidar_scan_from_variates(
    world: World,
    t_s: float,
    north_m: float,
    east_m: float,
    heading_rad: float,
    params: LidarParams,
    noise: np.ndarray,
    u_drop: np.ndarray,
    u_water: np.ndarray,
    roll_rad: float = 0.0,
    pitch_rad: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`lidar_scan` with its variates given.

    ``noise`` (standard normal), ``u_drop`` and ``u_water`` (uniform in [0, 1)), each of
    shape ``(n_beams,)``, are what :func:`lidar_scan` draws, in that order; with them the
    scan is the same.
    """
    n = params.n_beams
    if not (type(noise) is type(u_drop) is type(u_water) is np.ndarray and noise.shape == u_drop.shape == u_water.shape
            == (n,)) and not (np.shape(noise) == np.shape(u_drop) == np.shape(u_water) == (n,)):
        raise SensorError(
            f"noise, u_drop and u_water must have shape ({n},), got {np.shape(noise)}, "
            f"{np.shape(u_drop)}, {np.shape(u_water)}"
        )
    true_m, water = raycast_scan(
        world,
        t_s,
        (north_m, east_m),
        heading_rad,
        n,
        params.range_max_m,
        roll_rad=roll_rad,
        pitch_rad=pitch_rad,
        mount_height_m=params.mount_height_m,
    )
    if not (type(noise) is type(u_drop) is type(u_water) is np.ndarray
            and noise.dtype == u_drop.dtype == u_water.dtype == np.float64):  # the kernel reads float64
        noise, u_drop, u_water = (np.asarray(x, dtype=np.float64) for x in (noise, u_drop, u_water))
    return _sensor_kernels.lidar_returns(true_m, water, noise, u_drop, u_water, params.range_sigma_m,
                                         params.dropout_prob, params.water_return_prob, params.range_min_m,
                                         params.range_max_m)


def _lidar_variates(n_beams: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The variates of one revolution, in the one order: range noise, dropout, water."""
    return rng.standard_normal(n_beams), rng.random(n_beams), rng.random(n_beams)


def lidar_skip_scan(params: LidarParams, rng: np.random.Generator) -> None:
    """Advance ``rng`` exactly as :func:`lidar_scan` would, without ray casting.

    For a revolution that nobody reads: the next revolution then draws the same noise
    as if this one had been computed, so a run does not depend on when a client starts
    reading the LiDAR.
    """
    _lidar_variates(params.n_beams, rng)
