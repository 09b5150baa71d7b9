"""Missions: downloaded from the flight controller, or read from a QGroundControl file.

On ArduPilot, mission item 0 is home; the companion runs the items after it that a boat
can do (:mod:`companion.planning.mission_run`) and notes the others as skipped.  The
download follows the MAVLink mission protocol (MISSION_REQUEST_LIST →
MISSION_COUNT → MISSION_REQUEST_INT/MISSION_ITEM_INT … → MISSION_ACK) with its timeouts
(1.5 s for the count, 250 ms per item) and 5 retries.  Files: ``QGC WPL 110`` text
(``.waypoints``, read with pymavlink's ``mavwp``) or a QGroundControl ``.plan`` (JSON).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

from pymavlink import mavutil, mavwp

from companion.planning.guidance import Mission, MissionError, Waypoint
from companion.planning.mission_run import (DO_JUMP, DO_SET_HOME, NAV_LOITER_TIME, NAV_LOITER_UNLIM, POSITIONAL_COMMANDS,
                                            RUN_COMMANDS, ItemNed, mission_from_items)

mavlink = mavutil.mavlink

NAV_WAYPOINT = 16
COUNT_TIMEOUT_S = 1.5
ITEM_TIMEOUT_S = 0.25
RETRIES = 5


class MissionFileError(ValueError):
    """A mission file that cannot be used (names the file and, where known, the item)."""


class MissionDownloadError(IOError):
    """The flight controller did not deliver its mission."""


@dataclass(frozen=True, slots=True)
class GeoWaypoint:
    lat_deg: float
    lon_deg: float
    radius_m: float | None = None  # NAV_WAYPOINT param2 (acceptance radius), None: default


@dataclass(frozen=True, slots=True)
class GeoItem:
    """A mission item the boat runs (:data:`~companion.planning.mission_run.RUN_COMMANDS`).

    ``lat_deg``/``lon_deg`` are None for an item without a position, and for one at
    0°, 0° (ArduPilot: "where the vehicle is").
    """

    seq: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    lat_deg: float | None = None
    lon_deg: float | None = None


@dataclass(frozen=True, slots=True)
class GeoMission:
    """A mission as read: the positional items (``waypoints``), home, and the run items.

    ``items``: the items the boat runs, in order (empty: ``waypoints`` are plain
    NAV_WAYPOINTs); ``skipped``: one line for each item a boat cannot do, naming its seq
    and command (for a STATUSTEXT: 50 characters at most).
    """

    waypoints: tuple[GeoWaypoint, ...]
    home: GeoWaypoint | None = None
    source: str = ""
    mission_id: int = 0  # the plan's id on the flight controller (MISSION_COUNT.opaque_id), 0: unknown
    item_count: int = 0  # items on the flight controller, home included (0: from a file)
    items: tuple[GeoItem, ...] = ()
    skipped: tuple[str, ...] = ()


def command_name(command: int) -> str:
    """The MAV_CMD name without its prefix (``DO_DIGICAM_CONTROL``), or ``command N``."""
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else f"command {command}"


RawItem = tuple[int, int, tuple[float, float, float, float], float, float]  # seq, command, params 1-4, lat, lon


def _mission_from_items(items: list[RawItem], source: str, home_required: bool = True) -> GeoMission:
    """Items as (seq, command, (param1..4), lat_deg, lon_deg); item 0 is home.

    Keeps the items a boat runs; notes each other one as skipped; refuses home at
    0°, 0° and positions out of range.
    """
    home = None
    kept: list[GeoItem] = []
    skipped: list[str] = []
    for seq, command, params, lat, lon in items:
        if seq == 0:
            if lat == 0.0 and lon == 0.0:
                raise MissionFileError(f"{source}: home (item 0) is at 0°, 0° (no home set)")
            if not _valid_position(lat, lon):
                raise MissionFileError(f"{source}: home (item 0) has an invalid position ({lat}, {lon})")
            home = GeoWaypoint(lat, lon)
            continue
        if command not in RUN_COMMANDS:
            skipped.append(f"Skipped item {seq}: {command_name(command)}"[:50])
            continue
        position: tuple[float | None, float | None] = (None, None)
        if command in POSITIONAL_COMMANDS or (command == DO_SET_HOME and round(params[0]) != 1):
            if not _valid_position(lat, lon):
                raise MissionFileError(f"{source}: item {seq} ({command_name(command)}) has an invalid position ({lat}, {lon})")
            if not (lat == 0.0 and lon == 0.0):
                position = (lat, lon)
        kept.append(GeoItem(seq, command, *params, *position))
    if home is None and home_required:
        raise MissionFileError(f"{source}: no home (item 0)")
    wps: list[GeoWaypoint] = []
    for it in kept:
        if it.command not in POSITIONAL_COMMANDS:
            continue
        if it.lat_deg is None or it.lon_deg is None:
            if not wps:
                raise MissionFileError(f"{source}: item {it.seq} is at 0°, 0° (no position set)")
            wps.append(wps[-1])
            continue
        radius = it.param3 if it.command in (NAV_LOITER_TIME, NAV_LOITER_UNLIM) else it.param2
        wps.append(GeoWaypoint(it.lat_deg, it.lon_deg, abs(radius) if radius else None))
    if not wps:
        raise MissionFileError(f"{source}: no NAV_WAYPOINT (or loiter) items after home")
    geo = GeoMission(tuple(wps), home, source, items=tuple(kept), skipped=tuple(skipped))
    mission_in_frame(geo, lambda lat, lon: (lat, lon))  # the plan's structure (jumps), which no projection changes
    return geo


def _valid_position(lat: float, lon: float) -> bool:
    return math.isfinite(lat) and math.isfinite(lon) and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0


def _opaque_id(count_msg: Any) -> int:
    """MISSION_COUNT.opaque_id (a MAVLink 2 extension at payload offset 5), 0 when absent.

    pymavlink releases built from older definitions drop it; it is read from the frame.
    """
    value = getattr(count_msg, "opaque_id", None)
    if value is not None:
        return int(value)
    buf = bytes(count_msg.get_msgbuf() or b"")
    if len(buf) < 10 or buf[0] != 0xFD:
        return 0
    payload = buf[10:10 + buf[1]].ljust(9, b"\x00")
    return int.from_bytes(payload[5:9], "little")


def load_mission_file(path: str | Path) -> GeoMission:
    """Read a ``QGC WPL 110`` ``.waypoints`` file or a QGroundControl ``.plan``.

    A UTF-8 byte-order mark is accepted.  Anything malformed raises
    :class:`MissionFileError` naming the file and the line (or the item).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise MissionFileError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionFileError(f"{p}: cannot read: {exc}") from None
    if text.lstrip().startswith("{"):
        return _load_plan(p, text)
    if not text.startswith("QGC WPL 110"):
        raise MissionFileError(f"{p}:1: expected 'QGC WPL 110' or a QGroundControl .plan (JSON)")
    lines = text.splitlines(keepends=True)
    for number, line in enumerate(lines[1:], start=2):
        fields = line.split()
        if not fields or line.startswith("#"):
            continue
        if len(fields) != 12:
            raise MissionFileError(f"{p}:{number}: {len(fields)} fields, a QGC WPL 110 line has 12")
        for k, field in enumerate(fields):
            try:
                value = int(field) if k in (0, 1, 2, 3, 11) else float(field)
            except ValueError:
                kind = "an integer" if k in (0, 1, 2, 3, 11) else "a number"
                raise MissionFileError(f"{p}:{number}: field {k + 1} is {field!r}, not {kind}") from None
            if not math.isfinite(value):
                raise MissionFileError(f"{p}:{number}: field {k + 1} is {field!r}, not a finite number")
    loader = mavwp.MAVWPLoader()
    try:
        loader._read_waypoints_v110(iter(lines[1:]))  # mavwp's reader, on the text without its byte-order mark
    except Exception as exc:  # mavwp raises bare Exception/ValueError on bad lines
        raise MissionFileError(f"{p}: {exc}") from None
    items: list[RawItem] = []
    for i in range(loader.count()):
        w = loader.wp(i)
        items.append((int(w.seq), int(w.command), (float(w.param1), float(w.param2), float(w.param3), float(w.param4)),
                      float(w.x), float(w.y)))
    return _mission_from_items(items, str(p))


def _plan_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _load_plan(p: Path, text: str) -> GeoMission:
    try:
        plan = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(f"{p}:{exc.lineno}: not valid JSON: {exc.msg}") from None
    mission = plan.get("mission") if isinstance(plan, dict) else None
    raw_items = mission.get("items") if isinstance(mission, dict) else None
    if not isinstance(raw_items, list):
        raise MissionFileError(f"{p}: a .plan needs mission.items (a list)")
    assert isinstance(mission, dict)
    home_pos = mission.get("plannedHomePosition")
    if home_pos is not None:
        if not (isinstance(home_pos, list) and len(home_pos) == 3 and all(_plan_number(v) for v in home_pos)):
            raise MissionFileError(f"{p}: plannedHomePosition must be [lat, lon, alt] (3 numbers), got {json.dumps(home_pos)[:60]}")
        home_item: RawItem = (0, NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0), float(home_pos[0]), float(home_pos[1]))
    jump_ids: dict[int, int] = {}  # QGroundControl's doJumpId -> seq (a DO_JUMP's param1 is a doJumpId)
    items: list[RawItem] = []
    for k, item in enumerate(raw_items, start=1):
        where = f"{p}: mission item {k}"
        if not isinstance(item, dict):
            raise MissionFileError(f"{where} is not an object")
        kind = item.get("type")
        if kind == "ComplexItem":
            name = item.get("complexItemType", "complex item")
            raise MissionFileError(
                f"{where} is a {name} (a QGroundControl complex item), which the boat cannot run from the file: "
                f"upload the plan from QGroundControl to the flight controller (which turns the {name} into its "
                "waypoints) and run without --mission, which downloads them")
        if kind != "SimpleItem":
            raise MissionFileError(f"{where} has type {kind!r}; expected 'SimpleItem'")
        command = item.get("command")
        if not isinstance(command, int) or isinstance(command, bool) or command < 0:
            raise MissionFileError(f"{where}: command must be an integer, got {json.dumps(command)}")
        params = item.get("params")
        if not isinstance(params, list) or len(params) != 7:
            raise MissionFileError(f"{where}: params must be a list of 7 numbers or nulls, got {json.dumps(params)[:60]}")
        for j, v in enumerate(params):
            if v is not None and not _plan_number(v):
                raise MissionFileError(f"{where}: param {j + 1} must be a number or null, got {json.dumps(v)[:40]}")
        jump_id = item.get("doJumpId")
        if isinstance(jump_id, int) and not isinstance(jump_id, bool):
            jump_ids[jump_id] = k
        lat, lon = params[4], params[5]
        if command in POSITIONAL_COMMANDS and (lat is None or lon is None):
            raise MissionFileError(f"{where} ({command_name(command)}) has no position")
        p4 = tuple(float(v) if v is not None else 0.0 for v in params[:4])
        items.append((k, command, p4, float(lat) if lat is not None else 0.0, float(lon) if lon is not None else 0.0))  # type: ignore[arg-type]
    items = [(seq, cmd, (float(jump_ids.get(round(ps[0]), ps[0])), *ps[1:]) if cmd == DO_JUMP else ps, lat, lon)
             for seq, cmd, ps, lat, lon in items]
    if home_pos is None:
        return _mission_from_items(items, str(p), home_required=False)
    return _mission_from_items([home_item, *items], str(p))


def download_mission(link: Any, on_other: Callable[[Any], None] | None = None) -> GeoMission:
    """Download the mission from the flight controller over ``link`` (an FcLink)."""
    mav = link.master.mav
    target = (link.fc_sysid or 1, link.fc_compid)
    count_msg = None
    for _ in range(RETRIES):
        link.send(mav.mission_request_list_encode(*target, mavlink.MAV_MISSION_TYPE_MISSION))
        count_msg = link.wait_for(lambda m: m.get_type() == "MISSION_COUNT" and m.get_srcSystem() == target[0],
                                  COUNT_TIMEOUT_S, on_other)
        if count_msg is not None:
            break
    if count_msg is None:
        raise MissionDownloadError(f"no MISSION_COUNT after {RETRIES} requests")
    items = []
    for seq in range(count_msg.count):
        item = None
        for _ in range(RETRIES):
            link.send(mav.mission_request_int_encode(*target, seq, mavlink.MAV_MISSION_TYPE_MISSION))
            item = link.wait_for(lambda m: m.get_type() in ("MISSION_ITEM_INT", "MISSION_ITEM") and m.seq == seq,
                                 ITEM_TIMEOUT_S, on_other)
            if item is not None:
                break
        if item is None:
            raise MissionDownloadError(f"item {seq} of {count_msg.count} not received after {RETRIES} requests")
        scale = 1e-7 if item.get_type() == "MISSION_ITEM_INT" else 1.0
        items.append((int(item.seq), int(item.command),
                      (float(item.param1), float(item.param2), float(item.param3), float(item.param4)),
                      item.x * scale, item.y * scale))
    link.send(mav.mission_ack_encode(*target, mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_TYPE_MISSION))
    geo = _mission_from_items(items, "flight controller")
    return replace(geo, mission_id=_opaque_id(count_msg), item_count=int(count_msg.count))


def mission_in_frame(geo: GeoMission, to_ned: Callable[[float, float], tuple[float, float]]) -> Mission:
    """The :class:`Mission` the boat runs, its points in a local frame (``to_ned(lat, lon)``).

    Home goes to ``to_ned`` of ``geo.home`` (the frame's origin when there is none).
    A mission read without run items (``items`` empty) is its waypoints in order.
    """
    def ned(lat: float, lon: float) -> tuple[float, float]:
        n, e = to_ned(lat, lon)
        return float(n), float(e)

    home = ned(geo.home.lat_deg, geo.home.lon_deg) if geo.home is not None else (0.0, 0.0)
    if not geo.items:
        return Mission(tuple(Waypoint(*ned(w.lat_deg, w.lon_deg), w.radius_m) for w in geo.waypoints), home_ned_m=home)
    items = []
    for it in geo.items:
        n = e = None
        if it.lat_deg is not None and it.lon_deg is not None:
            n, e = ned(it.lat_deg, it.lon_deg)
        items.append(ItemNed(it.seq, it.command, it.param1, it.param2, it.param3, it.param4, n, e))
    try:
        return mission_from_items(items, home)
    except MissionError as exc:
        raise MissionFileError(f"{geo.source}: {exc}") from None
