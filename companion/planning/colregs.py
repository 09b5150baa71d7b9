"""Rules of the road (COLREGs 13-17) for the vessels about the boat.

Pure, like the other planning cores: no I/O and no clock (time comes in as ``t_s``).
Once per step::

    targets (LiDAR tracks, AIS, ...)  ──► merge_targets ──► colregs_step(state, own pose, goal, t_s)
                                                              │  1. CPA/TCPA per target (closed form)
                                                              │  2. encounter mode per target, with hysteresis
                                                              │  3. heading × speed search: clear CPAs + the rules
                                                              ▼
                                                   ColregsDecision (heading, speed or None: unchanged)

A target is a plain :class:`Target` (north_m, east_m, vel_north_m_s, vel_east_m_s,
length_m, beam_m, source, target_id), local NED about home: LiDAR tracks and AIS reports
both map to it, so the planner does not know where a target came from.

1. **CPA/TCPA** (:func:`cpa_tcpa`): with the target's position ``p`` and velocity
   ``v`` relative to the boat, ``tcpa = -p·v / |v|²`` and ``cpa = |p + v·tcpa|``; a
   TCPA in the past (the range opening) gives the range now.
2. **Encounters** (:func:`classify`), with MOOS-IvP's thresholds
   (``moos-ivp/moos-ivp``, ``ivp/src/lib_behaviors-colregs/BHV_AvdColregsV22.cpp``,
   ``checkModeOvertaking``, ``checkModeHeadOn``, ``checkModeGiveWay``,
   ``checkModeStandOn``), where β is the target's bearing relative to our bow and α
   ours relative to its bow, both in [0, 360):

   - ``overtaking`` (Rule 13, we overtake): α within 180° ± 67.5° (112.5°-247.5°),
     range closing;
   - ``head-on`` (Rule 14): |β| ≤ 12° and |α| ≤ 12°;
   - ``overtaken`` (we are overtaken, Rule 13/17: stand on): β within 112.5°-247.5°,
     range closing;
   - ``give-way`` (Rule 15/16): β ≤ 112.5° (the target on our starboard side) and
     α ≥ 247.5° (we on its port side);
   - ``stand-on`` (Rule 15/17): β ≥ 247.5° and α ≤ 112.5°;
   - ``cpa``: a close approach no rule names (plain avoidance);
   - ``none``: the CPA clears ``pass_margin_m`` plus the hulls, the range opens, or
     the target is beyond ``active_range_m`` (head-on: twice that, as MOOS-IvP).

   A mode is kept until the encounter is clear -- the range opening and beyond
   ``release_range_m`` -- as MOOS-IvP's release conditions keep it (entry and release
   differ, so that the mode does not thrash).
3. **The search** (:func:`colregs_step`): every heading on the planner's grid
   (``heading_step_deg``) at each of ``speed_fractions`` of the speed the mission asks
   for.  A candidate keeps the present course while it turns (at ``turn_rate_deg_s``), then
   goes on its own.  Its CPA with each target within ``horizon_s`` must clear the hulls
   plus ``pass_margin_m`` (at close quarters -- a target first known with a TCPA under
   ``close_quarters_tcpa_s`` -- ``close_quarters_fraction`` of the range it was first
   known at).  A LiDAR target's CPA is the least over its estimated velocity and that
   velocity off by ``lidar_velocity_error_m_s`` ahead, astern and to either side of its
   course (a few seconds of noisy centres, the boat's own position error in them).  The
   rules add costs (in degrees of deviation):

   - give-way and head-on: no alteration to port, and until an alteration of
     ``min_alteration_deg`` to starboard has been made, none smaller (Rule 16, "early
     and substantial action", Rule 8(b)); no passing ahead of a give-way target;
   - stand-on and overtaken: keep course and speed (Rule 17(a)(i)) until the CPA on that
     course falls under the pass distance within ``standon_act_tcpa_s``: the give-way
     vessel has not acted, and the boat acts (17(a)(ii)), never to port for a vessel on
     its port side (17(c));
   - overtaking: pass clear (the CPA test) on either side;
   - a target inside ``active_range_m`` with no risk on the present course, which we
     would give way to (or meet head-on) if there were: no turn to port, and no course
     crossing ahead of it.

   The cheapest candidate is the decision; without any encounter and with the goal
   clear, the decision is None and the boat steers as without targets.

The decision's heading is handed to the static planner as its goal
(:func:`companion.planning.safety_zone.plan_scan`), which keeps the swept-hull check on
walls and buoys: the rules choose where to go, the hull planner whether it can.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from companion.param_schema import ParamSet, param
from companion.types import frozen_constructor

MODES = ("none", "cpa", "overtaking", "overtaken", "head-on", "give-way", "stand-on")
#: NAMED_VALUE_FLOAT ``COLREG`` value of each mode (the strongest encounter's).
MODE_CODES = {"none": 0.0, "cpa": 1.0, "overtaking": 2.0, "overtaken": 3.0, "head-on": 4.0, "give-way": 5.0,
              "stand-on": 6.0}
_GIVE_WAY = ("head-on", "give-way")
_HOLD = ("stand-on", "overtaken")


MOOS = "MOOS-IvP BHV_AvdColregsV22 (moos-ivp/moos-ivp, ivp/src/lib_behaviors-colregs/BHV_AvdColregsV22.cpp)"


@dataclass(frozen=True, slots=True)
class ColregsParams(ParamSet):
    """Parameters of the rules of the road.

    Angles from MOOS-IvP's ``BHV_AvdColregsV22`` (moos-ivp/moos-ivp,
    ivp/src/lib_behaviors-colregs/BHV_AvdColregsV22.cpp): ``m_headon_abs_relbng_thresh``
    = 12°, ``m_overtaking_bng_range`` = 67.5° (the sector 112.5°-247.5° astern), the
    crossing limit 112.5° of ``checkModeGiveWay``/``checkModeStandOn``.  Distances are
    ours, for the boat's scale (10 m per nautical mile, 1 m/s for 10 kn): a pass of
    about 1 nautical mile, acting from 5.5 miles (MOOS-IvP's ``pwt_outer_dist`` 100 m is for
    its own vehicles' scale).  The alteration of at least 30° is the usual reading of
    Rule 8(b) "large enough to be readily apparent" (IMO's COLREG guidance; 30° is also the
    bound of MOOS-IvP's give-way objective).
    """

    enabled: bool = param(True, gcs="COLREG_ENABLE", cite="ours (paper: no other vessels)",
                          doc="give way, stand on and overtake by COLREGs 13-17 (LiDAR moving tracks, AIS)")
    headon_rel_bearing_deg: float = param(12.0, lo=0.0, hi=90.0, lo_open=True, unit="deg", gcs="COLREG_HEADON",
                                          cite=MOOS, doc="Rule 14: head-on when both relative bearings are within this")
    overtaking_half_sector_deg: float = param(67.5, lo=0.0, hi=90.0, lo_open=True, unit="deg", cite=MOOS,
                                              doc="Rule 13: overtaking from 180 +/- this of the other's bow")
    crossing_limit_deg: float = param(112.5, lo=0.0, hi=179.0, lo_open=True, unit="deg", cite=MOOS,
                                      doc="Rule 15: crossing with the other within this of the bow, on one side")
    active_range_m: float = param(55.0, lo=0.0, hi=2000.0, lo_open=True, unit="m", gcs="COLREG_RANGE_M",
                                  doc="encounters begin inside this (5.5 nm at 10 m per nm; head-on: twice this)")
    release_range_m: float = param(12.0, lo=0.0, hi=2000.0, lo_open=True, unit="m", cite=MOOS + " (the release)",
                                   doc="a mode holds until the range opens beyond this")
    pass_margin_m: float = param(8.5, lo=0.0, hi=1000.0, unit="m", gcs="COLREG_PASS_M",
                                 doc="pass at the two half lengths plus this, centre to centre (about 1 nm)")
    horizon_s: float = param(90.0, lo=1.0, hi=3600.0, unit="s", doc="CPAs within this time count")
    min_alteration_deg: float = param(30.0, lo=0.0, hi=90.0, unit="deg", gcs="COLREG_ALTER", cite="COLREGs Rule 8(b), 16",
                                      doc="give-way and head-on alter to starboard by at least this")
    standon_act_tcpa_s: float = param(25.0, lo=0.0, hi=3600.0, lo_open=True, unit="s", gcs="COLREG_SO_TCPA",
                                      cite="COLREGs Rule 17(a)(ii)",
                                      doc="stand-on acts when the CPA on its course is short and TCPA under this")
    hold_tolerance_deg: float = param(5.0, lo=0.0, hi=45.0, unit="deg", cite="COLREGs Rule 17(a)(i)",
                                      doc="the stand-on course is held within this")
    speed_fractions: tuple[float, ...] = param((1.0, 0.6, 0.3), lo=0.01, hi=1.0, kind="floats",
                                               doc="candidate speeds, fractions of the mission's (the first 1.0)")
    speed_cost_deg: float = param(60.0, lo=0.0, hi=1000.0, unit="deg", doc="going at no speed costs this course change")
    switch_cost_deg: float = param(10.0, lo=0.0, hi=180.0, unit="deg", doc="changing the decision costs this")
    rule_cost_deg: float = param(1000.0, lo=0.0, hi=1e6, unit="deg", doc="a candidate against a rule costs this")
    hold_cost_deg: float = param(300.0, lo=0.0, hi=1e6, unit="deg",
                                 doc="a stand-on candidate off its course and speed before acting costs this")
    clearance_cost_deg_per_m: float = param(10000.0, lo=0.0, hi=1e9, unit="deg/m",
                                            doc="each metre short of the pass distance costs this")
    fuse_gate_m: float = param(2.5, lo=0.0, hi=100.0, lo_open=True, unit="m",
                               doc="a LiDAR track this near an AIS (or other) target is the same vessel")
    lidar_min_speed_m_s: float = param(0.6, lo=0.0, hi=50.0, unit="m/s", gcs="COLREG_LID_SPD",
                                       doc="slower LiDAR tracks are no vessels under way (6 kn; a still buoy seen from "
                                           "a wandering position estimate seems to move at up to about 0.3 m/s)")
    ok_latest_tcpa_s: float = param(20.0, lo=0.0, hi=3600.0, unit="s",
                                    doc="judging a run (experiment imazu): a give-way manoeuvre begins above this TCPA")
    turn_rate_deg_s: float = param(30.0, lo=0.0, hi=360.0, lo_open=True, unit="deg/s",
                                   doc="the boat turns about this fast: a candidate's turn delays its new course")
    close_quarters_fraction: float = param(0.5, lo=0.0, hi=10.0, lo_open=True,
                                           doc="a target first known at close quarters: the pass asked is at most "
                                               "this x its range then")
    vessel_sweep_s: float = param(10.0, lo=0.0, hi=60.0, unit="s", gcs="COLREG_SWEEP_S",
                                  doc="a vessel heard on AIS is swept into the scan this far ahead (at most [tracking] "
                                      "horizon_s): the rules keep the pass from afar, the sweep the hull")
    close_quarters_tcpa_s: float = param(15.0, lo=0.0, hi=3600.0, lo_open=True, unit="s",
                                         doc="close quarters: a target first known with a TCPA under this")
    lidar_velocity_error_m_s: float = param(0.25, lo=0.0, hi=5.0, unit="m/s",
                                            doc="a LiDAR target's velocity may be off by this along and across its "
                                                "course: its CPA is the least of the five")
    lidar_keep_speed_m_s: float = param(0.35, lo=0.0, hi=50.0, unit="m/s",
                                        doc="a LiDAR track already taken for a vessel stays one down to this speed "
                                            "(at most lidar_min_speed_m_s)")

    def _check(self) -> None:
        if not self.speed_fractions or self.speed_fractions[0] != 1.0:
            self._refuse("speed_fractions", f"must start with 1.0, got {list(self.speed_fractions)}")


class Target(NamedTuple):
    """A vessel about the boat, local NED about home (LiDAR track, AIS report, ...)."""

    north_m: float
    east_m: float
    vel_north_m_s: float
    vel_east_m_s: float
    length_m: float
    beam_m: float
    source: str  # "lidar", "ais", ...
    target_id: int = 0  # unique within its source

    @property
    def key(self) -> str:
        return f"{self.source}:{self.target_id}"


@dataclass(frozen=True, slots=True)
class Encounter:
    """One target's encounter: its mode, since when, our course when it began, and what we did."""

    key: str
    mode: str
    since_s: float
    ref_course_deg: float  # our course when the mode began (alterations are measured from it)
    acted: bool = False  # stand-on / overtaken: the give-way vessel did not act, and we did
    cpa_m: float = math.inf
    tcpa_s: float = 0.0
    range_m: float = math.inf
    first_range_m: float = math.inf  # the range when first known at close quarters (TCPA then short), else inf


@dataclass(frozen=True, slots=True)
class ColregsState:
    encounters: tuple[Encounter, ...] = ()
    last_heading_deg: float | None = None  # the previous decision (hysteresis)


@dataclass(frozen=True, slots=True)
class ColregsDecision:
    """The step's result: a heading and speed to steer (None: as without targets), and the encounters."""

    heading_deg: float | None
    speed_m_s: float | None
    encounters: tuple[Encounter, ...] = field(default_factory=tuple)


def wrap_180(angle_deg: float) -> float:
    """An angle in [-180, 180) deg."""
    return (angle_deg + 180.0) % 360.0 - 180.0


def _wrap_180_array(angles_deg: np.ndarray) -> np.ndarray:
    """Angles in [-180, 180) deg, element-wise."""
    return np.asarray((angles_deg + 180.0) % 360.0 - 180.0, dtype=float)


def relative_bearing_deg(from_north_m: float, from_east_m: float, from_heading_deg: float,
                         to_north_m: float, to_east_m: float) -> float:
    """Bearing of a point from a vessel, relative to its bow, clockwise, in [0, 360) deg."""
    true = math.degrees(math.atan2(to_east_m - from_east_m, to_north_m - from_north_m))
    return (true - from_heading_deg) % 360.0


def cpa_tcpa(rel_north_m: float, rel_east_m: float, rel_vn_m_s: float, rel_ve_m_s: float) -> tuple[float, float]:
    """(CPA m, TCPA s) of a target at a relative position with a relative velocity (target - own).

    Closed form: ``tcpa = -p·v / |v|²``, ``cpa = |p + v·tcpa|``.  When the range opens
    (``tcpa < 0``) or the relative velocity is nil, TCPA is 0 and CPA the range now.
    """
    v2 = rel_vn_m_s * rel_vn_m_s + rel_ve_m_s * rel_ve_m_s
    if v2 < 1e-12:
        return math.hypot(rel_north_m, rel_east_m), 0.0
    t = -(rel_north_m * rel_vn_m_s + rel_east_m * rel_ve_m_s) / v2
    if t <= 0.0:
        return math.hypot(rel_north_m, rel_east_m), 0.0
    return math.hypot(rel_north_m + rel_vn_m_s * t, rel_east_m + rel_ve_m_s * t), t


def target_heading_deg(target: Target, fallback_deg: float = 0.0) -> float:
    """The target's course over ground, clockwise from north (``fallback_deg`` when it lies still)."""
    if math.hypot(target.vel_north_m_s, target.vel_east_m_s) < 1e-6:
        return fallback_deg
    return math.degrees(math.atan2(target.vel_east_m_s, target.vel_north_m_s)) % 360.0


def safe_distance_m(own_length_m: float, target: Target, params: ColregsParams) -> float:
    """Centre-to-centre pass distance: the two half lengths plus ``pass_margin_m``."""
    return 0.5 * own_length_m + 0.5 * target.length_m + params.pass_margin_m


def classify(own_north_m: float, own_east_m: float, own_heading_deg: float, own_vn_m_s: float, own_ve_m_s: float,
             target: Target, own_length_m: float, params: ColregsParams = ColregsParams()) -> tuple[str, float, float]:
    """The encounter the target makes with us now: (mode, CPA m, TCPA s); see the module docstring."""
    pn, pe = target.north_m - own_north_m, target.east_m - own_east_m
    vn, ve = target.vel_north_m_s - own_vn_m_s, target.vel_east_m_s - own_ve_m_s
    cpa, tcpa = cpa_tcpa(pn, pe, vn, ve)
    rng = math.hypot(pn, pe)
    if tcpa <= 0.0 or cpa >= safe_distance_m(own_length_m, target, params) or tcpa > params.horizon_s:
        return "none", cpa, tcpa
    role = encounter_role(own_north_m, own_east_m, own_heading_deg, target, params)
    if role == "head-on":
        return ("head-on" if rng < 2.0 * params.active_range_m else "none"), cpa, tcpa
    if rng >= params.active_range_m:
        return "none", cpa, tcpa
    return role, cpa, tcpa


def encounter_role(own_north_m: float, own_east_m: float, own_heading_deg: float, target: Target,
                   params: ColregsParams = ColregsParams()) -> str:
    """The rule the geometry alone would apply (no test of risk or range): head-on,
    overtaking, overtaken, give-way, stand-on or cpa (MOOS-IvP's order of tests)."""
    cn_heading = target_heading_deg(target, (own_heading_deg + 180.0) % 360.0)
    beta = relative_bearing_deg(own_north_m, own_east_m, own_heading_deg, target.north_m, target.east_m)
    alpha = relative_bearing_deg(target.north_m, target.east_m, cn_heading, own_north_m, own_east_m)
    hh = params.headon_rel_bearing_deg
    if min(beta, 360.0 - beta) <= hh and min(alpha, 360.0 - alpha) <= hh:
        return "head-on"
    lo, hi = 180.0 - params.overtaking_half_sector_deg, 180.0 + params.overtaking_half_sector_deg
    if lo <= alpha <= hi:
        return "overtaking"
    if lo <= beta <= hi:
        return "overtaken"
    cl = params.crossing_limit_deg
    if beta <= cl and alpha >= 360.0 - cl:
        return "give-way"
    if beta >= 360.0 - cl and alpha <= cl:
        return "stand-on"
    return "cpa"


def merge_targets(external: tuple[Target, ...], lidar: tuple[Target, ...],
                  params: ColregsParams = ColregsParams()) -> tuple[Target, ...]:
    """The external targets (AIS, ...) and the LiDAR ones that are none of them (farther than ``fuse_gate_m``)."""
    if not external:
        return lidar
    out = list(external)
    for t in lidar:
        if all(math.hypot(t.north_m - e.north_m, t.east_m - e.east_m) > params.fuse_gate_m for e in external):
            out.append(t)
    return tuple(out)


_new_encounter = frozen_constructor(Encounter)


def _update_encounters(state: ColregsState, targets: tuple[Target, ...], own_n: float, own_e: float,
                       heading_deg: float, own_vn: float, own_ve: float, own_length_m: float, t_s: float,
                       params: ColregsParams) -> tuple[Encounter, ...]:
    """Each target's mode, with MOOS-IvP's hysteresis: a mode holds until the range opens beyond release."""
    previous = {e.key: e for e in state.encounters}
    out = []
    for tg in targets:
        mode, cpa, tcpa = classify(own_n, own_e, heading_deg, own_vn, own_ve, tg, own_length_m, params)
        pn, pe = tg.north_m - own_n, tg.east_m - own_e
        rng = math.hypot(pn, pe)
        old = previous.get(tg.key)
        if old is not None and old.mode != "none":
            opening = pn * (tg.vel_north_m_s - own_vn) + pe * (tg.vel_east_m_s - own_ve) > 0.0
            if not (opening and rng > params.release_range_m):  # not clear yet: the mode holds
                out.append(_new_encounter(tg.key, old.mode, old.since_s, old.ref_course_deg, old.acted, cpa, tcpa, rng,
                                          old.first_range_m))
                continue
        if old is not None and old.mode == mode:
            out.append(_new_encounter(tg.key, mode, old.since_s, old.ref_course_deg, old.acted, cpa, tcpa, rng,
                                      old.first_range_m))
        else:
            if old is not None:
                first = old.first_range_m
            else:  # first known at close quarters: little time left (a LiDAR's short range)
                first = rng if 0.0 < tcpa < params.close_quarters_tcpa_s else math.inf
            out.append(_new_encounter(tg.key, mode, t_s, heading_deg % 360.0, False, cpa, tcpa, rng, first))
    return tuple(out)


def colregs_step(state: ColregsState, targets: tuple[Target, ...], own_north_m: float, own_east_m: float,
                 heading_deg: float, speed_m_s: float | None, goal_heading_deg: float, cruise_speed_m_s: float,
                 t_s: float, own_length_m: float, heading_step_deg: float,
                 params: ColregsParams = ColregsParams()) -> tuple[ColregsState, ColregsDecision]:
    """One step of the rules: the encounters and the heading and speed to steer.

    Parameters
    ----------
    targets : tuple of Target
        The vessels known now (their positions at ``t_s``).
    own_north_m, own_east_m, heading_deg, speed_m_s
        Our position (local NED, m), heading (clockwise from north, deg) and speed (m/s;
        not used: our velocity is ``cruise_speed_m_s`` along the heading, the speed we go
        at or are about to).
    goal_heading_deg : float
        Where the mission steers (clockwise from north).
    cruise_speed_m_s : float
        The speed the mission asks for (the first candidate speed).
    heading_step_deg : float
        Candidate headings every this many degrees (the static planner's grid).

    Returns
    -------
    (ColregsState, ColregsDecision)
        The decision's heading and speed are None when no encounter asks for anything
        and the goal is clear: steer as without targets.
    """
    if not params.enabled or not targets:
        return ColregsState((), None), ColregsDecision(None, None, ())
    # Our velocity is the mission's speed along the heading: the measured speed is noisy, and
    # zero at the start, when the encounters that matter are those at the speed we are about to go.
    del speed_m_s
    speed = cruise_speed_m_s
    h_rad = math.radians(heading_deg)
    own_vn, own_ve = speed * math.cos(h_rad), speed * math.sin(h_rad)
    encounters = _update_encounters(state, targets, own_north_m, own_east_m, heading_deg, own_vn, own_ve, own_length_m,
                                    t_s, params)
    # Candidates: (speeds S, headings M); targets N.
    m = int(round(360.0 / heading_step_deg))
    headings = (goal_heading_deg + heading_step_deg * np.arange(m)) % 360.0
    speeds = cruise_speed_m_s * np.asarray(params.speed_fractions)
    hr = np.radians(headings)
    cvn = speeds[:, None] * np.cos(hr)[None, :]  # (S, M)
    cve = speeds[:, None] * np.sin(hr)[None, :]
    tn = np.array([tg.north_m - own_north_m for tg in targets])
    te = np.array([tg.east_m - own_east_m for tg in targets])
    tvn = np.array([tg.vel_north_m_s for tg in targets])
    tve = np.array([tg.vel_east_m_s for tg in targets])
    # The boat keeps its course while it turns, for |turn| / turn_rate_deg_s: the candidate's
    # relative motion starts from where the turn ends, and the closest approach during the
    # turn counts too.
    turn_s = (np.abs(_wrap_180_array(headings - heading_deg)) / params.turn_rate_deg_s)[None, :, None]  # (1, M, 1)
    cpa, tc, dn, de = _candidate_cpa(tn, te, tvn, tve, own_vn, own_ve, cvn, cve, turn_s, params.horizon_s)
    # A LiDAR target's velocity is a few seconds of noisy centres (the boat's own position error
    # is in it): its CPA is the least over its velocity and that velocity off by the error along
    # and across its course, so that a pass does not hang on an estimate that wanders.
    err = np.array([params.lidar_velocity_error_m_s if tg.source == "lidar" else 0.0 for tg in targets])
    if err.any():
        spd = np.hypot(tvn, tve)
        moving = spd > 1e-6
        un = np.where(moving, tvn / np.where(moving, spd, 1.0), 1.0)  # along the course (north when still)
        ue = np.where(moving, tve / np.where(moving, spd, 1.0), 0.0)
        for an, ae in ((un, ue), (-un, -ue), (-ue, un), (ue, -un)):
            cpa_h = _candidate_cpa(tn, te, tvn + err * an, tve + err * ae, own_vn, own_ve, cvn, cve, turn_s,
                                   params.horizon_s)[0]
            cpa = np.minimum(cpa, cpa_h)
    # Close quarters (a target first known near with little time left, e.g. by a LiDAR of short
    # range): the full pass distance may be out of reach; ask for a fraction of the range when
    # it was first known, and no less than the hulls plus half a metre.
    first = np.array([e.first_range_m for e in encounters])
    safe = np.array([safe_distance_m(own_length_m, tg, params) for tg in targets])
    hulls = np.array([0.5 * (own_length_m + tg.length_m) for tg in targets])
    safe = np.minimum(safe, np.maximum(hulls + 0.5, params.close_quarters_fraction * first))
    cost = np.abs(_wrap_180_array(headings - goal_heading_deg))[None, :] + params.speed_cost_deg * (
        1.0 - np.asarray(params.speed_fractions))[:, None]
    # Far targets that make no encounter yet do not steer the boat (a head-on one 100 m off must not
    # turn it to port before the rules apply); near ones and encounters must be cleared.
    # A stand-on vessel leaves the avoiding to the give-way one until it has to act (Rule 17).
    relevant = np.array([(e.mode != "none" or e.range_m < params.active_range_m)
                         and not (e.mode in _HOLD and not _must_act(e, tg, own_north_m, own_east_m, speed,
                                                                    own_length_m, params))
                         for e, tg in zip(encounters, targets)])
    short = np.maximum(0.0, safe - cpa) * relevant
    cost = cost + params.clearance_cost_deg_per_m * short.sum(axis=2)
    # The course kept now, on the grid: the "hold" candidate of a stand-on vessel.
    updated = []
    for j, (tg, enc) in enumerate(zip(targets, encounters)):
        mode = enc.mode
        if mode == "none" and enc.range_m < params.active_range_m:
            # No risk on the present course, but a vessel we would have to give way to, or one
            # met head-on: no turn to port (toward it), and no course that crosses ahead of it.
            role = encounter_role(own_north_m, own_east_m, heading_deg, tg, params)
            if role in _GIVE_WAY:  # port of our course when it was first known (no creeping to port)
                port = _wrap_180_array(headings - enc.ref_course_deg) < -params.hold_tolerance_deg
                cost = cost + params.rule_cost_deg * port[None, :]
            if role == "give-way":
                ahead = (dn[:, :, j] * tvn[j] + de[:, :, j] * tve[j]) < 0.0
                cost = cost + params.rule_cost_deg * (ahead & (tc[:, :, j] > 0.0) & (cpa[:, :, j] < 2.0 * safe[j]))
        if mode == "none" or mode == "cpa" or mode == "overtaking":
            updated.append(enc)
            continue
        alteration = _wrap_180_array(headings - enc.ref_course_deg)  # starboard > 0, (M,)
        if mode in _GIVE_WAY:
            port = alteration < -params.hold_tolerance_deg
            cost = cost + params.rule_cost_deg * port[None, :]
            if wrap_180(heading_deg - enc.ref_course_deg) >= params.min_alteration_deg:
                enc = _with_acted(enc)
            if enc.tcpa_s > 0.0:  # until the target is passed: an alteration of at least the minimum
                # (aimed at the minimum plus the tolerance, so that the heading's wander keeps it)
                small = alteration < params.min_alteration_deg + params.hold_tolerance_deg
                cost = cost + params.rule_cost_deg * small[None, :]
            if mode == "give-way":  # do not cross ahead: at the CPA we must lie astern of the target
                ahead = (dn[:, :, j] * tvn[j] + de[:, :, j] * tve[j]) < 0.0  # own - target along its course > 0
                cost = cost + params.rule_cost_deg * (ahead & (tc[:, :, j] > 0.0))
        else:  # stand-on, overtaken
            if _must_act(enc, tg, own_north_m, own_east_m, speed, own_length_m, params):
                enc = _with_acted(enc)  # the give-way vessel has not acted: act (Rule 17(a)(ii))
            if not enc.acted:
                off = (np.abs(alteration) > params.hold_tolerance_deg)[None, :] | (
                    np.asarray(params.speed_fractions) < 1.0)[:, None]
                cost = cost + params.hold_cost_deg * off
            elif mode == "stand-on":  # Rule 17(c): not to port for a vessel on our port side
                cost = cost + params.rule_cost_deg * (alteration < -params.hold_tolerance_deg)[None, :]
        updated.append(enc)
    encounters = tuple(updated)
    if state.last_heading_deg is not None:
        cost = cost + params.switch_cost_deg * (np.abs(_wrap_180_array(headings - state.last_heading_deg))
                                                > heading_step_deg)[None, :]
    if all(e.mode == "none" for e in encounters) and cost[0, 0] <= np.min(cost) + 1e-9 and not short[0, 0].any():
        return ColregsState(encounters, None), ColregsDecision(None, None, encounters)
    s, k = np.unravel_index(int(np.argmin(cost)), cost.shape)
    heading = float(headings[k])
    return ColregsState(encounters, heading), ColregsDecision(heading, float(speeds[s]), encounters)


def _candidate_cpa(tn: np.ndarray, te: np.ndarray, tvn: np.ndarray, tve: np.ndarray, own_vn: float, own_ve: float,
                   cvn: np.ndarray, cve: np.ndarray, turn_s: np.ndarray,
                   horizon_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each candidate's CPA with each target, shape (S, M, N), and its TCPA and the target's
    offset at it (from where the turn ends): targets at (tn, te) relative to the boat with
    velocities (tvn, tve), shape (N,); the boat on (own_vn, own_ve) for ``turn_s`` (1, M, 1),
    then on the candidates' velocities (cvn, cve), shape (S, M).  The closest approach during
    the turn counts too."""
    nvn, nve = tvn - own_vn, tve - own_ve  # (N,): the relative velocity now
    v2_now = nvn * nvn + nve * nve
    t_now = np.where(v2_now > 1e-12, -(tn * nvn + te * nve) / np.where(v2_now > 1e-12, v2_now, 1.0), 0.0)
    t_turn = np.clip(t_now[None, None, :], 0.0, turn_s)
    d_turn = np.hypot(tn + nvn * t_turn, te + nve * t_turn)  # (1, M, N)
    pn, pe = tn + nvn * turn_s, te + nve * turn_s  # (1, M, N)
    rvn = tvn[None, None, :] - cvn[:, :, None]  # (S, M, N)
    rve = tve[None, None, :] - cve[:, :, None]
    v2 = rvn * rvn + rve * rve
    with np.errstate(invalid="ignore", divide="ignore"):
        tc = np.where(v2 > 1e-12, -(pn * rvn + pe * rve) / np.where(v2 > 1e-12, v2, 1.0), 0.0)
    tc = np.clip(tc, 0.0, horizon_s)
    dn, de = pn + rvn * tc, pe + rve * tc
    return np.minimum(np.hypot(dn, de), d_turn), tc, dn, de


def _must_act(enc: Encounter, tg: Target, own_n: float, own_e: float, speed_m_s: float, own_length_m: float,
              params: ColregsParams) -> bool:
    """A stand-on vessel must act: it has, or the CPA on its course (at its speed) is short of the
    pass distance with a TCPA of at most ``standon_act_tcpa_s``."""
    if enc.acted:
        return True
    ref = math.radians(enc.ref_course_deg)
    cpa, tcpa = cpa_tcpa(tg.north_m - own_n, tg.east_m - own_e, tg.vel_north_m_s - speed_m_s * math.cos(ref),
                         tg.vel_east_m_s - speed_m_s * math.sin(ref))
    return cpa < safe_distance_m(own_length_m, tg, params) and 0.0 < tcpa <= params.standon_act_tcpa_s


def _with_acted(enc: Encounter) -> Encounter:
    return enc if enc.acted else _new_encounter(enc.key, enc.mode, enc.since_s, enc.ref_course_deg, True, enc.cpa_m,
                                                enc.tcpa_s, enc.range_m, enc.first_range_m)


def tracks_as_targets(tracks: tuple, params: ColregsParams = ColregsParams(), source: str = "lidar",
                      min_speed_m_s: float | None = None, known: frozenset[str] = frozenset()) -> tuple[Target, ...]:
    """Tracks as targets (``track_id``, position, velocity, ``radius_m``: length and beam twice
    the radius): LiDAR tracks (:func:`companion.perception.tracking.moving_tracks`) at
    ``lidar_min_speed_m_s`` or more, or others (AIS tracks) at ``min_speed_m_s`` or more.

    A LiDAR track whose key is in ``known`` (the encounters of the last step: a vessel
    already) stays a target down to ``lidar_keep_speed_m_s``: its speed estimate wanders,
    and a vessel that drops out for a scan or two loses its encounter and the pass it asked."""
    floor = params.lidar_min_speed_m_s if min_speed_m_s is None else min_speed_m_s
    keep = min(floor, params.lidar_keep_speed_m_s) if min_speed_m_s is None else floor
    v2, keep2 = floor * floor, keep * keep
    out = []
    for tr in tracks:
        s2 = tr.vel_north_m_s * tr.vel_north_m_s + tr.vel_east_m_s * tr.vel_east_m_s
        if s2 >= v2 or (s2 >= keep2 and known and f"{source}:{tr.track_id}" in known):
            out.append(Target(tr.north_m, tr.east_m, tr.vel_north_m_s, tr.vel_east_m_s, 2.0 * tr.radius_m,
                              2.0 * tr.radius_m, source, tr.track_id))
    return tuple(out)


def strongest_mode(encounters: tuple[Encounter, ...]) -> str:
    """The encounter that binds most (for telemetry): give-way duties first, then stand-on, overtaking, cpa."""
    order = ("give-way", "head-on", "stand-on", "overtaken", "overtaking", "cpa")
    for mode in order:
        if any(e.mode == mode for e in encounters):
            return mode
    return "none"


__all__ = ["ColregsDecision", "ColregsParams", "ColregsState", "Encounter", "MODES",
           "MODE_CODES", "Target", "classify", "encounter_role", "colregs_step", "cpa_tcpa", "merge_targets", "relative_bearing_deg",
           "safe_distance_m", "strongest_mode", "target_heading_deg", "tracks_as_targets"]
