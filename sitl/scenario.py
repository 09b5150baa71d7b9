"""Scenario files: a start pose, a mission and a world, with the home that places them on the Earth.

Scenarios are TOML files in ``sitl/scenarios/`` (format: ``docs/scenarios.md``), loaded and
validated by :func:`load_scenario`.  File reading in :func:`load_scenario` and
:func:`list_scenarios` is the only I/O here.
"""

from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sitl.clearance import hull_clearance_m
from sitl.fc import EARTH_RADIUS_M
from sitl.geometry import Circle, Point, Polygon, World, WorldError, _finite, _point, _positive, wrap_pi
from sitl.vessels import AT_END, GIVE_WAY_LIMITS, Behaviour, GiveWay, StandOn, Vessel, hull_polygon

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["Scenario", "ScenarioError", "ScenarioGps", "list_scenarios", "load_scenario", "scenario_dir"]


class ScenarioError(ValueError):
    """A scenario file is missing, malformed or holds an invalid value.

    Attributes
    ----------
    path : str
        The file.
    line : int or None
        1-based line of the offending key or table, where it can be found.
    reason : str
        What is wrong, with the offending value.
    """

    def __init__(self, path: str, line: int | None, reason: str) -> None:
        self.path = path
        self.line = line
        self.reason = reason
        where = f"{path}:{line}" if line is not None else path
        super().__init__(f"{where}: {reason}")



@dataclass(frozen=True, slots=True)
class ScenarioGps:
    """A scenario's GPS error model, where it differs from the calibrated receiver.

    Each value left ``None`` keeps the simulation's default (``sitl.sensors
    .GpsNoiseParams``: the consumer receiver fitted to the paper's Fig. 6).  Indoors, where
    the position comes from another system (the towing tank's ultrasonic beacons), a
    scenario gives that system's figures.

    Parameters
    ----------
    white_sigma_m : float or None
        Standard deviation of the white part of each fix, per axis, m (>= 0).
    bias_sigma_m : float or None
        Stationary standard deviation of the wandering bias, per axis, m (>= 0).
    bias_tau_s : float or None
        Correlation time of the bias, s (> 0).
    """

    white_sigma_m: float | None = None
    bias_sigma_m: float | None = None
    bias_tau_s: float | None = None

    def __post_init__(self) -> None:
        for name, lo, hi, positive in (
            ("white_sigma_m", 0.0, GPS_SIGMA_MAX_M, False),
            ("bias_sigma_m", 0.0, GPS_SIGMA_MAX_M, False),
            ("bias_tau_s", 0.0, GPS_TAU_MAX_S, True),
        ):
            value = getattr(self, name)
            if value is None:
                continue
            v = _finite(name, value)
            if v < lo or v > hi or (positive and v <= 0.0):
                bound = ">" if positive else ">="
                raise WorldError(f"{name} must be {bound} {lo} and <= {hi}, got {value!r}")
            object.__setattr__(self, name, v)

    def overrides(self) -> dict[str, float]:
        """The values given, by ``GpsNoiseParams`` field name."""
        return {
            name: value
            for name in ("white_sigma_m", "bias_sigma_m", "bias_tau_s")
            if (value := getattr(self, name)) is not None
        }


GPS_SIGMA_MAX_M = 50.0
GPS_TAU_MAX_S = 86_400.0


@dataclass(frozen=True, slots=True)
class Scenario:
    """A start pose, a mission and a world, with the home that places them on the Earth.

    Parameters
    ----------
    name, description : str
        Identifier (the file's stem) and a sentence for people.
    home_lat_deg, home_lon_deg, home_alt_m : float
        Origin of the local NED frame (WGS-84), degrees and metres above the ellipsoid.
    start_north_m, start_east_m : float
        Start position of the boat's reference point in local NED, m.
    start_heading_deg : float
        Start heading, degrees clockwise from north.
    world : World
        Walls and obstacles.
    mission_ned_m : tuple of (float, float)
        Waypoints in local NED, m, in order.
    arrival_radius_m : float
        A waypoint is reached inside this radius, m (the paper: 2.5 m).
    keep_in_ned_m : tuple of (float, float)
        Optional polygon the boat must stay inside (a course's side lines), local NED, m;
        empty when there is none.  It is not seen by the LiDAR.
    gps : ScenarioGps
        The scenario's GPS error model, where it differs from the default receiver.
    vessels : tuple of Vessel
        Other vessels under way (:mod:`sitl.vessels`): seen by the LiDAR and, with AIS,
        reported by the flight controller.
    """

    name: str
    description: str
    home_lat_deg: float
    home_lon_deg: float
    home_alt_m: float
    start_north_m: float
    start_east_m: float
    start_heading_deg: float
    world: World
    mission_ned_m: tuple[tuple[float, float], ...]
    arrival_radius_m: float = 2.5
    keep_in_ned_m: tuple[tuple[float, float], ...] = ()
    gps: ScenarioGps = ScenarioGps()
    vessels: tuple[Vessel, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "vessels", tuple(self.vessels))
        for v in self.vessels:
            if not isinstance(v, Vessel):
                raise WorldError(f"vessels must hold Vessel values, got {v!r}")
        if not isinstance(self.gps, ScenarioGps):
            raise WorldError(f"gps must be a ScenarioGps, got {self.gps!r}")
        lat = _finite("home_lat_deg", self.home_lat_deg)
        lon = _finite("home_lon_deg", self.home_lon_deg)
        if not -90.0 <= lat <= 90.0:
            raise WorldError(f"home_lat_deg must be in [-90, 90], got {lat!r}")
        if not -180.0 <= lon <= 180.0:
            raise WorldError(f"home_lon_deg must be in [-180, 180], got {lon!r}")
        mission = tuple(_point("mission_ned_m", p) for p in self.mission_ned_m)
        if not mission:
            raise WorldError("mission_ned_m needs at least one waypoint")
        keep_in = tuple(_point("keep_in_ned_m", p) for p in self.keep_in_ned_m)
        if keep_in and len(keep_in) < 3:
            raise WorldError(f"keep_in_ned_m needs at least 3 vertices, got {keep_in!r}")
        object.__setattr__(self, "home_lat_deg", lat)
        object.__setattr__(self, "home_lon_deg", lon)
        object.__setattr__(self, "home_alt_m", _finite("home_alt_m", self.home_alt_m))
        object.__setattr__(self, "start_north_m", _finite("start_north_m", self.start_north_m))
        object.__setattr__(self, "start_east_m", _finite("start_east_m", self.start_east_m))
        object.__setattr__(
            self, "start_heading_deg", _finite("start_heading_deg", self.start_heading_deg)
        )
        object.__setattr__(self, "mission_ned_m", mission)
        object.__setattr__(
            self, "arrival_radius_m", _positive("arrival_radius_m", self.arrival_radius_m)
        )
        object.__setattr__(self, "keep_in_ned_m", keep_in)
        if not isinstance(self.world, World):
            raise WorldError(f"world must be a World, got {self.world!r}")

    @property
    def start_heading_rad(self) -> float:
        """Start heading, radians clockwise from north, wrapped to [-pi, pi)."""
        return wrap_pi(math.radians(self.start_heading_deg))


# --------------------------------------------------------------------------------------
# Scenario files
# --------------------------------------------------------------------------------------


def scenario_dir() -> Path:
    """The directory of the shipped scenario files."""
    return Path(__file__).resolve().parent / "scenarios"


def list_scenarios() -> list[str]:
    """Names of the shipped scenarios (file stems in :func:`scenario_dir`), sorted."""
    return sorted(p.stem for p in scenario_dir().glob("*.toml"))


_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_HEADER_RE = re.compile(r"^\s*(\[\[?)\s*([A-Za-z_][A-Za-z0-9_-]*)\s*(\]\]?)\s*(#.*)?$")
_TOML_LINE_RE = re.compile(r"at line (\d+)")

Section = tuple[str, int | None] | None


class _Reader:
    """Typed access to a parsed scenario with errors that name the file and line."""

    def __init__(self, path: str, text: str) -> None:
        self.path = path
        self.lines = text.splitlines()

    def line_of(self, section: Section, key: str | None = None) -> int | None:
        current: Section = None
        counts: dict[str, int] = {}
        header: int | None = None
        key_re = re.compile(rf"^\s*{re.escape(key)}\s*=") if key is not None else None
        for number, text in enumerate(self.lines, start=1):
            m = _HEADER_RE.match(text)
            if m:
                name = m.group(2)
                if m.group(1) == "[[":
                    counts[name] = counts.get(name, -1) + 1
                    current = (name, counts[name])
                else:
                    current = (name, None)
                if current == section and header is None:
                    header = number
                    if key_re is None:
                        return header
                continue
            if current == section and key_re is not None and key_re.match(text):
                return number
        if header is None and section is None and key is not None:
            # A top-level key given as a table header.
            for candidate in ((key, None), (key, 0)):
                found = self.line_of(candidate)
                if found is not None:
                    return found
        return header

    def fail(self, section: Section, key: str | None, reason: str) -> ScenarioError:
        return ScenarioError(self.path, self.line_of(section, key), reason)

    @staticmethod
    def label(section: Section, key: str | None) -> str:
        if section is None:
            return key or "file"
        name, index = section
        where = f"[{name}]" if index is None else f"[[{name}]] #{index + 1}"
        return f"{where} {key}" if key else where

    def table(
        self, data: dict[str, Any], section: Section, allowed: set[str], required: set[str]
    ) -> None:
        for key in data:
            if key not in allowed:
                raise self.fail(
                    section,
                    key,
                    f"unknown key {self.label(section, key)!r}; expected one of {sorted(allowed)}",
                )
        for key in sorted(required):
            if key not in data:
                raise self.fail(section, None, f"missing key {self.label(section, key)!r}")

    def number(
        self,
        data: dict[str, Any],
        section: Section,
        key: str,
        default: float | None = None,
        lo: float | None = None,
        hi: float | None = None,
        positive: bool = False,
    ) -> float:
        if key not in data:
            if default is None:
                raise self.fail(section, None, f"missing key {self.label(section, key)!r}")
            return default
        value = data[key]
        label = self.label(section, key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(section, key, f"{label} must be a number, got {value!r}")
        v = float(value)
        if not math.isfinite(v):
            raise self.fail(section, key, f"{label} must be finite, got {value!r}")
        if positive and v <= 0.0:
            raise self.fail(section, key, f"{label} must be > 0, got {value!r}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise self.fail(section, key, f"{label} must be in [{lo}, {hi}], got {value!r}")
        return v

    def string(self, data: dict[str, Any], section: Section, key: str, default: str) -> str:
        value = data.get(key, default)
        if not isinstance(value, str):
            raise self.fail(
                section, key, f"{self.label(section, key)} must be a string, got {value!r}"
            )
        return value

    def points(
        self,
        data: dict[str, Any],
        section: Section,
        key: str,
        min_count: int,
        default: list[Any] | None = None,
    ) -> tuple[Point, ...]:
        if key not in data:
            if default is None:
                raise self.fail(section, None, f"missing key {self.label(section, key)!r}")
            return tuple(tuple(p) for p in default)
        value = data[key]
        label = self.label(section, key)
        if not isinstance(value, list):
            raise self.fail(
                section, key, f"{label} must be a list of [north, east] pairs, got {value!r}"
            )
        out = []
        for p in value:
            out.append(self._pair(section, key, label, p))
        if len(out) < min_count:
            raise self.fail(
                section, key, f"{label} needs at least {min_count} points, got {len(out)}"
            )
        return tuple(out)

    def pair(
        self, data: dict[str, Any], section: Section, key: str, default: Point | None = None
    ) -> Point:
        if key not in data:
            if default is None:
                raise self.fail(section, None, f"missing key {self.label(section, key)!r}")
            return default
        return self._pair(section, key, self.label(section, key), data[key])

    def _pair(self, section: Section, key: str, label: str, p: Any) -> Point:
        if (
            not isinstance(p, list)
            or len(p) != 2
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in p)
        ):
            raise self.fail(
                section, key, f"{label} must hold [north, east] number pairs, got {p!r}"
            )
        if not all(math.isfinite(float(x)) for x in p):
            raise self.fail(section, key, f"{label} must be finite, got {p!r}")
        return (float(p[0]), float(p[1]))

    def array_of_tables(self, data: dict[str, Any], key: str) -> list[dict[str, Any]]:
        value = data.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.fail(
                None, key, f"{key!r} must be an array of tables ([[{key}]]), got {value!r}"
            )
        return value

    def sub_table(self, data: dict[str, Any], key: str) -> dict[str, Any]:
        if key not in data:
            raise self.fail(None, None, f"missing table [{key}]")
        value = data[key]
        if not isinstance(value, dict):
            raise self.fail(None, key, f"{key!r} must be a table ([{key}]), got {value!r}")
        return value


_TOP_KEYS = {"name", "description", "home", "start", "mission", "gps", "walls", "circles", "polygons", "vessels"}
#: The optional keys of a give-way vessel: its :class:`sitl.vessels.GiveWay` field and highest value.
_GIVE_WAY_KEYS = {f"give_way_{name}": (name, most) for name, most in GIVE_WAY_LIMITS.items()}
_VESSEL_KEYS = {
    "name", "length_m", "beam_m", "height_m", "north_m", "east_m", "lat_deg", "lon_deg", "course_deg", "speed_m_s",
    "waypoints_ned_m", "at_end", "ais", "mmsi", "callsign", "ais_period_s", "behaviour",
    *_GIVE_WAY_KEYS,
}
BEHAVIOURS = ("stand-on", "give-way")
_GPS_KEYS = {"white_sigma_m", "bias_sigma_m", "bias_tau_s"}


def _parse_scenario(path: str, text: str, stem: str) -> Scenario:
    rd = _Reader(path, text)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = _TOML_LINE_RE.search(str(exc))
        raise ScenarioError(
            path, int(m.group(1)) if m else None, f"not valid TOML: {exc}"
        ) from None
    rd.table(data, None, _TOP_KEYS, set())  # [home], [start], [mission]: sub_table
    name = rd.string(data, None, "name", stem)
    if name != stem:
        raise rd.fail(None, "name", f"name {name!r} must match the file name {stem!r}")
    description = rd.string(data, None, "description", "")

    home = rd.sub_table(data, "home")
    sec: Section = ("home", None)
    rd.table(home, sec, {"lat_deg", "lon_deg", "alt_m"}, {"lat_deg", "lon_deg", "alt_m"})
    lat = rd.number(home, sec, "lat_deg", lo=-90.0, hi=90.0)
    lon = rd.number(home, sec, "lon_deg", lo=-180.0, hi=180.0)
    alt = rd.number(home, sec, "alt_m", lo=-500.0, hi=9000.0)

    start = rd.sub_table(data, "start")
    sec = ("start", None)
    rd.table(start, sec, {"north_m", "east_m", "heading_deg"}, {"north_m", "east_m", "heading_deg"})
    start_n = rd.number(start, sec, "north_m")
    start_e = rd.number(start, sec, "east_m")
    heading = rd.number(start, sec, "heading_deg", lo=-360.0, hi=360.0)

    mission = rd.sub_table(data, "mission")
    sec = ("mission", None)
    rd.table(
        mission, sec, {"waypoints_ned_m", "arrival_radius_m", "keep_in_ned_m"}, {"waypoints_ned_m"}
    )
    waypoints = rd.points(mission, sec, "waypoints_ned_m", 1)
    arrival = rd.number(mission, sec, "arrival_radius_m", default=2.5, positive=True)
    keep_in = rd.points(mission, sec, "keep_in_ned_m", 3, default=[])

    gps = ScenarioGps()
    if "gps" in data:
        gps_table = rd.sub_table(data, "gps")
        sec = ("gps", None)
        rd.table(gps_table, sec, _GPS_KEYS, set())
        gps = ScenarioGps(
            white_sigma_m=_optional(rd, gps_table, sec, "white_sigma_m", 0.0, GPS_SIGMA_MAX_M),
            bias_sigma_m=_optional(rd, gps_table, sec, "bias_sigma_m", 0.0, GPS_SIGMA_MAX_M),
            bias_tau_s=_optional(rd, gps_table, sec, "bias_tau_s", 0.0, GPS_TAU_MAX_S, positive=True),
        )

    walls = []
    for i, w in enumerate(rd.array_of_tables(data, "walls")):
        sec = ("walls", i)
        rd.table(w, sec, {"points_ned_m", "closed"}, {"points_ned_m"})
        pts = rd.points(w, sec, "points_ned_m", 2)
        closed = w.get("closed", False)
        if not isinstance(closed, bool):
            raise rd.fail(
                sec, "closed", f"{rd.label(sec, 'closed')} must be true or false, got {closed!r}"
            )
        if closed:
            if len(pts) < 3:
                raise rd.fail(
                    sec, "points_ned_m", f"a closed wall needs at least 3 points, got {len(pts)}"
                )
            pts = (*pts, pts[0])
        walls.append(pts)

    circles = []
    for i, ct in enumerate(rd.array_of_tables(data, "circles")):
        sec = ("circles", i)
        rd.table(
            ct,
            sec,
            {"center_ned_m", "radius_m", "velocity_ned_m_s", "height_m"},
            {"center_ned_m", "radius_m"},
        )
        circles.append(
            Circle(
                center_ned_m=rd.pair(ct, sec, "center_ned_m"),
                radius_m=rd.number(ct, sec, "radius_m", positive=True),
                velocity_ned_m_s=rd.pair(ct, sec, "velocity_ned_m_s", (0.0, 0.0)),
                height_m=rd.number(ct, sec, "height_m", default=0.5, positive=True),
            )
        )

    polygons = []
    for i, pt in enumerate(rd.array_of_tables(data, "polygons")):
        sec = ("polygons", i)
        rd.table(pt, sec, {"vertices_ned_m", "velocity_ned_m_s", "height_m"}, {"vertices_ned_m"})
        vertices = rd.points(pt, sec, "vertices_ned_m", 3)
        try:
            polygons.append(
                Polygon(
                    vertices_ned_m=vertices,
                    velocity_ned_m_s=rd.pair(pt, sec, "velocity_ned_m_s", (0.0, 0.0)),
                    height_m=rd.number(pt, sec, "height_m", default=0.5, positive=True),
                )
            )
        except WorldError as exc:
            raise rd.fail(sec, "vertices_ned_m", str(exc)) from None

    try:
        world = World(walls=tuple(walls), circles=tuple(circles), polygons=tuple(polygons))
    except WorldError as exc:
        raise rd.fail(None, "walls", str(exc)) from None
    vessels = _parse_vessels(rd, data, lat, lon)
    for i, v in enumerate(vessels):
        alone = World(polygons=(hull_polygon(v, v.initial_state()),))
        clearance = hull_clearance_m(alone, 0.0, start_n, start_e, math.radians(heading))
        if clearance <= 0.0:
            sec = ("vessels", i)
            raise rd.fail(sec, "north_m" if "north_m" in data["vessels"][i] else "lat_deg",
                          f"{rd.label(sec, None)} starts touching the boat (clearance {clearance:.3f} m)")
    clearance = hull_clearance_m(world, 0.0, start_n, start_e, math.radians(heading))
    if clearance <= 0.0:
        raise rd.fail(
            ("start", None),
            "north_m",
            f"the boat starts touching a wall or obstacle (clearance {clearance:.3f} m)",
        )
    return Scenario(
        name=name,
        description=description,
        home_lat_deg=lat,
        home_lon_deg=lon,
        home_alt_m=alt,
        start_north_m=start_n,
        start_east_m=start_e,
        start_heading_deg=heading,
        world=world,
        mission_ned_m=waypoints,
        arrival_radius_m=arrival,
        keep_in_ned_m=keep_in,
        gps=gps,
        vessels=vessels,
    )


def _parse_vessels(rd: _Reader, data: dict[str, Any], home_lat_deg: float, home_lon_deg: float) -> tuple[Vessel, ...]:
    """The ``[[vessels]]`` tables (docs/scenarios.md, "Vessels")."""
    vessels: list[Vessel] = []
    names: set[str] = set()
    mmsis: set[int] = set()
    for i, vt in enumerate(rd.array_of_tables(data, "vessels")):
        sec: Section = ("vessels", i)
        rd.table(vt, sec, _VESSEL_KEYS, {"length_m", "beam_m", "speed_m_s"})
        name = rd.string(vt, sec, "name", f"vessel-{i + 1}")
        if name in names:
            raise rd.fail(sec, "name", f"{rd.label(sec, 'name')} {name!r} is used by another vessel")
        names.add(name)
        length = rd.number(vt, sec, "length_m", positive=True, hi=500.0)
        beam = rd.number(vt, sec, "beam_m", positive=True, hi=100.0)
        height = rd.number(vt, sec, "height_m", default=1.0, positive=True, hi=100.0)
        by_ned, by_geo = ("north_m" in vt or "east_m" in vt), ("lat_deg" in vt or "lon_deg" in vt)
        if by_ned == by_geo:
            raise rd.fail(sec, None, f"{rd.label(sec, None)} needs its start as north_m and east_m, "
                                     "or as lat_deg and lon_deg (one of the two)")
        if by_ned:
            start = (rd.number(vt, sec, "north_m"), rd.number(vt, sec, "east_m"))
        else:
            v_lat = rd.number(vt, sec, "lat_deg", lo=-90.0, hi=90.0)
            v_lon = rd.number(vt, sec, "lon_deg", lo=-180.0, hi=180.0)
            start = _geodetic_to_ned(v_lat, v_lon, home_lat_deg, home_lon_deg)
        speed = rd.number(vt, sec, "speed_m_s", lo=0.0, hi=30.0)
        course = _optional(rd, vt, sec, "course_deg", -360.0, 360.0)
        waypoints = rd.points(vt, sec, "waypoints_ned_m", 1, default=[])
        if course is None and not waypoints:
            raise rd.fail(sec, None, f"{rd.label(sec, None)} needs course_deg or waypoints_ned_m")
        at_end = rd.string(vt, sec, "at_end", "stop")
        if at_end not in AT_END:
            raise rd.fail(sec, "at_end", f"{rd.label(sec, 'at_end')} must be one of {list(AT_END)}, got {at_end!r}")
        if at_end == "loop" and len(waypoints) < 2:
            raise rd.fail(sec, "at_end", f"{rd.label(sec, 'at_end')} = 'loop' needs at least 2 waypoints_ned_m")
        behaviour_name = rd.string(vt, sec, "behaviour", "stand-on")
        if behaviour_name not in BEHAVIOURS:
            raise rd.fail(sec, "behaviour",
                          f"{rd.label(sec, 'behaviour')} must be one of {list(BEHAVIOURS)}, got {behaviour_name!r}")
        behaviour: Behaviour = StandOn()
        if behaviour_name == "give-way":
            behaviour = GiveWay(**{name: rd.number(vt, sec, key, lo=0.0, hi=most, positive=True)
                                   for key, (name, most) in _GIVE_WAY_KEYS.items() if key in vt})
        else:
            for key in _GIVE_WAY_KEYS:
                if key in vt:
                    raise rd.fail(sec, key, f"{rd.label(sec, key)} is for behaviour = 'give-way', "
                                            f"not {behaviour_name!r}")
        ais = vt.get("ais", False)
        if not isinstance(ais, bool):
            raise rd.fail(sec, "ais", f"{rd.label(sec, 'ais')} must be true or false, got {ais!r}")
        mmsi = vt.get("mmsi", 0)
        if isinstance(mmsi, bool) or not isinstance(mmsi, int) or not 0 <= mmsi <= 999_999_999:
            raise rd.fail(sec, "mmsi", f"{rd.label(sec, 'mmsi')} must be an integer of at most 9 digits, got {mmsi!r}")
        if ais and mmsi == 0:
            raise rd.fail(sec, "mmsi" if "mmsi" in vt else None,
                          f"{rd.label(sec, 'mmsi')} is needed (1..999999999) with ais = true")
        if ais and mmsi in mmsis:
            raise rd.fail(sec, "mmsi", f"{rd.label(sec, 'mmsi')} {mmsi} is used by another vessel")
        mmsis.add(mmsi)
        callsign = rd.string(vt, sec, "callsign", "")
        for key, text, most in (("name", name, 20), ("callsign", callsign, 7)):
            if len(text) > most or not text.isascii():
                raise rd.fail(sec, key, f"{rd.label(sec, key)} must be at most {most} ASCII characters, got {text!r}")
        period = _optional(rd, vt, sec, "ais_period_s", 0.0, 360.0, positive=True)
        try:
            vessels.append(Vessel(name=name, length_m=length, beam_m=beam, start_ned_m=start, speed_m_s=speed,
                                  course_deg=course, waypoints_ned_m=waypoints, at_end=at_end, ais=ais, mmsi=mmsi,
                                  callsign=callsign, ais_period_s=period, height_m=height, behaviour=behaviour))
        except WorldError as exc:  # pragma: no cover - every value was checked above
            raise rd.fail(sec, None, str(exc)) from None
    return tuple(vessels)


def _geodetic_to_ned(lat_deg: float, lon_deg: float, home_lat_deg: float, home_lon_deg: float) -> tuple[float, float]:
    """(lat, lon) -> local NED about home, m: the inverse of the simulation's flat-earth
    ``Simulation.ned_to_geodetic`` (ArduPilot's ``Location::get_distance_NE``)."""
    north = math.radians(lat_deg - home_lat_deg) * EARTH_RADIUS_M
    east = math.radians(lon_deg - home_lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(home_lat_deg))
    return (north, east)


def _optional(
    rd: _Reader,
    data: dict[str, Any],
    section: Section,
    key: str,
    lo: float | None,
    hi: float | None,
    positive: bool = False,
) -> float | None:
    """An optional number: None when absent, else validated as :meth:`_Reader.number`."""
    if key not in data:
        return None
    return rd.number(data, section, key, lo=lo, hi=hi, positive=positive)


def load_scenario(name_or_path: str) -> Scenario:
    """Load and validate a scenario.

    Parameters
    ----------
    name_or_path : str
        A bare name (``"kaboat"``) loads ``sitl/scenarios/kaboat.toml``; anything with a
        path separator or a ``.toml`` suffix is read as a path.

    Returns
    -------
    Scenario
        The validated scenario.

    Raises
    ------
    ScenarioError
        If the file is missing or unreadable, is not valid TOML, has unknown or missing
        keys, a value of the wrong type or out of range, or the boat starts in collision.
        The message names the file, the line where it can be found and the reason.
    """
    text_arg = str(name_or_path)
    is_path = "/" in text_arg or "\\" in text_arg or text_arg.endswith(".toml")
    if is_path:
        path = Path(text_arg)
    else:
        if not _NAME_RE.match(text_arg):
            raise ScenarioError(text_arg, None, f"not a scenario name: {text_arg!r}")
        path = scenario_dir() / f"{text_arg}.toml"
        if not path.is_file():
            raise ScenarioError(
                str(path), None, f"no scenario named {text_arg!r}; shipped: {list_scenarios()}"
            )
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(str(path), None, f"cannot read the file: {exc}") from None
    return _parse_scenario(str(path), text, path.stem)

