"""Other vessels: hulls that move through the world, seen by the LiDAR, some carrying AIS.

Frames as in :mod:`sitl.geometry` (local NED about home, m; courses clockwise from north).

A :class:`Vessel` is a hull rectangle (``length_m`` × ``beam_m``, its reference point at
the middle) that starts at ``start_ned_m`` and goes at ``speed_m_s``, either on a fixed
``course_deg`` or along ``waypoints_ned_m`` (then it steers for each waypoint in turn and,
after the last, ``at_end``: ``"stop"`` there or ``"loop"`` back to the first waypoint).
Its heading is its course over ground (no drift or leeway).

Its conduct is a :class:`Behaviour`: ``advance(vessel, state, t_s, dt_s, own_ship)``
returns its state at ``t_s + dt_s``, given the boat's own position, course and speed
(``own_ship``, None when there is no boat).  Two are here:

- :class:`StandOn` (the stand-on vessel of COLREGs Rule 17: keep course and speed, here
  the planned route), whose state is a closed-form function of time, :func:`route_state_at`;
- :class:`GiveWay`, a vessel that follows the rules of the road toward the boat.  Each step
  it judges the encounter as the companion does, with the companion's own
  :func:`companion.planning.colregs.cpa_tcpa` and
  :func:`~companion.planning.colregs.encounter_role` (the vessel as "own", the boat as the
  target; the sectors are MOOS-IvP's, ``ColregsParams``).  On a risk of collision -- a CPA
  under ``cpa_m`` within ``horizon_s``, the boat nearer than ``act_range_m`` -- it keeps
  out of the way when the boat meets it head-on (Rule 14), crosses from its starboard side
  (Rule 15) or is overtaken by it (Rule 13): it alters course to starboard by ``turn_deg``
  (Rule 16: early and substantial) at ``turn_rate_deg_s``, at its speed, and holds that
  course until the danger is past (the range opening, and the course back to its route
  running no risk).  Then it steers back at the same rate: for its next waypoint (by
  ``at_end`` after the last) or, without waypoints, on its ``course_deg``.  In any other
  encounter (the boat on its port side, Rule 17; the boat overtaking it) it keeps its
  course and speed; until it first alters, its state is :func:`route_state_at`'s, as a
  stand-on vessel's.  Once it has
  left its route its position is integrated step by step from its state, which carries its
  memory of the encounter (:class:`GiveWayState`): the behaviour itself is an immutable
  value, so vessels never share a state, and the same inputs give the same path.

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

from companion.planning.colregs import ColregsParams, Target, cpa_tcpa, encounter_role
from sitl.geometry import Polygon, World, WorldError, _finite, _point, _positive, hull_corners_ned_m, wrap_pi

__all__ = [
    "AT_END",
    "AisReport",
    "Behaviour",
    "GIVE_WAY_LIMITS",
    "GIVE_WAY_ROLES",
    "GiveWay",
    "GiveWayState",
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


#: The encounter sectors: the companion's own (MOOS-IvP's thresholds, ``ColregsParams``).
_SECTORS = ColregsParams()
#: The roles in which a :class:`GiveWay` vessel keeps out of the boat's way: head-on
#: (Rule 14), the boat crossing from its starboard side (Rule 15), overtaking it (Rule 13).
GIVE_WAY_ROLES = ("head-on", "give-way", "overtaking")
#: The highest value of each :class:`GiveWay` field (each must also be > 0); a scenario
#: file sets them as ``give_way_<field>``.
GIVE_WAY_LIMITS = {"turn_deg": 90.0, "cpa_m": 1000.0, "act_range_m": 2000.0, "horizon_s": 3600.0,
                   "turn_rate_deg_s": 360.0}
#: Off its route, a :class:`GiveWay` vessel has reached a waypoint within this many turning
#: radii (speed / rate of turn): more than one, so that it never circles a waypoint that
#: lies inside its turning circle.
ARRIVAL_TURN_RADII = 1.2


@dataclass(frozen=True, slots=True)
class GiveWayState(VesselState):
    """A :class:`GiveWay` vessel's state and its memory of the encounter.

    ``on_route``: it has never left its planned route (the state is then
    :func:`route_state_at`'s); ``avoiding``: it holds ``steer_deg``, the course it altered
    to; ``next_waypoint``: off the route, the index in ``waypoints_ned_m`` of the waypoint
    it steers for (``len(waypoints_ned_m)``: it has stopped at the end).
    """

    on_route: bool = True
    avoiding: bool = False
    steer_deg: float = 0.0
    next_waypoint: int = 0


@dataclass(frozen=True, slots=True)
class GiveWay:
    """Keep out of the boat's way by the rules of the road (module docstring).

    Parameters
    ----------
    turn_deg : float
        The alteration to starboard, deg, in (0, 90] (Rule 16: early and substantial).
    cpa_m : float
        Risk of collision: the CPA with the boat (centre to centre) under this, m (> 0, <= 1000), ...
    act_range_m : float
        ... the boat nearer than this, m (> 0, <= 2000), ...
    horizon_s : float
        ... and the CPA within this time, s (> 0, <= 3600).
    turn_rate_deg_s : float
        How fast it turns, deg/s (> 0, <= 360).
    """

    turn_deg: float = 40.0
    cpa_m: float = 6.0
    act_range_m: float = 30.0
    horizon_s: float = 60.0
    turn_rate_deg_s: float = 10.0

    def __post_init__(self) -> None:
        for name, most in GIVE_WAY_LIMITS.items():
            v = _positive(name, getattr(self, name))
            if v > most:
                raise WorldError(f"{name} must be in (0, {most:g}], got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)

    def advance(self, vessel: Vessel, state: VesselState, t_s: float, dt_s: float,
                own_ship: OwnShip | None) -> VesselState:
        if isinstance(state, GiveWayState):
            on_route, avoiding, steer, k = state.on_route, state.avoiding, state.steer_deg, state.next_waypoint
        else:  # the initial state: on the route
            on_route, avoiding, steer, k = True, False, state.course_deg, 0
        speed = vessel.speed_m_s
        home: float | None = None  # the course back to the route (None: stopped at its end)
        if not on_route:
            k, home = self._homing(vessel, state, k, dt_s)
        if avoiding:
            avoiding = not self._danger_past(state, home, speed, own_ship)
        elif own_ship is not None and state.speed_m_s > 0.0:
            if self._role_at_risk(state, state.course_deg, state.speed_m_s, own_ship) in GIVE_WAY_ROLES:
                avoiding, steer = True, (state.course_deg + self.turn_deg) % 360.0
                if on_route:
                    on_route, k = False, _route_at(vessel, t_s)[1]
        t1 = t_s + dt_s
        if on_route:
            s = route_state_at(vessel, t1)
            return GiveWayState(s.t_s, s.north_m, s.east_m, s.course_deg, s.speed_m_s, steer_deg=s.course_deg)
        if not avoiding:
            if home is None:  # stopped at the end of its route
                return GiveWayState(t1, state.north_m, state.east_m, state.course_deg, 0.0, on_route=False,
                                    steer_deg=state.course_deg, next_waypoint=k)
            steer = home
        c0 = state.course_deg
        turn_deg, c1 = _turn_toward_deg(c0, steer, self.turn_rate_deg_s * dt_s)
        mid = math.radians(c0 + 0.5 * turn_deg)  # along the chord of the step's arc
        d = speed * dt_s
        return GiveWayState(t1, state.north_m + d * math.cos(mid), state.east_m + d * math.sin(mid), c1, speed,
                            on_route=False, avoiding=avoiding, steer_deg=steer, next_waypoint=k)

    def _danger_past(self, state: VesselState, home_deg: float | None, speed_m_s: float,
                     own_ship: OwnShip | None) -> bool:
        """Whether an avoiding vessel at ``state`` may steer home: no boat, or the range
        opening (TCPA <= 0) and the course home, ``home_deg`` at ``speed_m_s`` (None: it
        stops, at the end of its route), running no risk of collision."""
        if own_ship is None:
            return True
        if self._closest_approach(state, state.course_deg, state.speed_m_s, own_ship)[1] > 0.0:
            return False
        return home_deg is None or self._role_at_risk(state, home_deg, speed_m_s, own_ship) is None

    @staticmethod
    def _closest_approach(state: VesselState, course_deg: float, speed_m_s: float,
                  own_ship: OwnShip) -> tuple[float, float, float, float, float]:
        """(CPA m, TCPA s, range m, boat's north and east velocity m/s) of the boat, the
        vessel at ``state``'s place on ``course_deg`` at ``speed_m_s``
        (:func:`companion.planning.colregs.cpa_tcpa`)."""
        rad, own_rad = math.radians(course_deg), math.radians(own_ship.course_deg)
        bn, be = own_ship.speed_m_s * math.cos(own_rad), own_ship.speed_m_s * math.sin(own_rad)
        pn, pe = own_ship.north_m - state.north_m, own_ship.east_m - state.east_m
        cpa, tcpa = cpa_tcpa(pn, pe, bn - speed_m_s * math.cos(rad), be - speed_m_s * math.sin(rad))
        return cpa, tcpa, math.hypot(pn, pe), bn, be

    def _role_at_risk(self, state: VesselState, course_deg: float, speed_m_s: float, own_ship: OwnShip) -> str | None:
        """The encounter's role (:func:`companion.planning.colregs.encounter_role`, the
        vessel as "own" and the boat as the target) when the vessel at ``state``'s place on
        ``course_deg`` at ``speed_m_s`` runs a risk of collision with the boat; else None."""
        cpa, tcpa, range_m, bn, be = self._closest_approach(state, course_deg, speed_m_s, own_ship)
        if not (0.0 < tcpa <= self.horizon_s and cpa < self.cpa_m and range_m < self.act_range_m):
            return None
        boat = Target(own_ship.north_m, own_ship.east_m, bn, be, 0.0, 0.0, "boat")
        return encounter_role(state.north_m, state.east_m, course_deg, boat, _SECTORS)

    def _homing(self, vessel: Vessel, state: VesselState, k: int, dt_s: float) -> tuple[int, float | None]:
        """(next waypoint, course) back to the route from ``state``: its ``course_deg``
        without waypoints, else toward waypoint ``k`` once the waypoints reached are passed
        (by ``at_end`` after the last); the course None when it has stopped at the end.

        A waypoint is reached within the step's run, or abeam or abaft within
        :data:`ARRIVAL_TURN_RADII` turning radii (inside the turning circle it would be
        circled for ever).
        """
        wps = vessel.waypoints_ned_m
        if not wps:
            return k, vessel.course_deg
        v = vessel.speed_m_s
        reach = ARRIVAL_TURN_RADII * v / math.radians(self.turn_rate_deg_s)
        for _ in range(len(wps)):
            if k >= len(wps):
                break
            n, e = wps[k]
            d = math.hypot(n - state.north_m, e - state.east_m)
            bearing = math.degrees(math.atan2(e - state.east_m, n - state.north_m)) % 360.0
            off_bow = abs(math.degrees(wrap_pi(math.radians(bearing - state.course_deg))))
            if d > v * dt_s and (d > reach or off_bow < 90.0):
                return k, bearing
            k = 0 if (k + 1 == len(wps) and vessel.at_end == "loop") else k + 1
        return len(wps), None  # past the last waypoint (or a loop all reached at once): it stops


def _turn_toward_deg(course_deg: float, target_deg: float, most_deg: float) -> tuple[float, float]:
    """(turn deg, clockwise positive; new course deg in [0, 360)) from ``course_deg`` toward
    ``target_deg`` the shorter way, at most ``most_deg``."""
    err = math.degrees(wrap_pi(math.radians(target_deg - course_deg)))
    if abs(err) <= most_deg:
        return err, target_deg % 360.0
    turn = math.copysign(most_deg, err)
    return turn, (course_deg + turn) % 360.0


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
    return _route_at(vessel, t_s)[0]


def _route_at(vessel: Vessel, t_s: float) -> tuple[VesselState, int]:
    """:func:`route_state_at` and the index in ``waypoints_ned_m`` of the waypoint it steers
    for then (``len(waypoints_ned_m)`` once stopped at the end; 0 without waypoints)."""
    t = _finite("t_s", t_s)
    n0, e0 = vessel.start_ned_m
    v = vessel.speed_m_s
    if not vessel.waypoints_ned_m:
        c = vessel.course_deg if vessel.course_deg is not None else 0.0
        rad = math.radians(c)
        d = v * t
        return VesselState(t, n0 + d * math.cos(rad), e0 + d * math.sin(rad), c, v), 0
    wps = vessel.waypoints_ned_m
    ends = range(len(wps))
    first = [(wps[k - 1] if k else vessel.start_ned_m, wps[k], k) for k in ends]
    legs = [(a, b, math.dist(a, b), k) for a, b, k in first if math.dist(a, b) > 0.0]
    loop: list[tuple[tuple[float, float], tuple[float, float], float, int]] = []
    if vessel.at_end == "loop":
        cycle = [(wps[k - 1], wps[k], k) for k in ends]  # from the last waypoint on (wps[-1] -> wps[0] first)
        loop = [(a, b, math.dist(a, b), k) for a, b, k in cycle if math.dist(a, b) > 0.0]
    if not legs and not loop:  # every waypoint at the start: it stays
        c = vessel.course_deg if vessel.course_deg is not None else 0.0
        return VesselState(t, n0, e0, c, 0.0), len(wps)
    s = max(0.0, v * t)
    for a, b, length, k in legs:
        if s <= length:
            return _on_leg(t, a, b, length, s, v), k
        s -= length
    if loop:
        total = sum(length for _, _, length, _ in loop)
        s = math.fmod(s, total)
        for a, b, length, k in loop:
            if s <= length:
                return _on_leg(t, a, b, length, s, v), k
            s -= length
        a, b, length, k = loop[-1]
        return _on_leg(t, a, b, length, length, v), k
    a, b, _, _ = legs[-1]
    return VesselState(t, b[0], b[1], _course_deg(a, b), 0.0), len(wps)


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
    vessel without waypoints; never one that reacts to the boat, such as :class:`GiveWay`):
    its hull is then a prism at constant velocity."""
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
