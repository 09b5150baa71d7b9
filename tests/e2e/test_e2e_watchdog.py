"""A hung control loop is killed and restarted by its supervisor, as systemd's watchdog does.

The test plays systemd's part for a ``Type=notify`` unit with ``WatchdogSec=2`` and
``Restart=on-watchdog``: it binds the notify socket (a unix datagram socket in the
abstract namespace, ``@name``), starts ``companion run`` with ``NOTIFY_SOCKET`` and
``WATCHDOG_USEC`` set, and when no ``WATCHDOG=1`` has arrived for ``WatchdogSec`` after
``READY=1`` it sends ``SIGABRT`` (systemd's default ``WatchdogSignal=``) and starts the
companion again.  The first companion's loop is hung on purpose by the test hook
``COMPANION_TEST_HANG_LOOP_AFTER_S`` (its sensor threads and sockets stay alive: only
the loop stops).  The second must connect and drive again: on the SITL, its heartbeat
and its RC overrides flow again.
"""
from __future__ import annotations

import os
import signal
import socket
import threading
import time
from dataclasses import dataclass

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from e2e_harness import COMPANION_COMPID, CompanionProcess, Processes, start_mission

pytestmark = pytest.mark.slow

WATCHDOG_S = 2.0  # WatchdogSec=2
HANG_AFTER_S = 6.0  # the first companion's loop hangs this long after READY=1
TRIM_US = 1500


@dataclass
class Note:
    wall_s: float  # time.monotonic()
    fields: dict[str, str]


class Supervisor:
    """The part of systemd this test needs: notify socket, watchdog, restart."""

    def __init__(self, processes: Processes, fc_url: str) -> None:
        self.processes, self.fc_url = processes, fc_url
        self.name = f"pass-companion-watchdog-{os.getpid()}-{time.monotonic_ns()}"
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(b"\0" + self.name.encode())
        self.sock.settimeout(0.05)
        self.notes: list[Note] = []
        self.runs: list[CompanionProcess] = []
        self.kills: list[tuple[float, float]] = []  # (last WATCHDOG=1, kill), monotonic
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._receive, name="notify", daemon=True)
        self._thread.start()

    def _receive(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            fields = dict(line.split("=", 1) for line in data.decode().splitlines() if "=" in line)
            self.notes.append(Note(time.monotonic(), fields))

    def start(self, extra_env: dict[str, str] | None = None) -> CompanionProcess:
        env = {"NOTIFY_SOCKET": "@" + self.name, "WATCHDOG_USEC": str(int(WATCHDOG_S * 1e6)), **(extra_env or {})}
        run = self.processes.companion(f"watchdog-companion-{len(self.runs)}", self.fc_url, "--lidar", "none", env=env)
        run.started_s = time.monotonic()  # type: ignore[attr-defined]
        self.runs.append(run)
        return run

    def since(self, start_s: float, key: str) -> list[Note]:
        return [n for n in list(self.notes) if n.wall_s >= start_s and key in n.fields]

    def supervise(self, timeout_s: float) -> bool:
        """Watch the newest run; on a missed watchdog kill it (SIGABRT) and start another. True when restarted."""
        run = self.runs[-1]
        start = run.started_s  # type: ignore[attr-defined]
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            time.sleep(0.02)
            ready = self.since(start, "READY")
            if not ready:
                continue
            beats = self.since(start, "WATCHDOG")
            last = beats[-1].wall_s if beats else ready[0].wall_s
            now = time.monotonic()
            if now - last > WATCHDOG_S:
                assert run.proc is not None
                run.proc.send_signal(signal.SIGABRT)
                self.kills.append((last, now))
                run.wait(10.0)
                self.start()
                return True
        return False

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sock.close()


def test_a_hung_loop_is_killed_by_the_watchdog_and_the_restarted_companion_drives_again(processes: Processes) -> None:
    sitl = processes.sitl("watchdog", "open-water", 1.0, lidar=False)
    gcs = processes.gcs(sitl.gcs_port)
    start_mission(gcs, sitl)
    gcs.set_rate(mavlink2.MAVLINK_MSG_ID_RC_CHANNELS, 10.0)
    supervisor = Supervisor(processes, sitl.fc_url)
    try:
        first = supervisor.start({"COMPANION_TEST_HANG_LOOP_AFTER_S": str(HANG_AFTER_S)})
        assert gcs.wait_text("Companion engaged", timeout_s=40.0, since_wall_s=0.0) is not None, first.stderr[-2000:]
        assert supervisor.supervise(timeout_s=40.0 + HANG_AFTER_S), "the hung companion was never killed"
        killed_wall = time.time()
        second = supervisor.runs[-1]
        # the first one died of the watchdog's signal, not of anything of its own
        assert first.returncode == -signal.SIGABRT, first.stderr[-2000:]
        assert "the loop hangs now (test hook)" in first.stderr
        first_start = first.started_s  # type: ignore[attr-defined]
        ready_1 = supervisor.since(first_start, "READY")[0].wall_s
        last_beat, kill = supervisor.kills[0]
        # it was fed from the loop every half period until the hang, then never again
        beats_1 = [n.wall_s for n in supervisor.since(first_start, "WATCHDOG") if n.wall_s < kill]
        gaps = [b - a for a, b in zip(beats_1, beats_1[1:])]
        assert len(beats_1) >= int(HANG_AFTER_S / (WATCHDOG_S / 2)) - 1
        assert max(gaps) <= WATCHDOG_S / 2 + 0.3, gaps
        assert last_beat - ready_1 == pytest.approx(HANG_AFTER_S, abs=WATCHDOG_S / 2 + 0.3)
        assert kill - last_beat == pytest.approx(WATCHDOG_S, abs=0.2)
        print(f"watchdog: last WATCHDOG=1 {last_beat - ready_1:.2f} s after READY=1, killed {kill - last_beat:.2f} s later")
        # the restarted companion connects, tells systemd it is ready, and drives again
        assert gcs.wait_text("Companion engaged", timeout_s=40.0, since_wall_s=killed_wall) is not None, second.stderr[-2000:]
        ready_2 = supervisor.since(second.started_s, "READY")  # type: ignore[attr-defined]
        assert ready_2, second.stderr[-2000:]
        hb = gcs.wait("HEARTBEAT", lambda m: (m.get_srcSystem(), m.get_srcComponent()) == (1, COMPANION_COMPID),
                      timeout_s=10.0, since_wall_s=killed_wall)
        assert hb is not None
        driven = gcs.wait("RC_CHANNELS", lambda m: m.get_srcComponent() == 1 and m.chan3_raw > TRIM_US + 20,
                          timeout_s=10.0, since_wall_s=killed_wall)
        assert driven is not None, "no RC override reached the SITL after the restart"
        restart_s = ready_2[0].wall_s - kill
        print(f"watchdog: the restarted companion was ready {restart_s:.2f} s after the kill")
        # the hung loop's own heartbeat had stopped as well: the flight controller saw it gone
        companion_hb = [h.wall_s for h in gcs.heard if h.msg.get_type() == "HEARTBEAT"
                        and (h.msg.get_srcSystem(), h.msg.get_srcComponent()) == (1, COMPANION_COMPID)]
        assert max(b - a for a, b in zip(companion_hb, companion_hb[1:])) >= WATCHDOG_S
        assert second.running()
    finally:
        supervisor.close()
        sitl.stop()
