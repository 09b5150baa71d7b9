"""Other vessels: hulls that move through the world, seen by the LiDAR, some carrying AIS.

Frames as in :mod:`sitl.geometry` (local NED about home, m; courses clockwise from north).

A :class:`Vessel` is a hull rectangle (``length_m`` × ``beam_m``, its reference point at
the middle) that starts at ``start_ned_m`` and goes at ``speed_m_s``, either on a fixed
``course_deg`` or along ``waypoints_ned_m`` (then it steers for each waypoint in turn and,
after the last, ``at_end``: ``"stop"`` there or ``"loop"`` back to the first waypoint).
Its heading is its course over ground (no drift or leeway).

Its conduct is a :class:`Behaviour`: ``advance(vessel, state, t_s, dt_s, own_ship)``
returns its state at ``t_s + dt_s``.  The only one here is :class:`StandOn` (the
stand-on vessel of COLREGs rule 17: keep course and speed, here the planned route), whose
state is a closed-form function of time, :func:`route_state_at`.  A behaviour that reacts
to the boat (a give-way vessel) gets the boat's own state as ``own_ship``.

Everything here is pure: time comes in as an argument.  :func:`hull_polygon` gives a
vessel's footprint as a :class:`sitl.geometry.Polygon` for the ray caster and the
clearance, placed so that at ``t_s`` it is where the vessel is;
:func:`ais_interval_s` is how often a class A transponder reports (ITU-R M.1371-5,
Table 1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

from sitl.geometry import Polygon, World, WorldError, _finite, _point, _positive, hull_corners_ned_m

__all__ = [
    "AT_END",
    "AisReport",
    "Behaviour",
    "OwnShip",
    "StandOn",
    "Vessel",
    "VesselState",
    "ais_interval_s",
    "ais_report",
    "constant_velocity_world",
    "hull_polygon",
    "route_state_at",
]

AT_END = ("stop", "loop")
MMSI_MAX = 999_999_999
#: Below this speed a vessel counts as not moving (AIS: at anchor or moored, 3 min reports).
AIS_MOVING_M_S = 0.05
KNOT_M_S = 1852.0 / 3600.0


@dataclass(frozen=True, slots=True)
class VesselState:
    """Where a vessel is at ``t_s``: reference point (m, local NED), course over ground
    (deg clockwise from north, [0, 360)), speed over ground (m/s)."""

    t_s: float
    north_m: float
    east_m: float
    course_deg: float
    speed_m_s: float

    @property
    def vel_north_m_s(self) -> float:
        return self.speed_m_s * math.cos(math.radians(self.course_deg))

    @property
    def vel_east_m_s(self) -> float:
        return self.speed_m_s * math.sin(math.radians(self.course_deg))


@dataclass(frozen=True, slots=True)
class OwnShip:
    """The simulated boat as another vessel's behaviour may see it (m, deg, m/s)."""

    north_m: float
    east_m: float
    course_deg: float
    speed_m_s: float


class Behaviour(Protocol):
    """A vessel's conduct: its state one step on."""

    def advance(self, vessel: Vessel, state: VesselState, t_s: float, dt_s: float,
                own_ship: OwnShip | None) -> VesselState:  # pragma: no cover - protocol
        ...


@dataclass(frozen=True, slots=True)
class StandOn:
    """Keep course and speed (the planned route), whatever the boat does."""

    def advance(self, vessel: Vessel, state: VesselState, t_s: float, dt_s: float,
                own_ship: OwnShip | None) -> VesselState:
        return route_state_at(vessel, t_s + dt_s)


@dataclass(frozen=True, slots=True)
class Vessel:
    """Another vessel (module docstring).

    Parameters
    ----------
    name : str
        Name for people and for AIS (at most 20 characters).
    length_m, beam_m : float
        Hull rectangle, m (> 0).
    start_ned_m : (float, float)
        Reference point at ``t = 0``, local NED, m.
    speed_m_s : float
        Speed over ground, m/s (>= 0).
    course_deg : float or None
        Course over ground, deg clockwise from north; needed without waypoints, and then
        also the heading at rest.  With waypoints, the course is toward the next one.
    waypoints_ned_m : tuple of (float, float)
        Route, local NED, m; empty for a straight course.
    at_end : str
        After the last waypoint: ``"stop"`` (stay there) or ``"loop"`` (go on to the first).
    ais : bool
        Whether it carries an AIS transponder (the SITL's flight controller sends its
        reports as AIS_VESSEL).
    mmsi : int
        Its Maritime Mobile Service Identity (9 digits; 0 without AIS).
    callsign : str
        At most 7 characters ('' : none).
    ais_period_s : float or None
        Seconds between position reports; None: the class A rate for its speed
        (:func:`ais_interval_s`).
    height_m : float
        Height of the hull above the water, m (the LiDAR sees it when it reaches the scan plane).
    behaviour : Behaviour
        Its conduct, :class:`StandOn` by default.
    """

    name: str
    length_m: float
    beam_m: float
    start_ned_m: tuple[float, float]
    speed_m_s: float
    course_deg: float | None = None
    waypoints_ned_m: tuple[tuple[float, float], ...] = ()
    at_end: str = "stop"
    ais: bool = False
    mmsi: int = 0
    callsign: str = ""
    ais_period_s: float | None = None
    height_m: float = 1.0
    behaviour: Behaviour = field(default_factory=StandOn)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or len(self.name) > 20:
            raise WorldError(f"name must be a string of at most 20 characters, got {self.name!r}")
        if not isinstance(self.callsign, str) or len(self.callsign) > 7:
            raise WorldError(f"callsign must be a string of at most 7 characters, got {self.callsign!r}")
        for text in (self.name, self.callsign):
            if not text.isascii():
                raise WorldError(f"AIS text must be ASCII, got {text!r}")
        object.__setattr__(self, "length_m", _positive("length_m", self.length_m))
        object.__setattr__(self, "beam_m", _positive("beam_m", self.beam_m))
        object.__setattr__(self, "height_m", _positive("height_m", self.height_m))
        object.__setattr__(self, "start_ned_m", _point("start_ned_m", self.start_ned_m))
        speed = _finite("speed_m_s", self.speed_m_s)
        if speed < 0.0:
            raise WorldError(f"speed_m_s must be >= 0, got {self.speed_m_s!r}")
        object.__setattr__(self, "speed_m_s", speed)
        wps = tuple(_point("waypoints_ned_m", p) for p in self.waypoints_ned_m)
        object.__setattr__(self, "waypoints_ned_m", wps)
        if self.course_deg is None:
            if not wps:
                raise WorldError("a vessel without waypoints needs course_deg")
        else:
            object.__setattr__(self, "course_deg", _finite("course_deg", self.course_deg) % 360.0)
        if self.at_end not in AT_END:
            raise WorldError(f"at_end must be one of {AT_END}, got {self.at_end!r}")
        if self.at_end == "loop" and len(wps) < 2:
            raise WorldError(f"at_end = 'loop' needs at least 2 waypoints, got {len(wps)}")
        if not isinstance(self.ais, bool):
            raise WorldError(f"ais must be true or false, got {self.ais!r}")
        if isinstance(self.mmsi, bool) or not isinstance(self.mmsi, int) or not 0 <= self.mmsi <= MMSI_MAX:
            raise WorldError(f"mmsi must be an integer in 0..{MMSI_MAX}, got {self.mmsi!r}")
        if self.ais and self.mmsi == 0:
            raise WorldError("a vessel with ais = true needs its mmsi (1..999999999)")
        if self.ais_period_s is not None:
            p = _positive("ais_period_s", self.ais_period_s)
            if p > 360.0:
                raise WorldError(f"ais_period_s must be <= 360, got {self.ais_period_s!r}")
            object.__setattr__(self, "ais_period_s", p)

    def initial_state(self) -> VesselState:
        return route_state_at(self, 0.0)


def _course_deg(a: tuple[float, float], b: tuple[float, float]) -> float:
    return math.degrees(math.atan2(b[1] - a[1], b[0] - a[0])) % 360.0


def route_state_at(vessel: Vessel, t_s: float) -> VesselState:
    """The vessel's state at ``t_s`` on its route at constant speed (from ``t = 0``).

    Without waypoints: a straight line on ``course_deg``.  With waypoints: the polyline
    start → waypoint 1 → … at ``speed_m_s``; after the last waypoint it stops there
    (speed 0, the course of the last leg) or, with ``at_end = "loop"``, goes on from the
    last waypoint to waypoint 1, 2, … again.  Legs of zero length are skipped.
    """
    t = _finite("t_s", t_s)
    n0, e0 = vessel.start_ned_m
    v = vessel.speed_m_s
    if not vessel.waypoints_ned_m:
        c = vessel.course_deg if vessel.course_deg is not None else 0.0
        rad = math.radians(c)
        d = v * t
        return VesselState(t, n0 + d * math.cos(rad), e0 + d * math.sin(rad), c, v)
    wps = vessel.waypoints_ned_m
    first = [(vessel.start_ned_m, wps[0])] + list(zip(wps[:-1], wps[1:], strict=True))
    legs = [(a, b, math.dist(a, b)) for a, b in first if math.dist(a, b) > 0.0]
    loop: list[tuple[tuple[float, float], tuple[float, float], float]] = []
    if vessel.at_end == "loop":
        cycle = [(wps[-1], wps[0]), *zip(wps[:-1], wps[1:], strict=True)]  # from the last waypoint on
        loop = [(a, b, math.dist(a, b)) for a, b in cycle if math.dist(a, b) > 0.0]
    if not legs and not loop:  # every waypoint at the start: it stays
        c = vessel.course_deg if vessel.course_deg is not None else 0.0
        return VesselState(t, n0, e0, c, 0.0)
    s = max(0.0, v * t)
    for a, b, length in legs:
        if s <= length:
            return _on_leg(t, a, b, length, s, v)
        s -= length
    if loop:
        total = sum(length for _, _, length in loop)
        s = math.fmod(s, total)
        for a, b, length in loop:
            if s <= length:
                return _on_leg(t, a, b, length, s, v)
            s -= length
        a, b, length = loop[-1]
        return _on_leg(t, a, b, length, length, v)
    a, b, _ = legs[-1]
    return VesselState(t, b[0], b[1], _course_deg(a, b), 0.0)


def _on_leg(t: float, a: tuple[float, float], b: tuple[float, float], length: float, s: float,
            v: float) -> VesselState:
    f = s / length
    return VesselState(t, a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), _course_deg(a, b), v)


def hull_polygon(vessel: Vessel, state: VesselState) -> Polygon:
    """The vessel's hull rectangle as a moving prism, at ``state``'s place at ``state.t_s``.

    The polygon's velocity is the vessel's; its vertices at ``t = 0`` are put back along
    it so that :meth:`sitl.geometry.Polygon.vertices_at` of ``state.t_s`` is the hull
    where the vessel is.
    """
    corners = hull_corners_ned_m(state.north_m, state.east_m, math.radians(state.course_deg),
                                 vessel.length_m, vessel.beam_m)
    vn, ve = state.vel_north_m_s, state.vel_east_m_s
    t = state.t_s
    return Polygon(
        vertices_ned_m=tuple((float(n - vn * t), float(e - ve * t)) for n, e in corners),
        velocity_ned_m_s=(vn, ve),
        height_m=vessel.height_m,
    )


def keeps_one_course(vessel: Vessel) -> bool:
    """Whether the vessel goes on one course at one speed from ``t = 0`` for ever (a stand-on
    vessel without waypoints): its hull is then a prism at constant velocity."""
    return isinstance(vessel.behaviour, StandOn) and not vessel.waypoints_ned_m


def constant_velocity_world(world: World, vessels: tuple[Vessel, ...]) -> World | None:
    """``world`` with every vessel's hull as a prism moving at constant velocity from ``t = 0``
    (:meth:`sitl.geometry.Polygon.vertices_at` is then exact at every time), when every
    vessel keeps one course (:func:`keeps_one_course`); None when one does not (it turns at
    a waypoint, or its behaviour may change its course): the world must then be rebuilt as
    it moves.  Without vessels, ``world`` itself."""
    if not vessels:
        return world
    if not all(keeps_one_course(v) for v in vessels):
        return None
    hulls = tuple(hull_polygon(v, route_state_at(v, 0.0)) for v in vessels)
    return World(walls=world.walls, circles=world.circles, polygons=world.polygons + hulls)


def ais_interval_s(speed_m_s: float, turning: bool = False) -> float:
    """Seconds between a class A transponder's position reports (ITU-R M.1371-5, Table 1).

    At anchor or moored and not moving: 180 s; 0-14 knots: 10 s (3⅓ s when changing
    course); 14-23 knots: 6 s (2 s when changing course); faster: 2 s.
    """
    v = _finite("speed_m_s", speed_m_s)
    if v < AIS_MOVING_M_S:
        return 180.0
    knots = v / KNOT_M_S
    if knots <= 14.0:
        return 10.0 / 3.0 if turning else 10.0
    if knots <= 23.0:
        return 2.0 if turning else 6.0
    return 2.0


# --------------------------------------------------------------------------------------
# AIS position reports, as the flight controller forwards them (AIS_VESSEL, id 301)
# --------------------------------------------------------------------------------------

# MAVLink AIS_FLAGS and the enums used (common.xml; the same numbers as pymavlink's
# generated dialect, which sitl.mavlink_server uses to send the message).
AIS_FLAGS_POSITION_ACCURACY = 1
AIS_FLAGS_VALID_COG = 2
AIS_FLAGS_VALID_VELOCITY = 4
AIS_FLAGS_VALID_DIMENSIONS = 64
AIS_FLAGS_VALID_CALLSIGN = 2048
AIS_FLAGS_VALID_NAME = 4096
AIS_NAV_STATUS_UNDER_WAY = 0
AIS_TYPE_PLEASURE = 37
AIS_TURN_RATE_UNKNOWN = -128  # AIS "not available": no AIS_FLAGS_VALID_TURN_RATE


@dataclass(frozen=True, slots=True)
class AisReport:
    """One AIS_VESSEL message's fields, as integers on the wire (units as in common.xml).

    ``lat``/``lon`` degE7, ``COG``/``heading`` cdeg in [0, 36000), ``velocity`` cm/s,
    dimensions m from the reference point (the hull's middle) to bow, stern, port and
    starboard, ``tslc`` s since the last communication, ``flags`` AIS_FLAGS.
    """

    MMSI: int
    lat: int
    lon: int
    COG: int
    heading: int
    velocity: int
    turn_rate: int
    navigational_status: int
    type: int  # noqa: A003 - the message's field name
    dimension_bow: int
    dimension_stern: int
    dimension_port: int
    dimension_starboard: int
    callsign: str
    name: str
    tslc: int
    flags: int


def _half_m(x_m: float) -> int:
    """Half a hull dimension in whole metres, rounded half up, at least 1 (AIS: 0 = unknown)."""
    return max(1, math.floor(0.5 * x_m + 0.5))


def ais_report(vessel: Vessel, state: VesselState, lat_deg: float, lon_deg: float) -> AisReport:
    """The AIS_VESSEL fields of a vessel at ``state``, its reference point at (lat, lon).

    COG and heading are the course over ground (the SITL's vessels have no leeway), in
    centidegrees; SOG in cm/s (ArduPilot's AP_AIS copies the AIS field, in tenths of a
    knot, into this cm/s field: the SITL sends the unit the message defines).  The
    position is accurate (a GPS better than 10 m), the turn rate not given.
    """
    cdeg = math.floor(state.course_deg * 100.0 + 0.5) % 36000
    flags = (AIS_FLAGS_POSITION_ACCURACY | AIS_FLAGS_VALID_COG | AIS_FLAGS_VALID_VELOCITY
             | AIS_FLAGS_VALID_DIMENSIONS)
    if vessel.callsign:
        flags |= AIS_FLAGS_VALID_CALLSIGN
    if vessel.name:
        flags |= AIS_FLAGS_VALID_NAME
    half_len, half_beam = _half_m(vessel.length_m), min(_half_m(vessel.beam_m), 63)
    return AisReport(
        MMSI=vessel.mmsi,
        lat=math.floor(lat_deg * 1e7 + 0.5),
        lon=math.floor(lon_deg * 1e7 + 0.5),
        COG=cdeg,
        heading=cdeg,
        velocity=min(math.floor(state.speed_m_s * 100.0 + 0.5), 65534),
        turn_rate=AIS_TURN_RATE_UNKNOWN,
        navigational_status=AIS_NAV_STATUS_UNDER_WAY,
        type=AIS_TYPE_PLEASURE,
        dimension_bow=min(half_len, 511),
        dimension_stern=min(half_len, 511),
        dimension_port=half_beam,
        dimension_starboard=half_beam,
        callsign=vessel.callsign,
        name=vessel.name,
        tslc=0,
        flags=flags,
    )
