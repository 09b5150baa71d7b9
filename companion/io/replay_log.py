"""The runtime's replay log: every sample the loop took and every decision it made.

``companion run --log DIR`` writes ``companion-….replay.jsonl.gz`` beside the loop CSV
and the scan log: gzip-compressed, one JSON array a line, in the order the loop took
them, so that ``companion replay`` can feed the same samples to the same code
(:mod:`companion.sensor_intake`, :func:`companion.autopilot.autopilot_step`)::

    ["replay-log", 1]                                         first line: format, version
    ["start", {"use_lidar": true}]                            how the run was started
    ["params", {section: {key: value}}]                       the parameters (again on each change)
    ["mission", {...}]                                        a mission taken (file or download)
    ["reset", alpha]                                          the FC restarted: estimates forgotten
    ["alpha", alpha]                                          the LPF's alpha set live
    ["att", t_s, heading_rad, yaw_rate_rad_s, roll_rad, pitch_rad]   the FC's ATTITUDE
    ["ahrs", t_s, heading_rad, roll_rad, pitch_rad, yaw_rate_rad_s]  a serial AHRS reading
    ["accel", t_s, fwd_m_s2, stbd_m_s2]                       the FC's SCALED_IMU, body FRD
    ["gps", t_s, lat_deg, lon_deg, speed_m_s]                 a GPS fix
    ["ned", t_s, north_m, east_m, speed_m_s]                  a position already local
    ["scan", t_s]                                             a scan (its beams: the k-th of the scan log)
    ["step", t_s, engaged, mode, port_pct, stbd_pct, desired_heading_deg, n0_pct,
             waypoint_index, arrived_at, pwm_us]             a step's decision and its command

Times are the flight controller's seconds, as the cores saw them.  Floats are written in
Python's shortest exact form, so a replay gets the very values the loop used; ``null``
is "none" (no desired heading, no command sent).  ``pwm_us`` maps the output channel (as
a string) to the pulse width sent, null when the companion did not drive.
"""
from __future__ import annotations

import gzip
import json
import zlib
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

from companion.io.mission_io import GeoItem, GeoMission, GeoWaypoint

FORMAT = "replay-log"
VERSION = 1
SUFFIX = ".replay.jsonl.gz"
_BIG = float("inf")
KINDS = ("start", "params", "mission", "reset", "alpha", "att", "ahrs", "accel", "gps", "ned", "scan", "step")


class ReplayLogError(ValueError):
    """A replay log that cannot be read; ``line`` is 1-based (None: the whole file)."""

    def __init__(self, path: str, line: int | None, reason: str) -> None:
        self.path, self.line, self.reason = path, line, reason
        super().__init__(f"{path}:{line}: {reason}" if line is not None else f"{path}: {reason}")


def mission_to_dict(geo: GeoMission) -> dict[str, Any]:
    """A mission as plain JSON values (the inverse of :func:`mission_from_dict`)."""
    return asdict(geo)


def mission_from_dict(d: dict[str, Any]) -> GeoMission:
    """The :class:`GeoMission` of :func:`mission_to_dict` (``TypeError``/``KeyError`` when malformed)."""
    home = d.get("home")
    return GeoMission(
        waypoints=tuple(GeoWaypoint(**w) for w in d["waypoints"]),
        home=None if home is None else GeoWaypoint(**home),
        source=str(d.get("source", "")),
        mission_id=int(d.get("mission_id", 0)),
        item_count=int(d.get("item_count", 0)),
        items=tuple(GeoItem(**it) for it in d.get("items", ())),
        skipped=tuple(d.get("skipped", ())),
    )


class ReplayLogWriter:
    """Appends records to a ``.replay.jsonl.gz`` file (fast compression, one line a record).

    Lines are handed to the compressor BATCH at a time (one call per record costs more
    than the record), and the rest at :meth:`close`.
    """

    BATCH = 64

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fh: Any = gzip.open(self.path, "wb", compresslevel=1)  # noqa: SIM115 - closed in close()
        self._lines: list[str] = []
        self.write(FORMAT, VERSION)

    def write(self, kind: str, *values: Any) -> None:
        """One record; a sample of finite floats (the common case, 100 a second) skips the JSON encoder."""
        try:
            if all(type(v) is float and -_BIG < v < _BIG for v in values):  # finite: repr is its JSON
                line = f'["{kind}",{",".join(map(float.__repr__, values))}]\n'
            else:
                line = json.dumps([kind, *values], separators=(",", ":")) + "\n"
        except TypeError:  # pragma: no cover - a comparison a value does not support
            line = json.dumps([kind, *values], separators=(",", ":")) + "\n"
        lines = self._lines
        lines.append(line)
        if len(lines) >= self.BATCH:
            self.flush()

    def flush(self) -> None:
        """Hand the lines held to the compressor (they reach the file as it fills its blocks)."""
        if self._lines and self._fh is not None:
            self._fh.write("".join(self._lines).encode("ascii"))
            self._lines.clear()

    def close(self) -> None:
        if self._fh is not None:
            self.flush()
            self._fh.close()
            self._fh = None


def read_replay_log(path: str | Path) -> tuple[list[list[Any]], bool]:
    """The records of a replay log, in order, and whether the file ended early.

    A log whose writer was killed ends inside the compressed stream: the records before
    that point are returned, with ``True``.

    Raises
    ------
    ReplayLogError
        With the file and line: not gzip, not a replay log, a line that is not a JSON
        array starting with a known kind.
    """
    name = str(path)
    records: list[list[Any]] = []
    truncated = False
    try:
        fh = gzip.open(path, "rt", encoding="utf-8")  # noqa: SIM115 - closed by the with below
    except FileNotFoundError:
        raise ReplayLogError(name, None, "no such file") from None
    except OSError as exc:
        raise ReplayLogError(name, None, f"cannot read: {exc.strerror or exc}") from None
    with fh:
        lines: Iterator[str] = iter(fh)
        number = 0
        while True:
            try:
                line = next(lines)
            except StopIteration:
                break
            except EOFError:
                truncated = True
                break
            except (OSError, zlib.error, UnicodeDecodeError) as exc:
                if number == 0:
                    raise ReplayLogError(name, None, f"not a gzip-compressed replay log: {exc}") from None
                truncated = True
                break
            number += 1
            if not line.endswith("\n"):
                truncated = True  # the last line was cut
                break
            try:
                record = json.loads(line)
            except json.JSONDecodeError as exc:
                raise ReplayLogError(name, number, f"not JSON: {exc.msg}") from None
            if number == 1:
                if record != [FORMAT, VERSION]:
                    raise ReplayLogError(name, 1, f"expected [{FORMAT!r}, {VERSION}] (a companion replay log)")
                continue
            if not (isinstance(record, list) and record and record[0] in KINDS):
                raise ReplayLogError(name, number, f"expected a JSON array starting with one of {', '.join(KINDS)}")
            records.append(record)
    if number == 0:
        raise ReplayLogError(name, None, "empty: not a replay log")
    return records, truncated


def log_paths(path: str | Path) -> tuple[Path, Path]:
    """The replay log and the scan log of a run, from either of them or its loop CSV."""
    p = Path(path)
    name = p.name
    for suffix in (SUFFIX, ".scans.csv.gz", ".csv"):
        if name.endswith(suffix):
            stem = p.with_name(name[: -len(suffix)])
            return stem.with_name(stem.name + SUFFIX), stem.with_name(stem.name + ".scans.csv.gz")
    return p, p.with_name(p.name + ".scans.csv.gz")


def load_run(path: str | Path) -> tuple[list[list[Any]], bool]:
    """A run's records, each ``scan`` with its beams from the scan log, and whether it ended early.

    ``path`` is the replay log, the scan log or the loop CSV of one run.

    Raises
    ------
    ReplayLogError
        As :func:`read_replay_log`; also when the run had a LiDAR and its scan log is
        missing, or its scans do not match the replay log's.
    """
    from companion.io.scan_log import ScanLogError, read_scan_log

    replay_path, scans_path = log_paths(path)
    if not replay_path.exists() and not Path(path).exists():
        raise ReplayLogError(str(path), None, "no such file")
    if not replay_path.exists():
        raise ReplayLogError(str(path), None, f"no replay log {replay_path.name} beside it "
                             "(written by `companion run --log DIR`)")
    records, truncated = read_replay_log(replay_path)
    n_scans = sum(1 for r in records if r[0] == "scan")
    if n_scans == 0:
        return records, truncated
    try:
        scans = read_scan_log(scans_path)
    except ScanLogError as exc:
        if exc.reason == "no such file":
            raise ReplayLogError(str(scans_path), None, "no such file (the scans of the replay log)") from None
        if not truncated:
            raise ReplayLogError(exc.path, exc.line, exc.reason) from None
        scans = []  # both logs ended early; the scans before that point are lost
    k = 0
    out: list[list[Any]] = []
    for number, record in enumerate(records, start=2):
        if record[0] == "scan":
            if k >= len(scans):
                truncated = True  # the scan log ended first (the run was killed)
                break
            scan = scans[k]
            if len(record) < 2 or scan.t_s != record[1]:
                raise ReplayLogError(str(replay_path), number, f"scan {k} of {scans_path.name} was taken at "
                                     f"t = {scan.t_s} s, the replay log says {record[1:2]}")
            record = ["scan", scan.t_s, scan.angles_ccw_deg, scan.ranges_m]
            k += 1
        out.append(record)
    return out, truncated
