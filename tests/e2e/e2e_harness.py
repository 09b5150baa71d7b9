"""End-to-end harness (imported by the tests and by conftest.py): the real ``boat-sitl`` and the real ``companion run``, as processes.

Everything talks over real loopback TCP (127.0.0.1, free ports) and the SITL's RPLidar
pseudo-terminal.  The SITL serves two MAVLink endpoints: one for the companion (the
flight controller's telemetry port) and one for :class:`Gcs`, a plain-pymavlink ground
station that records every message it hears in a background thread and heartbeats at
1 Hz.  Results come from the SITL's ground-truth CSV (``--log``), from what the ground
station saw, and from the companion's own CSV, ``.tlog`` and stderr.

Every process is stopped in ``finally`` blocks (SIGINT, then SIGKILL after a timeout),
so a failing test leaves nothing running.
"""
from __future__ import annotations

import csv
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.frames import LocalNedFrame
from companion.io.telemetry import loop_logs
from sitl.scenario import load_scenario

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[2]
WAIT_S = 10.0
COMPANION_COMPID = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
MANUAL, HOLD, INITIALISING = 0, 4, 16


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def sitl_supports(option: str) -> bool:
    """Whether this ``boat-sitl`` has a command-line option (features arrive over time)."""
    out = subprocess.run([str(BIN / "boat-sitl"), "--help"], capture_output=True, text=True, timeout=30, check=False)
    return option in out.stdout


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def fnum(row: dict[str, str], key: str) -> float:
    value = row.get(key, "")
    return float(value) if value not in ("", None) else math.nan


# --------------------------------------------------------------------------------------
# the SITL
# --------------------------------------------------------------------------------------
class SitlProcess:
    """``boat-sitl`` with one endpoint for the companion and one for the ground station."""

    def __init__(self, workdir: Path, name: str, scenario: str, speedup: float, *, fc_port: int | None = None,
                 gcs_port: int | None = None, lidar: bool = True, extra: tuple[str, ...] = ()) -> None:
        self.workdir, self.name, self.scenario_name = workdir, name, scenario
        self.fc_port = fc_port or free_port()
        self.gcs_port = gcs_port or free_port()
        self.lidar_link = workdir / "lidar"
        self.truth_path = workdir / f"{name}-truth.csv"
        self.log_path = workdir / f"{name}.log"
        self.cmd = [str(BIN / "boat-sitl"), "--scenario", scenario, "--seed", "0", "--speedup", str(speedup),
                    "--mavlink", f"tcpin:127.0.0.1:{self.fc_port}", "--mavlink", f"tcpin:127.0.0.1:{self.gcs_port}",
                    "--log", str(self.truth_path)]
        if lidar:
            self.cmd += ["--serial", "lidar", "--lidar-link", str(self.lidar_link)]
        else:
            self.cmd += ["--serial", "none"]
        self.cmd += list(extra)
        self.proc: subprocess.Popen[bytes] | None = None
        self.scenario = load_scenario(scenario)

    @property
    def fc_url(self) -> str:
        return f"tcp:127.0.0.1:{self.fc_port}"

    def start(self) -> SitlProcess:
        self._log = open(self.log_path, "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(self.cmd, stdout=self._log, stderr=subprocess.STDOUT)
        return self

    def kill(self) -> None:
        """A crash: SIGKILL, no clean-up on its side."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)
        self._close_log()

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self._close_log()

    def _close_log(self) -> None:
        log = getattr(self, "_log", None)
        if log is not None:
            log.close()
            self._log = None

    def truth(self) -> list[dict[str, str]]:
        return read_csv(self.truth_path)

    def wait_for_lidar(self, timeout_s: float = WAIT_S) -> None:
        deadline = time.monotonic() + timeout_s
        while not self.lidar_link.exists():
            if time.monotonic() > deadline:
                raise RuntimeError(f"the SITL made no LiDAR pty at {self.lidar_link}")
            time.sleep(0.05)

    def geo(self, north_m: float, east_m: float) -> tuple[float, float]:
        """Latitude and longitude of a point of the scenario's local NED frame (about home)."""
        sc = self.scenario
        lat, lon = LocalNedFrame(sc.home_lat_deg, sc.home_lon_deg).to_geodetic(north_m, east_m)
        return float(lat), float(lon)

    def mission_geo(self) -> tuple[tuple[float, float], list[tuple[float, float]]]:
        """(home lat/lon, waypoints lat/lon) of the scenario's mission."""
        sc = self.scenario
        return (sc.home_lat_deg, sc.home_lon_deg), [self.geo(n, e) for n, e in sc.mission_ned_m]


# --------------------------------------------------------------------------------------
# the ground station
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MissionItemSpec:
    """One mission item for :meth:`Gcs.upload_items`: MAV_CMD, params 1-4, position."""

    command: int
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    lat_deg: float = 0.0
    lon_deg: float = 0.0


@dataclass
class Heard:
    wall_s: float  # time.time() when received
    msg: Any


class Gcs:
    """A pymavlink ground station (sysid 255, compid 190) that records what it hears.

    A background thread receives every message into ``self.heard`` and sends a GCS
    heartbeat each second.  Sends from the test go through :meth:`send` under a lock.
    """

    def __init__(self, port: int, sysid: int = 255, compid: int = 190, connect_timeout_s: float = WAIT_S,
                 signing_key: bytes | None = None) -> None:
        deadline = time.monotonic() + connect_timeout_s
        while True:
            try:
                conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=sysid, source_component=compid,
                                                  retries=0)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        self.conn: Any = conn
        self.conn.mav = mavlink2.MAVLink(self.conn, srcSystem=sysid, srcComponent=compid)
        self.conn.mav.robust_parsing = True
        self.conn.WIRE_PROTOCOL_VERSION = "2.0"
        self.conn.first_byte = False
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self.mav: Any = self.conn.mav
        self.heard: list[Heard] = []
        self.fc_time_s = 0.0  # newest time_boot_ms of the autopilot
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gcs", daemon=True)
        self._thread.start()

    # -- the reader thread -----------------------------------------------------------
    def _run(self) -> None:
        last_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now - last_hb >= 1.0:
                last_hb = now
                self.send(lambda m: m.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0))
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.05)
            except OSError:
                time.sleep(0.05)
                continue
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            if msg.get_srcComponent() == 1:
                t = getattr(msg, "time_boot_ms", None)
                if t is not None:
                    self.fc_time_s = t / 1000.0
            self.heard.append(Heard(time.time(), msg))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        try:
            self.conn.close()
        except OSError:
            pass

    def send(self, fn: Callable[[Any], None]) -> None:
        with self._lock:
            try:
                fn(self.mav)
            except OSError:
                pass

    # -- queries -----------------------------------------------------------------------
    def messages(self, kind: str, since_wall_s: float = 0.0, src: tuple[int, int] | None = None) -> list[Any]:
        out = []
        for h in list(self.heard):
            m = h.msg
            if h.wall_s >= since_wall_s and m.get_type() == kind and (
                    src is None or (m.get_srcSystem(), m.get_srcComponent()) == src):
                out.append(m)
        return out

    def wait(self, kind: str, cond: Callable[[Any], bool] | None = None, timeout_s: float = WAIT_S,
             since_wall_s: float | None = None) -> Any:
        """The first message of ``kind`` heard after ``since_wall_s`` (default: now) with ``cond``."""
        start = time.time() if since_wall_s is None else since_wall_s
        deadline = time.monotonic() + timeout_s
        index = 0
        while True:
            heard = self.heard
            while index < len(heard):
                h = heard[index]
                index += 1
                if h.wall_s >= start and h.msg.get_type() == kind and (cond is None or cond(h.msg)):
                    return h.msg
            if time.monotonic() > deadline:
                return None
            time.sleep(0.01)

    def statustexts(self, src: tuple[int, int] | None = None, since_wall_s: float = 0.0) -> list[str]:
        return [m.text for m in self.messages("STATUSTEXT", since_wall_s, src)]

    def wait_text(self, fragment: str, src: tuple[int, int] = (1, COMPANION_COMPID), timeout_s: float = WAIT_S,
                  since_wall_s: float = 0.0) -> Any:
        return self.wait("STATUSTEXT", lambda m: (m.get_srcSystem(), m.get_srcComponent()) == src and fragment in m.text,
                         timeout_s, since_wall_s)

    def wait_fc_time(self, t_s: float, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while self.fc_time_s < t_s:
            if time.monotonic() > deadline:
                raise RuntimeError(f"the SITL's clock did not reach {t_s} s (at {self.fc_time_s} s)")
            time.sleep(0.01)

    # -- commands ----------------------------------------------------------------------
    def command(self, command: int, *params: float, target: tuple[int, int] = (1, 1), timeout_s: float = WAIT_S) -> Any:
        p = (list(params) + [0.0] * 7)[:7]
        since = time.time()
        self.send(lambda m: m.command_long_send(target[0], target[1], command, 0, *p))
        ack = self.wait("COMMAND_ACK", lambda a: a.command == command, timeout_s, since)
        if ack is None:
            raise RuntimeError(f"command {command} not acknowledged")
        return ack

    def set_mode(self, mode: int) -> Any:
        """DO_SET_MODE; returns its COMMAND_ACK (heard when the autopilot changed mode)."""
        ack = self.command(mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)
        if ack.result != mavlink2.MAV_RESULT_ACCEPTED:
            raise RuntimeError(f"mode {mode} refused: {ack.result}")
        return ack

    def arm(self) -> None:
        ack = self.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        if ack.result != mavlink2.MAV_RESULT_ACCEPTED:
            raise RuntimeError(f"arming refused: {ack.result}")

    def set_rate(self, msg_id: int, hz: float) -> None:
        self.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, int(1e6 / hz))

    def set_param(self, name: str, value: float, target: tuple[int, int] = (1, 1), timeout_s: float = WAIT_S) -> Any:
        since = time.time()
        self.send(lambda m: m.param_set_send(target[0], target[1], name.encode(), value, mavlink2.MAV_PARAM_TYPE_REAL32))
        return self.wait("PARAM_VALUE", lambda p: p.param_id == name and p.get_srcComponent() == target[1],
                         timeout_s, since)

    def read_param(self, name: str, target: tuple[int, int] = (1, 1), timeout_s: float = WAIT_S) -> Any:
        since = time.time()
        self.send(lambda m: m.param_request_read_send(target[0], target[1], name.encode(), -1))
        return self.wait("PARAM_VALUE", lambda p: p.param_id == name and p.get_srcComponent() == target[1],
                         timeout_s, since)

    def wait_ready(self, timeout_s: float = 30.0) -> None:
        """Until the autopilot has left INITIALISING (GPS fix, home set)."""
        if self.wait("HEARTBEAT", lambda h: h.get_srcComponent() == 1 and h.custom_mode != INITIALISING,
                     timeout_s, since_wall_s=0.0) is None:
            raise RuntimeError("the SITL stayed in INITIALISING")

    def upload_mission(self, home: tuple[float, float], points: list[tuple[float, float]], timeout_s: float = WAIT_S) -> None:
        """MISSION_COUNT → MISSION_REQUEST_INT … → MISSION_ACK; item 0 is home, then NAV_WAYPOINTs."""
        self.upload_items(home, [MissionItemSpec(mavlink2.MAV_CMD_NAV_WAYPOINT, lat_deg=lat, lon_deg=lon)
                                 for lat, lon in points], timeout_s)

    def upload_items(self, home: tuple[float, float], specs: list["MissionItemSpec"], timeout_s: float = WAIT_S) -> None:
        """Upload home and ``specs`` as items 0..N (MISSION_ITEM_INT), as a ground station does."""
        items = [MissionItemSpec(mavlink2.MAV_CMD_NAV_WAYPOINT, lat_deg=home[0], lon_deg=home[1]), *specs]
        since = time.time()
        self.send(lambda m: m.mission_count_send(1, 1, len(items), mavlink2.MAV_MISSION_TYPE_MISSION))
        deadline = time.monotonic() + timeout_s
        index = 0
        while time.monotonic() < deadline:
            heard = self.heard
            while index < len(heard):
                h = heard[index]
                index += 1
                msg = h.msg
                if h.wall_s < since or msg.get_srcComponent() != 1:
                    continue
                if msg.get_type() == "MISSION_ACK":
                    if msg.type != mavlink2.MAV_MISSION_ACCEPTED:
                        raise RuntimeError(f"mission refused: {msg.type}")
                    return
                if msg.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                    seq = msg.seq
                    it = items[seq]
                    frame = mavlink2.MAV_FRAME_GLOBAL if seq == 0 else mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
                    self.send(lambda m, seq=seq, it=it, frame=frame: m.mission_item_int_send(
                        1, 1, seq, frame, it.command, 0, 1, *it.params,
                        int(round(it.lat_deg * 1e7)), int(round(it.lon_deg * 1e7)), 0.0, mavlink2.MAV_MISSION_TYPE_MISSION))
            time.sleep(0.005)
        raise RuntimeError("mission upload timed out")


# --------------------------------------------------------------------------------------
# the companion
# --------------------------------------------------------------------------------------
class CompanionProcess:
    """``companion run`` as a subprocess, with its log directory, stdout and stderr."""

    def __init__(self, workdir: Path, name: str, fc_url: str, args: tuple[str, ...] = (),
                 env: dict[str, str] | None = None) -> None:
        self.workdir = workdir / name
        self.env = dict(env or {})
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.log_dir = self.workdir / "log"
        self.stdout_path = self.workdir / "stdout.txt"
        self.stderr_path = self.workdir / "stderr.txt"
        self.cmd = [str(BIN / "companion"), "run", "--fc", fc_url, "--log", str(self.log_dir), *args]
        self.proc: subprocess.Popen[bytes] | None = None
        self.returncode: int | None = None

    def start(self) -> CompanionProcess:
        self._out = open(self.stdout_path, "wb")  # noqa: SIM115 - closed in wait()
        self._err = open(self.stderr_path, "wb")  # noqa: SIM115
        env = dict(os.environ, PYTHONUNBUFFERED="1", **self.env)
        self.proc = subprocess.Popen(self.cmd, stdout=self._out, stderr=self._err, env=env)
        return self

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def wait(self, timeout_s: float = 60.0) -> int:
        assert self.proc is not None
        try:
            self.returncode = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.returncode = self.proc.wait(timeout=10)
        for fh in (self._out, self._err):
            fh.close()
        return self.returncode

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 15.0) -> int:
        """Ask it to stop (Ctrl-C by default); SIGKILL if it does not within the timeout."""
        if self.proc is None:
            return -1
        if self.returncode is not None:
            return self.returncode
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        return self.wait(timeout_s)

    @property
    def stdout(self) -> str:
        return self.stdout_path.read_text(encoding="utf-8", errors="replace")

    @property
    def stderr(self) -> str:
        return self.stderr_path.read_text(encoding="utf-8", errors="replace")

    def csv_path(self) -> Path:
        logs = loop_logs(self.log_dir)
        assert logs, f"no companion CSV in {self.log_dir}"
        return logs[-1]

    def rows(self) -> list[dict[str, str]]:
        return read_csv(self.csv_path())

    def sent(self) -> list[Any]:
        """Every message the companion sent, in order, from its ``.tlog``."""
        tlogs = sorted(self.log_dir.glob("companion-*.tlog"))
        assert tlogs, f"no tlog in {self.log_dir}"
        log = mavutil.mavlink_connection(str(tlogs[-1]), dialect="ardupilotmega")
        out = []
        try:
            while True:
                m = log.recv_match()
                if m is None:
                    break
                if m.get_srcComponent() == COMPANION_COMPID:
                    out.append(m)
        finally:
            log.close()
        return out


# --------------------------------------------------------------------------------------
# sessions
# --------------------------------------------------------------------------------------
@dataclass
class Rig:
    """What one shared session left behind for its tests to assert on."""

    workdir: Path
    sitl: SitlProcess
    gcs: Gcs
    companion: CompanionProcess
    notes: dict[str, Any]


class Processes:
    """Tracks everything started in a session, and stops it all."""

    def __init__(self, workdir: Path) -> None:
        self.workdir = workdir
        self.items: list[Any] = []

    def sitl(self, name: str, scenario: str, speedup: float, **kw: Any) -> SitlProcess:
        s = SitlProcess(self.workdir, name, scenario, speedup, **kw)
        self.items.append(s)
        return s.start()

    def gcs(self, port: int, signing_key: bytes | None = None) -> Gcs:
        g = Gcs(port, signing_key=signing_key)
        self.items.append(g)
        return g

    def companion(self, name: str, fc_url: str, *args: str, env: dict[str, str] | None = None) -> CompanionProcess:
        c = CompanionProcess(self.workdir, name, fc_url, tuple(args), env)
        self.items.append(c)
        return c.start()

    def close(self) -> None:
        for item in reversed(self.items):
            try:
                if isinstance(item, CompanionProcess):
                    item.stop(signal.SIGINT, 10.0)
                elif isinstance(item, Gcs):
                    item.close()
                else:
                    item.stop()
            except Exception as exc:  # keep stopping the others  # noqa: BLE001
                print(f"e2e: could not stop {item}: {exc}", file=sys.stderr)


def copy_params(dest_dir: Path) -> Path:
    dest = dest_dir / "boat.toml"
    shutil.copy(ROOT / "params" / "boat.toml", dest)
    return dest


def start_mission(gcs: Gcs, sitl: SitlProcess) -> None:
    """As the ground station: wait for the fix, upload the scenario's mission, MANUAL, arm."""
    gcs.wait_ready()
    home, points = sitl.mission_geo()
    gcs.upload_mission(home, points)
    gcs.set_mode(MANUAL)
    gcs.arm()


def armed_rows(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [r for r in rows if r.get("armed") in ("1", "True", "true")]
