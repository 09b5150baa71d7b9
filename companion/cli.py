"""The ``companion`` command.

``companion scan FILE [--params P] [--json] [--plot OUT.png] [--scan K] [--goal-bearing DEG]``
runs the planner on one recorded scan: which obstacles it recognised, which safety zones it found, which
it chose and the heading it would steer — for a user asking "why did the boat turn
there?".  ``companion mission FILE [--json]`` prints the legs, speeds, holds and length a
mission file makes the boat run.  ``companion replay LOG`` plays a recorded run or a ROS
bag back through the estimation, planner and control (:mod:`companion.replay`).  Bad arguments and files give one line on stderr and
exit status 2.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
from dataclasses import replace
from typing import Any, NoReturn, Sequence

from companion.frames import cw_bearing_to_ccw_from_bow_deg, signed_bearing_deg
from companion.io.params import load_params
from companion.io.scan_csv import RecordedScan, ScanFileError, read_scan
from companion.param_schema import ParamError
from companion.params import CompanionParams
from companion.perception.obstacles import ScanError
from companion.planning.safety_zone import plan_scan
from companion.planning.zones import ScanPlan

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, status 2
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _bearing_deg(text: str) -> float:
    """An argparse type: a finite bearing in degrees."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a bearing in degrees, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite bearing in degrees, got {text!r}")
    return value


def _gcs_sysid(text: str) -> int | str:
    """An argparse type: a system id 1..255, or ``fc`` (the flight controller's MAV_GCS_SYSID)."""
    if text == "fc":
        return text
    if not text.isdigit() or not 1 <= int(text) <= 255:
        raise argparse.ArgumentTypeError(f"expected a system id 1..255 or 'fc', got {text!r}")
    return int(text)


def _in_file_convention(angle_deg: float, first_angle_deg: float) -> float:
    """An unwrapped planner angle expressed in the file's own range of angles."""
    return round(first_angle_deg + (angle_deg - first_angle_deg) % 360.0, 6)


def plan_to_dict(plan: ScanPlan, scan: RecordedScan, params: CompanionParams,
                 goal_bearing_deg: float | None = None) -> dict[str, Any]:
    """The JSON object of ``companion scan --json``.

    ``goal_bearing_deg`` is the goal the plan was made for (clockwise from the bow), or
    None.  ``mode`` is ``"waypoint"`` (nothing inside the detection range), ``"avoid"``
    (an obstacle in range and a heading found) or ``"blocked"`` (an obstacle in range and
    no heading: the boat would stop, whether or not there are zones).
    """
    a0 = float(scan.angles_ccw_deg[0])
    detect = params.safety_zone.detection_range_m
    obstacles = [
        {
            "start_deg": _in_file_convention(o.start_ccw_deg, a0),
            "end_deg": _in_file_convention(o.end_ccw_deg, a0),
            "range_m": round(o.range_m, 4),
            "min_range_m": round(o.min_range_m, 4),
            "n_beams": o.n_beams,
            "in_detection_range": o.range_m <= detect,
        }
        for o in plan.obstacles
    ]
    zones = [
        {
            "start_deg": _in_file_convention(z.start_ccw_deg, a0),
            "end_deg": _in_file_convention(z.end_ccw_deg, a0),
            "start_range_m": None if z.start_range_m is None else round(z.start_range_m, 4),
            "end_range_m": None if z.end_range_m is None else round(z.end_range_m, 4),
            "width_deg": round(z.width_deg, 6),
        }
        for z in plan.zones
    ]
    rec = plan.recognition
    unseen = None
    if not rec.full_circle:
        unseen = {"start_deg": float(scan.angles_ccw_deg[-1]), "end_deg": float(scan.angles_ccw_deg[0])}
    if plan.obstacle_in_range:
        mode = "avoid" if plan.desired_bearing_deg is not None else "blocked"
    else:
        mode = "waypoint"
    return {
        "file": scan.path,
        "scan": scan.scan_index,
        "n_beams": int(scan.angles_ccw_deg.size),
        "full_circle": rec.full_circle,
        "unseen_sector": unseen,
        "obstacles": obstacles,
        "zones": zones,
        "chosen_zone": plan.chosen_zone,
        "desired_bearing_deg": None if plan.desired_bearing_deg is None else round(signed_bearing_deg(plan.desired_bearing_deg), 6),
        "nearest_obstacle_m": None if plan.nearest_obstacle_m is None else round(plan.nearest_obstacle_m, 4),
        "mode": mode,
        "planner": params.safety_zone.planner,
        "goal_bearing_deg": None if goal_bearing_deg is None else round(signed_bearing_deg(goal_bearing_deg), 6),
        "heading_weighting": params.safety_zone.heading_weighting,
        "warnings": list(scan.warnings),
    }


def _summary(d: dict[str, Any]) -> str:
    fov = "360°" if d["full_circle"] else f"{d['unseen_sector']['end_deg']:g}..{d['unseen_sector']['start_deg']:g}° (rest unseen)"
    out = [f"scan {d['scan']} of {d['file']}: {d['n_beams']} beams, field of view {fov}"]
    out += [f"warning: {w}" for w in d["warnings"]]
    out.append(f"obstacles: {len(d['obstacles'])} (angles CCW from the bow, as in the file)")
    for i, o in enumerate(d["obstacles"]):
        tag = "" if o["in_detection_range"] else "  (beyond detection range)"
        out.append(f"  #{i:<2} {o['start_deg']:8.2f} -> {o['end_deg']:8.2f} deg  range {o['range_m']:6.2f} m{tag}")
    paper = d.get("planner") == "paper"
    goal = d.get("goal_bearing_deg")
    if goal is not None:
        side = "ahead" if goal == 0 else ("to starboard" if goal > 0 else "to port")
        ignored = " (ignored by planner \"paper\", which takes the widest zone)" if paper else ""
        out.append(f"goal bearing: {goal:+.1f} deg clockwise from the bow ({abs(goal):.1f} deg {side}){ignored}")
    out.append(f"safety zones: {len(d['zones'])}")
    for i, z in enumerate(d["zones"]):
        mark = (" <- chosen (widest)" if paper else " <- chosen (holds the desired bearing)") if i == d["chosen_zone"] else ""
        sr = "unseen" if z["start_range_m"] is None else f"{z['start_range_m']:.2f} m"
        er = "unseen" if z["end_range_m"] is None else f"{z['end_range_m']:.2f} m"
        out.append(f"  #{i:<2} {z['start_deg']:8.2f} -> {z['end_deg']:8.2f} deg  width {z['width_deg']:6.1f} deg  bounded by {sr} / {er}{mark}")
    b = d["desired_bearing_deg"]
    n_zones = len(d["zones"])
    if b is None:
        listed = f"{n_zones} zone{'s' if n_zones != 1 else ''} listed"
        why = "no safety zone" if n_zones == 0 else (
            f"{listed}, but no heading lets the hull through" if not paper else f"{listed}, none chosen")
        out.append(f"desired bearing: none ({why}: the boat would stop)")
    else:
        side = "ahead" if abs(b) < 1e-9 else ("to starboard" if b > 0 else "to port")
        how = "the clear heading nearest the goal" if goal is not None and not paper else f"eq. 11 {d['heading_weighting']}"
        out.append(f"desired bearing: {b:+.1f} deg clockwise from the bow ({abs(b):.1f} deg {side}), {how}")
    if d["mode"] == "blocked":
        mode = ("blocked (obstacles in range and no zone): stop" if n_zones == 0
                else "stop (obstacles in range, and no heading through the zones keeps the hull clear)")
    else:
        mode = {"avoid": "avoid (an obstacle is inside the detection range)",
                "waypoint": "waypoint following (nothing inside the detection range)"}[d["mode"]]
    out.append(f"mode (Fig. 10): {mode}")
    return "\n".join(out)


def _cmd_scan(args: argparse.Namespace) -> int:
    try:
        params = load_params(args.params)
        if args.heading_weighting:
            params = replace(params, safety_zone=replace(params.safety_zone, heading_weighting=args.heading_weighting))
        scan = read_scan(args.file, args.scan)
        goal_ccw = None if args.goal_bearing is None else cw_bearing_to_ccw_from_bow_deg(args.goal_bearing)
        plan = plan_scan(scan.angles_ccw_deg, scan.ranges_m, params.obstacles, params.safety_zone, goal_ccw_deg=goal_ccw)
    except (ParamError, ScanFileError) as exc:
        print(f"companion scan: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except ScanError as exc:
        print(f"companion scan: error: {args.file}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    d = plan_to_dict(plan, scan, params, args.goal_bearing)
    if args.plot:
        from companion.viz import plot_scan

        title = f"{args.file} (scan {scan.scan_index})"
        try:
            path = plot_scan(plan, scan.angles_ccw_deg, scan.ranges_m, args.plot, title, params.safety_zone.detection_range_m)
        except OSError as exc:
            print(f"companion scan: error: cannot write the plot {args.plot}: {exc}", file=sys.stderr)
            return EXIT_USAGE
        d["plot"] = str(path)
    if args.json:
        print(json.dumps(d))
    else:
        print(_summary(d))
        if args.plot:
            print(f"plot: {d['plot']}")
    return 0


def _percentile(values: Sequence[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q / 100.0 * (len(ordered) - 1))))]


def _rss_mb() -> float | None:
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def lean_pymavlink() -> None:
    """Load only the MAVLink dialect the companion speaks (MAVLink 2, ``ardupilotmega``).

    On import, pymavlink's ``mavutil`` loads its MAVLink 1 "all" dialect (every message
    set, for PyInstaller's sake; it tolerates its absence), then the dialect named by
    ``MAVLINK_DIALECT`` (default "all") in the wire version ``MAVLINK20`` selects; and a
    connection opened with ``dialect="ardupilotmega"`` loads that dialect for MAVLink 1
    too.  The companion parses with the MAVLink 2 ``ardupilotmega`` module it imports
    itself, so the others are some 20 MB of resident memory it never uses.  Called by
    ``companion run`` before anything imports pymavlink (a variable set by the user wins).
    """
    if "pymavlink.mavutil" in sys.modules:
        return
    os.environ.setdefault("MAVLINK20", "1")
    os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")
    sys.modules.setdefault("pymavlink.dialects.v10.all", None)  # type: ignore[arg-type]  # the import fails; mavutil goes on


def _cmd_run(args: argparse.Namespace) -> int:
    import signal
    from pathlib import Path

    lean_pymavlink()
    from companion.app import Companion, RunOptions, StartupError
    from companion.io.mavlink_link import validate_fc_url
    from companion.io.mission_io import MissionFileError, load_mission_file

    try:
        validate_fc_url(args.fc)
        params = load_params(args.params)
        if args.actuation:
            params = replace(params, actuation=replace(params.actuation, method=args.actuation))
        mission = load_mission_file(args.mission) if args.mission else None
        key = None
        if args.signing_key:
            key = _read_key(args.signing_key)
        if args.connect_timeout <= 0 or (args.max_runtime is not None and args.max_runtime <= 0):
            raise ValueError("--connect-timeout and --max-runtime must be > 0 seconds")
        view = view_token = None
        if args.view_token and not args.view:
            raise ValueError("--view-token needs --view HOST:PORT")
        if args.view:  # the live view; aiohttp is imported only then
            from companion.view.server import ViewServer, parse_view_address, read_token

            view = parse_view_address(args.view)
            view_token = read_token(args.view_token) if args.view_token else None
            ViewServer(view[0], view[1], view_token)  # refuses a non-loopback address without a token
    except (ParamError, MissionFileError, ValueError) as exc:
        print(f"companion run: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    lidar = None if args.lidar in (None, "none") else args.lidar
    for name, path in (("--lidar", lidar), ("--gps", args.gps), ("--imu", args.imu)):
        if path is not None and not Path(path).exists() and "://" not in path:
            print(f"companion run: error: {name} {path}: no such device", file=sys.stderr)
            return EXIT_USAGE
    options = RunOptions(
        fc_url=args.fc, params=params, params_path=Path(args.params) if args.params else None, lidar=lidar,
        gps=args.gps, imu=args.imu, mission=mission, log_dir=Path(args.log) if args.log else None,
        signing_key=key, exit_when_done=args.exit_when_done, max_runtime_s=args.max_runtime,
        connect_timeout_s=args.connect_timeout, view=view, view_token=view_token, gcs_sysid=args.gcs_sysid,
    )
    app = Companion(options)

    def _stop(signum, frame):  # noqa: ARG001 - signal handler signature
        # The loop stops at its next pass and releases the thrusters before it exits; a
        # second Ctrl-C interrupts whatever is running (the release still runs in ``finally``).
        app.stop_event.set()
        signal.signal(signal.SIGINT, signal.default_int_handler)

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    # The serial sensor threads parse in Python; with the default 5 ms switch interval a
    # busy thread can hold the interpreter for 5 ms while the loop has a command to send.
    sys.setswitchinterval(0.001)
    try:
        stats = app.run()
    except StartupError as exc:
        if app.stop_event.is_set():
            print("companion run: stopped before the flight controller was connected", file=sys.stderr)
            return 0
        print(f"companion run: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        stats = app.stats
    p50, p99 = _percentile(stats.latencies_ms, 50), _percentile(stats.latencies_ms, 99)
    rss = _rss_mb()
    print(f"companion: {stats.steps} steps, {stats.commands_sent} commands sent, waypoints reached: "
          f"{[i + 1 for i in stats.arrived]}, mission {'complete' if stats.mission_complete else 'not complete'}")
    if p50 is not None:
        memory = "" if rss is None else f"; resident memory {rss:.0f} MB"
        print(f"loop latency (sensor in -> command out): median {p50:.2f} ms, p99 {p99:.2f} ms{memory}")
    if app.csv_path is not None:
        print(f"logs: {app.csv_path} {app.tlog_path}")
    return 0


def _read_key(path: str) -> bytes:
    import hashlib
    from pathlib import Path

    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise ValueError(f"signing key file {path}: {exc.strerror or exc}") from None
    text = raw.strip()
    if len(raw) == 32:
        return raw
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except ValueError:
            pass
    if not text:
        raise ValueError(f"signing key file {path} is empty")
    return hashlib.sha256(text).digest()  # a passphrase, as MAVProxy derives it


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="companion", description="MAVLink companion autopilot for twin-thruster boats.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    scan = sub.add_parser("scan", help="run the safety-zone planner on one recorded LiDAR scan")
    scan.add_argument("file", help="CSV with header angle_deg,range_m (or scan,angle_deg,range_m); .gz accepted")
    scan.add_argument("--params", help="parameter file (default: the shipped params/boat.toml)")
    scan.add_argument("--json", action="store_true", help="print one JSON object")
    scan.add_argument("--plot", metavar="OUT.png", help="draw the scan, obstacles, zones and heading (Fig. 9)")
    scan.add_argument("--scan", type=int, default=None, metavar="K", help="which scan of a multi-scan recording (default: the first)")
    scan.add_argument("--heading-weighting", choices=("text", "printed"), help="eq. 11 variant (overrides the params file)")
    scan.add_argument("--goal-bearing", type=_bearing_deg, metavar="DEG",
                      help="plan toward a goal DEG clockwise from the bow, as a compass reads (90 = starboard beam, "
                           "-90 = port beam); default: no goal (eq. 11 in the widest zone)")
    scan.set_defaults(func=_cmd_scan)

    run = sub.add_parser("run", help="drive a flight controller (or the SITL) over MAVLink")
    run.add_argument("--fc", required=True, help="flight controller: tcp:127.0.0.1:5760, udpin:0.0.0.0:14551, /dev/ttyACM0,115200 ...")
    run.add_argument("--lidar", help="RPLidar-protocol scanner device, or 'none' (waypoints only, nothing avoided)")
    run.add_argument("--gps", help="NMEA GPS device (instead of the flight controller's GPS)")
    run.add_argument("--imu", help="WitMotion serial AHRS device (instead of the flight controller's attitude)")
    run.add_argument("--mission", help="QGC WPL 110 .waypoints or QGroundControl .plan (default: download from the flight controller)")
    run.add_argument("--params", help="parameter file (default: the shipped params/boat.toml)")
    run.add_argument("--log", metavar="DIR", help="write a .tlog and a CSV of the loop here")
    run.add_argument("--actuation", choices=("rc-mixed", "rc-direct", "servo"), help="override actuation.method")
    run.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key (32 bytes, 64 hex digits, or a passphrase)")
    run.add_argument("--gcs-sysid", type=_gcs_sysid, metavar="N|fc",
                     help="take parameter sets only from system N (fc: the flight controller's MAV_GCS_SYSID); "
                          "default: from any system")
    run.add_argument("--exit-when-done", action="store_true", help="stop when the mission is complete")
    run.add_argument("--max-runtime", type=float, metavar="S", help="stop after S wall seconds")
    run.add_argument("--connect-timeout", type=float, default=30.0, metavar="S", help="wait this long for the flight controller")
    run.add_argument("--view", metavar="HOST:PORT", help="serve a live view of what the boat sees and decides (loopback unless --view-token)")
    run.add_argument("--view-token", metavar="FILE",
                     help="token (first line of FILE) every view request must carry; needed for a non-loopback --view")
    run.set_defaults(func=_cmd_run)

    mission = sub.add_parser("mission", help="print the plan a mission file makes the boat run (legs, speeds, holds)")
    mission.add_argument("file", help="QGC WPL 110 .waypoints/.txt or QGroundControl .plan")
    mission.add_argument("--json", action="store_true", help="print one JSON object")
    mission.set_defaults(func=_cmd_mission)

    params = sub.add_parser("params", help="check a parameter file and list every parameter (range, unit, GCS name, source)")
    params.add_argument("--params", help="parameter file (default: the shipped params/boat.toml)")
    shown = params.add_mutually_exclusive_group()
    shown.add_argument("--json", action="store_true", help="print one JSON object")
    shown.add_argument("--markdown", action="store_true", help="print the table of docs/parameters.md")
    params.set_defaults(func=_cmd_params)

    rp = sub.add_parser("replay", help="play a recorded run or a ROS bag through the estimation, planner and control")
    rp.add_argument("log", help="a run's companion-*.csv (or its .replay.jsonl.gz), or a ROS 1 .bag / ROS 2 bag (directory, .db3, .mcap)")
    rp.add_argument("--params", help="parameter file to replay with (default: the run's own; for a bag, the shipped params/boat.toml)")
    rp.add_argument("--mission", help="for a bag: the mission (default: one waypoint 1000 m ahead of the start)")
    rp.add_argument("--json", action="store_true", help="print one JSON object")
    rp.add_argument("--plot", metavar="OUT.png", help="draw one step: the scan with its safety zones beside the trajectory")
    rp.add_argument("--at", type=_finite, metavar="T", help="the step nearest T s drawn by --plot (default: the closest obstacle)")
    rp.add_argument("--decisions", metavar="OUT.csv", help="write every replayed step's decision")
    rp.add_argument("--view", metavar="HOST:PORT", help="serve the live view from the replay (loopback)")
    rp.add_argument("--speed", type=_positive, metavar="X", help="pace the replay X times real time (default: as fast as it goes)")
    for role, kind in (("scan", "sensor_msgs/LaserScan"), ("fix", "sensor_msgs/NavSatFix"), ("imu", "sensor_msgs/Imu"),
                       ("odom", "nav_msgs/Odometry")):
        rp.add_argument(f"--topic-{role}", metavar="T", help=f"the bag's {kind} topic (default: found by type)")
    rp.set_defaults(func=_cmd_replay)

    plot = sub.add_parser("plot", help="draw Fig. 12/13-style panels from a companion loop log (CSV)")
    plot.add_argument("log", help="the companion-*.csv written by `companion run --log DIR`")
    plot.add_argument("-o", "--out", help="PNG to write (default: next to the log)")
    plot.set_defaults(func=_cmd_plot)
    return parser


def _positive(text: str) -> float:
    """An argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return value


def _finite(text: str) -> float:
    """An argparse type: a finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


BAG_GOAL_AHEAD_M = 1000.0  # a bag without --mission: one waypoint this far ahead of the start


def _bag_plan(rec: Any, geo: Any, params: CompanionParams) -> tuple[Any, Any]:
    """The (mission in the local frame, frame) a bag is replayed with.

    With ``--mission``, its home is the frame's origin (an odometry position is taken as
    already about it).  Without, the frame's origin is the first fix and the mission one
    waypoint BAG_GOAL_AHEAD_M along the first heading from the start: the planner then
    shows what it makes of the obstacles on the way the boat was going.
    """
    from companion.frames import LocalNedFrame
    from companion.io.mission_io import mission_in_frame
    from companion.planning.guidance import Mission, Waypoint

    projection: Any = params.guidance.projection  # checked by the params: auto, utmk or utm
    if geo is not None:
        home = geo.home if geo.home is not None else geo.waypoints[0]
        geo_frame = LocalNedFrame(home.lat_deg, home.lon_deg, projection)
        return mission_in_frame(geo, geo_frame.to_ned), geo_frame
    frame = None
    start = rec.first_position_ned_m
    if rec.first_fix_deg is not None:
        frame = LocalNedFrame(rec.first_fix_deg[0], rec.first_fix_deg[1], projection)
        start = (0.0, 0.0)
    if start is None or rec.first_heading_rad is None:
        raise ValueError("the bag has no position or no heading to start from")
    h = rec.first_heading_rad
    goal = Waypoint(start[0] + BAG_GOAL_AHEAD_M * math.cos(h), start[1] + BAG_GOAL_AHEAD_M * math.sin(h))
    return Mission((goal,)), frame


def _cmd_replay(args: argparse.Namespace) -> int:
    import time
    from pathlib import Path

    from companion.autopilot import AutopilotInputError
    from companion.io.mission_io import MissionFileError, load_mission_file
    from companion.io.replay_log import ReplayLogError, load_run
    from companion.io.ros_bag import BagError, is_bag, read_bag, topic_summary
    from companion.perception.obstacles import ScanError
    from companion.replay import ReplayError, replay_records, result_dict, result_text

    def fail(text: str) -> int:
        print(f"companion replay: error: {text}", file=sys.stderr)
        return EXIT_USAGE

    topics = {"scan": args.topic_scan, "fix": args.topic_fix, "imu": args.topic_imu, "odom": args.topic_odom}
    path = Path(args.log)
    if not path.exists():
        return fail(f"{path}: no such file")
    bag = is_bag(path)
    if not bag and any(topics.values()):
        return fail(f"{path}: --topic-* name the topics of a ROS bag; this is a companion log")
    if not bag and args.mission:
        return fail(f"{path}: --mission is for a ROS bag; a companion log holds its missions")
    if args.at is not None and not args.plot:
        return fail("--at T picks the moment drawn by --plot OUT.png")
    view = None
    try:
        params = load_params(args.params) if args.params else None
        if args.view:
            from companion.view.server import ViewServer, parse_view_address

            host, port = parse_view_address(args.view)
            view = ViewServer(host, port)
        if bag:
            rec = read_bag(path, topics["scan"], topics["fix"], topics["imu"], topics["odom"])
            params = params if params is not None else load_params(None)
            geo = load_mission_file(args.mission) if args.mission else None
            mission, frame = _bag_plan(rec, geo, params)
            records, truncated, source = rec.records, False, "bag"
        else:
            records, truncated = load_run(path)
            mission = frame = None
            source = "log"
    except (ParamError, MissionFileError, ReplayLogError, BagError, ValueError) as exc:
        return fail(str(exc))

    started = [0.0, 0.0]  # wall clock and recording time of the first step (pacing)

    def on_step(step: Any, replayer: Any) -> None:
        t = step.inputs.t_s
        if args.speed is not None:
            now = time.monotonic()
            if step.index == 0:
                started[0], started[1] = now, t
            wait = started[0] + (t - started[1]) / args.speed - now
            if wait > 0.0:
                time.sleep(wait)
        if view is not None:
            p = replayer.params
            view.publish(t_s=t, out=step.out, north_m=step.inputs.north_m, east_m=step.inputs.east_m,
                         heading_deg=step.inputs.heading_deg, scan=step.inputs.scan, mission=replayer.mission,
                         tracks=replayer.state.tracks, tracking=p.tracking, engagement=None, latency_ms=None,
                         speed_m_s=step.inputs.speed_m_s, detection_range_m=p.safety_zone.detection_range_m,
                         boat_length_m=p.boat.length_m, boat_width_m=p.boat.width_m)

    wall = time.perf_counter()
    try:
        if view is not None:
            view.start()
            print(f"live view: {view.url}", file=sys.stderr, flush=True)
        result = replay_records(records, params, mission, frame, True, args.at, on_step)
    except (ReplayError, ScanError, AutopilotInputError, ParamError, MissionFileError) as exc:
        return fail(f"{path}: {exc}")
    except ValueError as exc:  # a view that cannot bind
        return fail(str(exc))
    finally:
        if view is not None:
            view.stop()
    wall = time.perf_counter() - wall
    result.truncated = truncated
    d = result_dict(result, source)
    d["file"] = str(path)
    if bag:
        d["topics"] = rec.topics
    d["replay_steps_per_s"] = round(result.steps / wall, 1) if wall > 0 else None
    if result.steps == 0:
        return fail(f"{path}: no step to replay (no heading, no mission or no scan in the recording)")
    if args.decisions:
        try:
            _write_decisions(args.decisions, result.decisions)
        except OSError as exc:
            return fail(f"cannot write {args.decisions}: {exc.strerror or exc}")
        d["decisions"] = args.decisions
    if args.plot:
        kept = result.kept
        if kept is None:
            return fail(f"{path}: no step with a scan to draw")
        from companion.viz import plot_replay_step

        out, inputs = kept.out, kept.inputs
        assert out.plan is not None and inputs.scan is not None and result.params is not None
        trail = [(n, e) for t, n, e in result.trail if t <= inputs.t_s]
        waypoints = [(w.north_m, w.east_m) for w in result.mission.waypoints] if result.mission else []
        try:
            plot_replay_step(out.plan, inputs.scan[0], inputs.scan[1], inputs.t_s, inputs.north_m or 0.0,
                             inputs.east_m or 0.0, inputs.heading_deg, out.desired_heading_deg, trail, waypoints,
                             args.plot, f"{path.name}: replayed step at t = {inputs.t_s:.1f} s",
                             result.params.safety_zone.detection_range_m, out.mode)
        except OSError as exc:
            return fail(f"cannot write the plot {args.plot}: {exc.strerror or exc}")
        d["plot"] = {"file": args.plot, "t_s": round(inputs.t_s, 3),
                     "nearest_obstacle_m": None if out.nearest_obstacle_m is None else round(out.nearest_obstacle_m, 3)}
    if args.json:
        print(json.dumps(d))
    else:
        print(result_text(d, path.name))
        if bag:
            print(f"topics: {topic_summary(rec)}")
        print(f"replay speed: {d['replay_steps_per_s']} steps/s")
        if args.plot:
            print(f"plot: {args.plot} (t = {d['plot']['t_s']:.1f} s)")
    return 0


def _write_decisions(path: str, rows: list[tuple[Any, ...]]) -> None:
    import csv

    from companion.replay import DECISION_COLUMNS

    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(DECISION_COLUMNS)
        w.writerows(rows)


def _cmd_mission(args: argparse.Namespace) -> int:
    from companion.io.mission_io import MissionFileError, load_mission_file
    from companion.io.mission_report import mission_route, route_dict, route_text

    try:
        geo = load_mission_file(args.file)
        route, frame = mission_route(geo)
    except MissionFileError as exc:
        print(f"companion mission: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    d = route_dict(geo, route, frame)
    print(json.dumps(d) if args.json else route_text(d))
    return 0


def _cmd_params(args: argparse.Namespace) -> int:
    from companion.params import SCHEMA

    try:
        params = load_params(args.params)
    except ParamError as exc:
        print(f"companion params: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    defaults = CompanionParams()
    rows = []
    for section, keys in SCHEMA.items():
        for key, entry in keys.items():
            spec = entry.spec
            rows.append({"name": entry.name, "value": entry.value(params), "default": entry.value(defaults),
                         "range": spec.describe_range(), "unit": spec.unit, "gcs": spec.gcs, "cite": spec.cite,
                         "doc": spec.doc})
    if args.json:
        print(json.dumps({"file": args.params, "params": rows}))
    elif args.markdown:
        print(params_markdown(rows))
    else:
        width = max(len(r["name"]) for r in rows)
        for r in rows:
            gcs = f"  [{r['gcs']}]" if r["gcs"] else ""
            unit = f" {r['unit']}" if r["unit"] else ""
            print(f"{r['name']:<{width}} = {_toml_value(r['value'])}{unit}   ({r['range']}){gcs}")
        print(f"{len(rows)} parameters, {sum(1 for r in rows if r['gcs'])} settable from a ground station: "
              f"{args.params or 'params/boat.toml'} is valid")
    return 0


def _toml_value(value: Any) -> str:
    from companion.io.params import toml_literal

    return toml_literal(value)


def params_markdown(rows: list[dict[str, Any]]) -> str:
    """The parameter table of ``docs/parameters.md`` (``companion params --markdown``)."""
    out = ["| key | GCS name | unit | range | left out | boat.toml | source | meaning |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = [f"`{r['name']}`", f"`{r['gcs']}`" if r["gcs"] else "", r["unit"], r["range"], f"`{_toml_value(r['default'])}`",
                 f"`{_toml_value(r['value'])}`", r["cite"], r["doc"]]
        out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(out)


def _cmd_plot(args: argparse.Namespace) -> int:
    from pathlib import Path

    from companion.viz import plot_run

    log = Path(args.log)
    if not log.is_file():
        print(f"companion plot: error: {log}: no such file", file=sys.stderr)
        return EXIT_USAGE
    out = Path(args.out) if args.out else log.with_suffix(".png")
    try:
        path = plot_run(log, out)
    except (ValueError, KeyError, IndexError) as exc:
        print(f"companion plot: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"companion plot: error: cannot write {out}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    print(f"plot: {path}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``companion``; returns the exit status.

    When stdout is a pipe whose reader stops early (``companion scan F --json | head -c 10``),
    a write or the final flush raises BrokenPipeError.  As the Python documentation
    recommends (signal module, "Note on SIGPIPE"), stdout is then pointed at
    ``os.devnull`` so the interpreter's flush at exit cannot fail again, and the command
    ends with one line on stderr and status 2.
    """
    try:
        logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
        args = build_parser().parse_args(argv)
        status = int(args.func(args))
        sys.stdout.flush()
        return status
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        try:
            print("companion: error: output closed before it was all written (broken pipe)", file=sys.stderr, flush=True)
        except OSError:
            pass
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
