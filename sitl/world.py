"""The simulated boat's surroundings: walls, obstacles, scenarios, ray casting, collisions.

Frames: local NED about the scenario's home, x north and y east in metres; headings
clockwise from north in radians.  LiDAR beam angles run **counter-clockwise** from the bow,
as the paper's beam index does (section 2.2); a beam at ``a`` rad CCW from the bow points
along the bearing ``heading - a`` (clockwise from north).

A :class:`World` holds three kinds of things:

- **walls**: polylines, infinitely tall (no beam passes over them), e.g. a tank's sides;
- **circles**: vertical cylinders (buoys) of a given height above the water;
- **polygons**: vertical prisms of a given height (boxes, pontoons, hulls).

Circles and polygons move in a straight line at constant velocity from ``t = 0``: their
position at ``t_s`` is the initial one plus ``velocity * t_s``.

:func:`raycast` casts a fan of beams from a point, vectorized over the beams and over all
segments and circles at once.  A level scan is plain 2D ray casting (an obstacle is seen
when it is at least as tall as the scan centre, which the defaults ensure).  A tilted scan
plane (roll, pitch) gives each beam an elevation: a beam pointing below the horizon meets
the water at the slant range ``mount_height / sin(depression)``, and a beam that is higher
than an obstacle's top where it reaches the obstacle passes over it (a beam falling onto
the top of a low obstacle hits the top face).  :func:`raycast_scan` casts a LiDAR's uniform
revolution and gives :func:`raycast_detailed`'s numbers bit for bit; for a level scan it
tests each wall segment, edge and buoy only against the beams of its angular window.

:func:`hull_clearance_m` gives the exact distance between the hull rectangle and the
nearest wall or obstacle, and a value <= 0 when they touch or overlap;
:func:`hull_clearance_fast_m` is the same in plain floats, and
:class:`HullClearanceTracker` keeps a run's smallest clearance and collision count while
evaluating only the steps and obstacles that can change them.  Where the compiled module
:mod:`sitl._world_kernels` is built, the level scan and the tracker run its loops, with
the same results bit for bit.

Scenarios are TOML files in ``sitl/scenarios/`` (format: ``docs/scenarios.md``), loaded and
validated by :func:`load_scenario`; :func:`random_buoy_field` draws random variants of the
KABOAT buoy course following SPEC.md's rules.  File reading in :func:`load_scenario` and
:func:`list_scenarios` is the only I/O here; everything else is pure.
"""

from __future__ import annotations

import functools
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sitl import _world_kernels

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "BuoyFieldSpec",
    "Circle",
    "Polygon",
    "Scenario",
    "ScenarioError",
    "ScenarioGps",
    "World",
    "WorldError",
    "HullClearanceTracker",
    "hull_clearance_fast_m",
    "hull_clearance_m",
    "hull_corners_ned_m",
    "list_scenarios",
    "load_scenario",
    "path_exists",
    "point_clearance_m",
    "random_buoy_field",
    "raycast",
    "raycast_detailed",
    "raycast_scan",
    "scan_beam_angles_ccw_rad",
    "scenario_dir",
]

Point = tuple[float, float]


class WorldError(ValueError):
    """A geometry value or a ray-casting/collision argument is invalid."""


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


# --------------------------------------------------------------------------------------
# Value types
# --------------------------------------------------------------------------------------


def _finite(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise WorldError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise WorldError(f"{name} must be finite, got {value!r}")
    return v


def _point(name: str, value: Any) -> Point:
    try:
        n, e = value
    except (TypeError, ValueError):
        raise WorldError(f"{name} must be a (north, east) pair, got {value!r}") from None
    return (_finite(name, n), _finite(name, e))


def _positive(name: str, value: float) -> float:
    v = _finite(name, value)
    if v <= 0.0:
        raise WorldError(f"{name} must be > 0, got {value!r}")
    return v


def _shoelace_area(vertices: np.ndarray) -> float:
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


@dataclass(frozen=True, slots=True)
class Circle:
    """A vertical cylinder (a buoy).

    Parameters
    ----------
    center_ned_m : tuple of float
        Centre at ``t = 0`` in local NED (north, east), m.
    radius_m : float
        Radius, m (> 0).
    velocity_ned_m_s : tuple of float
        Constant velocity over ground (north, east), m/s.
    height_m : float
        Height above the water, m (> 0).
    """

    center_ned_m: tuple[float, float]
    radius_m: float
    velocity_ned_m_s: tuple[float, float] = (0.0, 0.0)
    height_m: float = 0.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_ned_m", _point("center_ned_m", self.center_ned_m))
        object.__setattr__(self, "radius_m", _positive("radius_m", self.radius_m))
        object.__setattr__(
            self, "velocity_ned_m_s", _point("velocity_ned_m_s", self.velocity_ned_m_s)
        )
        object.__setattr__(self, "height_m", _positive("height_m", self.height_m))

    def center_at(self, t_s: float) -> Point:
        """Centre at time ``t_s`` (initial centre plus velocity times ``t_s``), m."""
        return (
            self.center_ned_m[0] + self.velocity_ned_m_s[0] * t_s,
            self.center_ned_m[1] + self.velocity_ned_m_s[1] * t_s,
        )


@dataclass(frozen=True, slots=True)
class Polygon:
    """A vertical prism with a simple polygon as its footprint (a box, a pontoon).

    Parameters
    ----------
    vertices_ned_m : tuple of (float, float)
        At least three footprint vertices at ``t = 0`` in local NED, m, in either order,
        without repeating the first.
    velocity_ned_m_s : tuple of float
        Constant velocity over ground (north, east), m/s.
    height_m : float
        Height above the water, m (> 0).
    """

    vertices_ned_m: tuple[tuple[float, float], ...]
    velocity_ned_m_s: tuple[float, float] = (0.0, 0.0)
    height_m: float = 0.5

    def __post_init__(self) -> None:
        try:
            raw = list(self.vertices_ned_m)
        except TypeError:
            raise WorldError(
                f"vertices_ned_m must be a sequence, got {self.vertices_ned_m!r}"
            ) from None
        vertices = tuple(_point("vertices_ned_m", v) for v in raw)
        if len(vertices) < 3:
            raise WorldError(
                f"a polygon needs at least 3 vertices, got {len(vertices)}: {vertices!r}"
            )
        if abs(_shoelace_area(np.array(vertices))) < 1e-9:
            raise WorldError(f"polygon has zero area: {vertices!r}")
        object.__setattr__(self, "vertices_ned_m", vertices)
        object.__setattr__(
            self, "velocity_ned_m_s", _point("velocity_ned_m_s", self.velocity_ned_m_s)
        )
        object.__setattr__(self, "height_m", _positive("height_m", self.height_m))

    def vertices_at(self, t_s: float) -> np.ndarray:
        """Vertices at time ``t_s``, shape (n, 2), local NED, m."""
        return np.asarray(self.vertices_ned_m) + t_s * np.asarray(self.velocity_ned_m_s)


@dataclass(frozen=True, slots=True)
class World:
    """Everything a beam can hit or a hull can touch.

    Parameters
    ----------
    walls : tuple of polylines
        Each wall is a polyline of at least two (north, east) points, m; walls are
        infinitely tall and do not move.  Close a loop by repeating the first point.
    circles : tuple of Circle
        Buoys.
    polygons : tuple of Polygon
        Prisms.
    """

    walls: tuple[tuple[tuple[float, float], ...], ...] = ()
    circles: tuple[Circle, ...] = ()
    polygons: tuple[Polygon, ...] = ()

    def __post_init__(self) -> None:
        walls = []
        for i, wall in enumerate(self.walls):
            try:
                raw = list(wall)
            except TypeError:
                raise WorldError(f"wall {i} must be a sequence of points, got {wall!r}") from None
            points = tuple(_point(f"wall {i} point", p) for p in raw)
            if len(points) < 2:
                raise WorldError(f"wall {i} needs at least 2 points, got {points!r}")
            for a, b in zip(points[:-1], points[1:], strict=True):
                if a == b:
                    raise WorldError(f"wall {i} repeats the point {a!r} (zero-length segment)")
            walls.append(points)
        object.__setattr__(self, "walls", tuple(walls))
        object.__setattr__(self, "circles", tuple(self.circles))
        object.__setattr__(self, "polygons", tuple(self.polygons))
        for c in self.circles:
            if not isinstance(c, Circle):
                raise WorldError(f"circles must hold Circle values, got {c!r}")
        for p in self.polygons:
            if not isinstance(p, Polygon):
                raise WorldError(f"polygons must hold Polygon values, got {p!r}")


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

    def __post_init__(self) -> None:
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
        wrapped = (math.radians(self.start_heading_deg) + math.pi) % (2.0 * math.pi) - math.pi
        return -math.pi if wrapped >= math.pi else wrapped


# --------------------------------------------------------------------------------------
# Geometry arrays, built once per World
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Geometry:
    seg_a_m: np.ndarray  # (M, 2) segment start at t = 0
    seg_e_m: np.ndarray  # (M, 2) segment vector (end - start)
    seg_vel_m_s: np.ndarray  # (M, 2)
    seg_height_m: np.ndarray  # (M,) inf for walls
    cir_c_m: np.ndarray  # (K, 2)
    cir_r_m: np.ndarray  # (K,)
    cir_vel_m_s: np.ndarray  # (K, 2)
    cir_height_m: np.ndarray  # (K,)
    min_obstacle_height_m: float
    poly_lo_m: np.ndarray  # (P, 2) footprint bounding box at t = 0
    poly_hi_m: np.ndarray  # (P, 2)
    poly_vel_m_s: np.ndarray  # (P, 2)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    a.setflags(write=False)
    return a


@functools.lru_cache(maxsize=64)
def _geometry(world: World) -> _Geometry:
    starts: list[np.ndarray] = []
    vecs: list[np.ndarray] = []
    vels: list[np.ndarray] = []
    heights: list[np.ndarray] = []
    for wall in world.walls:
        p = np.asarray(wall, dtype=float)
        starts.append(p[:-1])
        vecs.append(p[1:] - p[:-1])
        vels.append(np.zeros((len(p) - 1, 2)))
        heights.append(np.full(len(p) - 1, np.inf))
    for poly in world.polygons:
        p = np.asarray(poly.vertices_ned_m, dtype=float)
        starts.append(p)
        vecs.append(np.roll(p, -1, axis=0) - p)
        vels.append(np.tile(np.asarray(poly.velocity_ned_m_s), (len(p), 1)))
        heights.append(np.full(len(p), poly.height_m))
    cat2 = lambda xs: np.concatenate(xs) if xs else np.zeros((0, 2))  # noqa: E731
    cat1 = lambda xs: np.concatenate(xs) if xs else np.zeros(0)  # noqa: E731
    circles = world.circles
    heights_all = [c.height_m for c in circles] + [p.height_m for p in world.polygons]
    return _Geometry(
        seg_a_m=_readonly(cat2(starts)),
        seg_e_m=_readonly(cat2(vecs)),
        seg_vel_m_s=_readonly(cat2(vels)),
        seg_height_m=_readonly(cat1(heights)),
        cir_c_m=_readonly(np.array([c.center_ned_m for c in circles]).reshape(-1, 2)),
        cir_r_m=_readonly(np.array([c.radius_m for c in circles])),
        cir_vel_m_s=_readonly(np.array([c.velocity_ned_m_s for c in circles]).reshape(-1, 2)),
        cir_height_m=_readonly(np.array([c.height_m for c in circles])),
        min_obstacle_height_m=min(heights_all) if heights_all else math.inf,
        poly_lo_m=_readonly(
            np.array([np.min(p.vertices_ned_m, axis=0) for p in world.polygons]).reshape(-1, 2)
        ),
        poly_hi_m=_readonly(
            np.array([np.max(p.vertices_ned_m, axis=0) for p in world.polygons]).reshape(-1, 2)
        ),
        poly_vel_m_s=_readonly(
            np.array([p.velocity_ned_m_s for p in world.polygons]).reshape(-1, 2)
        ),
    )


def _points_in_polygon(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Even-odd test of ``points`` (N, 2) against a polygon (n, 2); loops over edges."""
    inside = np.zeros(len(points), dtype=bool)
    px, py = points[:, 0], points[:, 1]
    n = len(vertices)
    for i in range(n):
        x1, y1 = vertices[i]
        x2, y2 = vertices[(i + 1) % n]
        if y1 == y2:
            continue
        crosses = (y1 > py) != (y2 > py)
        x_at = x1 + (py - y1) * (x2 - x1) / (y2 - y1)
        inside ^= crosses & (px < x_at)
    return inside


# --------------------------------------------------------------------------------------
# Ray casting
# --------------------------------------------------------------------------------------


def raycast_detailed(
    world: World,
    t_s: float,
    origin_ned_m: tuple[float, float],
    heading_rad: float,
    beam_angles_ccw_rad: np.ndarray,
    max_range_m: float,
    roll_rad: float = 0.0,
    pitch_rad: float = 0.0,
    mount_height_m: float = 0.3,
) -> tuple[np.ndarray, np.ndarray]:
    """Like :func:`raycast`, and also say which beams ended on the water surface.

    Returns
    -------
    ranges_m : np.ndarray, shape (N,)
        Slant range from the scan centre to the first surface hit, m; ``inf`` where nothing
        is hit within ``max_range_m``.
    hits_water : np.ndarray of bool, shape (N,)
        True where that first surface is the water.
    """
    t = _finite("t_s", t_s)
    on, oe = _point("origin_ned_m", origin_ned_m)
    psi = _finite("heading_rad", heading_rad)
    roll = _finite("roll_rad", roll_rad)
    pitch = _finite("pitch_rad", pitch_rad)
    if abs(roll) >= 0.5 * math.pi or abs(pitch) >= 0.5 * math.pi:
        raise WorldError(f"roll_rad {roll_rad!r} and pitch_rad {pitch_rad!r} must be within ±pi/2")
    max_range = _positive("max_range_m", max_range_m)
    mount = _positive("mount_height_m", mount_height_m)
    a = np.asarray(beam_angles_ccw_rad, dtype=float)
    if a.ndim != 1:
        raise WorldError(f"beam_angles_ccw_rad must be 1-D, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise WorldError("beam_angles_ccw_rad must be finite")
    geo = _geometry(world)

    # Beam direction: (cos a, -sin a, 0) in FRD (CCW from the bow is toward port), then
    # roll about x and pitch about y into the level frame, then heading about z into NED.
    bx, by = np.cos(a), -np.sin(a)
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    fwd = cp * bx + sp * sr * by
    right = cr * by
    down = -sp * bx + cp * sr * by
    horiz = np.hypot(fwd, right)  # > 0 for |roll|, |pitch| < pi/2
    fwd = fwd / horiz
    right = right / horiz
    sh, ch = math.sin(psi), math.cos(psi)
    dn = ch * fwd - sh * right
    de = sh * fwd + ch * right
    slope = down / horiz  # metres of drop per horizontal metre travelled
    descending = slope > 0.0
    any_descending = bool(np.any(descending))
    low_obstacles = geo.min_obstacle_height_m < mount

    best = np.full(a.shape, np.inf)  # horizontal distance to the first obstacle hit
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if len(geo.seg_a_m):
            w = geo.seg_a_m + t * geo.seg_vel_m_s - (on, oe)  # (M, 2)
            e = geo.seg_e_m
            denom = dn[:, None] * e[:, 1] - de[:, None] * e[:, 0]  # D x E, (N, M)
            w_x_e = w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]  # (M,)
            w_x_d = w[None, :, 0] * de[:, None] - w[None, :, 1] * dn[:, None]  # (N, M)
            s = w_x_e / denom
            u = w_x_d / denom
            ok = (s >= 0.0) & (u >= 0.0) & (u <= 1.0)
            ok &= mount - s * slope[:, None] <= geo.seg_height_m
            best = np.minimum(best, np.where(ok, s, np.inf).min(axis=1))
        if len(geo.cir_r_m):
            w = geo.cir_c_m + t * geo.cir_vel_m_s - (on, oe)  # (K, 2)
            b = dn[:, None] * w[:, 0] + de[:, None] * w[:, 1]  # (N, K)
            c2 = np.einsum("ij,ij->i", w, w) - geo.cir_r_m**2  # (K,)
            disc = b * b - c2
            hit = disc >= 0.0
            s_in = b - np.sqrt(np.where(hit, disc, 0.0))
            ok = hit & (s_in >= 0.0) & (mount - s_in * slope[:, None] <= geo.cir_height_m)
            cand = np.where(ok, s_in, np.inf)
            if any_descending and low_obstacles:
                # A falling beam meets the top face z = height inside the circle.
                s_top = (mount - geo.cir_height_m) / slope[:, None]
                top = (
                    descending[:, None]
                    & (geo.cir_height_m < mount)
                    & (s_top * s_top - 2.0 * s_top * b + c2 <= 0.0)
                )
                cand = np.minimum(cand, np.where(top, s_top, np.inf))
            best = np.minimum(best, cand.min(axis=1))
        if any_descending and low_obstacles:
            for poly in world.polygons:
                if poly.height_m >= mount:
                    continue
                s_top = np.where(descending, (mount - poly.height_m) / slope, np.inf)
                pts = np.column_stack((on + s_top * dn, oe + s_top * de))
                pts[~descending] = 0.0
                inside = descending & _points_in_polygon(pts, poly.vertices_at(t))
                best = np.minimum(best, np.where(inside, s_top, np.inf))
        r_obstacle = best / horiz
        r_water = np.where(down > 0.0, mount / down, np.inf)
    ranges = np.minimum(r_obstacle, r_water)
    hits_water = r_water < r_obstacle
    too_far = ranges > max_range
    ranges[too_far] = np.inf
    hits_water &= ~too_far
    return ranges, hits_water


def raycast(
    world: World,
    t_s: float,
    origin_ned_m: tuple[float, float],
    heading_rad: float,
    beam_angles_ccw_rad: np.ndarray,
    max_range_m: float,
    roll_rad: float = 0.0,
    pitch_rad: float = 0.0,
    mount_height_m: float = 0.3,
) -> np.ndarray:
    """Range from a point to the first wall, obstacle or water surface along each beam.

    Parameters
    ----------
    world : World
        Walls and obstacles.
    t_s : float
        Time, s; moving obstacles are at their initial position plus velocity times ``t_s``.
    origin_ned_m : tuple of float
        Scan centre (north, east) in local NED, m.
    heading_rad : float
        Bow heading, clockwise from north, rad.
    beam_angles_ccw_rad : np.ndarray, shape (N,)
        Beam angles counter-clockwise from the bow, rad.
    max_range_m : float
        Hits farther than this are reported as ``inf``, m.
    roll_rad, pitch_rad : float
        Tilt of the scan plane, rad (starboard down, bow up positive; within ±pi/2).
        Zero for a level scan, which is plain 2D ray casting.
    mount_height_m : float
        Height of the scan centre above the water, m.

    Returns
    -------
    np.ndarray, shape (N,)
        Slant range per beam, m (equal to the horizontal range for a level scan); ``inf``
        where nothing is hit within ``max_range_m``.  A beam below the horizon ends on the
        water at ``mount_height_m / sin(depression)`` unless something is nearer.

    Notes
    -----
    A beam that starts inside a circle or polygon does not see that obstacle.
    """
    ranges, _ = raycast_detailed(
        world,
        t_s,
        origin_ned_m,
        heading_rad,
        beam_angles_ccw_rad,
        max_range_m,
        roll_rad=roll_rad,
        pitch_rad=pitch_rad,
        mount_height_m=mount_height_m,
    )
    return ranges


# --------------------------------------------------------------------------------------
# Ray casting a uniform revolution: a level fast path
# --------------------------------------------------------------------------------------

#: Circles farther than the range limit times this factor plus :data:`_CULL_SLACK_M`
#: are not tested (far above rounding: their hits would be reported as ``inf`` anyway).
_CULL_FACTOR = 1.0 + 1e-9
_CULL_SLACK_M = 1e-9
#: An origin this close to a segment's line or a circle's outline tests every beam
#: against it (its angular window would be ill-conditioned there).
_NEAR_M = 1e-6
#: Beams tested beyond each end of an angular window, besides the beams inside it.
_PAD_BEAMS = 1
#: Revolutions of fewer beams take the general path (a window is then never wider than
#: the revolution).
_MIN_FAST_BEAMS = 16


def scan_beam_angles_ccw_rad(n_beams: int) -> np.ndarray:
    """Angles of a uniform revolution: beam ``i`` at ``i * 360 / n_beams`` degrees CCW, rad.

    The angles :func:`raycast_scan` casts (``np.deg2rad`` of ``i * (360 / n_beams)``
    degrees, as the LiDAR model numbers its beams), as a new array.
    """
    return _level_beams(_beam_count(n_beams)).angles_rad.copy()


def _beam_count(n_beams: int) -> int:
    if isinstance(n_beams, bool) or not isinstance(n_beams, (int, np.integer)):
        raise WorldError(f"n_beams must be an int, got {n_beams!r}")
    if n_beams < 1:
        raise WorldError(f"n_beams must be >= 1, got {n_beams!r}")
    return int(n_beams)


def _float(name: str, value: float) -> float:
    """:func:`_finite`, accepting a finite Python float at once."""
    if type(value) is float and math.isfinite(value):
        return value
    return _finite(name, value)


@dataclass(frozen=True, slots=True)
class _LevelBeams:
    """A uniform revolution's beam directions in a level scan plane (built once per count).

    ``fwd2`` and ``right2`` hold each beam's unit direction along the bow and to
    starboard as :func:`raycast_detailed` computes them for zero roll and pitch, with
    the revolution repeated (index ``i + n`` is beam ``i``), so that a window of beams
    wrapping past the last one is a plain range of indices.
    """

    angles_rad: np.ndarray  # (n,)
    horiz: np.ndarray  # (n,) norm of (cos a, -sin a) as computed, ~1
    fwd2: np.ndarray  # (2n,)
    right2: np.ndarray  # (2n,)
    table: np.ndarray  # (n, 3) fwd, right, horiz, for the compiled path


@functools.lru_cache(maxsize=16)
def _level_beams(n_beams: int) -> _LevelBeams:
    a = np.deg2rad(np.arange(n_beams, dtype=float) * (360.0 / n_beams))
    # raycast_detailed with roll = pitch = 0: fwd = 1 * bx + 0 * by, right = 1 * by.
    bx, by = np.cos(a), -np.sin(a)
    horiz = np.hypot(bx, by)
    return _LevelBeams(_readonly(a), _readonly(horiz), _readonly(np.tile(bx / horiz, 2)),
                       _readonly(np.tile(by / horiz, 2)), _readonly(np.column_stack((bx / horiz, by / horiz, horiz))))


@dataclass(frozen=True, slots=True)
class _ScanArrays:
    """Per-world arrays of the level fast path, beside :class:`_Geometry` (built once).

    Segments (walls and polygon edges, ``M``): ``seg_ends_en_m`` holds their starts and
    then their ends (``2M`` columns), east in row 0 and north in row 1, at ``t = 0``;
    where nothing moves, ``seg_ends_pos_en_m`` / ``seg_ends_neg_en_m`` are the same plus
    ``t * velocity`` for a positive / negative ``t`` (the signs of zeros as the general
    path gets them).  ``seg_rows`` is the template of the per-segment rows a scan fills
    in and repeats to its (beam, segment) pairs: segment vector east, start east, start
    north, segment vector north and ``w x e``.
    Circles (``K``): the centres likewise, as ``(K, 2)`` north-east rows.
    ``seg_table_m`` and ``cir_table_m`` hold the same numbers per element for
    :func:`sitl._world_kernels.level_scan`.
    """

    seg_ends_en_m: np.ndarray  # (2, 2M)
    seg_ends_vel_en_m_s: np.ndarray  # (2, 2M)
    seg_ends_pos_en_m: np.ndarray | None  # (2, 2M)
    seg_ends_neg_en_m: np.ndarray | None
    seg_e_n_m: np.ndarray  # (M,) segment vector, north
    seg_e_e_m: np.ndarray  # (M,) segment vector, east
    seg_near_m2: np.ndarray  # (M,) _NEAR_M * |e|: |w x e| at most this is near the line
    seg_rows: np.ndarray  # (5, 2M)
    seg_height_m: np.ndarray  # (M,), -inf for a zero-length edge (never hit)
    cir_pos_m: np.ndarray | None  # (K, 2) centre + t * velocity, static worlds only
    cir_neg_m: np.ndarray | None
    cir_r2_m2: np.ndarray  # (K,) squared radius, as the general path computes it
    visible: dict[float, tuple[np.ndarray | None, np.ndarray | None]]
    seg_table_m: np.ndarray  # (M, 9) start n, e; end n, e; velocity n, e; vector n, e; seg_near_m2
    cir_table_m: np.ndarray  # (K, 6) centre n, e; velocity n, e; radius; squared radius


_SCAN_ARRAYS: dict[int, tuple[World, _Geometry, _ScanArrays]] = {}
_SCAN_ARRAYS_MAX = 64


def _scan_arrays(world: World) -> tuple[_Geometry, _ScanArrays]:
    """The world's :class:`_Geometry` and :class:`_ScanArrays`, cached by identity.

    Looking a world up by ``id`` (checked with ``is``) skips hashing its every wall and
    obstacle, which costs more than a level scan of a small world.
    """
    entry = _SCAN_ARRAYS.get(id(world))
    if entry is not None and entry[0] is world:
        return entry[1], entry[2]
    geo = _geometry(world)
    m = len(geo.seg_a_m)
    e = geo.seg_e_m
    ends = np.concatenate((geo.seg_a_m, geo.seg_a_m + e))[:, ::-1].T  # (2, 2M) east, north
    vel = np.concatenate((geo.seg_vel_m_s, geo.seg_vel_m_s))[:, ::-1].T
    seg_static = not np.any(vel)
    cir_static = not np.any(geo.cir_vel_m_s)
    rows = np.zeros((5, 2 * m))
    rows[0, :m] = e[:, 1]
    rows[3, :m] = e[:, 0]
    length = np.hypot(e[:, 0], e[:, 1])
    near = _NEAR_M * length
    r2 = geo.cir_r_m**2
    # a zero-length edge (a repeated polygon vertex) is never hit: 0 / 0 in the general path
    arrays = _ScanArrays(
        seg_ends_en_m=_readonly(ends),
        seg_ends_vel_en_m_s=_readonly(vel),
        seg_ends_pos_en_m=_readonly(ends + 1.0 * vel) if seg_static else None,
        seg_ends_neg_en_m=_readonly(ends + -1.0 * vel) if seg_static else None,
        seg_e_n_m=_readonly(e[:, 0]),
        seg_e_e_m=_readonly(e[:, 1]),
        seg_near_m2=_readonly(near),
        seg_rows=_readonly(rows),
        seg_height_m=_readonly(np.where(length > 0.0, geo.seg_height_m, -np.inf)),
        cir_pos_m=_readonly(geo.cir_c_m + 1.0 * geo.cir_vel_m_s) if cir_static else None,
        cir_neg_m=_readonly(geo.cir_c_m + -1.0 * geo.cir_vel_m_s) if cir_static else None,
        cir_r2_m2=_readonly(r2),
        visible={},
        seg_table_m=_readonly(np.column_stack((geo.seg_a_m, geo.seg_a_m + e, geo.seg_vel_m_s, e, near))),
        cir_table_m=_readonly(np.column_stack((geo.cir_c_m, geo.cir_vel_m_s, geo.cir_r_m, r2))),
    )
    if len(_SCAN_ARRAYS) >= _SCAN_ARRAYS_MAX:
        del _SCAN_ARRAYS[next(iter(_SCAN_ARRAYS))]
    _SCAN_ARRAYS[id(world)] = (world, geo, arrays)
    return geo, arrays


def _visible(geo: _Geometry, arr: _ScanArrays, mount: float) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Which segments and circles a level scan at ``mount`` can see: 0/1, None for all.

    A level beam has zero slope, so the general path's height test ``mount - s * slope
    <= height`` is ``mount <= height``.
    """
    vis = arr.visible.get(mount)
    if vis is None:
        if len(arr.visible) >= 8:
            arr.visible.clear()
        seg = arr.seg_height_m >= mount
        cir = geo.cir_height_m >= mount
        vis = (None if seg.all() else seg.astype(np.intp), None if cir.all() else cir.astype(np.intp))
        arr.visible[mount] = vis
    return vis


def raycast_scan(
    world: World,
    t_s: float,
    origin_ned_m: tuple[float, float],
    heading_rad: float,
    n_beams: int,
    max_range_m: float,
    roll_rad: float = 0.0,
    pitch_rad: float = 0.0,
    mount_height_m: float = 0.3,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`raycast_detailed` over a uniform revolution of ``n_beams`` beams.

    Beam ``i`` points ``i * 360 / n_beams`` degrees counter-clockwise from the bow (the
    angles of :func:`scan_beam_angles_ccw_rad`), as a LiDAR revolution does.  The result
    is the one :func:`raycast_detailed` gives for those angles, bit for bit.

    A level scan (zero roll and pitch) of at least 16 beams takes a fast path: each wall
    segment, polygon edge and circle is tested only against the beams of its angular
    window -- between the bearings of a segment's two ends, or within ``asin(radius /
    distance)`` of a circle's centre, padded by a beam on each side -- and circles beyond
    ``max_range_m`` not at all.  Each tested pair is computed with the general path's
    arithmetic, so the nearest hit of each beam is the same number.  Other scans
    (a tilted one can meet the water and the tops of low obstacles) take the general path.

    Returns
    -------
    ranges_m : np.ndarray, shape (n_beams,)
        Slant range per beam, m; ``inf`` where nothing is hit within ``max_range_m``.
    hits_water : np.ndarray of bool, shape (n_beams,)
        True where the beam ended on the water surface (never for a level scan).
    """
    n = _beam_count(n_beams)
    roll = _float("roll_rad", roll_rad)
    pitch = _float("pitch_rad", pitch_rad)
    beams = _level_beams(n)
    if roll != 0.0 or pitch != 0.0 or n < _MIN_FAST_BEAMS:
        return raycast_detailed(world, t_s, origin_ned_m, heading_rad, beams.angles_rad, max_range_m,
                                roll_rad=roll, pitch_rad=pitch, mount_height_m=mount_height_m)
    t = _float("t_s", t_s)
    try:
        on, oe = origin_ned_m
    except (TypeError, ValueError):
        on, oe = _point("origin_ned_m", origin_ned_m)
    on = _float("origin_ned_m", on)
    oe = _float("origin_ned_m", oe)
    psi = _float("heading_rad", heading_rad)
    max_range = _float("max_range_m", max_range_m)
    if max_range <= 0.0:
        _positive("max_range_m", max_range_m)
    mount = _float("mount_height_m", mount_height_m)
    if mount <= 0.0:
        _positive("mount_height_m", mount_height_m)
    geo, arr = _scan_arrays(world)
    seg_vis, cir_vis = _visible(geo, arr, mount)
    if _world_kernels.COMPILED:
        k = n / (2.0 * math.pi)
        ranges = _world_kernels.level_scan(arr.seg_table_m, seg_vis, arr.cir_table_m, cir_vis, beams.table, t, on, oe,
                                           math.cos(psi), math.sin(psi), psi * k, k, max_range,
                                           max_range * _CULL_FACTOR + _CULL_SLACK_M, _NEAR_M, _PAD_BEAMS)
        return ranges, np.zeros(n, dtype=bool)
    best2 = np.full(2 * n, np.inf)  # nearest hit per beam, over the doubled beam indices
    if len(geo.seg_a_m) or len(geo.cir_r_m):
        ch = np.array(math.cos(psi))
        sh = np.array(math.sin(psi))
        k = n / (2.0 * math.pi)  # beams per radian
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            if len(geo.seg_a_m):
                _level_segments(best2, arr, beams, ch, sh, seg_vis, t, on, oe, psi * k, k, n)
            if len(geo.cir_r_m):
                _level_circles(best2, geo, arr, beams, ch, sh, cir_vis, t, on, oe, psi * k, k, n,
                               max_range * _CULL_FACTOR + _CULL_SLACK_M)
    ranges = np.minimum(best2[:n], best2[n:])
    ranges /= beams.horiz
    ranges[ranges > max_range] = np.inf
    return ranges, np.zeros(n, dtype=bool)


# Every quantity a (beam, element) pair's hit is decided on is computed below by the
# operations of raycast_detailed (with the beam's zero slope, its height test is
# _visible), so each tested pair gives the general path's number and the minimum over
# the tested pairs is its minimum: the windows only leave out pairs that miss.


def _repeat(rows: np.ndarray, first: np.ndarray, count: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The beam index (into the doubled beam arrays) of every pair of the windows
    ``(first, count)`` and the elements' ``rows`` repeated to their pairs."""
    ends = np.add.accumulate(count)
    beam = np.arange(int(ends[-1])) + np.repeat(first + count - ends, count)
    return beam, np.repeat(rows, count, axis=1)


def _window_ints(lo: np.ndarray, length: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """First beam (in ``[0, n)``) and beam count of windows from ``lo`` over ``length``.

    A window runs from ``floor(lo)`` over ``ceil(length)`` beams, padded by
    :data:`_PAD_BEAMS` at both ends, and never over more than the ``n`` beams.
    """
    first = (np.floor(lo) - _PAD_BEAMS).astype(np.intp) % n
    count = (np.ceil(length) + (1 + 2 * _PAD_BEAMS)).astype(np.intp)
    np.minimum(count, n, out=count)
    return first, count


def _level_segments(
    best2: np.ndarray,
    arr: _ScanArrays,
    beams: _LevelBeams,
    ch: np.ndarray,
    sh: np.ndarray,
    vis: np.ndarray | None,
    t: float,
    on: float,
    oe: float,
    psi_k: float,
    k: float,
    n: int,
) -> None:
    m = len(arr.seg_near_m2)
    if arr.seg_ends_pos_en_m is None:
        ends = arr.seg_ends_en_m + t * arr.seg_ends_vel_en_m_s
    else:
        ends = arr.seg_ends_pos_en_m if math.copysign(1.0, t) > 0.0 else arr.seg_ends_neg_en_m
    # rows: e_east, w_east, w_north, e_north, w x e; w = a + t * v - origin (starts, then
    # the ends in columns m..2m, which are not repeated)
    rows = arr.seg_rows.copy()
    w_e = np.subtract(ends[0], oe, out=rows[1])
    w_n = np.subtract(ends[1], on, out=rows[2])
    e_e = arr.seg_e_e_m
    e_n = arr.seg_e_n_m
    w_x_e = np.subtract(w_n[:m] * e_e, w_e[:m] * e_n, out=rows[4, :m])
    # Window: from the beam index of one end's bearing to the other's, the way the origin
    # sees the segment (w x e > 0: the bearing grows from the start to the end, and the
    # beam index falls).
    f = np.arctan2(w_e, w_n)
    f *= -k
    f += psi_k
    f_a = f[:m]
    f_b = f[m:]
    pos = w_x_e > 0.0
    lo = np.where(pos, f_b, f_a)
    length = f_a + f_b - lo - lo
    length %= n
    first, count = _window_ints(lo, length, n)
    count[np.abs(w_x_e) <= arr.seg_near_m2] = n
    if vis is not None:
        count *= vis
    beam, p = _repeat(rows[:, :m], first, count)
    if not len(beam):
        return
    fwd = beams.fwd2.take(beam)
    right = beams.right2.take(beam)
    dn = ch * fwd - sh * right
    de = sh * fwd + ch * right
    denom = dn * p[0] - de * p[3]  # D x E
    s = p[4] / denom
    u = (p[2] * de - p[1] * dn) / denom  # w x D / D x E
    ok = (np.minimum(s, u) >= 0.0) & (u <= 1.0)
    np.minimum.at(best2, beam, np.where(ok, s, np.inf))


def _level_circles(
    best2: np.ndarray,
    geo: _Geometry,
    arr: _ScanArrays,
    beams: _LevelBeams,
    ch: np.ndarray,
    sh: np.ndarray,
    vis: np.ndarray | None,
    t: float,
    on: float,
    oe: float,
    psi_k: float,
    k: float,
    n: int,
    cull_m: float,
) -> None:
    if arr.cir_pos_m is None:
        w = geo.cir_c_m + t * geo.cir_vel_m_s - (on, oe)  # (K, 2), as the general path
    else:
        w = (arr.cir_pos_m if math.copysign(1.0, t) > 0.0 else arr.cir_neg_m) - (on, oe)
    rows = np.empty((3, len(w)))  # w north, w east, |w|^2 - r^2
    rows[:2] = w.T
    np.subtract(np.einsum("ij,ij->i", w, w), arr.cir_r2_m2, out=rows[2])
    w_n = rows[0]
    w_e = rows[1]
    r = geo.cir_r_m
    dist = np.hypot(w_n, w_e)
    gap = dist - r
    # Window: within asin(r / d) of the beam index of the centre's bearing.
    half = np.arcsin(np.minimum(r / dist, 1.0))
    half *= k
    lo = np.arctan2(w_e, w_n)
    lo *= -k
    lo += psi_k
    lo -= half
    first, count = _window_ints(lo, half + half, n)
    count[gap <= _NEAR_M] = n
    count[gap > cull_m] = 0
    if vis is not None:
        count *= vis
    beam, p = _repeat(rows, first, count)
    if not len(beam):
        return
    fwd = beams.fwd2.take(beam)
    right = beams.right2.take(beam)
    b = (ch * fwd - sh * right) * p[0] + (sh * fwd + ch * right) * p[1]
    disc = b * b - p[2]
    hit = disc >= 0.0
    s_in = b - np.sqrt(np.where(hit, disc, 0.0))
    ok = hit & (s_in >= 0.0)
    np.minimum.at(best2, beam, np.where(ok, s_in, np.inf))


# --------------------------------------------------------------------------------------
# Hull clearance
# --------------------------------------------------------------------------------------


def hull_corners_ned_m(
    north_m: float, east_m: float, heading_rad: float, length_m: float = 1.2, width_m: float = 0.64
) -> np.ndarray:
    """Corners of the hull rectangle in local NED, m.

    Returns
    -------
    np.ndarray, shape (4, 2)
        Bow-starboard, bow-port, stern-port, stern-starboard corners (north, east).
    """
    hx, hy = 0.5 * length_m, 0.5 * width_m
    body = np.array([[hx, hy], [hx, -hy], [-hx, -hy], [-hx, hy]])
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return np.column_stack(
        (north_m + c * body[:, 0] - s * body[:, 1], east_m + s * body[:, 0] + c * body[:, 1])
    )


def _box_sdf(x: np.ndarray, y: np.ndarray, hx: float, hy: float) -> np.ndarray:
    """Signed distance from body-frame points to the box |x| <= hx, |y| <= hy."""
    qx = np.abs(x) - hx
    qy = np.abs(y) - hy
    outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
    return outside + np.minimum(np.maximum(qx, qy), 0.0)


_PAIRS_I = np.array([0, 0, 0, 1, 1, 2])
_PAIRS_J = np.array([1, 2, 3, 2, 3, 3])


def _segments_clearance(
    p: np.ndarray, q: np.ndarray, hx: float, hy: float, disjoint: bool = False
) -> np.ndarray:
    """Clearance between the box and body-frame segments ``p -> q`` (M, 2) each.

    ``disjoint``: the caller knows that no segment touches the box (skips the overlap test).
    """
    d = q - p
    if disjoint:
        return _disjoint_clearance(p, q, d, hx, hy)
    # Inside the box its signed distance is max(x - hx, -x - hx, y - hy, -y - hy), and
    # outside that maximum is a lower bound of it; along a segment each term is affine in
    # the parameter u, so the minimum over the segment is at u = 0, 1 or a crossing.
    alpha = np.stack((p[:, 0] - hx, -p[:, 0] - hx, p[:, 1] - hy, -p[:, 1] - hy), axis=1)
    beta = np.stack((d[:, 0], -d[:, 0], d[:, 1], -d[:, 1]), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        u_cross = (alpha[:, _PAIRS_J] - alpha[:, _PAIRS_I]) / (
            beta[:, _PAIRS_I] - beta[:, _PAIRS_J]
        )
    u_cross = np.where(np.isfinite(u_cross), np.clip(u_cross, 0.0, 1.0), 0.0)
    u = np.concatenate((np.zeros((len(p), 1)), np.ones((len(p), 1)), u_cross), axis=1)  # (M, 8)
    g = (alpha[:, None, :] + beta[:, None, :] * u[:, :, None]).max(axis=2).min(axis=1)
    return np.where(g <= 0.0, g, _disjoint_clearance(p, q, d, hx, hy))


def _disjoint_clearance(p: np.ndarray, q: np.ndarray, d: np.ndarray, hx: float, hy: float) -> np.ndarray:
    """Distance between the box and segments that do not touch it."""
    # Disjoint convex sets: the distance is reached at a vertex of one of them.
    d_ends = np.minimum(_box_sdf(p[:, 0], p[:, 1], hx, hy), _box_sdf(q[:, 0], q[:, 1], hx, hy))
    corners = np.array([[hx, hy], [hx, -hy], [-hx, -hy], [-hx, hy]])  # (4, 2)
    dd = np.einsum("ij,ij->i", d, d)
    rel = corners[None, :, :] - p[:, None, :]  # (M, 4, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        tt = np.einsum("mkj,mj->mk", rel, d) / dd[:, None]
    tt = np.where(np.isfinite(tt), np.clip(tt, 0.0, 1.0), 0.0)
    near = p[:, None, :] + tt[:, :, None] * d[:, None, :]
    d_corners = np.hypot(*(corners[None, :, :] - near).transpose(2, 0, 1)).min(axis=1)
    return np.minimum(d_ends, d_corners)


def hull_clearance_m(
    world: World,
    t_s: float,
    north_m: float,
    east_m: float,
    heading_rad: float,
    length_m: float = 1.2,
    width_m: float = 0.64,
) -> float:
    """Smallest distance between the hull rectangle and any wall or obstacle.

    Parameters
    ----------
    world : World
        Walls and obstacles.
    t_s : float
        Time, s (moving obstacles are placed at this time).
    north_m, east_m : float
        Centre of the hull rectangle in local NED, m.
    heading_rad : float
        Heading of the bow, clockwise from north, rad.
    length_m, width_m : float
        Hull length along the bow and width across it, m (the paper: 1.2 x 0.64).

    Returns
    -------
    float
        Exact Euclidean distance, m, when the hull is clear of everything; ``inf`` for an
        empty world.  A value <= 0 means the hull touches or overlaps something (the sign
        is exact).  A negative value is minus a penetration depth, measured inward from
        the hull's sides: for a wall or polygon edge the depth of its deepest point inside
        the hull; for a circle ``radius - sdf(centre)``, with ``sdf`` the hull's signed
        distance function; for a polygon that contains the hull's centre ``min(length,
        width) / 2``, the deepest possible.
    """
    t = _finite("t_s", t_s)
    n0 = _finite("north_m", north_m)
    e0 = _finite("east_m", east_m)
    psi = _finite("heading_rad", heading_rad)
    hx = 0.5 * _positive("length_m", length_m)
    hy = 0.5 * _positive("width_m", width_m)
    geo = _geometry(world)
    c, s = math.cos(psi), math.sin(psi)

    def to_body(pts: np.ndarray) -> np.ndarray:
        rn = pts[..., 0] - n0
        re_ = pts[..., 1] - e0
        return np.stack((c * rn + s * re_, -s * rn + c * re_), axis=-1)

    best = math.inf
    if len(geo.seg_a_m):
        a = geo.seg_a_m + t * geo.seg_vel_m_s
        # Broad phase: the hull contains its centre and lies within ``radius`` of it, so a
        # segment's clearance is between (centre distance - radius) and the centre
        # distance; only segments whose lower bound reaches the smallest upper bound can
        # hold the minimum, and those are measured exactly.
        d_centre = _point_segments_distance(n0, e0, a, geo.seg_e_m)
        radius = math.hypot(hx, hy)
        keep = d_centre - radius <= d_centre.min() + 1e-9
        a = a[keep]
        # every kept segment farther from the centre than the hull's circumradius is clear
        disjoint = bool(d_centre[keep].min() > radius + 1e-9)
        pb, qb = to_body(a), to_body(a + geo.seg_e_m[keep])
        best = min(best, float(_segments_clearance(pb, qb, hx, hy, disjoint).min()))
    if len(geo.cir_r_m):
        cb = to_body(geo.cir_c_m + t * geo.cir_vel_m_s)
        best = min(best, float((_box_sdf(cb[:, 0], cb[:, 1], hx, hy) - geo.cir_r_m).min()))
    for i in _polygons_around(geo, t, n0, e0):
        if _points_in_polygon(np.array([[n0, e0]]), world.polygons[i].vertices_at(t))[0]:
            best = min(best, -min(hx, hy))
    return best


# --------------------------------------------------------------------------------------
# Hull clearance in plain floats, element by element, and the clearance tracker
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Elements:
    """A world's walls, obstacles and polygon interiors as plain-float tuples (built once).

    ``segments``: ``(north, east, d_north, d_east, vel_north, vel_east)`` of each wall
    and polygon edge at ``t = 0``; ``circles``: ``(north, east, radius, vel_north,
    vel_east)``; ``polygons``: ``(vertices, vel_north, vel_east)``.
    """

    segments: tuple[tuple[float, float, float, float, float, float], ...]
    circles: tuple[tuple[float, float, float, float, float], ...]
    polygons: tuple[tuple[tuple[tuple[float, float], ...], float, float], ...]
    max_speed_m_s: float


@functools.lru_cache(maxsize=64)
def _elements(world: World) -> _Elements:
    segments = []
    for wall in world.walls:
        for (an, ae), (bn, be) in zip(wall[:-1], wall[1:], strict=True):
            segments.append((an, ae, bn - an, be - ae, 0.0, 0.0))
    speeds = [0.0]
    for poly in world.polygons:
        vn, ve = poly.velocity_ned_m_s
        speeds.append(math.hypot(vn, ve))
        v = poly.vertices_ned_m
        for i, (an, ae) in enumerate(v):
            bn, be = v[(i + 1) % len(v)]
            segments.append((an, ae, bn - an, be - ae, vn, ve))
    circles = []
    for c in world.circles:
        vn, ve = c.velocity_ned_m_s
        speeds.append(math.hypot(vn, ve))
        circles.append((c.center_ned_m[0], c.center_ned_m[1], c.radius_m, vn, ve))
    polygons = tuple((p.vertices_ned_m, p.velocity_ned_m_s[0], p.velocity_ned_m_s[1]) for p in world.polygons)
    return _Elements(tuple(segments), tuple(circles), polygons, max(speeds))


def _box_sdf_f(x: float, y: float, hx: float, hy: float) -> float:
    """:func:`_box_sdf` of one point, in floats."""
    qx = abs(x) - hx
    qy = abs(y) - hy
    if qx > 0.0:
        return math.hypot(qx, qy) if qy > 0.0 else qx
    if qy > 0.0:
        return qy
    return qx if qx > qy else qy


def _point_segment_dist_f(x: float, y: float, px: float, py: float, dx: float, dy: float, dd: float) -> float:
    """Distance from ``(x, y)`` to the segment ``p -> p + d`` (``dd = |d|²``)."""
    tt = ((x - px) * dx + (y - py) * dy) / dd if dd > 0.0 else 0.0
    tt = 0.0 if tt < 0.0 else (1.0 if tt > 1.0 else tt)
    return math.hypot(x - (px + tt * dx), y - (py + tt * dy))


def _segment_box_clearance_f(px: float, py: float, qx: float, qy: float, hx: float, hy: float) -> float:
    """Signed clearance between the box ``|x| <= hx, |y| <= hy`` and the segment ``p -> q``.

    The same quantity as :func:`_segments_clearance` for one body-frame segment: the
    distance when they are apart, minus the depth of the segment's deepest point when it
    reaches into the box.
    """
    dx = qx - px
    dy = qy - py
    apart = (px > hx and qx > hx) or (px < -hx and qx < -hx) or (py > hy and qy > hy) or (py < -hy and qy < -hy)
    if not apart:
        # the segment's line misses the box: |d x p| beyond the box's support along d's normal
        apart = abs(dx * py - dy * px) > abs(dy) * hx + abs(dx) * hy
    if not apart:
        # Inside the box its signed distance is max of the four affine terms; along the
        # segment the smallest maximum is at an end or where two terms cross.
        alpha = (px - hx, -px - hx, py - hy, -py - hy)
        beta = (dx, -dx, dy, -dy)
        g = math.inf
        for u in (0.0, 1.0):
            m = max(alpha[0] + beta[0] * u, alpha[1] + beta[1] * u, alpha[2] + beta[2] * u, alpha[3] + beta[3] * u)
            g = m if m < g else g
        for i, j in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)):
            den = beta[i] - beta[j]
            if den == 0.0:
                continue
            u = (alpha[j] - alpha[i]) / den
            u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
            m = max(alpha[0] + beta[0] * u, alpha[1] + beta[1] * u, alpha[2] + beta[2] * u, alpha[3] + beta[3] * u)
            g = m if m < g else g
        if g <= 0.0:
            return g
    # Apart: the distance of two disjoint convex sets is reached at a vertex of one.
    best = _box_sdf_f(px, py, hx, hy)
    d = _box_sdf_f(qx, qy, hx, hy)
    best = d if d < best else best
    dd = dx * dx + dy * dy
    if dd > 0.0:
        # A corner's distance to the segment is its distance to the line where the foot
        # falls inside the segment, else to an end, which the ends' distances bound.
        for cx, cy in ((hx, hy), (hx, -hy), (-hx, -hy), (-hx, hy)):
            rx = cx - px
            ry = cy - py
            along = rx * dx + ry * dy
            if 0.0 < along < dd:
                d = abs(rx * dy - ry * dx) / math.sqrt(dd)
                best = d if d < best else best
    return best


def _point_in_polygon_f(x: float, y: float, vertices: tuple[tuple[float, float], ...], sn: float, se: float) -> bool:
    """Even-odd test of one point against ``vertices`` shifted by ``(sn, se)``."""
    inside = False
    n = len(vertices)
    for i in range(n):
        x1, y1 = vertices[i]
        x2, y2 = vertices[(i + 1) % n]
        x1 += sn
        x2 += sn
        y1 += se
        y2 += se
        if y1 == y2:
            continue
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def _polygon_boundary_dist_f(x: float, y: float, vertices: tuple[tuple[float, float], ...], sn: float, se: float) -> float:
    """Distance from a point to the edges of ``vertices`` shifted by ``(sn, se)``."""
    best = math.inf
    n = len(vertices)
    for i in range(n):
        an, ae = vertices[i]
        bn, be = vertices[(i + 1) % n]
        dx = bn - an
        dy = be - ae
        d = _point_segment_dist_f(x, y, an + sn, ae + se, dx, dy, dx * dx + dy * dy)
        best = d if d < best else best
    return best


def _clearance_table(el: _Elements) -> np.ndarray:
    """The elements as one array for :func:`sitl._world_kernels.clearance_update`.

    The numbers of segments, circles and polygons; the six numbers of each segment and
    the five of each circle as in :class:`_Elements`; per polygon its vertex count,
    velocity north and east, and its vertices (north, east).
    """
    out = [float(len(el.segments)), float(len(el.circles)), float(len(el.polygons))]
    for row in el.segments + el.circles:
        out.extend(row)
    for vertices, vn, ve in el.polygons:
        out.extend((float(len(vertices)), vn, ve))
        for v in vertices:
            out.extend(v)
    return _readonly(np.array(out, dtype=float))


class _Pose:
    """The hull's pose at one time, with the body-frame transform (floats)."""

    __slots__ = ("t", "n", "e", "c", "s")

    def __init__(self, t_s: float, north_m: float, east_m: float, heading_rad: float) -> None:
        self.t = t_s
        self.n = north_m
        self.e = east_m
        self.c = math.cos(heading_rad)
        self.s = math.sin(heading_rad)


def _segment_clearance_at(seg: tuple[float, ...], pose: _Pose, hx: float, hy: float) -> float:
    an, ae, dn, de, vn, ve = seg
    if vn != 0.0 or ve != 0.0:
        an += pose.t * vn
        ae += pose.t * ve
    c, s = pose.c, pose.s
    rn = an - pose.n
    re_ = ae - pose.e
    px = c * rn + s * re_
    py = -s * rn + c * re_
    rn = an + dn - pose.n
    re_ = ae + de - pose.e
    return _segment_box_clearance_f(px, py, c * rn + s * re_, -s * rn + c * re_, hx, hy)


def _circle_clearance_at(cir: tuple[float, ...], pose: _Pose, hx: float, hy: float) -> float:
    cn, ce, radius, vn, ve = cir
    if vn != 0.0 or ve != 0.0:
        cn += pose.t * vn
        ce += pose.t * ve
    rn = cn - pose.n
    re_ = ce - pose.e
    return _box_sdf_f(pose.c * rn + pose.s * re_, -pose.s * rn + pose.c * re_, hx, hy) - radius


def hull_clearance_fast_m(
    world: World,
    t_s: float,
    north_m: float,
    east_m: float,
    heading_rad: float,
    length_m: float = 1.2,
    width_m: float = 0.64,
) -> float:
    """:func:`hull_clearance_m` in plain floats, one wall, edge or buoy at a time.

    The same quantity by the same construction (it agrees to rounding, about 1e-15 m);
    for the small worlds of the scenarios it is several times faster than the vectorized
    :func:`hull_clearance_m`, which stays the reference.
    """
    hx = 0.5 * _positive("length_m", length_m)
    hy = 0.5 * _positive("width_m", width_m)
    pose = _Pose(_finite("t_s", t_s), _finite("north_m", north_m), _finite("east_m", east_m),
                 _finite("heading_rad", heading_rad))
    el = _elements(world)
    best = math.inf
    for seg in el.segments:
        d = _segment_clearance_at(seg, pose, hx, hy)
        best = d if d < best else best
    for cir in el.circles:
        d = _circle_clearance_at(cir, pose, hx, hy)
        best = d if d < best else best
    for vertices, vn, ve in el.polygons:
        if _point_in_polygon_f(pose.n, pose.e, vertices, pose.t * vn, pose.t * ve):
            best = min(best, -min(hx, hy))
    return best


class HullClearanceTracker:
    """Smallest hull clearance and collision count over a run, evaluating only what can matter.

    Feeding it every physics step's pose gives the numbers that evaluating
    :func:`hull_clearance_fast_m` at every step gives -- the smallest clearance, the
    number of collisions (clearance <= 0, counted on entry) and, with ``windows=True``,
    the smallest clearance of each window between :meth:`take_window_min` calls -- without
    evaluating most steps.

    The bound: each wall segment, polygon edge and buoy keeps the clearance ``c`` it had
    when last evaluated; since then every point of the hull has moved at most ``D`` (the
    sum over the steps of translation plus rotation times the hull's circumradius) and
    every obstacle at most its speed times the elapsed time, so that element's clearance
    is now at least ``c - D - v_max·Δt``.  An element is evaluated again only when this
    bound reaches the level that decides something: the smallest clearance so far (or of
    the window), or zero for a collision.  A polygon's interior (the hull's centre inside
    it) is checked again only when the centre may have crossed its boundary.

    Parameters
    ----------
    world : World
        Walls and obstacles.
    length_m, width_m : float
        Hull length and width, m.
    windows : bool
        Also keep the exact smallest clearance of each window (costs more evaluations:
        a window's minimum has to be found even where it is far from the run's).
    """

    #: Slack on every comparison of a bound, m: far above rounding, far below anything seen.
    EPS_M = 1e-9

    def __init__(self, world: World, length_m: float = 1.2, width_m: float = 0.64, windows: bool = False) -> None:
        self._hx = 0.5 * _positive("length_m", length_m)
        self._hy = 0.5 * _positive("width_m", width_m)
        el = _elements(world)
        self._segments = el.segments
        self._circles = el.circles
        self._polygons = el.polygons
        self._n_seg = len(el.segments)
        self._radius_m = math.hypot(self._hx, self._hy)
        self._v_max = el.max_speed_m_s
        self._windows = windows
        n_el = len(el.segments) + len(el.circles)
        self._keys = [-math.inf] * n_el  # clearance at last evaluation + motion then, m
        self._poly_keys = [-math.inf] * len(el.polygons)  # centre-to-boundary distance + motion
        self._poly_inside = [False] * len(el.polygons)
        self._inside_value = math.inf  # -min(hx, hy) while the centre is inside a polygon
        self._min_key = -math.inf
        self._min_poly_key = -math.inf if el.polygons else math.inf
        self._moved_m = 0.0
        self._last: tuple[float, float, float, float] | None = None
        self.min_clearance_m = math.inf
        self.collisions = 0
        self.in_collision = False
        self.window_min_m = math.inf
        self.evaluations = 0  # element evaluations, for the benchmarks
        self._table = _clearance_table(el)

    def take_window_min(self) -> float:
        """The smallest clearance since the last call (or the start), and start a new window."""
        if not self._windows:
            raise WorldError("take_window_min needs a tracker made with windows=True")
        out = self.window_min_m
        self.window_min_m = math.inf
        return out

    def update(self, t_s: list[float], north_m: list[float], east_m: list[float], heading_rad: list[float]) -> None:
        """Feed consecutive poses (one per physics step, in order)."""
        if _world_kernels.COMPILED:
            try:
                same = len(t_s) == len(north_m) == len(east_m) == len(heading_rad)
            except TypeError:  # iterators: the loop below
                same = False
            if same:
                _world_kernels.clearance_update(self, self._table, t_s, north_m, east_m, heading_rad)
                return
        eps = self.EPS_M
        radius = self._radius_m
        v_max = self._v_max
        pi = math.pi
        two_pi = 2.0 * math.pi
        hypot = math.hypot
        moved = self._moved_m
        last = self._last
        for t, n, e, h in zip(t_s, north_m, east_m, heading_rad, strict=True):
            if last is not None:
                lt, ln, le, lh = last
                dh = h - lh
                if dh > pi or dh < -pi:
                    dh = (dh + pi) % two_pi - pi
                moved += hypot(n - ln, e - le) + radius * abs(dh) + v_max * abs(t - lt)
            last = (t, n, e, h)
            level = self.window_min_m if self._windows else self.min_clearance_m
            level = (level if level > 0.0 else 0.0) + eps
            if self._min_key - moved > level and self._min_poly_key - moved > eps:
                # Nothing can be at or below ``level``, and no polygon's interior changed:
                # the clearance is minus the half width inside one, else above ``level``.
                inside = self._inside_value
                if inside < self.window_min_m:
                    self.window_min_m = inside
                self.in_collision = inside <= 0.0
                continue
            self._moved_m = moved
            self._evaluate(_Pose(t, n, e, h), level)
        self._moved_m = moved
        self._last = last

    def _evaluate(self, pose: _Pose, level: float) -> None:
        moved = self._moved_m
        hx, hy = self._hx, self._hy
        keys = self._keys
        n_seg = self._n_seg
        best = math.inf
        for j, key in enumerate(keys):
            if key - moved > level:
                continue
            if j < n_seg:
                d = _segment_clearance_at(self._segments[j], pose, hx, hy)
            else:
                d = _circle_clearance_at(self._circles[j - n_seg], pose, hx, hy)
            self.evaluations += 1
            keys[j] = d + moved
            best = d if d < best else best
        self._min_key = min(keys) if keys else math.inf
        if self._polygons:
            for i, key in enumerate(self._poly_keys):
                if key - moved > self.EPS_M:
                    continue
                vertices, vn, ve = self._polygons[i]
                sn, se = pose.t * vn, pose.t * ve
                self._poly_inside[i] = _point_in_polygon_f(pose.n, pose.e, vertices, sn, se)
                self._poly_keys[i] = _polygon_boundary_dist_f(pose.n, pose.e, vertices, sn, se) + moved
            self._min_poly_key = min(self._poly_keys)
            self._inside_value = -min(hx, hy) if any(self._poly_inside) else math.inf
            best = min(best, self._inside_value)
        # Elements not evaluated are above ``level``, so ``best`` is the exact clearance
        # whenever it is at or below ``level``; above it, this step decides nothing.
        if best <= level:
            if best < self.min_clearance_m:
                self.min_clearance_m = best
            if best < self.window_min_m:
                self.window_min_m = best
            hit = best <= 0.0
            if hit and not self.in_collision:
                self.collisions += 1
            self.in_collision = hit
        else:
            self.in_collision = False


def _point_segments_distance(
    north_m: float, east_m: float, a: np.ndarray, e: np.ndarray
) -> np.ndarray:
    """Distance from one point to each segment ``a -> a + e`` (M, 2), m."""
    wn = north_m - a[:, 0]
    we = east_m - a[:, 1]
    ee = e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(ee > 0.0, (wn * e[:, 0] + we * e[:, 1]) / ee, 0.0)
    u = np.clip(u, 0.0, 1.0)
    return np.hypot(wn - u * e[:, 0], we - u * e[:, 1])


def _polygons_around(geo: _Geometry, t_s: float, north_m: float, east_m: float) -> list[int]:
    """Indices of the polygons whose bounding box at ``t_s`` contains the point."""
    if not len(geo.poly_lo_m):
        return []
    shift = t_s * geo.poly_vel_m_s
    p = np.array((north_m, east_m))
    inside = np.all((geo.poly_lo_m + shift <= p) & (p <= geo.poly_hi_m + shift), axis=1)
    return [int(i) for i in np.flatnonzero(inside)]


def point_clearance_m(world: World, t_s: float, north_m: float, east_m: float) -> float:
    """Signed distance from a point to the nearest wall or obstacle, m.

    Parameters
    ----------
    world : World
        Walls and obstacles.
    t_s : float
        Time, s (moving obstacles are placed at this time).
    north_m, east_m : float
        The point in local NED, m (the boat's centre, for the log's nearest obstacle).

    Returns
    -------
    float
        The Euclidean distance to the nearest surface when the point is outside every
        obstacle (``inf`` for an empty world); minus the depth below the nearest surface
        when it is inside a buoy or a box.  Walls are lines: never negative.
    """
    t = _finite("t_s", t_s)
    n0 = _finite("north_m", north_m)
    e0 = _finite("east_m", east_m)
    geo = _geometry(world)
    best = math.inf
    if len(geo.seg_a_m):
        a = geo.seg_a_m + t * geo.seg_vel_m_s
        best = float(_point_segments_distance(n0, e0, a, geo.seg_e_m).min())
    inside_depth = 0.0
    for i in _polygons_around(geo, t, n0, e0):
        poly = world.polygons[i]
        v = poly.vertices_at(t)
        if _points_in_polygon(np.array([[n0, e0]]), v)[0]:
            edges = np.roll(v, -1, axis=0) - v
            inside_depth = max(inside_depth, float(_point_segments_distance(n0, e0, v, edges).min()))
    if len(geo.cir_r_m):
        c = geo.cir_c_m + t * geo.cir_vel_m_s
        d = np.hypot(c[:, 0] - n0, c[:, 1] - e0) - geo.cir_r_m
        best = min(best, float(np.abs(d).min()))
        inside_depth = max(inside_depth, float(-d.min()))
    return -inside_depth if inside_depth > 0.0 else best


# --------------------------------------------------------------------------------------
# Free-path check
# --------------------------------------------------------------------------------------


def _segment_point_distance(pts: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = b - a
    dd = float(d @ d)
    t = np.clip(((pts - a) @ d) / dd, 0.0, 1.0) if dd > 0.0 else np.zeros(len(pts))
    near = a + t[:, None] * d
    return np.hypot(pts[:, 0] - near[:, 0], pts[:, 1] - near[:, 1])


def path_exists(
    world: World,
    t_s: float,
    start_ned_m: tuple[float, float],
    goal_ned_m: tuple[float, float],
    bounds_ned_m: tuple[float, float, float, float],
    clearance_radius_m: float,
    cell_m: float = 0.1,
) -> bool:
    """Whether a disc can travel from start to goal without touching anything.

    A coarse occupancy grid over ``bounds_ned_m`` marks a cell blocked when its centre is
    within ``clearance_radius_m`` plus half a cell diagonal of a wall, obstacle or the
    bounds (so the answer errs on the side of "no path"), and a 4-connected flood fill
    from the start cell looks for the goal cell.  Obstacles are frozen at ``t_s``.

    Parameters
    ----------
    world : World
        Walls and obstacles.
    t_s : float
        Time at which obstacles are placed, s.
    start_ned_m, goal_ned_m : tuple of float
        End points in local NED, m.
    bounds_ned_m : tuple of float
        ``(north_min, north_max, east_min, east_max)`` the disc must stay within, m.
    clearance_radius_m : float
        Radius of the disc, m (e.g. half the hull width plus a margin).
    cell_m : float
        Grid cell size, m.

    Returns
    -------
    bool
        True if the goal's cell is reachable from the start's cell.
    """
    n_min, n_max, e_min, e_max = (_finite("bounds_ned_m", v) for v in bounds_ned_m)
    t_s = _finite("t_s", t_s)
    if not (n_max > n_min and e_max > e_min):
        raise WorldError(f"bounds_ned_m must be (n_min, n_max, e_min, e_max), got {bounds_ned_m!r}")
    cell = _positive("cell_m", cell_m)
    radius = _positive("clearance_radius_m", clearance_radius_m) + cell * math.sqrt(0.5)
    ns = n_min + cell * (np.arange(math.ceil((n_max - n_min) / cell)) + 0.5)
    es = e_min + cell * (np.arange(math.ceil((e_max - e_min) / cell)) + 0.5)
    gn, ge = np.meshgrid(ns, es, indexing="ij")
    pts = np.column_stack((gn.ravel(), ge.ravel()))
    blocked = (
        (pts[:, 0] - n_min < radius)
        | (n_max - pts[:, 0] < radius)
        | (pts[:, 1] - e_min < radius)
        | (e_max - pts[:, 1] < radius)
    )
    for circ in world.circles:
        cn, ce = circ.center_at(t_s)
        blocked |= np.hypot(pts[:, 0] - cn, pts[:, 1] - ce) < circ.radius_m + radius
    geo = _geometry(world)
    a_all = geo.seg_a_m + t_s * geo.seg_vel_m_s
    for a, e in zip(a_all, geo.seg_e_m, strict=True):
        blocked |= _segment_point_distance(pts, a, a + e) < radius
    for poly in world.polygons:
        blocked |= _points_in_polygon(pts, poly.vertices_at(t_s))
    free = ~blocked.reshape(gn.shape)

    def cell_of(p: tuple[float, float]) -> tuple[int, int] | None:
        i = math.floor((p[0] - n_min) / cell)
        j = math.floor((p[1] - e_min) / cell)
        if 0 <= i < free.shape[0] and 0 <= j < free.shape[1]:
            return i, j
        return None

    start = cell_of(start_ned_m)
    goal = cell_of(goal_ned_m)
    if start is None or goal is None or not free[start] or not free[goal]:
        return False
    reach = np.zeros_like(free)
    reach[start] = True
    while True:
        grown = reach.copy()
        grown[1:, :] |= reach[:-1, :]
        grown[:-1, :] |= reach[1:, :]
        grown[:, 1:] |= reach[:, :-1]
        grown[:, :-1] |= reach[:, 1:]
        grown &= free
        if grown[goal]:
            return True
        if np.array_equal(grown, reach):
            return False
        reach = grown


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
            return tuple(tuple(p) for p in default)  # type: ignore[misc]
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


_TOP_KEYS = {"name", "description", "home", "start", "mission", "gps", "walls", "circles", "polygons"}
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
    )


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


# --------------------------------------------------------------------------------------
# Random KABOAT buoy fields
# --------------------------------------------------------------------------------------

_KABOAT_SITES_M: tuple[tuple[float, float], ...] = tuple(
    [(x, y) for x in (3.0, 9.0, 15.0) for y in (-3.0, 0.0, 3.0)]
    + [(x, y) for x in (6.0, 12.0, 18.0) for y in (-4.5, -1.5, 1.5, 4.5)]
)


@dataclass(frozen=True, slots=True)
class BuoyFieldSpec:
    """The KABOAT obstacle course and the rules for random variants (SPEC.md).

    Course coordinates ``(x, y)`` map to local NED as x -> north, y -> east.

    Parameters
    ----------
    sites_xy_m : tuple of (float, float)
        Nominal buoy positions (the 21 of the fixed layout), m.
    gate_length_m : float
        Distance from the start gate line (x = 0) to the end gate line, m.
    half_width_m : float
        The sides are at y = ±half_width_m; the gate buoys sit on them, m.
    buoy_radius_m, gate_buoy_radius_m, buoy_height_m : float
        Obstacle and gate buoy radius, and buoy height above the water, m.
    jitter_m : float
        Each buoy is moved by up to ±jitter_m along x and y (uniform), m.
    min_spacing_m : float
        No two obstacle buoy centres closer than this, m.
    gate_margin_m, side_margin_m : float
        No obstacle buoy centre within this of a gate line or a side, m.
    min_buoys, max_buoys : int
        Allowed number of obstacle buoys.
    start_xy_m, goal_xy_m : tuple of float
        Boat start (heading +x) and goal, m.
    hull_width_m, path_margin_m : float
        A free path must exist for a disc of radius ``hull_width_m / 2 + path_margin_m``
        (the hull aligned with the passage, plus the margin), m.
    grid_cell_m : float
        Cell of the occupancy grid for the path check, m.
    home_lat_deg, home_lon_deg, home_alt_m : float
        Home of the generated scenarios (open water off Busan).
    """

    sites_xy_m: tuple[tuple[float, float], ...] = _KABOAT_SITES_M
    gate_length_m: float = 20.0
    half_width_m: float = 6.0
    buoy_radius_m: float = 0.25
    gate_buoy_radius_m: float = 0.25
    buoy_height_m: float = 0.5
    jitter_m: float = 0.5
    min_spacing_m: float = 2.5
    gate_margin_m: float = 1.0
    side_margin_m: float = 1.0
    min_buoys: int = 12
    max_buoys: int = 24
    start_xy_m: tuple[float, float] = (-3.0, 0.0)
    goal_xy_m: tuple[float, float] = (23.0, 0.0)
    hull_width_m: float = 0.64
    path_margin_m: float = 0.15
    grid_cell_m: float = 0.1
    home_lat_deg: float = 35.1350
    home_lon_deg: float = 129.1450
    home_alt_m: float = 0.0

    @property
    def clearance_radius_m(self) -> float:
        """Radius of the disc that must find a free path, m."""
        return 0.5 * self.hull_width_m + self.path_margin_m

    @property
    def keep_in_xy_m(self) -> tuple[tuple[float, float], ...]:
        """The course's keep-in rectangle: 2 m behind the start to 2 m past the goal."""
        x0 = self.start_xy_m[0] - 2.0
        x1 = self.goal_xy_m[0] + 2.0
        w = self.half_width_m
        return ((x0, -w), (x1, -w), (x1, w), (x0, w))

    def gate_buoys(self) -> tuple[Circle, ...]:
        """The four gate buoys at (0, ±w) and (gate_length, ±w)."""
        w, r, h = self.half_width_m, self.gate_buoy_radius_m, self.buoy_height_m
        return tuple(
            Circle((x, y), r, height_m=h) for x in (0.0, self.gate_length_m) for y in (-w, w)
        )

    def allowed(self, xy: tuple[float, float]) -> bool:
        """Whether a buoy centre keeps the gate-line and side margins."""
        x, y = xy
        return (
            self.gate_margin_m <= x <= self.gate_length_m - self.gate_margin_m
            and abs(y) <= self.half_width_m - self.side_margin_m
        )


def random_buoy_field(
    rng: np.random.Generator,
    n_buoys: int,
    spec: BuoyFieldSpec = BuoyFieldSpec(),
    max_attempts: int = 200,
    name: str | None = None,
) -> Scenario:
    """Draw a random variant of the KABOAT buoy course (SPEC.md's rules).

    ``n_buoys`` of the nominal sites are picked at random (all of them, plus buoys placed
    uniformly in the obstacle zone, when ``n_buoys`` exceeds the number of sites), each is
    jittered by up to ``±spec.jitter_m`` along both axes, and a buoy is redrawn until it
    keeps ``spec.min_spacing_m`` from the ones already placed and the gate-line and side
    margins.  The finished field is kept only if a disc of ``spec.clearance_radius_m`` can
    go from the start to the goal inside the sides (:func:`path_exists`); otherwise the
    whole field is drawn again.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of randomness.
    n_buoys : int
        Number of obstacle buoys, ``spec.min_buoys`` .. ``spec.max_buoys`` (12 .. 24).
    spec : BuoyFieldSpec
        Course geometry and rules.
    max_attempts : int
        Fields drawn before giving up.
    name : str, optional
        Scenario name; default ``"kaboat-random-<n_buoys>"``.

    Returns
    -------
    Scenario
        Start at ``spec.start_xy_m`` heading north (+x), one waypoint at the goal, the gate
        buoys and the obstacle buoys, and the course rectangle as ``keep_in_ned_m``.

    Raises
    ------
    WorldError
        If ``n_buoys`` is out of range or no valid field was found in ``max_attempts``.
    """
    if isinstance(n_buoys, bool) or not isinstance(n_buoys, (int, np.integer)):
        raise WorldError(f"n_buoys must be an int, got {n_buoys!r}")
    if not spec.min_buoys <= n_buoys <= spec.max_buoys:
        raise WorldError(f"n_buoys must be in {spec.min_buoys}..{spec.max_buoys}, got {n_buoys!r}")
    sites = np.asarray(spec.sites_xy_m, dtype=float)
    bounds = (
        spec.start_xy_m[0] - 2.0,
        spec.goal_xy_m[0] + 2.0,
        -spec.half_width_m,
        spec.half_width_m,
    )
    gates = spec.gate_buoys()
    j = spec.jitter_m
    zone_lo = np.array([spec.gate_margin_m, -(spec.half_width_m - spec.side_margin_m)])
    zone_hi = np.array(
        [spec.gate_length_m - spec.gate_margin_m, spec.half_width_m - spec.side_margin_m]
    )

    def fits(p: np.ndarray, placed: list[np.ndarray]) -> bool:
        if not spec.allowed((float(p[0]), float(p[1]))):
            return False
        return all(math.hypot(*(p - q)) >= spec.min_spacing_m for q in placed)

    for _ in range(max_attempts):
        chosen = sites[rng.permutation(len(sites))[: min(n_buoys, len(sites))]]
        placed: list[np.ndarray] = []
        failed = False
        for site in chosen:
            for _try in range(50):
                p = site + rng.uniform(-j, j, size=2)
                if fits(p, placed):
                    placed.append(p)
                    break
            else:
                failed = True
                break
        while not failed and len(placed) < n_buoys:
            for _try in range(500):
                p = rng.uniform(zone_lo, zone_hi)
                if fits(p, placed):
                    placed.append(p)
                    break
            else:
                failed = True
        if failed:
            continue
        buoys = tuple(
            Circle((float(p[0]), float(p[1])), spec.buoy_radius_m, height_m=spec.buoy_height_m)
            for p in placed
        )
        world = World(circles=gates + buoys)
        if path_exists(
            world,
            0.0,
            spec.start_xy_m,
            spec.goal_xy_m,
            bounds,
            spec.clearance_radius_m,
            spec.grid_cell_m,
        ):
            return Scenario(
                name=name or f"kaboat-random-{n_buoys}",
                description=(
                    f"Random KABOAT buoy field: {n_buoys} buoys jittered ±{j} m, at least "
                    f"{spec.min_spacing_m} m apart (course x -> north, y -> east)."
                ),
                home_lat_deg=spec.home_lat_deg,
                home_lon_deg=spec.home_lon_deg,
                home_alt_m=spec.home_alt_m,
                start_north_m=spec.start_xy_m[0],
                start_east_m=spec.start_xy_m[1],
                start_heading_deg=0.0,
                world=world,
                mission_ned_m=(spec.goal_xy_m,),
                arrival_radius_m=2.5,
                keep_in_ned_m=spec.keep_in_xy_m,
            )
    raise WorldError(f"no valid field of {n_buoys} buoys found in {max_attempts} attempts")
