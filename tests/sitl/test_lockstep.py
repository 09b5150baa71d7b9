"""Lockstep: after each LiDAR revolution the SITL holds simulated time until a command comes.

A plain pymavlink ground station plays the companion: it reads the LiDAR's pty (SCAN
request, then whatever comes) and sends RC_CHANNELS_OVERRIDE by hand.  Simulated time is
read from the simulation (it runs in a thread here) and from the vehicle's time stamps.
"""
from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from sitl.sim import LOCKSTEP_IDLE_SPEEDUP, SimConfig, SimError

LIDAR_PERIOD_S = 0.1
TIMEOUT_S = 0.4  # the lockstep timeout of these tests, wall s


class LidarReader:
    """Opens the LiDAR pty, starts a standard scan and reads everything it sends."""

    def __init__(self, path: Path) -> None:
        self.fd = os.open(str(path), os.O_RDWR | os.O_NOCTTY)
        self.bytes = 0
        self._stop = threading.Event()
        os.write(self.fd, bytes((0xA5, 0x20)))  # SCAN
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                self.bytes += len(os.read(self.fd, 65536))
            except OSError:
                return

    def close(self) -> None:
        self._stop.set()
        os.close(self.fd)
        self._thread.join(timeout=2.0)


@pytest.fixture
def lockstep(start_sitl: Callable[..., Any], tmp_path: Path) -> Iterator[tuple[Any, Any, LidarReader]]:
    """A lockstep SITL as fast as it goes, a ground station and a LiDAR reader."""
    link = tmp_path / "lidar"
    sitl = start_sitl(speedup=0.0, lockstep=True, lockstep_timeout_s=TIMEOUT_S, serial=("lidar",),
                      lidar_link=str(link), run=False)
    gcs = sitl.gcs()
    reader = LidarReader(link)
    sitl.start()
    try:
        yield sitl, gcs, reader
    finally:
        reader.close()


def _settled_time(sim: Any, quiet_s: float = 0.15, timeout_s: float = 3.0) -> float:
    """Simulated time once it has not moved for ``quiet_s`` of wall time."""
    deadline = time.monotonic() + timeout_s
    last, since = sim.t_s, time.monotonic()
    while time.monotonic() < deadline:
        time.sleep(0.01)
        now = sim.t_s
        if now != last:
            last, since = now, time.monotonic()
        elif time.monotonic() - since >= quiet_s:
            return now
    raise AssertionError(f"simulated time kept moving: {sim.t_s}")


def _wait_until(pred: Callable[[], bool], timeout_s: float = 3.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.005)
    return pred()


def test_time_holds_at_a_scan_until_a_command_comes_then_runs_on_after_the_timeout(lockstep: Any) -> None:
    sitl, gcs, reader = lockstep
    sim = sitl.sim
    # Before any command the simulation only keeps the idle pace, and does not hold.
    assert _wait_until(lambda: sim.t_s > 1.0 and reader.bytes > 0)
    assert sim.lockstep_holds == 0
    # The first command engages lockstep: time stops at the next revolution.
    gcs.override(ch1=1500, ch3=1500)
    held = _settled_time(sim)
    assert sim.lockstep_holds == 1
    assert round(held / LIDAR_PERIOD_S, 6) == round(held / LIDAR_PERIOD_S)  # a revolution's instant
    assert sim.t_s == held  # and it stays there (no command since)
    # Each command lets it go on to the next revolution, exactly one LiDAR period later.
    for k in range(1, 4):
        gcs.override(ch1=1500, ch3=1500)
        assert _wait_until(lambda: sim.lockstep_holds == 1 + k)
        assert _settled_time(sim, quiet_s=0.1) == pytest.approx(held + k * LIDAR_PERIOD_S, abs=1e-9)
    assert sim.lockstep_timeouts == 0
    # No command: after the timeout it runs on (at the idle pace), and says so once.
    last = sim.t_s
    assert _wait_until(lambda: sim.lockstep_timeouts == 1, TIMEOUT_S + 2.0)
    assert _wait_until(lambda: sim.t_s > last + 1.0)
    text = gcs.wait("STATUSTEXT", 2.0, lambda m: "lockstep" in m.text)
    assert text is not None and "running on" in text.text
    # The vehicle's own clock agrees: its time stamps moved on past the held instant.
    att = gcs.wait("ATTITUDE", 2.0, lambda m: m.time_boot_ms / 1000.0 > last + 0.5)
    assert att is not None


def test_a_command_engages_it_again_after_a_timeout(lockstep: Any) -> None:
    sitl, gcs, reader = lockstep
    sim = sitl.sim
    assert _wait_until(lambda: reader.bytes > 0)
    gcs.override(ch1=1500, ch3=1500)
    assert _wait_until(lambda: sim.lockstep_timeouts == 1, TIMEOUT_S + 3.0)  # one hold, no answer
    gcs.override(ch1=1500, ch3=1500)
    assert _wait_until(lambda: sim.lockstep_holds == 2)
    held = _settled_time(sim)
    assert round(held / LIDAR_PERIOD_S, 6) == round(held / LIDAR_PERIOD_S)


def test_while_the_lidar_is_silent_engaged_lockstep_keeps_the_idle_pace(start_sitl: Callable[..., Any],
                                                                         tmp_path: Path) -> None:
    # Nothing holds time while no revolution comes; at full speed the companion, stepping
    # on its attitude messages meanwhile, would fall behind the flight controller's clock.
    link = tmp_path / "lidar"
    idle = 2.0
    sitl = start_sitl(speedup=0.0, lockstep=True, lockstep_timeout_s=5.0, lockstep_idle_speedup=idle,
                      serial=("lidar",), lidar_link=str(link), run=False)
    gcs = sitl.gcs()
    reader = LidarReader(link)
    sitl.start()
    try:
        sim = sitl.sim
        assert _wait_until(lambda: reader.bytes > 0)
        gcs.override(ch1=1500, ch3=1500)
        held = _settled_time(sim)
        assert sim.lockstep_holds == 1
        silent_s = 2.0
        sim.faults.lidar_silent_until_s = held + silent_s
        t0 = time.monotonic()
        gcs.override(ch1=1500, ch3=1500)  # answers the held scan: time runs into the silence
        assert _wait_until(lambda: sim.t_s >= held + 1.5, 5.0)
        wall_s = time.monotonic() - t0
        assert wall_s >= 0.9 * 1.5 / idle  # no faster than the idle pace
        assert sim.lockstep_holds == 1 and sim.lockstep_timeouts == 0
        # the LiDAR back: its first revolution holds time again
        assert _wait_until(lambda: sim.lockstep_holds == 2, 5.0)
        assert _settled_time(sim) >= held + silent_s
    finally:
        reader.close()


def test_without_a_lidar_reader_nothing_holds(start_sitl: Callable[..., Any], tmp_path: Path) -> None:
    sitl = start_sitl(speedup=0.0, lockstep=True, lockstep_timeout_s=TIMEOUT_S, serial=("lidar",),
                      lidar_link=str(tmp_path / "lidar"), run=False)
    gcs = sitl.gcs()
    sitl.start()
    gcs.override(ch1=1500, ch3=1500)
    t0 = time.monotonic()
    assert _wait_until(lambda: sim_t(sitl) > 2.0)
    assert sitl.sim.lockstep_holds == 0
    # the idle pace: no faster than LOCKSTEP_IDLE_SPEEDUP
    assert sim_t(sitl) <= LOCKSTEP_IDLE_SPEEDUP * (time.monotonic() - t0) + 1.0


def sim_t(sitl: Any) -> float:
    return float(sitl.sim.t_s)


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"lockstep": True}, "needs a MAVLink endpoint"),
        ({"lockstep": True, "endpoints": ("tcpin:127.0.0.1:5760",), "lockstep_timeout_s": 0.0}, "lockstep_timeout_s"),
        ({"lockstep_timeout_s": float("nan")}, "lockstep_timeout_s"),
    ],
)
def test_bad_lockstep_settings_are_refused(overrides: dict[str, Any], match: str) -> None:
    with pytest.raises(SimError, match=match):
        SimConfig(**overrides)
