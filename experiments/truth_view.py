"""``boat-sitl --view HOST:PORT``: the live view of the SITL's ground truth.

The same page as ``companion run --view`` (:mod:`companion.view`), fed with what the
simulation knows and the companion can only estimate: the true position, heading and
speed of the boat, the scan the LiDAR served, the true obstacles (buoys, prisms and walls
where they are now), the moving ones with their true velocity, the flight controller's
mode, outputs and mission, and the hull's true clearance.  Put the two views side by side
to see what the companion gets wrong.

:func:`truth_snapshot` is pure (plain values in, a JSON-ready dict out); the observer that
:func:`start_truth_view` returns reads the simulation every 0.1 s of simulated time and
hands the values to the view's thread, which builds and encodes the snapshot.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from companion.frames import LocalNedFrame
from companion.view.server import ViewServer, parse_view_address, read_token
from companion.view.snapshot import ROUND_M
from sitl.fc import CMD_NAV_WAYPOINT
from sitl.geometry import World
from sitl.sim import Simulation

#: Mission commands drawn as points: NAV_WAYPOINT, LOITER_UNLIM, LOITER_TURNS, LOITER_TIME, SPLINE_WAYPOINT.
NAV_COMMANDS = frozenset({CMD_NAV_WAYPOINT, 17, 18, 19, 82})
DETECTION_RANGE_M = 12.0  # the LiDAR's range in the scenario files; the ring drawn around the boat


def _num(value: float | None, nd: int = ROUND_M) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(float(value), nd)


def world_shapes(world: World, t_s: float, origin_ned_m: tuple[float, float] = (0.0, 0.0)) -> dict[str, list[Any]]:
    """The obstacles where they are at ``t_s``: ``{circles: [{north_m, east_m, radius_m}],
    polygons: [[[n, e], ...]], walls: [[[n, e], ...]]}``, m north and east of ``origin_ned_m``
    (a point of the scenario's frame)."""
    n0, e0 = origin_ned_m
    circles = []
    for c in world.circles:
        n, e = c.center_at(t_s)
        circles.append({"north_m": _num(n - n0), "east_m": _num(e - e0), "radius_m": _num(c.radius_m)})
    polygons = [[[_num(v[0] - n0), _num(v[1] - e0)] for v in p.vertices_at(t_s).tolist()] for p in world.polygons]
    walls = [[[_num(v[0] - n0), _num(v[1] - e0)] for v in wall] for wall in world.walls]
    return {"circles": circles, "polygons": polygons, "walls": walls}


def moving_objects(world: World, t_s: float, origin_ned_m: tuple[float, float] = (0.0, 0.0)) -> list[dict[str, Any]]:
    """The obstacles that move, as the view draws tracks: true position (about
    ``origin_ned_m``) and velocity."""
    n0, e0 = origin_ned_m
    out = []
    for k, c in enumerate(world.circles):
        vn, ve = c.velocity_ned_m_s
        if vn or ve:
            n, e = c.center_at(t_s)
            out.append({"id": k, "north_m": _num(n - n0), "east_m": _num(e - e0), "vel_north_m_s": _num(vn),
                        "vel_east_m_s": _num(ve), "radius_m": _num(c.radius_m), "hits": None, "moving": True})
    for k, p in enumerate(world.polygons):
        vn, ve = p.velocity_ned_m_s
        if vn or ve:
            v = p.vertices_at(t_s) - np.asarray(origin_ned_m)
            n, e = (float(x) for x in v.mean(axis=0))
            radius = float(max(math.hypot(a - n, b - e) for a, b in v.tolist()))
            out.append({"id": len(world.circles) + k, "north_m": _num(n), "east_m": _num(e), "vel_north_m_s": _num(vn),
                        "vel_east_m_s": _num(ve), "radius_m": _num(radius), "hits": None, "moving": True})
    return out


def truth_snapshot(
    t_s: float,
    north_m: float,
    east_m: float,
    heading_deg: float,
    speed_m_s: float,
    port_pct: float,
    stbd_pct: float,
    mode: str,
    armed: bool,
    failsafe: bool,
    world: World,
    scan: tuple[Sequence[float], Sequence[float]] | None = None,
    mission_ned_m: Sequence[tuple[int, float, float]] = (),
    current_seq: int | None = None,
    hull_clearance_m: float | None = None,
    trail: Sequence[tuple[float, float]] = (),
    boat_length_m: float | None = None,
    boat_width_m: float | None = None,
    origin_ned_m: tuple[float, float] = (0.0, 0.0),
) -> dict[str, Any]:
    """The ground truth at one instant, with the keys of :func:`companion.view.snapshot.build_snapshot`.

    Positions (``north_m``, ``east_m``, ``mission_ned_m``, the obstacles) come in the
    scenario's frame and go out about ``origin_ned_m``: the flight controller's home, the
    origin of the companion's frame, so that the two views overlay.  So does ``trail``
    (the server keeps it from the published positions).

    What only the companion knows (its desired heading, n0, zones, engagement, latency)
    is ``None`` or empty; ``source`` is ``"sitl"`` and ``world`` holds the true obstacles
    (:func:`world_shapes`).  ``mission_ned_m`` is ``(seq, north_m, east_m)`` per
    positional item; ``current_seq`` the item the flight controller runs.  ``mode`` is the
    flight controller's mode name; ``failsafe`` whether one of its failsafes has acted.
    """
    snap_scan = None
    if scan is not None:
        angles, ranges = scan
        snap_scan = {"angles_ccw_deg": [_num(a) for a in angles],
                     "ranges_m": [_num(r) if r is not None and math.isfinite(r) and r > 0.0 else None for r in ranges]}
    n0, e0 = origin_ned_m
    mission = [{"index": k, "seq": seq, "kind": "waypoint", "north_m": _num(n - n0), "east_m": _num(e - e0)}
               for k, (seq, n, e) in enumerate(mission_ned_m)]
    current_index = next((m["index"] for m in mission if m["seq"] == current_seq), None)
    return {
        "source": "sitl",
        "t_s": _num(t_s),
        "north_m": _num(north_m - n0),
        "east_m": _num(east_m - e0),
        "heading_deg": _num(heading_deg % 360.0, 2),
        "desired_heading_deg": None,
        "heading_error_deg": None,
        "speed_m_s": _num(speed_m_s),
        "port_pct": _num(port_pct, 1),
        "stbd_pct": _num(stbd_pct, 1),
        "n0_pct": None,
        "n_pct": None,
        "mode": mode,
        "engaged": bool(armed),
        "engage_reason": "armed" if armed else "disarmed",
        "failsafe": f"flight controller failsafe ({mode})" if failsafe else None,
        "latency_ms": None,
        "scan": snap_scan,
        "obstacles": [],
        "zones": [],
        "chosen_zone": None,
        "desired_bearing_deg": None,
        "nearest_obstacle_m": _num(hull_clearance_m),
        "unseen": None,
        "tracks": moving_objects(world, t_s, origin_ned_m),
        "mission": mission,
        "current_index": current_index,
        "trail": [(round(n - n0, 2), round(e - e0, 2)) for n, e in trail],
        "detection_range_m": DETECTION_RANGE_M,
        "boat": {"length_m": _num(boat_length_m), "width_m": _num(boat_width_m)},
        "world": world_shapes(world, t_s, origin_ned_m),
    }


class TruthViewer:
    """Reads a :class:`~sitl.sim.Simulation` and publishes its ground truth to a view server."""

    def __init__(self, server: ViewServer, sim: Simulation) -> None:
        self.server = server
        sc = sim.scenario
        self._frame = LocalNedFrame(sc.home_lat_deg, sc.home_lon_deg)
        self._mission_key: tuple[Any, ...] = ()
        self._mission_ned: tuple[tuple[int, float, float], ...] = ()
        self._home = (0.0, 0.0)

    @property
    def url(self) -> str:
        return self.server.url

    def _mission(self, sim: Simulation) -> tuple[tuple[float, float], tuple[tuple[int, float, float], ...]]:
        """(home, positional items) in the scenario's frame; home (0, 0) until the FC sets it
        (at its first 3-D fix: item 0 of the mission it serves, the companion's origin)."""
        items, home = sim.fc.mission, sim.fc.home
        key = (home, *((it.seq, it.command, it.x, it.y) for it in items))
        if key != self._mission_key:  # converted once per upload or new home
            if home is not None:
                n, e = self._frame.to_ned(home.lat_deg, home.lon_deg)
                self._home = (float(n), float(e))
            pts = []
            for it in items[1:]:
                if it.command in NAV_COMMANDS and (it.x or it.y):
                    n, e = self._frame.to_ned(it.x * 1e-7, it.y * 1e-7)
                    pts.append((it.seq, float(n), float(e)))
            self._mission_key, self._mission_ned = key, tuple(pts)
        return self._home, self._mission_ned

    def observe(self, sim: Simulation) -> None:
        """Hand the simulation's state now to the server (cheap: the snapshot is built there)."""
        b = sim.boat
        port, stbd = sim.fc.thrust_pct()
        scan = sim.last_scan
        hull, _ = sim.clearances_m()
        home, mission = self._mission(sim)
        self.server.publish(
            t_s=sim.t_s, north_m=b.north_m, east_m=b.east_m, heading_deg=math.degrees(b.heading_rad),
            speed_m_s=math.hypot(b.surge_m_s, b.sway_m_s), port_pct=port, stbd_pct=stbd, mode=sim.fc.mode.name,
            armed=sim.fc.armed, failsafe=sim.fc.failsafe_active, world=sim.world_at(sim.t_s),
            scan=(scan[1].tolist(), scan[2].tolist()) if scan is not None else None,
            mission_ned_m=mission, current_seq=sim.fc.mission_current, hull_clearance_m=hull,
            boat_length_m=sim.config.boat.length_m, boat_width_m=sim.config.boat.width_m, origin_ned_m=home,
        )

    def stop(self) -> None:
        self.server.stop()


def start_truth_view(address: str, token_path: str | None, sim: Simulation) -> TruthViewer:
    """Bind ``address`` (``HOST:PORT``) and serve the ground truth of ``sim``; ValueError
    (:class:`companion.view.server.ViewError`) for a bad address or token, or a port in use."""
    host, port = parse_view_address(address)
    token = read_token(token_path) if token_path else None
    server = ViewServer(host, port, token, build=truth_snapshot)
    server.start()
    return TruthViewer(server, sim)
