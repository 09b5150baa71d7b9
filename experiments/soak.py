"""``boat-sitl experiment soak --hours H``: hours on the water, with faults piling up.

The SITL runs in this process, in fast time and in lockstep with the companion (each
LiDAR revolution waits for its command), over real MAVLink on loopback and the RPLidar
on a pseudo-terminal; ``companion run`` is a separate process, and a ground station (a
pymavlink link on the SITL's second port, in its own thread) flies the loop mission of
``harbour-loop``: a 30 m square through eight buoys, repeated by a DO_JUMP for ever.

Faults are injected at random, about ``--per-hour`` of each kind per simulated hour
(:data:`FAULT_KINDS`), one at a time, in slots of ``3600 / (per_hour · kinds)`` seconds:

- ``lidar_silent``: the scanner writes nothing for 3-10 s;
- ``gps_lost``: no fix for 5-15 s; ``gps_jump``: every fix 20 m off for 5-15 s;
- ``link_drop``: the MAVLink links silent both ways for 5-15 s (a radio out of range);
- ``fc_reboot``: the flight controller off for 2-5 s, then booting afresh (clock from
  zero, disarmed; the ground station arms it again, as an operator would);
- ``corrupt``: for 10-30 s, bytes flipped, dropped and inserted on the MAVLink link (both
  ways) and on the LiDAR's serial line;
- ``param_storm``: 200 PARAM_SETs to the companion from the ground station, at once: the
  values they hold, out-of-range values, NaN and unknown names;
- ``mission_reupload``: the same mission uploaded again mid-leg;
- ``hold_and_back``: the ground station switches to HOLD for 5-15 s, then MANUAL.

The invariants, checked every 0.1 s of simulated time on the ground truth:

- after a fault that has a failsafe, the thrust (the mean of port and starboard, on the
  flight controller's outputs) is neutral or astern within that failsafe's time
  (:func:`neutral_deadline_s`), and stays so while the fault lasts;
- the companion drives again within :data:`RESUME_S` of the fault's end;
- no collision (the hull's true clearance stays above 0);
- no waypoint skipped: the companion's log advances its target one waypoint at a time, in
  the mission's order, each when the true boat is within the arrival radius (+2.5 m, the
  GPS's error: a fix 20 m off must not count as an arrival);
- no exception: the companion keeps running and writes no traceback.

The companion's resident memory is sampled every simulated minute; its growth is the
least-squares slope after the first ``WARMUP_S``, in MB per simulated hour.
"""
from __future__ import annotations

import argparse
import csv
import math
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil

from companion.io.telemetry import loop_logs
from experiments.common import Experiment, ExperimentError, print_table
from experiments.demo import command, connect_gcs, free_port, status_kb, upload_items, wait_ready
from sitl.sim import SimConfig, Simulation

mavlink = mavutil.mavlink

FAULT_KINDS = ("lidar_silent", "gps_lost", "gps_jump", "link_drop", "fc_reboot", "corrupt", "param_storm",
               "mission_reupload", "hold_and_back")
#: (min, max) duration of each kind, simulated s (0: an instant action).
DURATION_S = {"lidar_silent": (3.0, 10.0), "gps_lost": (5.0, 15.0), "gps_jump": (5.0, 15.0), "link_drop": (5.0, 15.0),
              "fc_reboot": (2.0, 5.0), "corrupt": (10.0, 30.0), "param_storm": (0.0, 0.0),
              "mission_reupload": (0.0, 0.0), "hold_and_back": (5.0, 15.0)}
#: Longest time from a fault's end until the companion drives again, simulated s.  A reboot
#: needs a GPS fix, home, the ground station's arming and the companion's re-engagement.
RESUME_S = {"lidar_silent": 10.0, "gps_lost": 15.0, "gps_jump": 15.0, "link_drop": 15.0, "fc_reboot": 40.0,
            "corrupt": 15.0, "param_storm": 10.0, "mission_reupload": 10.0, "hold_and_back": 10.0}
SCENARIO = "harbour-loop"
WARMUP_S = 120.0  # no fault in the first two minutes (start-up, first lap)
GPS_JUMP_M = 20.0
NEUTRAL_PCT = 2.0  # mean thrust at most this: neutral (or astern)
DRIVING_PCT = 5.0  # mean thrust at least this: driving
LOOP_PERIOD_S = 0.1  # one LiDAR revolution: the companion's step
# The GPS receiver's error that an arrival may carry: the SITL's receiver wanders with a
# Gauss-Markov bias of 0.695 m per axis (sitl.sensors.GpsNoiseParams), a horizontal error of
# Rayleigh law, over 3.5 m with probability exp(-3.5² / (2 × 0.695²)) ≈ 3e-6 (over 2.5 m:
# 1.5e-3, which 240 arrivals in 2 h reach about once in three soaks; the paper's Fig. 6
# saw 2.8 m at most over 15 min at rest).
ARRIVAL_SLACK_M = 3.5
STORM_SETS = 200
RSS_EVERY_S = 60.0
COMPANION_COMPID = 191
#: The pace while no scan paces the run (a silent LiDAR, a link down, a reboot): real
#: time, as on the water.  The companion then steps on its attitude messages; at 3x, on a
#: machine loaded to 6-9 on 2 cores, a stall of 0.4 s of its wall time became 1.2 s of the
#: flight controller's, and a LiDAR failsafe was judged 1.1 s late (seed 1).
IDLE_SPEEDUP = 1.0


@dataclass(frozen=True, slots=True)
class Fault:
    t_s: float
    kind: str
    duration_s: float
    seed: int  # for the fault's own random choices (direction of a jump, bytes corrupted)


def schedule(rng: np.random.Generator, sim_s: float, per_hour: float, kinds: tuple[str, ...] = FAULT_KINDS,
             warmup_s: float = WARMUP_S) -> tuple[Fault, ...]:
    """Faults at random, ``per_hour`` of each kind per hour, one per slot.

    The time after ``warmup_s`` is cut into slots of ``3600 / (per_hour · len(kinds))`` s;
    each slot gets one fault at a random time in its first part, leaving the rest of the
    slot for the fault, its failsafe and the resumption.  Kinds go round in a new random
    order each round, so every kind comes equally often.
    """
    if not (per_hour > 0 and math.isfinite(per_hour)):
        raise ExperimentError(f"--per-hour must be > 0, got {per_hour}")
    unknown = [k for k in kinds if k not in FAULT_KINDS]
    if unknown or not kinds:
        raise ExperimentError(f"unknown fault kind(s) {unknown}; choose from {', '.join(FAULT_KINDS)}")
    slot_s = 3600.0 / (per_hour * len(kinds))
    need_s = max(DURATION_S[k][1] + RESUME_S[k] for k in kinds) + 5.0
    if slot_s < need_s:
        raise ExperimentError(f"--per-hour {per_hour:g} leaves {slot_s:.0f} s per fault; at least {need_s:.0f} s are needed")
    faults: list[Fault] = []
    order: list[str] = []
    t0 = warmup_s
    while t0 + slot_s <= sim_s:
        if not order:
            order = [kinds[i] for i in rng.permutation(len(kinds))]
        kind = order.pop()
        lo, hi = DURATION_S[kind]
        duration = float(rng.uniform(lo, hi)) if hi > 0 else 0.0
        latest = slot_s - duration - RESUME_S[kind] - 5.0
        t = t0 + float(rng.uniform(0.0, max(latest, 0.0)))
        faults.append(Fault(round(t, 1), kind, round(duration, 1), int(rng.integers(2**31))))
        t0 += slot_s
    return tuple(faults)


def fault_before(faults: tuple[Fault, ...], t_s: float, within_s: float = 30.0) -> str | None:
    """The newest fault that began at most ``within_s`` before ``t_s``, said for a violation's
    record (e.g. ``"gps_lost at 5336.0 s, 11.4 s before, for 14.4 s"``); None if none did."""
    began = [f for f in faults if t_s - within_s <= f.t_s <= t_s]
    if not began:
        return None
    f = max(began, key=lambda g: g.t_s)
    return f"{f.kind} at {f.t_s:.1f} s, {t_s - f.t_s:.1f} s before, for {f.duration_s:.1f} s"


def rss_trend(rss_mb: np.ndarray) -> tuple[float, float] | None:
    """The least-squares line through (simulated s, MB) samples: (growth, MB/h; MB at 0 h);
    None with fewer than three."""
    if len(rss_mb) < 3:
        return None
    slope, intercept = np.polyfit(rss_mb[:, 0] / 3600.0, rss_mb[:, 1], 1)
    return float(slope), float(intercept)


def neutral_deadline_s(kind: str, fc_params: dict[str, float], companion_timeouts: dict[str, float]) -> float | None:
    """How long after the start of a fault the thrust must be neutral, s (None: no failsafe).

    The failsafe's own time, plus one loop period, plus the flight controller's throttle
    slew from full thrust (``MOT_SLEWRATE`` % per second) in the modes that slew."""
    slew_s = 100.0 / max(fc_params.get("MOT_SLEWRATE", 100.0), 1.0)
    if kind == "lidar_silent":
        return companion_timeouts["lidar_timeout_s"] + LOOP_PERIOD_S + slew_s
    if kind == "gps_lost":
        return companion_timeouts["gps_timeout_s"] + LOOP_PERIOD_S + slew_s
    if kind == "link_drop":  # the FC lets the overrides go after RC_OVERRIDE_TIME
        return fc_params.get("RC_OVERRIDE_TIME", 3.0) + LOOP_PERIOD_S + slew_s
    if kind == "fc_reboot":  # no PWM at all
        return LOOP_PERIOD_S
    if kind == "hold_and_back":  # the time for the ground station's command to arrive, and the slew
        return 1.0 + slew_s
    return None


def corrupter(seed: int, byte_prob: float) -> Any:
    """A noisy line: each byte flipped, dropped or doubled with probability ``byte_prob`` /
    3 each, and now and then a chunk cut short (a truncated frame)."""
    rng = np.random.default_rng(seed)

    def corrupt(data: bytes) -> bytes:
        if not data:
            return data
        buf = bytearray(data)
        n = len(buf)
        hits = np.flatnonzero(rng.random(n) < byte_prob)
        if hits.size == 0 and rng.random() > 0.02:
            return data
        out = bytearray()
        last = 0
        for i in hits.tolist():
            out += buf[last:i]
            what = rng.integers(3)
            if what == 0:
                out.append(buf[i] ^ int(rng.integers(1, 256)))
            elif what == 2:
                out += bytes((buf[i], int(rng.integers(256))))
            last = i + 1
        out += buf[last:]
        if rng.random() < 0.02 and len(out) > 4:  # truncated
            out = out[: int(rng.integers(1, len(out)))]
        return bytes(out)

    return corrupt


# -- the ground station ---------------------------------------------------------------------------------


class _Gcs(threading.Thread):
    """The ground station: flies the mission, answers the injector's requests, re-arms after a reboot."""

    def __init__(self, port: int, home: tuple[float, float], specs: list[Any]) -> None:
        super().__init__(name="soak-gcs", daemon=True)
        self.port, self.home, self.specs = port, home, specs
        self.requests: queue.Queue[tuple[str, Any]] = queue.Queue()
        self.ready = threading.Event()
        self.stop_flag = threading.Event()
        self.want_armed = True
        self.errors: list[str] = []
        self.params: dict[str, float] = {}
        self.rearms = 0
        self.storm_sent = 0

    def run(self) -> None:
        try:
            m = connect_gcs(self.port, timeout_s=60.0)
            wait_ready(m, timeout_s=120.0)
            upload_items(m, self.home, self.specs)
            command(m, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0)
            command(m, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        except Exception as exc:  # noqa: BLE001 - reported by the soak
            self.errors.append(f"start: {exc}")
            self.ready.set()
            return
        self.ready.set()
        last_hb = 0.0
        while not self.stop_flag.is_set():
            now = time.monotonic()
            if now - last_hb >= 1.0:
                m.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE)
                last_hb = now
            try:
                name, arg = self.requests.get_nowait()
            except queue.Empty:
                name = ""
            try:
                if name:
                    self._do(m, name, arg)
                msg = m.recv_match(blocking=True, timeout=0.05)
                if msg is not None:
                    self._watch(m, msg)
            except Exception as exc:  # noqa: BLE001 - a failed request is reported, the station goes on
                self.errors.append(f"{name or 'receive'}: {exc}")
        m.close()

    def _watch(self, m: Any, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "PARAM_VALUE" and msg.get_srcComponent() == COMPANION_COMPID:
            self.params[msg.param_id] = float(msg.param_value)
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1 and self.want_armed:
            armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if not armed and msg.custom_mode != 16:  # out of INITIALISING after a reboot: fly on
                try:
                    command(m, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0)
                    command(m, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                    self.rearms += 1
                except RuntimeError:  # refused or unanswered (still booting): the next heartbeat tries again
                    pass

    def _do(self, m: Any, name: str, arg: Any) -> None:
        if name == "param_list":
            m.mav.param_request_list_send(1, COMPANION_COMPID)
        elif name == "param_storm":
            rng = np.random.default_rng(arg)
            if not self.params:  # learn the names and values first: a storm changes nothing it does not know
                m.mav.param_request_list_send(1, COMPANION_COMPID)
                deadline = time.monotonic() + 10.0
                while time.monotonic() < deadline:
                    msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
                    if msg is not None:
                        self._watch(m, msg)
                    elif self.params:
                        break
            names = sorted(self.params)
            if not names:
                raise RuntimeError("the companion's parameters did not come")
            for _ in range(STORM_SETS):
                pick = names[int(rng.integers(len(names)))]
                what = int(rng.integers(4))
                value = (self.params[pick], 1e9, float("nan"), 1.0)[what]  # the same value, too large, NaN, unknown
                pid = pick if what != 3 else f"NOPE_{int(rng.integers(1000))}"
                m.mav.param_set_send(1, COMPANION_COMPID, pid.encode("ascii"), value, mavlink.MAV_PARAM_TYPE_REAL32)
                self.storm_sent += 1
        elif name == "mission_reupload":
            upload_items(m, self.home, self.specs)
        elif name == "hold":
            self.want_armed = True
            command(m, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
        elif name == "manual":
            command(m, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0)


# -- the run ----------------------------------------------------------------------------------------------


@dataclass(slots=True)
class _Open:
    """A fault being watched: its deadlines and what was seen."""

    fault: Fault
    end_s: float
    neutral_by_s: float | None
    last_above_s: float | None = None  # the last check, while the fault lasted, with thrust above neutral
    judged: bool = False
    resumed_at_s: float | None = None


@dataclass(slots=True)
class _Watch:
    violations: list[dict[str, Any]] = field(default_factory=list)
    collisions: int = 0
    in_contact: bool = False
    min_clearance_m: float = math.inf
    neutral_delays_s: dict[str, list[float]] = field(default_factory=dict)
    resume_delays_s: dict[str, list[float]] = field(default_factory=dict)
    rss: list[tuple[float, float]] = field(default_factory=list)
    truth: list[tuple[float, float, float, float]] = field(default_factory=list)  # (wall epoch s, t_s, north, east)


def _rss_mb(pid: int) -> float | None:
    kb = status_kb(pid, "VmRSS")
    return None if kb is None else kb / 1024.0


def _loop_specs(sim: Simulation) -> tuple[tuple[float, float], list[Any]]:
    from companion.frames import LocalNedFrame

    sc = sim.scenario
    frame = LocalNedFrame(sc.home_lat_deg, sc.home_lon_deg)
    specs = []
    for n, e in sc.mission_ned_m:
        lat, lon = frame.to_geodetic(n, e)
        specs.append((mavlink.MAV_CMD_NAV_WAYPOINT, (0.0, sc.arrival_radius_m, 0.0, 0.0), float(lat), float(lon)))
    specs.append((mavlink.MAV_CMD_DO_JUMP, (1.0, -1.0, 0.0, 0.0), 0.0, 0.0))  # back to item 1, for ever
    return (sc.home_lat_deg, sc.home_lon_deg), specs


def _exit_on_sigterm(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def run_soak(hours: float, seed: int = 0, per_hour: float = 4.0, kinds: tuple[str, ...] = FAULT_KINDS,
             corrupt_prob: float = 0.001, workdir: Path | None = None, progress: bool = True,
             fc_param_values: dict[str, float] | None = None) -> dict[str, Any]:
    """Run the soak (module docstring) and return its figures (the ``--json`` keys).

    ``fc_param_values``: flight-controller parameters set before the start, as an operator
    would load them (e.g. ``{"RC_OVERRIDE_TIME": 1.0}``); the rest are the boat's file's.
    """
    if not (hours > 0 and math.isfinite(hours)):
        raise ExperimentError(f"--hours must be > 0, got {hours}")
    sim_s = hours * 3600.0
    faults = schedule(np.random.default_rng(seed), sim_s, per_hour, kinds)
    own_dir = workdir is None
    work = Path(tempfile.mkdtemp(prefix="soak-")) if workdir is None else Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    fc_port, gcs_port = free_port(), free_port()
    lidar_link = work / "lidar"
    params_path = work / "boat.toml"
    shutil.copy(Path(__file__).resolve().parents[1] / "params" / "boat.toml", params_path)
    config = SimConfig(scenario=SCENARIO, endpoints=(f"tcpin:127.0.0.1:{fc_port}", f"tcpin:127.0.0.1:{gcs_port}"),
                       speedup=0.0, seed=seed, duration_s=sim_s, serial=("lidar",), lidar_link=str(lidar_link),
                       lockstep=True, lockstep_idle_speedup=IDLE_SPEEDUP, preload_mission=False)
    from companion.io.params import load_params

    cparams = load_params(str(params_path))
    timeouts = {"lidar_timeout_s": cparams.failsafe.lidar_timeout_s, "gps_timeout_s": cparams.failsafe.gps_timeout_s}
    sim = Simulation(config)
    try:
        sim.fc.params.apply(fc_param_values or {})  # all checked before any is set
    except (KeyError, ValueError) as e:
        sim.close()
        raise ExperimentError(f"--fc-param: {e}") from None
    fc_params = {name: float(sim.fc.params.get(name)) for name in ("MOT_SLEWRATE", "RC_OVERRIDE_TIME")}
    watch = _Watch()
    companion: subprocess.Popen[bytes] | None = None
    gcs: _Gcs | None = None
    exceptions: list[str] = []
    counts = {k: 0 for k in kinds}
    wall0 = time.monotonic()
    # SIGTERM (kill, a CI runner's timeout) ends the run as Ctrl-C does, through the
    # clean-up below: a companion left running would hold on to its LiDAR pty's path,
    # open the next soak's pty of the same number and take its bytes.
    old_term = None
    if threading.current_thread() is threading.main_thread():
        old_term = signal.signal(signal.SIGTERM, _exit_on_sigterm)
    try:
        home, specs = _loop_specs(sim)
        gcs = _Gcs(gcs_port, home, specs)
        gcs.start()
        err = open(work / "companion.stderr", "wb")  # noqa: SIM115 - closed below
        companion = subprocess.Popen(
            [sys.executable, "-m", "companion.cli", "run", "--fc", f"tcp:127.0.0.1:{fc_port}", "--lidar", str(lidar_link),
             "--params", str(params_path), "--log", str(work), "--connect-timeout", "60"],
            stdout=subprocess.DEVNULL, stderr=err, cwd=Path(__file__).resolve().parents[1])
        pending = list(faults)
        open_faults: list[_Open] = []
        next_rss = WARMUP_S
        next_progress = [time.monotonic() + 10.0]
        asked_params = [False]

        def observe(s: Simulation) -> None:
            nonlocal next_rss
            t = s.t_s
            port, stbd = s.fc.thrust_pct() if s.faults.fc_down_until_s is None else (0.0, 0.0)
            mean = 0.5 * (port + stbd)
            hull, _ = s.clearances_m()
            watch.min_clearance_m = min(watch.min_clearance_m, hull)
            if hull <= 0.0 and not watch.in_contact:
                watch.collisions += 1
                contact = {"t_s": round(t, 1), "kind": "collision", "clearance_m": round(hull, 3)}
                if (after := fault_before(faults, t)) is not None:
                    contact["after"] = after
                watch.violations.append(contact)
            watch.in_contact = hull <= 0.0
            b = s.boat
            watch.truth.append((time.time(), t, b.north_m, b.east_m))
            if not asked_params[0] and t > 30.0 and gcs is not None and gcs.ready.is_set():
                gcs.requests.put(("param_list", None))
                asked_params[0] = True
            # start the faults that are due
            while pending and pending[0].t_s <= t:
                f = pending.pop(0)
                counts[f.kind] += 1
                _inject(s, f, gcs, corrupt_prob)
                open_faults.append(_Open(f, t + f.duration_s, None if (d := neutral_deadline_s(f.kind, fc_params, timeouts))
                                         is None else t + d))
            # end them
            for o in open_faults:
                f = o.fault
                if o.end_s <= t and o.end_s > t - LOOP_PERIOD_S - 1e-9:
                    _clear(s, f, gcs)
                active = t < o.end_s
                if o.neutral_by_s is not None and active and mean > NEUTRAL_PCT:
                    o.last_above_s = t
                if o.neutral_by_s is not None and not active and not o.judged:
                    # neutral from the check after the last one above it, until the fault's end
                    o.judged = True
                    delay = 0.0 if o.last_above_s is None else o.last_above_s + LOOP_PERIOD_S - f.t_s
                    watch.neutral_delays_s.setdefault(f.kind, []).append(round(delay, 2))
                    if f.t_s + delay > o.neutral_by_s + 1e-6:
                        watch.violations.append({"t_s": round(f.t_s, 1), "kind": f"{f.kind}: thrust neutral only "
                                                 f"{delay:.1f} s after the fault began (at most "
                                                 f"{o.neutral_by_s - f.t_s:.1f} s)"})
                if not active and o.resumed_at_s is None and mean >= DRIVING_PCT:
                    o.resumed_at_s = t
                    watch.resume_delays_s.setdefault(f.kind, []).append(round(t - o.end_s, 2))
            for o in list(open_faults):
                if o.resumed_at_s is not None:
                    open_faults.remove(o)
                elif t > o.end_s + RESUME_S[o.fault.kind]:
                    watch.violations.append({"t_s": round(t, 1), "kind": f"{o.fault.kind}: no drive within "
                                             f"{RESUME_S[o.fault.kind]:g} s of its end"})
                    open_faults.remove(o)
            if t >= next_rss and companion is not None:
                rss = _rss_mb(companion.pid)
                if rss is not None:
                    watch.rss.append((t, rss))
                next_rss += RSS_EVERY_S
            if companion is not None and companion.poll() is not None:
                exceptions.append(f"the companion exited with status {companion.returncode} at t = {t:.1f} s")
                s.request_stop()
            if progress and time.monotonic() >= next_progress[0]:
                next_progress[0] = time.monotonic() + 10.0
                print(f"soak: t = {t / 3600.0:.2f} of {hours:g} h simulated, {len(faults) - len(pending)} faults, "
                      f"{len(watch.violations)} violations, x{t / max(time.monotonic() - wall0, 1e-9):.0f}",
                      file=sys.stderr, flush=True)

        sim.run(observe)
    except ExperimentError:
        raise
    except Exception as exc:  # noqa: BLE001 - an exception escaping the run is one of the figures
        exceptions.append(f"soak runner: {type(exc).__name__}: {exc}")
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
        if gcs is not None:
            gcs.stop_flag.set()
        if companion is not None and companion.poll() is None:
            companion.send_signal(2)
            try:
                companion.wait(timeout=20)
            except subprocess.TimeoutExpired:
                companion.kill()
                companion.wait()
        sim.close()
        if gcs is not None:
            gcs.join(timeout=5)
    wall_s = time.monotonic() - wall0
    stderr = (work / "companion.stderr").read_text(errors="replace") if (work / "companion.stderr").exists() else ""
    if "Traceback" in stderr:
        exceptions.append("the companion wrote a traceback: " + stderr[stderr.index("Traceback"):][:400])
    if gcs is not None:
        exceptions.extend(f"ground station: {e}" for e in gcs.errors)
    csv_rows = _companion_rows(work)
    watch.violations.extend(_waypoint_violations(csv_rows, watch.truth, sim.scenario))
    latencies = np.array([float(r["latency_ms"]) for r in csv_rows if r.get("latency_ms")], dtype=float)
    rss = np.array(watch.rss, dtype=float).reshape(-1, 2)
    trend = rss_trend(rss)
    growth = trend[0] if trend is not None else None
    result = {
        "sim_hours": round(sim.t_s / 3600.0, 3),
        "wall_s": round(wall_s, 1),
        "seed": seed,
        "fc_params": fc_params,
        "faults": counts,
        "violations": sorted(watch.violations, key=lambda v: v["t_s"]),
        "schedule": [{"t_s": f.t_s, "kind": f.kind, "duration_s": f.duration_s} for f in faults],
        "collisions": watch.collisions,
        "min_clearance_m": round(watch.min_clearance_m, 3),
        "rss_start_mb": round(float(rss[0, 1]), 1) if len(rss) else None,
        "rss_end_mb": round(float(rss[-1, 1]), 1) if len(rss) else None,
        "rss_growth_mb_per_h": round(growth, 2) if growth is not None else None,
        "rss_mb": [[round(float(t), 1), round(float(mb), 2)] for t, mb in rss],  # (simulated s, MB) each minute
        "latency_p99_ms": round(float(np.percentile(latencies, 99)), 2) if latencies.size else None,
        "exceptions": exceptions,
        "neutral_delay_max_s": {k: max(v) for k, v in sorted(watch.neutral_delays_s.items())},
        "resume_delay_max_s": {k: max(v) for k, v in sorted(watch.resume_delays_s.items())},
        "laps": _laps(csv_rows, len(sim.scenario.mission_ned_m)),
        "fc_reboots": sim.fc_reboots,
        "rearms": gcs.rearms if gcs is not None else 0,
        "param_sets_sent": gcs.storm_sent if gcs is not None else 0,
        "workdir": str(work) if not own_dir else None,
    }
    if own_dir:
        shutil.rmtree(work, ignore_errors=True)
    return result


def _inject(sim: Simulation, f: Fault, gcs: _Gcs | None, corrupt_prob: float) -> None:
    t, until = sim.t_s, sim.t_s + f.duration_s
    faults = sim.faults
    rng = np.random.default_rng(f.seed)
    if f.kind == "lidar_silent":
        faults.lidar_silent_until_s = until
    elif f.kind == "gps_lost":
        faults.gps_lost_until_s = until
    elif f.kind == "gps_jump":
        a = float(rng.uniform(0.0, 2.0 * math.pi))
        faults.gps_jump_ned_m = (GPS_JUMP_M * math.cos(a), GPS_JUMP_M * math.sin(a))
        faults.gps_jump_until_s = until
    elif f.kind == "link_drop":
        faults.link_blackout_until_s = until
    elif f.kind == "fc_reboot":
        sim.reboot_fc(f.duration_s)
    elif f.kind == "corrupt":
        if sim.server is not None:
            sim.server.set_corruption(corrupter(f.seed, corrupt_prob), corrupter(f.seed + 1, corrupt_prob))
        if sim.devices is not None:
            sim.devices.set_corruption(corrupter(f.seed + 2, corrupt_prob))
    elif gcs is not None and f.kind == "param_storm":
        gcs.requests.put(("param_storm", f.seed))
    elif gcs is not None and f.kind == "mission_reupload":
        gcs.requests.put(("mission_reupload", None))
    elif gcs is not None and f.kind == "hold_and_back":
        gcs.requests.put(("hold", None))
    del t


def _clear(sim: Simulation, f: Fault, gcs: _Gcs | None) -> None:
    if f.kind == "corrupt":
        if sim.server is not None:
            sim.server.set_corruption(None, None)
        if sim.devices is not None:
            sim.devices.set_corruption(None)
    elif f.kind == "hold_and_back" and gcs is not None:
        gcs.requests.put(("manual", None))


def _companion_rows(work: Path) -> list[dict[str, str]]:
    logs = loop_logs(work)
    rows: list[dict[str, str]] = []
    for path in logs:
        with open(path, newline="", encoding="utf-8") as fh:
            rows.extend(csv.DictReader(fh))
    return rows


def _waypoint_violations(rows: list[dict[str, str]], truth: list[tuple[float, float, float, float]],
                         scenario: Any) -> list[dict[str, Any]]:
    """A change of the companion's target that is not to the next waypoint of the loop, or
    made while the true boat was farther than the arrival radius (+ slack) from the one left."""
    if not rows or not truth:
        return []
    wps = scenario.mission_ned_m
    n = len(wps)
    tw = np.array([r[0] for r in truth])
    tn = np.array([r[2] for r in truth])
    te = np.array([r[3] for r in truth])
    tt = np.array([r[1] for r in truth])
    out = []
    prev = None
    for r in rows:
        if not r.get("waypoint"):
            continue
        wp = int(float(r["waypoint"]))
        if prev is not None and wp != prev:
            host = float(r["host_time_s"]) if r.get("host_time_s") else None
            t_s = float(np.interp(host, tw, tt)) if host is not None else float("nan")
            if wp != (prev + 1) % n:
                out.append({"t_s": round(t_s, 1), "kind": f"waypoint skipped: target {prev + 1} -> {wp + 1}"})
            elif host is not None:
                north, east = float(np.interp(host, tw, tn)), float(np.interp(host, tw, te))
                d = math.hypot(north - wps[prev][0], east - wps[prev][1])
                if d > scenario.arrival_radius_m + ARRIVAL_SLACK_M:
                    out.append({"t_s": round(t_s, 1), "kind": f"waypoint {prev + 1} taken as reached {d:.1f} m from it"})
        prev = wp
    return out


def _laps(rows: list[dict[str, str]], n: int) -> int:
    """Full laps the companion's target went round."""
    changes = 0
    prev = None
    for r in rows:
        if r.get("waypoint"):
            wp = int(float(r["waypoint"]))
            if prev is not None and wp != prev:
                changes += 1
            prev = wp
    return changes // max(n, 1)


# -- the experiment's face --------------------------------------------------------------------------------


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--hours", type=float, default=2.0, help="simulated hours (default 2)")
    p.add_argument("--per-hour", type=float, default=4.0, help="faults of each kind per simulated hour (default 4)")
    p.add_argument("--kinds", default=",".join(FAULT_KINDS), help=f"comma list of fault kinds (default all: {','.join(FAULT_KINDS)})")
    p.add_argument("--workdir", help="keep the companion's logs here (default: a temporary directory, removed)")
    p.add_argument("--fc-param", action="append", default=[], metavar="NAME=VALUE",
                   help="a flight-controller parameter set before the start (repeatable), e.g. RC_OVERRIDE_TIME=1")


def _run(args: argparse.Namespace) -> dict[str, Any]:
    kinds = tuple(k for k in args.kinds.split(",") if k)
    return run_soak(args.hours, args.seed, args.per_hour, kinds, workdir=Path(args.workdir) if args.workdir else None,
                    fc_param_values=parse_fc_params(args.fc_param))


def parse_fc_params(items: list[str]) -> dict[str, float]:
    """``NAME=VALUE`` items as a mapping (ExperimentError for one that is not)."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not sep or not name.strip() or not math.isfinite(number):
            raise ExperimentError(f"--fc-param wants NAME=VALUE with a finite number, got {item!r}")
        out[name.strip().upper()] = number
    return out


def _print(result: dict[str, Any]) -> None:
    rows = [(k, v, result["neutral_delay_max_s"].get(k, "-"), result["resume_delay_max_s"].get(k, "-"))
            for k, v in result["faults"].items()]
    print_table(f"Soak: {result['sim_hours']:g} h simulated in {result['wall_s']:.0f} s wall (seed {result['seed']}), "
                f"{result['laps']} laps, {result['fc_reboots']} reboots",
                ["fault", "count", "neutral after (max s)", "drives again after (max s)"], rows)
    print(f"  violations {len(result['violations'])}, collisions {result['collisions']} (min clearance "
          f"{result['min_clearance_m']} m), exceptions {len(result['exceptions'])}")
    print(f"  companion RSS {result['rss_start_mb']} -> {result['rss_end_mb']} MB ({result['rss_growth_mb_per_h']} MB/h), "
          f"loop latency p99 {result['latency_p99_ms']} ms")
    for v in result["violations"][:20]:
        print(f"  t = {v['t_s']} s: {v['kind']}" + (f" (after {v['after']})" if "after" in v else ""))
    for e in result["exceptions"][:5]:
        print(f"  exception: {e}")


def _plot(result: dict[str, Any], out_path: Path) -> list[Path]:
    """The companion's resident memory over the run with its fitted growth, above the faults
    (one row per kind, a bar for each one's duration) and the violations (red)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    rss = np.array(result["rss_mb"], dtype=float).reshape(-1, 2)
    if len(rss):
        ax1.plot(rss[:, 0] / 3600.0, rss[:, 1], ".", ms=3, color="tab:blue", label="companion VmRSS, each simulated minute")
    trend = rss_trend(rss)
    if trend is not None:
        h = rss[:, 0] / 3600.0
        ax1.plot(h, trend[1] + trend[0] * h, "-", color="k", lw=1, label=f"least squares: {trend[0]:+.2f} MB/h")
    ax1.set_ylabel("resident memory (MB)")
    ax1.legend(loc="lower right", fontsize=8)
    kinds = list(FAULT_KINDS)
    for f in result["schedule"]:
        row = kinds.index(f["kind"])  # schedule() took only known kinds
        ax2.plot([f["t_s"] / 3600.0, (f["t_s"] + max(f["duration_s"], 5.0)) / 3600.0], [row, row], "-",
                 lw=4, color="tab:gray", solid_capstyle="butt")
    for v in result["violations"]:
        ax2.axvline(v["t_s"] / 3600.0, color="tab:red", lw=1)
    ax2.set_yticks(range(len(kinds)), kinds, fontsize=7)
    ax2.set_xlabel("simulated time (h)")
    fig.suptitle(f"Soak, seed {result['seed']}: {sum(result['faults'].values())} faults, "
                 f"{len(result['violations'])} violations, {result['collisions']} collisions, "
                 f"loop p99 {result['latency_p99_ms']} ms", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return [out]


EXPERIMENTS = {
    "soak": Experiment(_run, _print, _plot, _add_arguments,
                       "hours on a buoy loop in fast time with faults injected at random; invariants checked"),
}
