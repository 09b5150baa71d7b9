"""Missions: downloaded from the flight controller, or read from a QGroundControl file.

On ArduPilot, mission item 0 is home; the companion follows the NAV_WAYPOINT items
after it.  The download follows the MAVLink mission protocol (MISSION_REQUEST_LIST →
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
class GeoMission:
    waypoints: tuple[GeoWaypoint, ...]
    home: GeoWaypoint | None = None
    source: str = ""
    mission_id: int = 0  # the plan's id on the flight controller (MISSION_COUNT.opaque_id), 0: unknown
    item_count: int = 0  # items on the flight controller, home included (0: from a file)


def _waypoints_from_items(items: list[tuple[int, int, float, float, float, int]], source: str) -> GeoMission:
    """Items as (seq, command, param2, lat_deg, lon_deg, frame); item 0 is home."""
    home = None
    wps: list[GeoWaypoint] = []
    for seq, command, param2, lat, lon, _frame in items:
        if seq == 0:
            home = GeoWaypoint(lat, lon)
            continue
        if command != NAV_WAYPOINT:
            continue  # DO_* and other commands do not move the boat here
        if not (math.isfinite(lat) and math.isfinite(lon)) or not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise MissionFileError(f"{source}: item {seq} has an invalid position ({lat}, {lon})")
        if lat == 0.0 and lon == 0.0:
            raise MissionFileError(f"{source}: item {seq} is at 0°, 0° (no position set)")
        wps.append(GeoWaypoint(lat, lon, param2 if param2 > 0.0 else None))
    if not wps:
        raise MissionFileError(f"{source}: no NAV_WAYPOINT items after home")
    return GeoMission(tuple(wps), home, source)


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
    """Read a ``QGC WPL 110`` ``.waypoints`` file or a QGroundControl ``.plan``."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissionFileError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionFileError(f"{p}: cannot read: {exc}") from None
    if text.lstrip().startswith("{"):
        return _load_plan(p, text)
    if not text.startswith("QGC WPL 110"):
        raise MissionFileError(f"{p}:1: expected 'QGC WPL 110' or a QGroundControl .plan (JSON)")
    loader = mavwp.MAVWPLoader()
    try:
        loader.load(str(p))
    except Exception as exc:  # mavwp raises bare Exception/ValueError on bad lines
        raise MissionFileError(f"{p}: {exc}") from None
    items = []
    for i in range(loader.count()):
        w = loader.wp(i)
        items.append((int(w.seq), int(w.command), float(w.param2), float(w.x), float(w.y), int(w.frame)))
    return _waypoints_from_items(items, str(p))


def _load_plan(p: Path, text: str) -> GeoMission:
    try:
        plan = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(f"{p}:{exc.lineno}: not valid JSON: {exc.msg}") from None
    try:
        mission = plan["mission"]
        home_pos = mission.get("plannedHomePosition") or [math.nan, math.nan, 0.0]
        raw_items = mission["items"]
    except (KeyError, TypeError, AttributeError):
        raise MissionFileError(f"{p}: a .plan needs mission.items") from None
    items = [(0, NAV_WAYPOINT, 0.0, float(home_pos[0]), float(home_pos[1]), 0)]
    for k, item in enumerate(raw_items, start=1):
        if not isinstance(item, dict):
            raise MissionFileError(f"{p}: mission item {k} is not an object")
        if item.get("type") != "SimpleItem":
            raise MissionFileError(f"{p}: mission item {k} is a {item.get('complexItemType', item.get('type'))!r}; only simple waypoints are supported")
        params = item.get("params")
        if not isinstance(params, list) or len(params) != 7:
            raise MissionFileError(f"{p}: mission item {k} needs 7 params")
        lat, lon = params[4], params[5]
        if lat is None or lon is None:
            raise MissionFileError(f"{p}: mission item {k} has no position")
        items.append((k, int(item.get("command", 0)), float(params[1] or 0.0), float(lat), float(lon), int(item.get("frame", 3))))
    home = _waypoints_from_items(items, str(p))
    return home if math.isfinite(home_pos[0]) else GeoMission(home.waypoints, None, str(p))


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
        items.append((int(item.seq), int(item.command), float(item.param2), item.x * scale, item.y * scale, int(item.frame)))
    link.send(mav.mission_ack_encode(*target, mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_TYPE_MISSION))
    geo = _waypoints_from_items(items, "flight controller")
    return replace(geo, mission_id=_opaque_id(count_msg), item_count=int(count_msg.count))
