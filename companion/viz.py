"""Pictures for people: the planner's view of one scan, in the style of the paper's Fig. 9.

The boat sits at the centre with its bow up; port is to the left.  Blue points are the
LiDAR returns, sectors are the recognised obstacles (red inside the detection range,
green beyond it), pale wedges the safety zones (the chosen one darker), the red line the
desired heading and the green line the current heading (the bow), as in Fig. 9.  A grey
hatched wedge is the sector the scanner does not see.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from companion.planning.zones import ScanPlan


def _mpl_deg(angle_ccw_from_bow_deg: float) -> float:
    """Matplotlib angles run CCW from +x; the bow points to +y."""
    return 90.0 + angle_ccw_from_bow_deg


def plot_scan(plan: ScanPlan, angles_ccw_deg, ranges_m, out_path: str | Path, title: str = "",
              detection_range_m: float = 5.0) -> Path:
    """Draw the plan of one scan to a PNG file and return its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 7.5))
    draw_scan(ax, plan, angles_ccw_deg, ranges_m, title, detection_range_m)
    return _save(fig, out_path)


def _save(fig, out_path: str | Path) -> Path:
    import matplotlib.pyplot as plt

    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def draw_scan(ax, plan: ScanPlan, angles_ccw_deg, ranges_m, title: str = "", detection_range_m: float = 5.0) -> None:
    """The picture of Fig. 9 on the axes ``ax``: the boat at the centre, its bow up."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Wedge

    angles = np.asarray(angles_ccw_deg, dtype=float)
    ranges = np.asarray(ranges_m, dtype=float)
    finite = np.isfinite(ranges) & (ranges > 0)
    r_show = float(np.nanmax(ranges[finite])) if finite.any() else detection_range_m
    extent = max(detection_range_m, min(r_show, 3.0 * detection_range_m)) * 1.08

    rec = plan.recognition
    if not rec.full_circle:
        a_first, a_last = float(angles[0]), float(angles[-1])
        ax.add_patch(Wedge((0, 0), extent, _mpl_deg(a_last), _mpl_deg(a_first + 360.0), facecolor="0.85",
                           edgecolor="0.6", hatch="//", alpha=0.6, label="unseen (unknown)"))
    for i, z in enumerate(plan.zones):
        chosen = i == plan.chosen_zone
        ax.add_patch(Wedge((0, 0), detection_range_m, _mpl_deg(z.start_ccw_deg), _mpl_deg(z.end_ccw_deg),
                           facecolor="tab:blue", alpha=0.28 if chosen else 0.08, edgecolor="tab:blue",
                           linewidth=1.5 if chosen else 0.5, label="chosen safety zone" if chosen else None))
    labelled: set[str] = set()
    for o in rec.obstacles:
        near = o.range_m <= detection_range_m
        colour = "tab:red" if near else "tab:green"
        label = ("obstacle in range" if near else "obstacle beyond range")
        half = 0.5 * rec.spacing_deg
        ax.add_patch(Wedge((0, 0), o.range_m, _mpl_deg(o.start_ccw_deg - half), _mpl_deg(o.end_ccw_deg + half),
                           facecolor=colour, alpha=0.35, edgecolor=colour,
                           label=label if label not in labelled else None))
        labelled.add(label)
    th = np.radians(angles[finite])
    ax.scatter(-ranges[finite] * np.sin(th), ranges[finite] * np.cos(th), s=6, c="tab:blue", label="LiDAR returns", zorder=3)
    ax.plot([0, 0], [0, 0.9 * extent], color="tab:green", linewidth=2, label="current heading (bow)")
    if plan.desired_ccw_deg is not None:
        t = math.radians(plan.desired_ccw_deg)
        ax.plot([0, -0.9 * extent * math.sin(t)], [0, 0.9 * extent * math.cos(t)], color="tab:red", linewidth=2.5,
                label=f"desired heading ({plan.desired_bearing_deg:+.1f}° cw)")
    ax.add_patch(plt.Circle((0, 0), detection_range_m, fill=False, linestyle="--", color="0.4", linewidth=0.8))
    ax.plot([-0.32, 0.32, 0.32, 0.0, -0.32, -0.32], [-0.6, -0.6, 0.35, 0.6, 0.35, -0.6], color="k", linewidth=1)
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, extent)
    ax.set_aspect("equal")
    ax.set_xlabel("to starboard (m)")
    ax.set_ylabel("ahead (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower left", fontsize=8, framealpha=0.85)
    ax.set_title(title or "Safety-zone planner")


MAP_REACH_M = 100.0  # waypoints farther than this from the boat stay out of the replay picture's frame


def plot_replay_step(plan: ScanPlan, angles_ccw_deg, ranges_m, t_s: float, north_m: float, east_m: float,
                     heading_deg: float, desired_heading_deg: float | None, trail_ned_m, waypoints_ned_m,
                     out_path: str | Path, title: str = "", detection_range_m: float = 5.0, mode: str = "") -> Path:
    """One replayed step: the scan with its safety zones (Fig. 9) beside the trajectory up to it.

    ``trail_ned_m`` is the boat's (north, east) positions up to ``t_s``, ``waypoints_ned_m``
    the mission's; the right panel has north up and east to the right, the scan's returns
    put in the world (:func:`companion.frames.scan_to_ned`), the heading (green) and the
    desired heading (red) drawn from the boat.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from companion.frames import scan_to_ned

    fig, (ax_scan, ax_map) = plt.subplots(1, 2, figsize=(14.5, 7.6), layout="constrained")
    draw_scan(ax_scan, plan, angles_ccw_deg, ranges_m, f"t = {t_s:.1f} s: scan, obstacles and safety zones"
              + (f" ({mode})" if mode else ""), detection_range_m)
    trail = np.asarray(trail_ned_m, dtype=float).reshape(-1, 2)
    if trail.size:
        ax_map.plot(trail[:, 1], trail[:, 0], color="tab:blue", linewidth=1.5, label="trajectory up to t")
    wps = np.asarray(waypoints_ned_m, dtype=float).reshape(-1, 2)
    if wps.size:
        ax_map.plot(wps[:, 1], wps[:, 0], "o--", color="0.45", markersize=6, linewidth=0.8, label="mission")
        for k, (n, e) in enumerate(wps, start=1):
            ax_map.annotate(str(k), (e, n), textcoords="offset points", xytext=(5, 5), fontsize=8)
    ranges = np.asarray(ranges_m, dtype=float)
    finite = np.isfinite(ranges) & (ranges > 0)
    pn, pe = scan_to_ned(np.asarray(angles_ccw_deg, dtype=float)[finite], ranges[finite], north_m, east_m, heading_deg)
    ax_map.scatter(pe, pn, s=4, c="tab:red", label="LiDAR returns at t", zorder=3)
    arrow = max(1.0, 0.4 * detection_range_m)
    for hdg, colour, label in ((heading_deg, "tab:green", "heading"), (desired_heading_deg, "tab:red", "desired heading")):
        if hdg is None:
            continue
        h = math.radians(hdg)
        ax_map.plot([east_m, east_m + arrow * math.sin(h)], [north_m, north_m + arrow * math.cos(h)], color=colour,
                    linewidth=2.2, label=label)
    ax_map.plot([east_m], [north_m], "ks", markersize=5, label="boat at t")
    # the view: the trail, the returns and the waypoints near them (a far goal is left out of frame)
    pts = [np.array([[north_m, east_m]]), trail, np.column_stack([pn, pe])]
    if wps.size:
        pts.append(wps[np.hypot(wps[:, 0] - north_m, wps[:, 1] - east_m) <= MAP_REACH_M])
    box = np.concatenate([p.reshape(-1, 2) for p in pts])
    centre = 0.5 * (box.min(axis=0) + box.max(axis=0))
    half = 0.5 * float((box.max(axis=0) - box.min(axis=0)).max()) + 2.0  # a square, north up
    ax_map.set_xlim(centre[1] - half, centre[1] + half)
    ax_map.set_ylim(centre[0] - half, centre[0] + half)
    ax_map.set_aspect("equal", adjustable="box")
    ax_map.set_xlabel("east (m)")
    ax_map.set_ylabel("north (m)")
    ax_map.grid(True, alpha=0.3)
    ax_map.legend(loc="best", fontsize=8, framealpha=0.85)
    ax_map.set_title("trajectory (local NED about home)")
    if title:
        fig.suptitle(title)
    return _save(fig, out_path)


#: Columns of the companion's loop log (``companion.io.telemetry.LOG_COLUMNS``) that the panels of
#: :func:`plot_run` draw; a CSV without any of them is not a loop log.
PLOT_COLUMNS: tuple[str, ...] = (
    "t_s", "north_raw_m", "east_raw_m", "heading_deg", "desired_heading_deg", "heading_error_deg",
    "speed_m_s", "port_pct", "stbd_pct", "n0_pct", "nearest_obstacle_m",
)


class LogFileError(ValueError):
    """A CSV given to :func:`plot_run` is not a usable loop log (the message names the file)."""


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    import csv

    with open(path, newline="", encoding="utf-8-sig") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise LogFileError(f"{path}: empty file, not a companion loop log")
    head, body = rows[0], rows[1:]
    cols: dict[str, np.ndarray] = {}
    for j, name in enumerate(head):
        values = [r[j] if j < len(r) else "" for r in body]
        try:
            cols[name] = np.array([float(v) if v != "" else np.nan for v in values])
        except ValueError:
            cols[name] = np.array(values, dtype=object)
    return cols


def _shorten(names: list[str], limit: int = 8) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f", … ({len(names) - limit} more)" if len(names) > limit else "")


def check_loop_log(columns: dict[str, np.ndarray], path: str | Path) -> None:
    """Raise :class:`LogFileError` unless ``columns`` (from the CSV at ``path``) can be drawn.

    The log needs every column of :data:`PLOT_COLUMNS`, at least one row, and numbers (or
    empty cells) in those columns.
    """
    missing = [c for c in PLOT_COLUMNS if c not in columns]
    if missing:
        found = [c for c in columns if c]
        raise LogFileError(
            f"{path}: not a companion loop log: missing column(s) {', '.join(missing)}"
            f" (it has {_shorten(found) if found else 'no named columns'})"
        )
    if columns["t_s"].size == 0:
        raise LogFileError(f"{path}: empty loop log: a header and no rows")
    for c in PLOT_COLUMNS:
        values = columns[c]
        if values.dtype == object:
            row = next(i for i, v in enumerate(values) if not _is_number(v))
            raise LogFileError(f"{path}:{row + 2}: column {c}: {values[row]!r} is not a number")
    if not np.isfinite(columns["t_s"]).all():
        row = int(np.flatnonzero(~np.isfinite(columns["t_s"]))[0])
        raise LogFileError(f"{path}:{row + 2}: column t_s: no time")


def _is_number(text: object) -> bool:
    try:
        float(str(text))
    except ValueError:
        return str(text) == ""
    return True


def _legend(ax, **kw) -> None:
    """A legend only when something in ``ax`` has a label (matplotlib warns otherwise)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kw)


def plot_run(log_csv: str | Path, out_path: str | Path, title: str = "") -> Path:
    """Fig. 12/13-style panels from a companion loop log: trajectory with the obstacles it
    saw, ψ and ψd, heading error, speed, and port/starboard thrust.

    Raises
    ------
    LogFileError
        The CSV is not a loop log (columns of :data:`PLOT_COLUMNS` missing, no rows, or a
        cell that is not a number); the message names the file, and nothing is written.
    """
    log_csv = Path(log_csv)
    d = _read_csv(log_csv)
    check_loop_log(d, log_csv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = d["t_s"] - d["t_s"][0]
    fig = plt.figure(figsize=(11, 10))
    grid = fig.add_gridspec(4, 2, height_ratios=[1.6, 1, 1, 1])
    ax = fig.add_subplot(grid[0, :])
    obstacles = log_csv.with_suffix(".obstacles.csv")
    if obstacles.exists():
        o = _read_csv(obstacles)
        if o.get("north_m") is not None and o["north_m"].size:
            ax.scatter(o["east_m"], o["north_m"], s=3, c="tab:red", alpha=0.25, label="obstacles seen (LiDAR)")
    for key, style, label in (("north_raw_m", ".", "GPS fixes"), ("north_lpf_m", "-", "LPF (eq. 6-7)"), ("north_kf_m", "-", "EKF")):
        east = d.get(key.replace("north", "east"))
        if east is not None and np.isfinite(d[key]).any():
            ax.plot(east, d[key], style, markersize=1.5, linewidth=1.0, label=label, alpha=0.8)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    _legend(ax, fontsize=8, loc="best")
    ax.set_title(title or f"companion log {log_csv.name}")
    panels = [
        (grid[1, 0], [("heading_deg", "ψ"), ("desired_heading_deg", "ψd")], "heading (deg)"),
        (grid[1, 1], [("heading_error_deg", "e")], "heading error (deg)"),
        (grid[2, 0], [("speed_m_s", "U")], "speed (m/s)"),
        (grid[2, 1], [("port_pct", "port"), ("stbd_pct", "starboard")], "thrust (%)"),
        (grid[3, 0], [("n0_pct", "n0")], "base thrust n0 (%)"),
        (grid[3, 1], [("nearest_obstacle_m", "nearest obstacle")], "distance (m)"),
    ]
    for spec, series, ylabel in panels:
        a = fig.add_subplot(spec)
        for key, label in series:
            if key in d:
                a.plot(t, d[key], linewidth=1.0, label=label)
        a.set_ylabel(ylabel)
        a.set_xlabel("time (s)")
        a.grid(True, alpha=0.3)
        if len(series) > 1:
            _legend(a, fontsize=8)
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
