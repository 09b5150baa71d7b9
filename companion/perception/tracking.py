"""Moving obstacles: compact LiDAR clusters tracked across scans, and their predicted sweep.

The paper handles static obstacles only (its first named limit): a buoy drifting across the
track is planned around where it *is*, and the boat steers into where it *will be*.  Here,
with no clock and no I/O like the other cores:

1. :func:`scan_clusters` cuts a scan into clusters of neighbouring returns (a range jump of
   more than ``cluster_gap_m`` or more than ``bridge_beams`` beams in a row with no return
   ends one: a lost beam does not split a buoy in two) and keeps the compact ones
   (chord no longer than ``max_extent_m``: buoys, boats, swimmers — walls and quays are
   structures and are not tracked; the chord is widened by one beam's arc, as the outermost
   hits lie inside the silhouette) that stand in front of what is beside them (the beams
   next to both edges return nothing or something farther: a wall seen at a slant breaks
   into short pieces, each nearer than the next, which must not be taken for objects).  A
   cluster's centre lies along the middle of its silhouette, a radius ρ (half the chord)
   beyond its nearest return: where a round object's centre is.
2. :func:`track_step` places the clusters in local NED with the boat's estimated pose and
   keeps one constant-velocity Kalman filter per track and per axis (closed form:
   four numbers per axis; a few microseconds a track), associating each cluster with the
   nearest predicted track within ``gate_m``.  A track unseen for ``max_age_s`` is dropped.
3. :func:`moving_tracks` keeps the confirmed tracks (``min_hits`` updates) whose speed is
   at least ``min_speed_m_s``, known to better than ``max_speed_sigma_m_s``, and which have
   gone farther from where they were first seen than ``min_travel_m`` and than their own
   size: a static buoy seen from a boat whose position estimate wanders, or a box whose
   seen outline changes as the boat goes by, must not look like a moving one.
4. :func:`inject_predicted` adds, to a copy of the scan, the positions a moving obstacle
   will pass through from now until the boat could get there (the straight-line time at the
   boat's speed, times ``horizon_factor``, at most ``horizon_s``), sampled every
   ``sample_s`` and widened by its radius plus ``margin_m`` (but not the part of the path
   within ``clear_of_boat_m`` of the boat: a head-on obstacle must not box the boat in on
   its own path).  Any planner downstream then
   avoids the obstacle's path as it avoids a wall: it passes behind a crossing buoy, not in
   front of it, and slows down when the path lies across its way.

The loops of steps 1-4 are compiled (:mod:`companion.perception._tracking_kernels`).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from companion.param_schema import ParamSet, param
from companion.perception import _tracking_kernels


@dataclass(frozen=True, slots=True)
class TrackingParams(ParamSet):
    """Parameters of moving-obstacle tracking (all ours: the paper has none)."""

    enabled: bool = param(True, gcs="TRK_ENABLE", cite="ours (paper: static obstacles only, its first named limit)",
                          doc="track compact LiDAR clusters across scans and plan around the path of those that move")
    cluster_gap_m: float = param(0.5, lo=0.05, hi=5.0, unit="m", doc="a range jump beyond this ends a cluster ...")
    bridge_beams: int = param(2, lo=0, hi=10, doc="... as do more than this many beams in a row with no return")
    max_extent_m: float = param(2.0, lo=0.1, hi=20.0, unit="m", gcs="TRK_MAX_EXT_M",
                                doc="clusters longer than this are structures (walls, quays) and are not tracked")
    gate_m: float = param(1.2, lo=0.1, hi=10.0, unit="m", gcs="TRK_GATE_M",
                          doc="a cluster this near a track's predicted position belongs to it")
    accel_sigma_m_s2: float = param(0.3, lo=0.01, hi=10.0, unit="m/s^2", doc="the tracks' constant-velocity filters: white acceleration ...")
    meas_sigma_m: float = param(0.2, lo=0.01, hi=5.0, unit="m", doc="... and the noise of a cluster's centre")
    min_hits: int = param(10, lo=1, hi=100, gcs="TRK_MIN_HITS", doc="updates (1 s at 10 Hz) before a track may count as moving ...")
    min_speed_m_s: float = param(0.3, lo=0.0, hi=10.0, unit="m/s", gcs="TRK_MIN_SPD",
                                 doc="... at this speed or more, relative to the motion the tracks share (the boat's own position error) ...")
    min_travel_m: float = param(1.0, lo=0.0, hi=20.0, unit="m", gcs="TRK_MIN_TRAVEL",
                                doc="... having gone at least this far, and farther than its own size, from where it was first seen ...")
    max_speed_sigma_m_s: float = param(0.2, lo=0.01, hi=10.0, unit="m/s", doc="... with its speed known to this")
    max_age_s: float = param(1.0, lo=0.1, hi=10.0, unit="s", doc="a track unseen this long is dropped")
    horizon_s: float = param(30.0, lo=0.0, hi=60.0, unit="s", gcs="TRK_HORIZON_S",
                             doc="a moving obstacle's path is swept at most this far ahead ...")
    horizon_factor: float = param(10.0, lo=0.1, hi=20.0,
                                  doc="... and at most this many times the time the boat needs to get there")
    sample_s: float = param(0.25, lo=0.05, hi=5.0, unit="s", doc="the path is sampled this often")
    margin_m: float = param(0.3, lo=0.0, hi=5.0, unit="m", gcs="TRK_MARGIN_M",
                            doc="the swept path is this much wider than the obstacle on each side")
    clear_of_boat_m: float = param(1.5, lo=0.0, hi=10.0, unit="m",
                                   doc="the path within this distance of the boat is left open (a head-on obstacle must not box it in)")
    remember_hits: int = param(3, lo=0, hi=100, doc="a track seen this often that drops out of view where the tilt may hide it "
                                                     "is put back where it was, until max_age_s (0: never)")


class Clusters(NamedTuple):
    """The compact clusters of one scan, in local NED: estimated centres and radii (arrays)."""

    north_m: np.ndarray
    east_m: np.ndarray
    radius_m: np.ndarray

    def __len__(self) -> int:
        return int(self.north_m.size)


NO_CLUSTERS = Clusters(np.empty(0), np.empty(0), np.empty(0))


class Track(NamedTuple):
    """One tracked obstacle: a constant-velocity filter per axis, in local NED.

    ``p_north``/``p_east`` are the axes' covariances (position², position·velocity,
    velocity²) in m², m²/s, m²/s².
    """

    track_id: int
    t_s: float
    north_m: float
    east_m: float
    vel_north_m_s: float
    vel_east_m_s: float
    p_north: tuple[float, float, float]
    p_east: tuple[float, float, float]
    radius_m: float
    hits: int
    first_north_m: float | None = None  # where the track was started (None: not known)
    first_east_m: float | None = None

    @property
    def travel_m(self) -> float | None:
        """How far the track has gone from where it started (None if that is not known)."""
        if self.first_north_m is None or self.first_east_m is None:
            return None
        return math.hypot(self.north_m - self.first_north_m, self.east_m - self.first_east_m)

    @property
    def speed_m_s(self) -> float:
        return math.hypot(self.vel_north_m_s, self.vel_east_m_s)

    @property
    def speed_sigma_m_s(self) -> float:
        """A scalar bound on the speed's standard deviation (the larger axis)."""
        return math.sqrt(max(self.p_north[2], self.p_east[2]))


class TrackSet(NamedTuple):
    """All tracks and the next free id (the tracker's whole state)."""

    tracks: tuple[Track, ...] = ()
    next_id: int = 1


def scan_clusters(angles_ccw_deg: np.ndarray, ranges_m: np.ndarray, north_m: float, east_m: float,
                  heading_deg: float, range_min_m: float, range_max_m: float,
                  params: TrackingParams = TrackingParams()) -> Clusters:
    """Compact clusters of a scan (sorted by angle), as centres in local NED.

    Returns beyond ``[range_min_m, range_max_m]``, 0, NaN and inf are no return.  In a full
    circle a cluster straddling the end and the start of the array is one cluster.  No
    Python loop over beams or clusters.
    """
    a = np.asarray(angles_ccw_deg, dtype=float)
    r = np.asarray(ranges_m, dtype=float)
    if a.ndim != 1 or r.shape != a.shape:
        raise ValueError(f"angles and ranges must be 1-D and equally long, got {a.shape} and {r.shape}")
    found = _tracking_kernels.scan_clusters(a, r, north_m, east_m, heading_deg, range_min_m, range_max_m,
                                            params.cluster_gap_m, params.bridge_beams, params.max_extent_m)
    return NO_CLUSTERS if found is None else Clusters(*found)


def track_step(tracks: TrackSet, clusters: Clusters, t_s: float, params: TrackingParams = TrackingParams()) -> TrackSet:
    """Predict every track to ``t_s``, associate the clusters, update, start and drop tracks.

    Association is greedy nearest-neighbour within ``gate_m``, the closest pairs first.
    """
    trs = tracks.tracks
    if len(clusters) == 0:
        if not trs:
            return tracks
        if type(trs) is tuple:  # every track coasts: with none too old, the tracks are unchanged
            max_age_s = params.max_age_s
            for tr in trs:
                dt = t_s - tr.t_s
                if dt < 0.0:  # time went back (a log replayed, a clock reset): start over
                    return TrackSet((), tracks.next_id)
                if not dt <= max_age_s:
                    break  # one is dropped: the full step below
            else:
                return tracks
    q = params.accel_sigma_m_s2 ** 2
    r = params.meas_sigma_m ** 2
    cn_, ce_, cr_ = (_as_vector(v) for v in clusters)
    stepped = _tracking_kernels.track_step(tuple(tracks.tracks), cn_, ce_, cr_, t_s, q, r, params.gate_m,
                                           params.max_age_s, tracks.next_id, Track)
    return TrackSet((), tracks.next_id) if stepped is None else TrackSet(*stepped)


_FLOAT64 = np.dtype(np.float64)


def _as_vector(x: object) -> np.ndarray:
    """``x`` as a 1-D array of native float64 (what the compiled tracker takes)."""
    if type(x) is np.ndarray and x.dtype == _FLOAT64 and x.ndim == 1:
        return x
    return np.ascontiguousarray(x, dtype=float).reshape(-1)


#: Confirmed tracks needed before their shared velocity counts as the boat's own error.
MIN_TRACKS_FOR_COMMON = 3


def moving_tracks(tracks: TrackSet, params: TrackingParams = TrackingParams()) -> tuple[Track, ...]:
    """The confirmed tracks that move: enough updates, fast enough, speed known well enough.

    Velocities are taken relative to the velocity the confirmed tracks share, the error of
    the boat's own motion: every static object seen from a boat whose position estimate
    wanders (a GPS bias that drifts, the filter's corrections) appears to move with minus
    that wander.  With at least :data:`MIN_TRACKS_FOR_COMMON` confirmed tracks, most of them
    are static (a buoy field, moored boats), so the per-axis median of their velocities is
    that apparent motion; with fewer there is no telling it from real motion, and it is
    taken as zero.  The tracks returned carry the corrected velocity.
    """
    return _tracking_kernels.moving_tracks(tuple(tracks.tracks), params.min_hits, params.max_speed_sigma_m_s ** 2,
                                           params.min_travel_m, params.min_speed_m_s, MIN_TRACKS_FOR_COMMON)


def remembered_tracks(tracks: TrackSet, t_s: float, moving: tuple[Track, ...],
                      params: TrackingParams = TrackingParams()) -> tuple[Track, ...]:
    """The tracks not seen in the scan of ``t_s`` that are still kept: obstacles out of view.

    A buoy drops out of a scan for a scan or a few — a tilted scan plane passes over it in
    waves, another buoy hides it, its returns drop out — while it is still there.  Those
    with at least ``remember_hits`` updates are returned as still (velocity zero) where they
    were last seen, or, if they are among ``moving``, with their (corrected) velocity, so
    that :func:`inject_remembered` can put them back into the scan until ``max_age_s``.
    """
    if params.remember_hits <= 0:
        return ()
    moving_by_id = {tr.track_id: tr for tr in moving}
    out = []
    for tr in tracks.tracks:
        if tr.t_s < t_s and tr.hits >= params.remember_hits:
            out.append(moving_by_id.get(tr.track_id, tr._replace(vel_north_m_s=0.0, vel_east_m_s=0.0)))
    return tuple(out)


@functools.lru_cache(maxsize=16)
def _remembered_params(params: TrackingParams) -> TrackingParams:
    return replace(params, horizon_s=0.0, margin_m=0.0, clear_of_boat_m=0.0)


def inject_remembered(angles_ccw_deg: np.ndarray, ranges_m: np.ndarray, remembered: tuple[Track, ...], t_s: float,
                      north_m: float, east_m: float, heading_deg: float, range_max_m: float,
                      params: TrackingParams = TrackingParams()) -> np.ndarray:
    """The scan's ranges with the obstacles out of view put back, each as it was last seen
    (its radius, where it has got to at ``t_s``): :func:`inject_predicted` with no sweep and
    no margin.  Without any, the input array itself."""
    if not remembered:
        return ranges_m
    return inject_predicted(angles_ccw_deg, ranges_m, remembered, t_s, north_m, east_m, heading_deg, None,
                            range_max_m, _remembered_params(params))


def inject_predicted(angles_ccw_deg: np.ndarray, ranges_m: np.ndarray, moving: tuple[Track, ...], t_s: float,
                     north_m: float, east_m: float, heading_deg: float, boat_speed_m_s: float | None,
                     range_max_m: float, params: TrackingParams = TrackingParams()) -> np.ndarray:
    """The scan's ranges with the moving obstacles' predicted paths added as returns.

    Each track is swept from its position now (predicted from its last update to ``t_s``)
    to where it will be after ``T = min(horizon_s, horizon_factor · d / v)``, where d is its
    distance and v the boat's speed (at least 0.5 m/s), sampled every ``sample_s``; each
    sample blocks the beams within ``asin((ρ + margin) / d)`` of its bearing at range
    ``d − ρ``.  A beam keeps its own return where that is nearer.  Returns a new array (the
    input is not changed); without moving tracks, the input array itself.
    """
    if not moving:
        return ranges_m
    a = np.asarray(angles_ccw_deg, dtype=float)
    r = np.array(ranges_m, dtype=float)
    v_boat = max(0.5, boat_speed_m_s or 0.0)
    if a.ndim != 1 or r.shape != a.shape:
        raise ValueError(f"angles and ranges must be 1-D and equally long, got {a.shape} and {r.shape}")
    _tracking_kernels.inject_predicted(a, r, tuple(moving), t_s, north_m, east_m, heading_deg, v_boat, range_max_m,
                                       params.horizon_s, params.horizon_factor, params.sample_s, params.margin_m,
                                       params.clear_of_boat_m)
    return r
