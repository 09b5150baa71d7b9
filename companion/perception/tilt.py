"""A tilted scan plane: the water returns it makes, found from the boat's attitude.

The paper's second named limit: roll and pitch tilt a 2D LiDAR's scan plane and spoil
detection.  A scan centre ``h`` above the water, rolled by φ (starboard down positive)
and pitched by θ (bow up positive), sends the beam at α (counter-clockwise from the bow;
in FRD the direction ``(cos α, −sin α, 0)``) down at

    s(α) = −sin θ · cos α − cos θ · sin φ · sin α        (the sine of its dip)

— the z component of the body direction turned by roll and pitch into the level frame,
as the flight controller's ATTITUDE gives them.  A beam that dips (s > 0) meets the
water ``h / s`` along it.  A choppy surface sends some of those beams back: an arc of
"obstacles" at 2-4 m ahead when the bow dips 5-8°, which a planner that trusts every
return steers away from and slows for.  Here, with no clock and no I/O:

- :func:`beam_dip_sin` gives s(α) for a scan;
- :func:`drop_water_returns` takes out every return at or beyond the water range of its
  beam, less a tolerance for the attitude's error (``water_margin``, a fraction of that
  range) — nothing solid can be seen past the water, and a return there is the water
  itself — and puts the others on the level (a return ``r`` along a beam that dips by
  s lies ``r·√(1 − s²)`` away over the water).

The attitude must be the scan's own: a scan is read some time after its beams were
measured (an RPLidar's revolution is complete only when the next one begins, about one
revolution later: ``scan_delay_s``), and in waves of 8° and 2.5 s the attitude moves 2° in
0.1 s — enough to leave most of the water in.  :func:`attitude_at` interpolates the
attitude samples at that instant.

A beam that rises (s < 0) passes over low obstacles beyond ``(H − h) / −s`` for an
obstacle of height H, and nothing in one scan says what it missed.  :func:`tilt_may_hide`
tells where the tilt may hide an obstacle — under a rising beam, or beyond the kept part
of a dipping one — so that the autopilot can put back the buoys it tracked there in
earlier scans (``companion.perception.tracking.remembered_tracks``).  The effect is
measured in ``experiments/tilt.py``.
"""
from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from companion.param_schema import ParamSet, param


@dataclass(frozen=True, slots=True)
class TiltParams(ParamSet):
    """Tilt compensation of the scan (ours: the paper has none)."""

    enabled: bool = param(True, gcs="TILT_ENABLE", cite="ours (paper: its second named limit, roll and pitch tilt the scan)",
                          doc="take out returns where a dipping beam meets the water (from the attitude)")
    mount_height_m: float = param(0.3, lo=0.01, hi=10.0, unit="m", gcs="TILT_LIDAR_H_M",
                                  doc="the scan centre's height above the water")
    water_margin: float = param(0.25, lo=0.0, hi=0.99, gcs="TILT_WATER_MARG",
                                doc="a return from (1 - this) x a beam's water range on is the water (allows for attitude error)")
    min_dip_deg: float = param(1.0, lo=0.0, hi=45.0, unit="deg", doc="beams dipping less than this are taken as level")
    scan_delay_s: float = param(0.1, lo=0.0, hi=1.0, unit="s", gcs="TILT_SCAN_DLY_S",
                                doc="a scan is read this long after its beams were measured (RPLidar: about one revolution)")

    @property
    def level_sin(self) -> float:
        """``sin(min_dip_deg)``: a beam whose dip sine lies within ± this is level."""
        return math.sin(math.radians(self.min_dip_deg))


def attitude_is_level(roll_rad: float, pitch_rad: float, params: TiltParams = TiltParams()) -> bool:
    """Whether every beam is level within ``min_dip_deg`` (|dip sine| <= |sin roll| + |sin pitch|)."""
    return abs(math.sin(pitch_rad)) + abs(math.sin(roll_rad)) < params.level_sin


def beam_dip_sin(angles_ccw_deg: np.ndarray, roll_rad: float, pitch_rad: float) -> np.ndarray:
    """The sine of each beam's dip below the horizontal (positive: toward the water)."""
    a = np.radians(np.asarray(angles_ccw_deg, dtype=float))
    return -math.sin(pitch_rad) * np.cos(a) - math.cos(pitch_rad) * math.sin(roll_rad) * np.sin(a)


def drop_water_returns(angles_ccw_deg: np.ndarray, ranges_m: np.ndarray, roll_rad: float, pitch_rad: float,
                       params: TiltParams = TiltParams()) -> tuple[np.ndarray, int]:
    """The scan's ranges with water returns taken out (NaN: no return), put on the level.

    Returns the new ranges and how many returns were taken as water.  With the attitude
    level within ``min_dip_deg`` on every beam, the input array itself and 0.
    """
    if attitude_is_level(roll_rad, pitch_rad, params):  # no arrays needed
        return ranges_m, 0
    level = params.level_sin
    r = np.asarray(ranges_m, dtype=float)
    s = beam_dip_sin(angles_ccw_deg, roll_rad, pitch_rad)
    if float(np.abs(s).max(initial=0.0)) < level:
        return ranges_m, 0
    out = r * np.sqrt(np.maximum(0.0, 1.0 - s * s))
    dips = s > level
    water_m = np.full(r.shape, np.inf)
    water_m[dips] = params.mount_height_m / s[dips]
    with np.errstate(invalid="ignore"):
        water = np.isfinite(r) & (r > 0.0) & (r >= (1.0 - params.water_margin) * water_m)
    out[water] = np.nan
    return out, int(water.sum())


def attitude_at(samples: Sequence[tuple[float, float, float]], t_s: float) -> tuple[float, float] | None:
    """(roll, pitch) at ``t_s``, linearly between the samples ``(t_s, roll, pitch)`` around it.

    The samples are in time order; before the first or after the last, the nearest one.
    None without samples.
    """
    n = len(samples)
    if n == 0:
        return None
    i = bisect.bisect_left(samples, t_s, key=lambda s: s[0])
    if i <= 0:
        return samples[0][1], samples[0][2]
    if i >= n:
        return samples[-1][1], samples[-1][2]
    (t0, r0, p0), (t1, r1, p1) = samples[i - 1], samples[i]
    w = 0.0 if t1 <= t0 else (t_s - t0) / (t1 - t0)
    return r0 + w * (r1 - r0), p0 + w * (p1 - p0)


def tilt_may_hide(north_m: np.ndarray, east_m: np.ndarray, radius_m: np.ndarray, boat_north_m: float,
                  boat_east_m: float, heading_deg: float, roll_rad: float, pitch_rad: float,
                  params: TiltParams = TiltParams()) -> np.ndarray:
    """Whether the tilt may hide an obstacle at each NED point (of ``radius_m``).

    Where the beam toward it rises by more than ``min_dip_deg`` the scan plane may pass
    over it; where it dips, an obstacle whose near side lies beyond ``(1 − water_margin)``
    of the beam's water range is either behind the water or taken out with it by
    :func:`drop_water_returns`.  Either way, not seeing it there says nothing.
    """
    from companion.frames import ned_to_scan

    angles, dist = ned_to_scan(np.asarray(north_m, dtype=float), np.asarray(east_m, dtype=float),
                               boat_north_m, boat_east_m, heading_deg)
    s = beam_dip_sin(angles, roll_rad, pitch_rad)
    level = params.level_sin
    rising = s < -level
    dipping = s > level
    water_m = np.where(dipping, params.mount_height_m / np.where(dipping, s, 1.0), np.inf)
    return rising | (dipping & (dist - np.asarray(radius_m, dtype=float) >= (1.0 - params.water_margin) * water_m))
