"""What the sensors last said, and the autopilot's inputs built from it.

The runtime (:class:`companion.app.Companion`) and the in-process harness
(:func:`experiments.harness.run_scenario`) each keep their newest samples in a
:class:`SensorState` and build the autopilot's inputs with :func:`autopilot_inputs`,
so that the figures of the harness come from the rule that runs on the boat::

    ATTITUDE / AHRS  ──► heading, yaw rate, attitude (history) ─┐
    GPS fix          ──► raw and low-passed position, its time ─┤
    LiDAR scan       ──► the scan, its time, its attitude ──────┤──► autopilot_inputs(t_s, state, estimate, source)
    NavFilter        ──► estimate (position, velocity) ─────────┘              │
                                                                             AutopilotInputs

Pure: no I/O and no clock.  The time of the step comes in as an argument, and so does
the navigation filter's estimate (the filter is fed differently by each path: sample by
sample from MAVLink, a block of IMU samples at a time in the harness).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from companion.autopilot import AutopilotInputs
from companion.perception.ais_tracks import AisPlan

if TYPE_CHECKING:
    from companion.estimation.kf import NavEstimate

POSITION_SOURCES = ("kf", "lpf", "raw")


@dataclass(frozen=True, slots=True)
class SensorState:
    """The newest value of each sensor, with the time it was taken.

    Attributes
    ----------
    heading_rad : float or None
        Newest heading (compass, AHRS or the FC's attitude), clockwise from north, rad.
    yaw_rate_rad_s : float or None
        Newest yaw rate, clockwise positive, rad/s.
    attitude_deg : (float, float) or None
        Newest (roll, pitch), deg (starboard down and bow up positive).
    scan_attitude_deg : (float, float) or None
        (roll, pitch) when the newest scan's beams were measured, deg; the scan plane
        tilts with it.  None: not known (then the newest attitude stands for it).
    pos_raw_ned_m : (float, float) or None
        Newest GPS fix in local NED about home, m.
    pos_lpf_ned_m : (float, float) or None
        The same through the paper's low-pass filter, m.
    gps_t_s : float or None
        Time of the newest fix, s (None: no fix yet).
    gps_speed_m_s : float or None
        Speed over ground that the GPS reports, m/s; used while the filter has no estimate.
    scan : (angles, ranges) or None
        Newest LiDAR scan: angles counter-clockwise from the bow in degrees, ranges in
        metres.  None without a LiDAR or before the first scan.
    scan_t_s : float or None
        Time the newest scan was taken in, s.
    """

    heading_rad: float | None = None
    yaw_rate_rad_s: float | None = None
    attitude_deg: tuple[float, float] | None = None
    scan_attitude_deg: tuple[float, float] | None = None
    pos_raw_ned_m: tuple[float, float] | None = None
    pos_lpf_ned_m: tuple[float, float] | None = None
    gps_t_s: float | None = None
    gps_speed_m_s: float | None = None
    scan: tuple[Any, Any] | None = None
    scan_t_s: float | None = None

    @property
    def heading_deg(self) -> float | None:
        """The heading in [0, 360) deg, clockwise from north (None: no heading yet)."""
        return None if self.heading_rad is None else math.degrees(self.heading_rad) % 360.0


def position_ned_m(state: SensorState, estimate: NavEstimate | None, source: str) -> tuple[float, float] | None:
    """The position the autopilot steers by, local NED m (None: no position).

    ``source`` is ``params.estimation.position_source``: ``"kf"`` takes the filter's
    estimate and, until it has one, the low-passed fix; ``"lpf"`` the low-passed fix;
    ``"raw"`` the fix itself.  Without a low-passed fix, the raw one.
    """
    if source not in POSITION_SOURCES:
        raise ValueError(f"position source must be one of {', '.join(POSITION_SOURCES)}, got {source!r}")
    if source == "kf" and estimate is not None:
        return estimate.north_m, estimate.east_m
    if source != "raw" and state.pos_lpf_ned_m is not None:
        return state.pos_lpf_ned_m
    return state.pos_raw_ned_m


def autopilot_inputs(t_s: float, state: SensorState, estimate: NavEstimate | None,
                     position_source: str, ais: AisPlan = AisPlan()) -> AutopilotInputs | None:
    """The autopilot's inputs at ``t_s`` from the newest samples (None: no heading yet).

    Parameters
    ----------
    t_s : float
        Time of the step (the newest sensor time), s.
    state : SensorState
        The newest samples.
    estimate : NavEstimate or None
        The navigation filter's estimate, None while it has none.
    position_source : str
        ``"kf"``, ``"lpf"`` or ``"raw"`` (:func:`position_ned_m`).
    ais : AisPlan
        Vessels heard on AIS, for the planner, and the LiDAR tracks they stand for
        (``AutopilotInputs.ais_tracks`` and ``ais_lidar_ids``).

    The ages of the fix and the scan are never negative (a sample stamped a little after
    ``t_s`` is fresh).  The speed is the filter's, else the GPS's; the signed surge (for
    braking, which needs to tell ahead from astern) only comes from the filter, projected
    on the measured heading.  The attitude is the scan's own when known, else the newest.
    """
    heading_rad = state.heading_rad
    if heading_rad is None:
        return None
    pos = position_ned_m(state, estimate, position_source)
    gps_age_s = None if state.gps_t_s is None else max(0.0, t_s - state.gps_t_s)
    lidar_age_s = None if state.scan_t_s is None else max(0.0, t_s - state.scan_t_s)
    if estimate is not None:
        speed_m_s: float | None = estimate.speed_m_s
        surge_m_s: float | None = estimate.surge_m_s(heading_rad)
    else:
        speed_m_s, surge_m_s = state.gps_speed_m_s, None
    yaw_rate = None if state.yaw_rate_rad_s is None else math.degrees(state.yaw_rate_rad_s)
    attitude = state.scan_attitude_deg if state.scan_attitude_deg is not None else state.attitude_deg
    roll_deg, pitch_deg = attitude if attitude is not None else (None, None)
    kf = estimate if estimate is not None and position_source == "kf" else None
    reset_t = kf.position_reset_t_s if kf is not None else None
    return AutopilotInputs(t_s, pos[0] if pos is not None else None, pos[1] if pos is not None else None,
                           math.degrees(heading_rad) % 360.0, yaw_rate, state.scan, lidar_age_s, gps_age_s,
                           speed_m_s, surge_m_s, roll_deg, pitch_deg, ais.tracks,
                           None if reset_t is None else max(0.0, t_s - reset_t),
                           kf is not None and kf.gps_rejecting, ais_lidar_ids=ais.lidar_ids)
