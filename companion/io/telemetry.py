"""What the companion tells people: the ground station over the flight controller's link, and its logs.

- STATUSTEXT for every event (and the same line in the log);
- NAMED_VALUE_FLOAT at 5 Hz of the host clock: ``DES_HDG``, ``HDG_ERR``, ``N0``,
  ``ZONE_BRG``, ``MOVING``, ``WATER``, ``COLREG`` (the binding encounter's mode:
  :data:`companion.planning.colregs.MODE_CODES`);
- STATUSTEXT "COLREGs: give-way to ais:3" when an encounter's mode changes
  (:func:`encounter_texts`);
- OBSTACLE_DISTANCE at 10 Hz of the host clock: the newest scan in 72 sectors;
- ADSB_VEHICLE at 2 Hz of the host clock, and at once when it is confirmed, for each
  contact (a confirmed LiDAR track, a vessel heard on AIS, or both fused): ICAO address
  ``0xF00000`` + its number, callsign ``TRKnnn``, emitter type 18 (surface vehicle), so
  that a ground station draws it on its map as traffic; and COLLISION for the most
  dangerous contact (closest point of approach within the ``[ais]`` limits);
- with ``--log DIR``: the loop CSV (one row per step), the obstacles seen
  (``.obstacles.csv``), the contacts (``.contacts.csv``, one row per contact and step), the
  scans taken (``.scans.csv.gz``, :mod:`companion.io.scan_log`) and every sample and
  decision of the loop (``.replay.jsonl.gz``, :mod:`companion.io.replay_log`) for
  ``companion replay``; the ``.tlog`` is written by the link itself.

The telemetry rates are the host's: they are for people, and a ``--speedup`` SITL
should not flood the ground station.
"""
from __future__ import annotations

import csv
import logging
import math
import time
from pathlib import Path
from typing import Any

from pymavlink import mavutil

from companion.autopilot import AutopilotInputs, AutopilotOutput
from companion.io.clocks import DualClockTimer
from companion.io.mavlink_codec import obstacle_distance_sectors
from companion.io.mavlink_link import FcLink
from companion.io.params import params_to_mapping
from companion.params import CompanionParams
from companion.io.replay_log import SUFFIX as REPLAY_SUFFIX
from companion.io.replay_log import ReplayLogWriter, mission_to_dict
from companion.io.scan_log import ScanLogWriter
from companion.planning.colregs import MODE_CODES, Encounter, strongest_mode

mavlink = mavutil.mavlink
logger = logging.getLogger(__name__)

NAMED_PERIOD_S = 0.2
OBSTACLE_PERIOD_S = 0.1
CONTACT_PERIOD_S = 0.5
ICAO_BASE = 0xF00000  # contacts' ICAO addresses: 0xF00000 + number (a block no aircraft is given here)
ADSB_EMITTER_SERVICE_SURFACE = 18
CONTACT_FLAGS = (mavlink.ADSB_FLAGS_VALID_COORDS | mavlink.ADSB_FLAGS_VALID_HEADING | mavlink.ADSB_FLAGS_VALID_VELOCITY
                 | mavlink.ADSB_FLAGS_VALID_CALLSIGN)


CONTACT_COLUMNS = ("t_s", "callsign", "source", "north_m", "east_m", "vel_north_m_s", "vel_east_m_s", "radius_m",
                   "last_seen_t_s", "lidar_id", "mmsi")


def contact_callsign(contact_id: int) -> str:
    """A contact's callsign: ``TRK`` and its number in three digits (``TRK007``; ``TRK1234`` past 999)."""
    return f"TRK{contact_id:03d}"


def contact_icao(contact_id: int) -> int:
    """A contact's ICAO address: ``0xF00000`` + its number (24 bits)."""
    return (ICAO_BASE + contact_id) & 0xFFFFFF
LOG_COLUMNS = (
    "t_s", "engaged", "mode", "lat_deg", "lon_deg", "north_raw_m", "east_raw_m", "north_lpf_m", "east_lpf_m",
    "north_kf_m", "east_kf_m", "north_m", "east_m", "speed_m_s", "heading_deg", "desired_heading_deg",
    "heading_error_deg", "n0_pct", "n_pct", "port_pct", "stbd_pct", "nearest_obstacle_m", "zone_bearing_deg",
    "n_obstacles", "n_zones", "waypoint", "distance_to_waypoint_m", "latency_ms", "surge_m_s", "host_time_s",
)


_ROLE_WORDS = {"give-way": "give-way to", "head-on": "head-on with", "stand-on": "stand-on for",
               "overtaking": "overtaking", "overtaken": "overtaken by", "cpa": "keeping clear of"}


def encounter_texts(before: tuple[Encounter, ...], now: tuple[Encounter, ...]) -> list[str]:
    """STATUSTEXTs for the encounters whose mode changed between two steps, e.g.
    ``"COLREGs: give-way to lidar:3"`` or ``"COLREGs: clear of ais:1"`` (each under 50 characters)."""
    old = {e.key: e.mode for e in before}
    texts = []
    for e in now:
        was = old.pop(e.key, "none")
        if e.mode != was:
            texts.append(f"COLREGs: {_ROLE_WORDS[e.mode]} {e.key}"[:50] if e.mode != "none" else f"COLREGs: clear of {e.key}"[:50])
    texts += [f"COLREGs: clear of {key}"[:50] for key, mode in old.items() if mode != "none"]
    return texts


def loop_logs(log_dir: Path) -> list[Path]:
    """The loop CSVs (``companion-<stamp>.csv``, one per run) in ``log_dir``, oldest first;
    not the obstacle and contact logs beside them."""
    return sorted(p for p in log_dir.glob("companion-*.csv") if not p.name.endswith((".obstacles.csv", ".contacts.csv")))


def _f(v: float | None, nd: int = 3) -> str:
    return "" if v is None else f"{v:.{nd}f}"


class Telemetry:
    """The companion's words and logs.

    Attributes
    ----------
    link : FcLink or None
    statustexts : list of str
        Every text said, in order.
    tlog_path, csv_path : Path or None
        The logs of this run (``--log``).
    """

    def __init__(self, statustexts: list[str] | None = None) -> None:
        self.link: FcLink | None = None
        self.statustexts = statustexts if statustexts is not None else []
        self.named = DualClockTimer()
        self.obstacles = DualClockTimer()
        self.contacts_timer = DualClockTimer()
        self.tlog_path: Path | None = None
        self.csv_path: Path | None = None
        self._csv_file: Any = None
        self._csv: Any = None
        self._obstacle_file: Any = None
        self._obstacle_csv: Any = None
        self._contact_file: Any = None
        self._contact_csv: Any = None
        self.scan_log: ScanLogWriter | None = None
        self.replay_log: ReplayLogWriter | None = None

    # -- words -----------------------------------------------------------------------
    def say(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """A log line and a STATUSTEXT (which carries 50 characters: keep texts within them)."""
        (logger.warning if severity <= mavlink.MAV_SEVERITY_WARNING else logger.info)("%s", text)
        self.statustexts.append(text)
        if self.link is not None:
            try:
                self.link.statustext(text, severity)
            except OSError:
                pass

    def publish(self, out: AutopilotOutput | None, scan: tuple[Any, Any] | None, range_min_m: float,
                range_max_m: float, wall_s: float, fc_s: float | None) -> None:
        """NAMED_VALUE_FLOAT of the newest step's output and OBSTACLE_DISTANCE of the newest scan, when due."""
        link = self.link
        assert link is not None
        if out is not None and self.named.due(NAMED_PERIOD_S, wall_s, None):
            self.named.mark(wall_s, None)
            tb = int((fc_s or 0.0) * 1000)
            for name, value in (("DES_HDG", out.desired_heading_deg), ("HDG_ERR", out.heading_error_deg),
                                ("N0", out.n0_pct), ("ZONE_BRG", out.zone_bearing_deg),
                                ("MOVING", float(out.moving_obstacles)), ("WATER", float(out.water_returns)),
                                ("COLREG", MODE_CODES[strongest_mode(out.encounters)])):
                if value is not None:
                    link.named_value_float(tb, name, value)
        if scan is not None and self.obstacles.due(OBSTACLE_PERIOD_S, wall_s, None):
            self.obstacles.mark(wall_s, None)
            od = obstacle_distance_sectors(scan[0], scan[1], max(range_min_m, 0.01), range_max_m)
            link.send(link.master.mav.obstacle_distance_encode(
                int((fc_s or 0.0) * 1e6), mavlink.MAV_DISTANCE_SENSOR_LASER, od.distances_cm, 0,
                od.min_distance_cm, od.max_distance_cm, od.increment_deg, od.angle_offset_deg, mavlink.MAV_FRAME_BODY_FRD))

    def contacts_due(self, wall_s: float) -> bool:
        """Whether the periodic contacts are due on the host clock (and if so, marks them sent)."""
        if not self.contacts_timer.due(CONTACT_PERIOD_S, wall_s, None):
            return False
        self.contacts_timer.mark(wall_s, None)
        return True

    def send_contacts(self, contacts: Any, to_geodetic: Any, t_s: float, threat: Any = None) -> None:
        """ADSB_VEHICLE for each of ``contacts`` (:class:`companion.perception.ais_tracks.Contact`),
        their local NED placed on the Earth by ``to_geodetic(north_m, east_m)``, ``tslc`` the
        seconds since each was last measured at flight-controller time ``t_s``; then
        COLLISION for ``threat`` (a :class:`~companion.perception.ais_tracks.Threat`) when given."""
        link = self.link
        if link is None:
            return
        mav = link.master.mav
        try:
            for c in contacts:
                lat, lon = to_geodetic(c.north_m, c.east_m)
                tslc = int(min(255, max(0, round(t_s - c.last_seen_t_s))))
                link.send(mav.adsb_vehicle_encode(
                    contact_icao(c.contact_id), round(lat * 1e7), round(lon * 1e7),
                    mavlink.ADSB_ALTITUDE_TYPE_GEOMETRIC, 0, round(c.course_deg * 100.0) % 36000,
                    min(65534, round(c.speed_m_s * 100.0)), 0, contact_callsign(c.contact_id).encode("ascii"),
                    ADSB_EMITTER_SERVICE_SURFACE, tslc, CONTACT_FLAGS, 0))
            if threat is not None:
                link.send(mav.collision_encode(
                    mavlink.MAV_COLLISION_SRC_ADSB, contact_icao(threat.contact.contact_id),
                    mavlink.MAV_COLLISION_ACTION_REPORT,
                    mavlink.MAV_COLLISION_THREAT_LEVEL_HIGH if threat.high else mavlink.MAV_COLLISION_THREAT_LEVEL_LOW,
                    threat.tcpa_s, 0.0, threat.dcpa_m))
        except OSError:
            pass

    # -- logs ------------------------------------------------------------------------
    def open_logs(self, log_dir: Path, scans: bool, params: CompanionParams | None = None) -> None:
        """Open this run's logs in ``log_dir`` (``scans``: with the scan log; ``params``: the run's).

        Raises
        ------
        OSError
            The directory or a file cannot be written.
        """
        log_dir.mkdir(parents=True, exist_ok=True)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.tlog_path = log_dir / f"companion-{stamp}.tlog"
        self.csv_path = csv_path = log_dir / f"companion-{stamp}.csv"
        self._csv_file = open(csv_path, "w", newline="", encoding="utf-8")  # noqa: SIM115 - closed in close()
        self._obstacle_file = open(csv_path.with_suffix(".obstacles.csv"), "w", newline="", encoding="utf-8")  # noqa: SIM115
        if scans:
            self.scan_log = ScanLogWriter(csv_path.with_suffix(".scans.csv.gz"))
        self.replay_log = ReplayLogWriter(csv_path.with_suffix(REPLAY_SUFFIX))
        self.replay_log.write("start", {"use_lidar": scans})
        if params is not None:
            self.log_params(params)
        self._csv = csv.writer(self._csv_file)
        self._csv.writerow(LOG_COLUMNS)
        self._obstacle_csv = csv.writer(self._obstacle_file)
        self._obstacle_csv.writerow(("t_s", "north_m", "east_m", "range_m"))
        self._contact_file = open(csv_path.with_suffix(".contacts.csv"), "w", newline="", encoding="utf-8")  # noqa: SIM115
        self._contact_csv = csv.writer(self._contact_file)
        self._contact_csv.writerow(CONTACT_COLUMNS)

    # -- the replay log (companion.io.replay_log) ---------------------------------------
    def _replay_write(self, kind: str, *values: Any) -> None:
        if self.replay_log is None:
            return
        try:
            self.replay_log.write(kind, *values)
        except OSError as exc:
            logger.warning("cannot write the replay log: %s", exc)
            self.replay_log = None

    def log_input(self, kind: str, values: tuple[Any, ...]) -> None:
        """A sample the loop took (:class:`companion.sensor_intake.SensorIntake`'s recorder)."""
        if self.replay_log is not None:
            self._replay_write(kind, *values)

    def log_params(self, params: CompanionParams) -> None:
        """The parameters from now on."""
        if self.replay_log is not None:
            self._replay_write("params", params_to_mapping(params))

    def log_mission(self, geo: Any) -> None:
        """A mission taken (a :class:`companion.io.mission_io.GeoMission`)."""
        if self.replay_log is not None:
            self._replay_write("mission", mission_to_dict(geo))

    def log_step(self, inputs: AutopilotInputs, out: AutopilotOutput, engaged: bool, latency_ms: float | None,
                 estimate: Any, host_s: float, plan: Any, fix_lat_lon_deg: tuple[float, float] | None,
                 raw: tuple[float, float] | None, lpf: tuple[float, float] | None,
                 pwm_us: dict[int, int] | None = None) -> None:
        """One row of the loop CSV and of the replay log, and the obstacles in range to their CSV.

        ``estimate`` is the filter's (None: none), ``plan`` the newest scan's plan (its
        counts), ``host_s`` the host's clock (Unix s) when the step ran, ``pwm_us`` the
        command sent ({channel: µs}; None: not driving).
        """
        t = inputs.t_s
        if self.replay_log is not None:
            self._replay_write("step", t, int(engaged), out.mode, out.thrust.port_pct, out.thrust.stbd_pct,
                               out.desired_heading_deg, out.n0_pct, out.waypoint_index, out.arrived_at,
                               None if pwm_us is None else {str(k): int(v) for k, v in pwm_us.items()})
        if self._csv is None:
            return
        pos = None if inputs.north_m is None or inputs.east_m is None else (inputs.north_m, inputs.east_m)
        heading_deg = inputs.heading_deg
        gps, kf = fix_lat_lon_deg, estimate
        self._csv.writerow((
            f"{t:.3f}", int(engaged), out.mode,
            _f(gps[0] if gps else None, 8), _f(gps[1] if gps else None, 8),
            _f(raw[0] if raw else None), _f(raw[1] if raw else None),
            _f(lpf[0] if lpf else None), _f(lpf[1] if lpf else None),
            _f(kf.north_m if kf else None), _f(kf.east_m if kf else None),
            _f(pos[0] if pos else None), _f(pos[1] if pos else None), _f(inputs.speed_m_s),
            _f(heading_deg, 2), _f(out.desired_heading_deg, 2), _f(out.heading_error_deg, 2),
            _f(out.n0_pct, 1), _f(out.n_pct, 2), _f(out.thrust.port_pct, 2), _f(out.thrust.stbd_pct, 2),
            _f(out.nearest_obstacle_m), _f(out.zone_bearing_deg, 2),
            len(plan.recognition.range_m) if plan else "", len(plan.zones) if plan else "",
            out.waypoint_index, _f(out.distance_to_waypoint_m), _f(latency_ms, 3),
            _f(inputs.surge_m_s), f"{host_s:.6f}",
        ))
        if out.plan is not None and pos is not None and self._obstacle_csv is not None:
            for o in out.plan.in_range:
                centre_ccw = 0.5 * (o.start_ccw_deg + o.end_ccw_deg)
                b = math.radians(heading_deg - centre_ccw)  # clockwise bearing in the world
                self._obstacle_csv.writerow((f"{t:.3f}", f"{pos[0] + o.min_range_m * math.cos(b):.3f}",
                                             f"{pos[1] + o.min_range_m * math.sin(b):.3f}", f"{o.min_range_m:.3f}"))

    def log_contacts(self, t_s: float, contacts: Any) -> None:
        """The contacts at flight-controller time ``t_s`` to ``.contacts.csv`` (with ``--log``)."""
        if self._contact_csv is None:
            return
        for c in contacts:
            self._contact_csv.writerow((
                f"{t_s:.3f}", contact_callsign(c.contact_id), c.source, f"{c.north_m:.3f}", f"{c.east_m:.3f}",
                f"{c.vel_north_m_s:.3f}", f"{c.vel_east_m_s:.3f}", f"{c.radius_m:.3f}", f"{c.last_seen_t_s:.3f}",
                "" if c.lidar_id is None else c.lidar_id, "" if c.mmsi is None else c.mmsi))

    def log_scan(self, t_s: float, host_s: float, scan: tuple[Any, Any]) -> None:
        """A scan the loop took at flight-controller time ``t_s`` (host clock ``host_s``)."""
        if self.scan_log is None:
            return
        try:
            self.scan_log.write(t_s, host_s, scan[0], scan[1])
        except OSError as exc:
            logger.warning("cannot write the scan log: %s", exc)
            self.scan_log = None

    def close(self) -> None:
        for fh in (self._csv_file, self._obstacle_file, self._contact_file, self.scan_log, self.replay_log):
            if fh is not None:
                fh.close()
        self._csv_file = self._obstacle_file = self._contact_file = self.scan_log = self.replay_log = None
        self._csv = self._obstacle_csv = self._contact_csv = None
