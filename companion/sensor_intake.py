"""Decoded sensor samples in, the newest-sample state and the estimators out.

The one place where a sample — an attitude, an acceleration, a GPS fix, an AHRS reading,
a LiDAR scan — updates what the autopilot's inputs are built from::

    on_attitude / on_ahrs ──► heading, yaw rate, attitude (+ history), EKF heading
    on_accel             ──► EKF prediction
    on_fix / on_fix_ned  ──► raw and low-passed position (eq. 6-7), EKF position
    take_scan            ──► the scan, its time and its attitude
                               │
                  inputs(t_s) = sensor_state.autopilot_inputs(...)

The runtime (:class:`companion.app.Companion`) feeds it from MAVLink and the serial
sensor threads; ``companion replay`` (:mod:`companion.replay`) feeds it from a recorded
session or a ROS bag, so that a replay runs the very estimation of the boat.

No I/O and no clock: every sample comes with its time (flight-controller seconds).  An
optional ``recorder(kind, values)`` is called with each sample as it is taken, in the
order taken; the runtime writes them to its replay log
(:mod:`companion.io.replay_log`).
"""
from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from companion.autopilot import AutopilotInputs
from companion.estimation.kf import NavEstimate, NavFilter
from companion.estimation.lpf import PositionLpf
from companion.frames import LocalNedFrame
from companion.perception.tilt import attitude_at
from companion.sensor_state import SensorState, autopilot_inputs

logger = logging.getLogger(__name__)

ATTITUDE_HISTORY = 100  # attitude samples kept (2 s at 50 Hz): a scan's own attitude is looked up in them
KF_MAX_GAP_S = 5.0  # a longer silence (a lost link) restarts the filter instead of predicting across it
MAX_FIX_FROM_HOME_M = 50_000.0  # a GPS fix farther than this from home is not this boat's

Recorder = Callable[[str, tuple[Any, ...]], None]


class SensorIntake:
    """The newest samples (:class:`SensorState`), the LPF and the EKF, fed sample by sample.

    Attributes
    ----------
    sensors : SensorState
        The newest samples.
    attitudes : deque of (t_s, roll_deg, pitch_deg)
        Recent attitudes, for the attitude at which a scan's beams were measured.
    lpf : PositionLpf
    kf : NavFilter
    frame : LocalNedFrame or None
        The local frame fixes go to (None: no home yet; fixes are ignored).
    fix_lat_lon_deg : (float, float) or None
        The newest fix, for the log.
    accel_frd : (float, float) or None
        The newest horizontal acceleration, m/s², body FRD.
    """

    def __init__(self, alpha: float, recorder: Recorder | None = None) -> None:
        self.recorder = recorder
        self.frame: LocalNedFrame | None = None
        self._warned_far = False
        self.reset(alpha)

    def _record(self, kind: str, *values: Any) -> None:
        if self.recorder is not None:
            self.recorder(kind, values)

    def reset(self, alpha: float) -> None:
        """Forget every sample and estimate (the flight controller restarted); the frame stays.

        The speed is taken as 0 until the GPS reports one.
        """
        self._record("reset", alpha)
        self.sensors = SensorState(gps_speed_m_s=0.0)
        self.attitudes: deque[tuple[float, float, float]] = deque(maxlen=ATTITUDE_HISTORY)
        self.fix_lat_lon_deg: tuple[float, float] | None = None
        self.lpf = PositionLpf(alpha)
        self.kf = NavFilter()
        self.accel_frd: tuple[float, float] | None = None

    def set_frame(self, frame: LocalNedFrame) -> None:
        """A new local frame (a new home): the positions and their filters start again."""
        self.frame = frame
        self.lpf.reset()
        self.kf = NavFilter()
        self.sensors = replace(self.sensors, pos_raw_ned_m=None, pos_lpf_ned_m=None)

    def set_alpha(self, alpha: float) -> None:
        """The LPF's α changed (a parameter set live)."""
        self._record("alpha", alpha)
        self.lpf.alpha = alpha

    # -- samples -----------------------------------------------------------------------
    def kf_at(self, t_s: float) -> NavFilter:
        """The filter, ready for a measurement at ``t_s``: restarted after a long silence.

        Predicting across minutes without data would take as many steps and mean
        nothing; the filter starts again from the next fix and heading instead.
        """
        kf = self.kf
        if kf.initialised and kf.t_s is not None and t_s - kf.t_s > KF_MAX_GAP_S:
            logger.warning("estimator restarted: no data for %.1f s", t_s - kf.t_s)
            self.kf = kf = NavFilter()
        return kf

    def kf_time(self) -> float:
        t = self.kf.t_s
        return t if t is not None else -math.inf

    def on_attitude(self, t_s: float, heading_rad: float, yaw_rate_rad_s: float, roll_rad: float,
                    pitch_rad: float) -> None:
        """An attitude (the FC's ATTITUDE): heading clockwise from north, yaw rate clockwise, rad."""
        self._record("att", t_s, heading_rad, yaw_rate_rad_s, roll_rad, pitch_rad)
        roll_deg, pitch_deg = math.degrees(roll_rad), math.degrees(pitch_rad)
        self.sensors = replace(self.sensors, heading_rad=heading_rad, yaw_rate_rad_s=yaw_rate_rad_s,
                               attitude_deg=(roll_deg, pitch_deg))
        if not self.attitudes or t_s > self.attitudes[-1][0]:
            self.attitudes.append((t_s, roll_deg, pitch_deg))
        kf = self.kf_at(t_s)
        if kf.initialised:
            kf.update_heading(t_s, heading_rad)
            kf.update_yaw_rate(t_s, yaw_rate_rad_s)

    def on_ahrs(self, t_s: float, heading_rad: float, roll_rad: float, pitch_rad: float,
                yaw_rate_rad_s: float | None) -> None:
        """A serial AHRS reading (heading only to the newest samples, not to the filter)."""
        self._record("ahrs", t_s, heading_rad, roll_rad, pitch_rad, yaw_rate_rad_s)
        if not math.isfinite(heading_rad):
            return
        sensors = replace(self.sensors, heading_rad=heading_rad)
        if math.isfinite(roll_rad) and math.isfinite(pitch_rad):
            attitude = (math.degrees(roll_rad), math.degrees(pitch_rad))
            sensors = replace(sensors, attitude_deg=attitude)
            if not self.attitudes or t_s > self.attitudes[-1][0]:
                self.attitudes.append((t_s, *attitude))
        if yaw_rate_rad_s is not None:
            sensors = replace(sensors, yaw_rate_rad_s=yaw_rate_rad_s)
        self.sensors = sensors

    def on_accel(self, t_s: float, accel_fwd_m_s2: float, accel_stbd_m_s2: float) -> None:
        """A horizontal acceleration, body FRD, m/s² (the FC's SCALED_IMU)."""
        self._record("accel", t_s, accel_fwd_m_s2, accel_stbd_m_s2)
        self.accel_frd = (accel_fwd_m_s2, accel_stbd_m_s2)
        kf = self.kf_at(t_s)
        if kf.initialised:
            kf.predict_to(max(t_s, self.kf_time()), self.accel_frd)

    def on_fix(self, t_s: float, lat_deg: float, lon_deg: float, speed_m_s: float | None) -> bool:
        """A GPS fix; False when it was ignored (no home yet, or implausibly far from home)."""
        self._record("gps", t_s, lat_deg, lon_deg, speed_m_s)
        if self.frame is None:
            return False
        n, e = self.frame.to_ned(lat_deg, lon_deg)
        n, e = float(n), float(e)
        if not (math.isfinite(n) and math.isfinite(e)) or math.hypot(n, e) > MAX_FIX_FROM_HOME_M:
            if not self._warned_far:  # once
                self._warned_far = True
                logger.warning("ignored a GPS fix %.0f km from home", math.hypot(n, e) / 1000.0)
            return False
        self.fix_lat_lon_deg = (lat_deg, lon_deg)
        self._take_position(t_s, n, e, speed_m_s)
        return True

    def on_fix_ned(self, t_s: float, north_m: float, east_m: float, speed_m_s: float | None) -> None:
        """A position already in the local frame, m (a ROS odometry pose; no geodesy)."""
        self._record("ned", t_s, north_m, east_m, speed_m_s)
        self._take_position(t_s, north_m, east_m, speed_m_s)

    def _take_position(self, t_s: float, n: float, e: float, speed: float | None) -> None:
        sensors = self.sensors
        self.sensors = sensors = replace(sensors, pos_raw_ned_m=(n, e), pos_lpf_ned_m=self.lpf.update(n, e), gps_t_s=t_s,
                                         gps_speed_m_s=speed if speed is not None else sensors.gps_speed_m_s)
        kf = self.kf_at(t_s)
        kf.update_gps(t_s, n, e)
        if sensors.heading_rad is not None and not kf.initialised:
            kf.update_heading(t_s, sensors.heading_rad)

    def take_scan(self, t_s: float, angles_ccw_deg: Any, ranges_m: Any, scan_delay_s: float) -> None:
        """A LiDAR scan taken at ``t_s`` (angles counter-clockwise from the bow, deg; ranges m).

        Its attitude is the one when its beams were measured, ``scan_delay_s`` earlier
        (:mod:`companion.perception.tilt`).  Recorded without its beams (the scan log
        holds them).
        """
        self._record("scan", t_s)
        self.sensors = replace(self.sensors, scan=(angles_ccw_deg, ranges_m), scan_t_s=t_s,
                               scan_attitude_deg=attitude_at(self.attitudes, t_s - scan_delay_s))

    # -- out -----------------------------------------------------------------------------
    def estimate(self) -> NavEstimate | None:
        """The navigation filter's estimate now (None while it has none)."""
        return self.kf.estimate() if self.kf.initialised else None

    def inputs(self, t_s: float, position_source: str) -> AutopilotInputs | None:
        """The autopilot's inputs at ``t_s`` (:func:`companion.sensor_state.autopilot_inputs`)."""
        return autopilot_inputs(t_s, self.sensors, self.estimate(), position_source)
