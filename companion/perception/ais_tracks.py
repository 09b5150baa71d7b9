"""Vessels heard on AIS, fused with the LiDAR's tracks into one numbered list of contacts.

The LiDAR sees 12 m; a vessel's AIS transponder reports its position, course and speed
from afar (every 2-10 s under way, relayed by the flight controller as AIS_VESSEL).
With no clock and no I/O, like the other cores:

1. :class:`AisTrackSet` keeps one :class:`AisTrack` per MMSI, in local NED: the newest
   report (position, velocity over ground, size), dead-reckoned to any later time.  A
   report older than the one held is ignored; a track not heard from for
   ``timeout_s`` is deleted (:meth:`AisTrackSet.expire`).
2. :func:`update_contacts` joins them with the LiDAR's confirmed tracks
   (:class:`companion.perception.tracking.Track`, at least ``min_hits`` updates): an AIS
   track whose dead-reckoned position lies within ``fuse_gate_m`` of a LiDAR track is the
   same vessel (greedy nearest pairs, pairs already fused first).  Each contact has a
   number that it keeps: a fused contact keeps the number the first of its two tracks
   had.  Further LiDAR tracks within the gate of a fused AIS track (a hull seen as two
   clusters) belong to that contact too.  A fused contact takes its position from the LiDAR (centimetres, in the boat's
   own frame) and its velocity from AIS (the vessel's own GPS, better than a LiDAR
   track's first seconds).  Contacts new at this step are returned: their confirmation.
3. :func:`cpa` is the closest point of approach of a contact and the boat, each at
   constant velocity; :func:`most_dangerous` the contact that comes within
   ``collision_radius_m`` soonest, inside ``collision_horizon_s``.
4. :func:`ais_moving_tracks` gives the contacts heard on AIS in the LiDAR tracks' form,
   so that the planner sweeps their predicted paths as it does a moving buoy's
   (:func:`companion.perception.tracking.inject_predicted`) and the rules of the road take
   them as targets; :func:`without_fused` drops the LiDAR tracks they stand for, as the
   contact table fused them (:func:`fused_lidar_ids`; both in an :class:`AisPlan`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from companion.param_schema import ParamSet, param
from companion.perception.tracking import Track, TrackingParams, TrackSet

__all__ = [
    "AisParams",
    "AisPlan",
    "AisReport",
    "AisTrack",
    "AisTrackSet",
    "Contact",
    "ContactTable",
    "Threat",
    "ais_moving_tracks",
    "fused_lidar_ids",
    "without_fused",
    "contacts_step",
    "cpa",
    "most_dangerous",
    "update_contacts",
]


@dataclass(frozen=True, slots=True)
class AisParams(ParamSet):
    """The ``[ais]`` section: AIS tracks, their fusion with the LiDAR's and the collision warning (ours)."""

    enabled: bool = param(True, gcs="AIS_ENABLE", cite="ours (the paper has no AIS)",
                          doc="keep AIS tracks, fuse them with the LiDAR's, send contacts as ADSB_VEHICLE and COLLISION")
    timeout_s: float = param(30.0, lo=1.0, hi=600.0, unit="s", gcs="AIS_TIMEOUT_S",
                             doc="an AIS track not heard from this long is deleted (three class A reports at 10 s)")
    fuse_gate_m: float = param(3.0, lo=0.1, hi=50.0, unit="m", gcs="AIS_FUSE_GATE_M",
                               doc="an AIS track this near a confirmed LiDAR track is the same vessel (AIS positions: GPS, a few m)")
    plan: bool = param(True, gcs="AIS_PLAN",
                       doc="the planner sweeps the predicted paths of vessels heard on AIS, as it does a moving buoy's")
    collision_radius_m: float = param(3.0, lo=0.1, hi=500.0, unit="m", gcs="AIS_CPA_M",
                                      doc="a contact whose closest approach is nearer than this is a collision threat (COLLISION) ...")
    collision_horizon_s: float = param(60.0, lo=1.0, hi=600.0, unit="s", gcs="AIS_CPA_HOR_S",
                                       doc="... if it comes within this time ...")
    high_threat_s: float = param(20.0, lo=1.0, hi=600.0, unit="s", doc="... and a high one within this time")


@dataclass(frozen=True, slots=True)
class AisReport:
    """One AIS position report in local NED.

    ``t_s`` is when it was received (the flight controller's clock) less its age (the
    message's time since last contact); velocity over ground m/s, None where the report
    says it is not valid; length and beam m, None where unknown.
    """

    mmsi: int
    t_s: float
    north_m: float
    east_m: float
    vel_north_m_s: float | None
    vel_east_m_s: float | None
    length_m: float | None = None
    beam_m: float | None = None
    name: str = ""
    callsign: str = ""

    def __post_init__(self) -> None:
        for name in ("t_s", "north_m", "east_m"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v!r}")
        for name in ("vel_north_m_s", "vel_east_m_s", "length_m", "beam_m"):
            v = getattr(self, name)
            if v is not None and not math.isfinite(v):
                raise ValueError(f"{name} must be finite or None, got {v!r}")


#: Size taken for a vessel whose report gives none, m (a small craft).
DEFAULT_LENGTH_M = 2.0


@dataclass(frozen=True, slots=True)
class AisTrack:
    """A vessel heard on AIS: its newest report, dead-reckoned (local NED, m, m/s)."""

    mmsi: int
    t_s: float  # time of the newest report
    north_m: float
    east_m: float
    vel_north_m_s: float
    vel_east_m_s: float
    length_m: float
    beam_m: float
    name: str
    callsign: str
    first_t_s: float
    reports: int

    def position_at(self, t_s: float) -> tuple[float, float]:
        """Where it is at ``t_s`` at its reported velocity (no extrapolation backwards)."""
        dt = max(0.0, t_s - self.t_s)
        return self.north_m + self.vel_north_m_s * dt, self.east_m + self.vel_east_m_s * dt

    @property
    def radius_m(self) -> float:
        """Half the hull's diagonal, m: a circle that holds the hull whatever its heading."""
        return 0.5 * math.hypot(self.length_m, self.beam_m)


@dataclass(frozen=True, slots=True)
class AisTrackSet:
    """The vessels heard on AIS, by MMSI (the whole state)."""

    tracks: tuple[AisTrack, ...] = ()

    def update(self, report: AisReport) -> AisTrackSet:
        """Take one report: a new track, or the newer state of one held (an older report is ignored)."""
        old = next((tr for tr in self.tracks if tr.mmsi == report.mmsi), None)
        if old is not None and report.t_s < old.t_s:
            return self
        vn = report.vel_north_m_s if report.vel_north_m_s is not None else 0.0
        ve = report.vel_east_m_s if report.vel_east_m_s is not None else 0.0
        length = report.length_m if report.length_m is not None else (old.length_m if old else DEFAULT_LENGTH_M)
        beam = report.beam_m if report.beam_m is not None else (old.beam_m if old else 0.4 * length)
        new = AisTrack(report.mmsi, report.t_s, report.north_m, report.east_m, vn, ve, length, beam,
                       report.name or (old.name if old else ""), report.callsign or (old.callsign if old else ""),
                       old.first_t_s if old else report.t_s, (old.reports if old else 0) + 1)
        rest = tuple(tr for tr in self.tracks if tr.mmsi != report.mmsi)
        return AisTrackSet(tuple(sorted((*rest, new), key=lambda tr: tr.first_t_s)))

    def expire(self, t_s: float, params: AisParams = AisParams()) -> AisTrackSet:
        """Without the tracks not heard from for longer than ``timeout_s`` (or heard "after"
        ``t_s``: the clock went back, a restarted flight controller)."""
        kept = tuple(tr for tr in self.tracks if 0.0 <= t_s - tr.t_s <= params.timeout_s
                     or -1e-6 < t_s - tr.t_s < 0.0)
        return self if len(kept) == len(self.tracks) else AisTrackSet(kept)


@dataclass(frozen=True, slots=True)
class Contact:
    """One vessel or obstacle as the ground station sees it: a number and an earth-frame state.

    ``source`` is ``"lidar"``, ``"ais"`` or ``"fused"``; ``t_s`` the time of the state (the
    step's); ``last_seen_t_s`` of the newest measurement (a scan or a report);
    ``confirmed_t_s`` when the contact got its number.
    """

    contact_id: int
    source: str
    t_s: float
    north_m: float
    east_m: float
    vel_north_m_s: float
    vel_east_m_s: float
    radius_m: float
    last_seen_t_s: float
    confirmed_t_s: float
    lidar_id: int | None = None
    mmsi: int | None = None
    name: str = ""

    @property
    def speed_m_s(self) -> float:
        return math.hypot(self.vel_north_m_s, self.vel_east_m_s)

    @property
    def course_deg(self) -> float:
        """Course over ground, [0, 360) clockwise from north (0 at rest)."""
        return math.degrees(math.atan2(self.vel_east_m_s, self.vel_north_m_s)) % 360.0


@dataclass(frozen=True, slots=True)
class ContactTable:
    """The numbered contacts and which track each number stands for (the whole state)."""

    contacts: tuple[Contact, ...] = ()
    lidar_ids: tuple[tuple[int, int], ...] = ()  # (LiDAR track id, contact id)
    ais_ids: tuple[tuple[int, int], ...] = ()  # (MMSI, contact id)
    pairs: tuple[tuple[int, int], ...] = ()  # (MMSI, LiDAR track id) fused at the last step
    next_id: int = 1


def _pairs(ais: list[tuple[AisTrack, tuple[float, float]]], lidar: list[Track], previous: set[tuple[int, int]],
           gate_m: float) -> list[tuple[int, int]]:
    """Greedy nearest (MMSI, LiDAR id) pairs within ``gate_m``, the pairs fused before first."""
    candidates = []
    for a, (an, ae) in ais:
        for tr in lidar:
            d = math.hypot(an - tr.north_m, ae - tr.east_m)
            if d <= gate_m:
                candidates.append((0 if (a.mmsi, tr.track_id) in previous else 1, d, a.mmsi, tr.track_id))
    candidates.sort()
    used_a: set[int] = set()
    used_l: set[int] = set()
    out = []
    for _, _, mmsi, lid in candidates:
        if mmsi in used_a or lid in used_l:
            continue
        used_a.add(mmsi)
        used_l.add(lid)
        out.append((mmsi, lid))
    return out


def update_contacts(table: ContactTable, t_s: float, lidar_tracks: tuple[Track, ...], ais: AisTrackSet,
                    min_hits: int, params: AisParams = AisParams()) -> tuple[ContactTable, tuple[Contact, ...]]:
    """The contacts at ``t_s`` from the LiDAR's tracks and the AIS tracks (module docstring, step 2).

    Parameters
    ----------
    table : ContactTable
        The previous step's table.
    t_s : float
        Time of the step, s.
    lidar_tracks : tuple of Track
        The LiDAR tracker's tracks (all: those with fewer than ``min_hits`` updates are
        not contacts yet).
    ais : AisTrackSet
        The AIS tracks (already expired to ``t_s``).
    min_hits : int
        Updates a LiDAR track needs to be a contact (``tracking.min_hits``).

    Returns
    -------
    table : ContactTable
        The new table.
    confirmed : tuple of Contact
        The contacts that got their number at this step.
    """
    confirmed_lidar = [tr for tr in lidar_tracks if tr.hits >= min_hits]
    ais_now = [(a, a.position_at(t_s)) for a in ais.tracks]
    pairs = _pairs(ais_now, confirmed_lidar, set(table.pairs), params.fuse_gate_m)
    lidar_of = {mmsi: lid for mmsi, lid in pairs}
    fused_lidar = set(lidar_of.values())
    # A vessel the LiDAR sees as two tracks (its outline seen from a new side, a long hull
    # in pieces): the tracks beyond its pair within the gate are the same vessel too.
    absorbed: dict[int, int] = {}
    for tr in confirmed_lidar:
        if tr.track_id in fused_lidar:
            continue
        near = [(math.hypot(an - tr.north_m, ae - tr.east_m), a.mmsi) for a, (an, ae) in ais_now
                if a.mmsi in lidar_of]
        near = [x for x in near if x[0] <= params.fuse_gate_m]
        if near:
            absorbed[tr.track_id] = min(near)[1]
    old_lidar, old_ais = dict(table.lidar_ids), dict(table.ais_ids)
    old_contacts = {c.contact_id: c for c in table.contacts}
    next_id = table.next_id
    lidar_ids: dict[int, int] = {}
    ais_ids: dict[int, int] = {}
    contacts: list[Contact] = []
    new: list[Contact] = []

    used: set[int] = set()

    def number(*candidates: int | None) -> tuple[int, bool]:
        nonlocal next_id
        known = [c for c in candidates if c is not None and c in old_contacts and c not in used]
        if known:  # the number of the track confirmed first
            cid = min(known, key=lambda c: (old_contacts[c].confirmed_t_s, c))
            used.add(cid)
            return cid, False
        next_id += 1
        used.add(next_id - 1)
        return next_id - 1, True

    for a, (an, ae) in ais_now:
        lid = lidar_of.get(a.mmsi)
        paired = next((x for x in confirmed_lidar if x.track_id == lid), None) if lid is not None else None
        cid, is_new = number(old_ais.get(a.mmsi), old_lidar.get(lid) if lid is not None else None)
        ais_ids[a.mmsi] = cid
        prev = old_contacts.get(cid)
        if paired is not None:
            lidar_ids[paired.track_id] = cid
            age = max(0.0, t_s - paired.t_s)
            c = Contact(cid, "fused", t_s, paired.north_m + paired.vel_north_m_s * age, paired.east_m + paired.vel_east_m_s * age,
                        a.vel_north_m_s, a.vel_east_m_s, max(a.radius_m, paired.radius_m), max(a.t_s, paired.t_s),
                        prev.confirmed_t_s if prev else t_s, paired.track_id, a.mmsi, a.name)
        else:
            c = Contact(cid, "ais", t_s, an, ae, a.vel_north_m_s, a.vel_east_m_s, a.radius_m, a.t_s,
                        prev.confirmed_t_s if prev else t_s, None, a.mmsi, a.name)
        contacts.append(c)
        if is_new:
            new.append(c)
    for lid, mmsi in absorbed.items():
        lidar_ids[lid] = ais_ids[mmsi]
    for tr in confirmed_lidar:
        if tr.track_id in fused_lidar or tr.track_id in absorbed:
            continue
        cid, is_new = number(old_lidar.get(tr.track_id))  # a number taken by an AIS track this step: a new one
        lidar_ids[tr.track_id] = cid
        prev = old_contacts.get(cid)
        age = max(0.0, t_s - tr.t_s)
        c = Contact(cid, "lidar", t_s, tr.north_m + tr.vel_north_m_s * age, tr.east_m + tr.vel_east_m_s * age,
                    tr.vel_north_m_s, tr.vel_east_m_s, tr.radius_m, tr.t_s,
                    prev.confirmed_t_s if prev and not is_new else t_s, tr.track_id, None, "")
        contacts.append(c)
        if is_new:
            new.append(c)
    contacts.sort(key=lambda c: c.contact_id)
    out = ContactTable(tuple(contacts), tuple(sorted(lidar_ids.items())), tuple(sorted(ais_ids.items())),
                       tuple(sorted(pairs)), next_id)
    return out, tuple(new)


@dataclass(frozen=True, slots=True)
class Threat:
    """A contact on a collision course: time to and distance at the closest point of approach."""

    contact: Contact
    tcpa_s: float
    dcpa_m: float
    high: bool


def cpa(rel_north_m: float, rel_east_m: float, rel_vel_north_m_s: float,
        rel_vel_east_m_s: float) -> tuple[float, float]:
    """Closest point of approach of a contact at a relative position and velocity (contact
    minus boat, m and m/s): (time to it, s, >= 0; distance then, m).

    With r the relative position and v the relative velocity, t = −(r·v)/|v|² (0 when
    they draw apart or do not move relative to each other) and d = |r + v t|.
    """
    v2 = rel_vel_north_m_s ** 2 + rel_vel_east_m_s ** 2
    t = 0.0
    if v2 > 1e-12:
        t = max(0.0, -(rel_north_m * rel_vel_north_m_s + rel_east_m * rel_vel_east_m_s) / v2)
    return t, math.hypot(rel_north_m + rel_vel_north_m_s * t, rel_east_m + rel_vel_east_m_s * t)


def most_dangerous(contacts: tuple[Contact, ...], north_m: float, east_m: float, vel_north_m_s: float,
                   vel_east_m_s: float, params: AisParams = AisParams()) -> Threat | None:
    """The contact that comes within ``collision_radius_m`` of the boat soonest (inside
    ``collision_horizon_s``), ties by the closer approach; None when none does.  ``high``:
    within ``high_threat_s``."""
    best: Threat | None = None
    for c in contacts:
        t, d = cpa(c.north_m - north_m, c.east_m - east_m, c.vel_north_m_s - vel_north_m_s,
                   c.vel_east_m_s - vel_east_m_s)
        if d > params.collision_radius_m or t > params.collision_horizon_s:
            continue
        if best is None or (t, d) < (best.tcpa_s, best.dcpa_m):
            best = Threat(c, t, d, t <= params.high_threat_s)
    return best


def ais_moving_tracks(table: ContactTable, ais: AisTrackSet, t_s: float) -> tuple[Track, ...]:
    """The contacts heard on AIS as LiDAR tracks (:class:`Track`), for the planner.

    An AIS-only contact is its AIS track dead-reckoned to ``t_s``; a fused one is its
    contact state (the LiDAR's position, AIS's velocity) dead-reckoned from its last
    update: the vessel's own report of its course and speed is steadier than a velocity
    estimated from a few scans, and the planner takes it in place of the LiDAR track
    (:func:`without_fused`).  The radius is the hull's half diagonal (the larger of the
    two for a fused contact).
    """
    out = []
    by_mmsi = {a.mmsi: a for a in ais.tracks}
    for c in table.contacts:
        if c.mmsi is None or c.mmsi not in by_mmsi:
            continue
        a = by_mmsi[c.mmsi]
        if c.source == "ais":
            n, e = a.position_at(t_s)
        elif c.source == "fused":
            dt = max(0.0, t_s - c.t_s)
            n, e = c.north_m + c.vel_north_m_s * dt, c.east_m + c.vel_east_m_s * dt
        else:
            continue
        out.append(Track(-c.contact_id, t_s, n, e, a.vel_north_m_s, a.vel_east_m_s, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                         c.radius_m, a.reports, a.north_m, a.east_m))
    return tuple(out)


def fused_lidar_ids(table: ContactTable) -> frozenset[int]:
    """The LiDAR track ids the table takes for vessels heard on AIS: each fused contact's
    pair and the tracks it absorbed (a hull seen as two clusters)."""
    heard = {c.contact_id for c in table.contacts if c.mmsi is not None}
    return frozenset(lid for lid, cid in table.lidar_ids if cid in heard)


def without_fused(lidar: tuple[Track, ...], fused_ids: frozenset[int]) -> tuple[Track, ...]:
    """The LiDAR tracks that stand for no AIS contact (:func:`fused_lidar_ids`, as the
    contact table decided it): a fused vessel is then planned around once, as
    :func:`ais_moving_tracks` gives it, with AIS's velocity."""
    if not fused_ids:
        return lidar
    return tuple(tr for tr in lidar if tr.track_id not in fused_ids)


@dataclass(frozen=True, slots=True)
class AisPlan:
    """What the planner takes of the contacts: the vessels heard on AIS as tracks
    (:func:`ais_moving_tracks`) and the LiDAR tracks they stand for (:func:`fused_lidar_ids`)."""

    tracks: tuple[Track, ...] = ()
    lidar_ids: frozenset[int] = frozenset()


def contacts_step(table: ContactTable, ais: AisTrackSet, t_s: float, lidar: TrackSet, tracking: TrackingParams,
                  params: AisParams = AisParams()) -> tuple[ContactTable, AisTrackSet, AisPlan, tuple[Contact, ...]]:
    """One update of everything above at ``t_s``, as the runtime and the in-process harness
    make it: the AIS tracks expired, the contacts from them and the LiDAR's tracks
    (confirmed at ``tracking.min_hits``), and the planner's share of them (an empty
    :class:`AisPlan` unless ``params.plan``).  Returns (contacts, AIS tracks, the plan's
    share, contacts new now)."""
    ais = ais.expire(t_s, params)
    table, new = update_contacts(table, t_s, lidar.tracks, ais, tracking.min_hits, params)
    planned = AisPlan()
    if params.plan:
        planned = AisPlan(ais_moving_tracks(table, ais, t_s), fused_lidar_ids(table))
    return table, ais, planned, new
