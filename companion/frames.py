"""Angles, frames and geodesy: the one place where conventions are converted.

Conventions (SPEC.md, section 2.2):

- World frame: local NED about an origin (x north, y east, z down).
- Heading: clockwise from north, as MAVLink/ArduPilot yaw.
- LiDAR: the paper's beam index runs **counter-clockwise** from the bow.  Bearings used by
  the controller run **clockwise** from the bow.  :func:`ccw_from_bow_to_cw_bearing_deg` is
  the single conversion between the two.

Geodesy follows the paper (section 3.3): latitude/longitude go to UTM-K (EPSG:5179) in
Korea; elsewhere UTM-K is meaningless and the UTM zone of the origin is used.  A grid's
north is not true north (meridian convergence, about 1° at Busan) and a grid metre is not a
metre (point scale, 0.9996 on the central meridian), so :class:`LocalNedFrame` rotates and
scales the grid offsets about its origin: the local frame is true-north aligned and metric
at the origin, which is what a heading from the compass is compared with.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, overload

import numpy as np
from pyproj import CRS, Proj, Transformer

UTMK_EPSG = 5179
# Bounds of the area of use of EPSG:5179 (Republic of Korea, onshore and offshore).
_KOREA_LAT_DEG = (28.0, 40.0)
_KOREA_LON_DEG = (122.0, 133.0)


def wrap_pi(angle_rad: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle to [-π, π)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


@overload
def wrap_180_deg(angle_deg: float) -> float: ...
@overload
def wrap_180_deg(angle_deg: np.ndarray) -> np.ndarray: ...
def wrap_180_deg(angle_deg: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle in degrees to [-180, 180) (element-wise for an array)."""
    return (angle_deg + 180.0) % 360.0 - 180.0


def wrap_360_deg(angle_deg: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle in degrees to [0, 360)."""
    return angle_deg % 360.0


def signed_bearing_deg(angle_deg: float) -> float:
    """Wrap an angle in degrees to (-180, 180] (a bearing relative to the bow)."""
    wrapped = -((-angle_deg + 180.0) % 360.0 - 180.0)
    return 0.0 if wrapped == 0.0 else float(wrapped)


def ccw_from_bow_to_cw_bearing_deg(angle_ccw_deg: float) -> float:
    """The paper's LiDAR angle (counter-clockwise from the bow) as a clockwise bearing.

    This is the one conversion between the LiDAR convention and the heading convention.

    Returns
    -------
    float
        Bearing relative to the bow, clockwise positive, in (-180, 180].
    """
    return signed_bearing_deg(-angle_ccw_deg)


def ccw_to_cw_bearings_deg(angles_ccw_deg: np.ndarray) -> np.ndarray:
    """Vectorised :func:`ccw_from_bow_to_cw_bearing_deg`, in [0, 360) (for whole scans)."""
    return (-np.asarray(angles_ccw_deg, dtype=float)) % 360.0


def cw_bearings_to_ccw_deg(bearings_cw_deg: np.ndarray) -> np.ndarray:
    """Vectorised :func:`cw_bearing_to_ccw_from_bow_deg`: a device's clockwise angles as the
    paper's counter-clockwise ones, in [0, 360)."""
    return (-np.asarray(bearings_cw_deg, dtype=float)) % 360.0


def cw_bearing_to_ccw_from_bow_deg(bearing_cw_deg: float) -> float:
    """Inverse of :func:`ccw_from_bow_to_cw_bearing_deg`, in [0, 360)."""
    return float(wrap_360_deg(-bearing_cw_deg))


def scan_to_ned(angles_ccw_deg: np.ndarray, ranges_m: np.ndarray, north_m: float, east_m: float,
                heading_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """LiDAR returns (angles counter-clockwise from the bow, ranges) as local NED points.

    The beam at α (CCW) points at x_fwd = r·cos α, y_stbd = −r·sin α in the body frame
    (FRD); the body frame is turned by the heading ψ (clockwise from north) and put at the
    boat's position: north = n + x·cos ψ − y·sin ψ, east = e + x·sin ψ + y·cos ψ.
    """
    a = np.radians(np.asarray(angles_ccw_deg, dtype=float))
    r = np.asarray(ranges_m, dtype=float)
    psi = math.radians(heading_deg)
    # bearing clockwise from north of each beam: ψ − α
    bearing = psi - a
    return north_m + r * np.cos(bearing), east_m + r * np.sin(bearing)


def ned_to_scan(north_m: np.ndarray, east_m: np.ndarray, boat_north_m: float, boat_east_m: float,
                heading_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`scan_to_ned`: NED points as (angles CCW from the bow in [0, 360), ranges)."""
    dn = np.asarray(north_m, dtype=float) - boat_north_m
    de = np.asarray(east_m, dtype=float) - boat_east_m
    bearing_deg = np.degrees(np.arctan2(de, dn))  # clockwise from north
    return (heading_deg - bearing_deg) % 360.0, np.hypot(dn, de)


# -- ROS (REP 103 / REP 105): body FLU (x forward, y left, z up), world ENU ----------------
def ros_scan_angles_ccw_deg(angle_min_rad: float, angle_increment_rad: float, n_beams: int) -> np.ndarray:
    """The beam angles of a ROS ``sensor_msgs/LaserScan`` in the paper's LiDAR convention.

    REP 103 measures a scan's angles counter-clockwise from the scanner's +x (forward)
    seen from above, in radians: the paper's convention (counter-clockwise from the bow)
    in other units.  Beam ``i`` is at ``angle_min + i * angle_increment``; returned in
    degrees, unwrapped (ascending when the increment is positive).
    """
    return np.degrees(angle_min_rad + angle_increment_rad * np.arange(n_beams, dtype=float))


def enu_quaternion_to_ned_attitude_rad(x: float, y: float, z: float, w: float) -> tuple[float, float, float]:
    """(roll, pitch, heading) of a ROS orientation, as MAVLink's ATTITUDE gives them, rad.

    The quaternion turns the body frame FLU into the world frame ENU (REP 103/105).  Its
    ZYX Euler angles are yaw ψ_ENU (counter-clockwise from east), pitch θ_ENU (about the
    left axis: positive is bow *down*) and roll φ (about the bow: positive is starboard
    down).  In NED/FRD the same attitude is heading = π/2 − ψ_ENU (clockwise from north),
    pitch = −θ_ENU (bow up positive) and the same roll.  The heading is in [-π, π).

    Raises
    ------
    ValueError
        A quaternion that is not finite or has no length.
    """
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not (math.isfinite(norm) and norm > 1e-9):
        raise ValueError(f"orientation quaternion must be finite and non-zero, got ({x}, {y}, {z}, {w})")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    yaw_enu = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    sin_pitch = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch_enu = math.asin(sin_pitch)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    return roll, -pitch_enu, float(wrap_pi(0.5 * math.pi - yaw_enu))


def flu_to_frd(x: float, y: float, z: float) -> tuple[float, float, float]:
    """A body vector (acceleration, angular rate) from ROS's FLU to MAVLink's FRD."""
    return x, -y, -z


def enu_to_ned(east: float, north: float, up: float = 0.0) -> tuple[float, float, float]:
    """A world vector from ENU (ROS's x east, y north) to NED."""
    return north, east, -up


class GeodesyError(ValueError):
    """A position outside the domain of the chosen projection, or a bad coordinate."""


def utm_zone(lat_deg: float, lon_deg: float) -> int:
    """UTM zone number of a point, with the Norway and Svalbard exceptions."""
    _check_lat_lon(lat_deg, lon_deg)
    lon = (lon_deg + 180.0) % 360.0 - 180.0
    zone = int((lon + 180.0) // 6.0) + 1
    if 56.0 <= lat_deg < 64.0 and 3.0 <= lon < 12.0:
        zone = 32
    if 72.0 <= lat_deg < 84.0 and 0.0 <= lon < 42.0:
        zone = 31 if lon < 9.0 else 33 if lon < 21.0 else 35 if lon < 33.0 else 37
    return min(zone, 60)


def utm_epsg(lat_deg: float, lon_deg: float) -> int:
    """EPSG code of the WGS84 UTM zone of a point (326zz north, 327zz south)."""
    return (32600 if lat_deg >= 0.0 else 32700) + utm_zone(lat_deg, lon_deg)


def in_korea(lat_deg: float, lon_deg: float) -> bool:
    """Whether a point lies in the area of use of UTM-K (EPSG:5179)."""
    return (_KOREA_LAT_DEG[0] <= lat_deg <= _KOREA_LAT_DEG[1]) and (
        _KOREA_LON_DEG[0] <= lon_deg <= _KOREA_LON_DEG[1]
    )


def _check_lat_lon(lat_deg: float, lon_deg: float) -> None:
    if not (math.isfinite(lat_deg) and math.isfinite(lon_deg)):
        raise GeodesyError(f"latitude/longitude must be finite, got ({lat_deg}, {lon_deg})")
    if not -90.0 <= lat_deg <= 90.0:
        raise GeodesyError(f"latitude {lat_deg} deg is outside [-90, 90]")
    if not -180.0 <= lon_deg <= 360.0:
        raise GeodesyError(f"longitude {lon_deg} deg is outside [-180, 360]")


@dataclass(frozen=True)
class GridProjection:
    """WGS84 latitude/longitude to a projected grid (easting, northing) in metres.

    Parameters
    ----------
    epsg : int
        EPSG code of the projected CRS: 5179 for UTM-K, 326zz/327zz for UTM.
    """

    epsg: int
    _to_grid: Transformer = field(init=False, repr=False, compare=False)
    _to_geo: Transformer = field(init=False, repr=False, compare=False)
    _proj: Proj = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        crs = CRS.from_epsg(self.epsg)
        object.__setattr__(self, "_to_grid", Transformer.from_crs(4326, crs, always_xy=True))
        object.__setattr__(self, "_to_geo", Transformer.from_crs(crs, 4326, always_xy=True))
        object.__setattr__(self, "_proj", Proj(crs))

    @classmethod
    def for_point(cls, lat_deg: float, lon_deg: float, kind: Literal["auto", "utmk", "utm"] = "auto") -> "GridProjection":
        """UTM-K in Korea (``auto``) or when asked (``utmk``), the point's UTM zone otherwise."""
        _check_lat_lon(lat_deg, lon_deg)
        if kind not in ("auto", "utmk", "utm"):
            raise GeodesyError(f"projection must be 'auto', 'utmk' or 'utm', got {kind!r}")
        if kind == "utmk" or (kind == "auto" and in_korea(lat_deg, lon_deg)):
            return cls(UTMK_EPSG)
        return cls(utm_epsg(lat_deg, lon_deg))

    def to_grid(self, lat_deg, lon_deg):
        """(easting_m, northing_m) of WGS84 points (scalars or arrays)."""
        return self._to_grid.transform(lon_deg, lat_deg)

    def to_geodetic(self, easting_m, northing_m):
        """(lat_deg, lon_deg) of grid points."""
        lon, lat = self._to_geo.transform(easting_m, northing_m)
        return lat, lon

    def convergence_and_scale(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """Meridian convergence and point scale of the grid at a point.

        Returns
        -------
        (convergence_deg, scale)
            ``convergence_deg`` as pyproj reports it: a true bearing is the grid
            bearing plus this angle (about +0.92° at Busan, east of UTM-K's central
            meridian 127.5° E); ``scale`` is the grid's point scale factor.
        """
        factors = self._proj.get_factors(lon_deg, lat_deg)
        return float(factors.meridian_convergence), float(factors.meridional_scale)


class LocalNedFrame:
    """A local north-east frame about an origin, built on UTM-K or UTM.

    ``to_ned`` maps WGS84 points to metres north and east of the origin, true-north
    aligned: grid offsets are rotated by the meridian convergence at the origin and
    divided by the point scale.  Over a few hundred metres the residual is millimetres.

    Parameters
    ----------
    origin_lat_deg, origin_lon_deg : float
        The origin (home), WGS84 degrees.
    projection : {"auto", "utmk", "utm"}
        ``auto`` picks UTM-K inside Korea and the origin's UTM zone elsewhere.
    """

    def __init__(self, origin_lat_deg: float, origin_lon_deg: float, projection: Literal["auto", "utmk", "utm"] = "auto") -> None:
        self.origin_lat_deg = float(origin_lat_deg)
        self.origin_lon_deg = float(origin_lon_deg)
        self.grid = GridProjection.for_point(origin_lat_deg, origin_lon_deg, projection)
        self.origin_easting_m, self.origin_northing_m = self.grid.to_grid(origin_lat_deg, origin_lon_deg)
        conv_deg, scale = self.grid.convergence_and_scale(origin_lat_deg, origin_lon_deg)
        self.grid_convergence_deg = conv_deg
        self.point_scale = scale
        # true bearing = grid bearing + convergence: rotate grid offsets by +convergence.
        c = math.radians(conv_deg)
        self._cos, self._sin = math.cos(c), math.sin(c)

    @property
    def epsg(self) -> int:
        return self.grid.epsg

    def to_ned(self, lat_deg, lon_deg):
        """(north_m, east_m) of WGS84 points (scalars or arrays) about the origin."""
        e, n = self.grid.to_grid(lat_deg, lon_deg)
        # A point the projection cannot take (a latitude beyond ±90°) comes back as inf:
        # its north and east are then not finite, which callers test, without a warning.
        with np.errstate(invalid="ignore", over="ignore"):
            de = (np.asarray(e) - self.origin_easting_m) / self.point_scale
            dn = (np.asarray(n) - self.origin_northing_m) / self.point_scale
            # Rotate grid axes onto true north: a grid bearing b is a true bearing b + conv.
            north = dn * self._cos - de * self._sin
            east = dn * self._sin + de * self._cos
        if np.ndim(north) == 0:
            return float(north), float(east)
        return north, east

    def to_geodetic(self, north_m, east_m):
        """(lat_deg, lon_deg) of local NED points."""
        n = np.asarray(north_m, dtype=float)
        e = np.asarray(east_m, dtype=float)
        dn = n * self._cos + e * self._sin
        de = -n * self._sin + e * self._cos
        lat, lon = self.grid.to_geodetic(
            self.origin_easting_m + de * self.point_scale, self.origin_northing_m + dn * self.point_scale
        )
        if np.ndim(lat) == 0:
            return float(lat), float(lon)
        return lat, lon
