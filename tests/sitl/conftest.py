"""Fixtures for driving the SITL over real loopback sockets, as a ground station would.

``start_sitl(**config)`` builds a :class:`sitl.sim.Simulation` on free 127.0.0.1 ports
(its MAVLink listening sockets exist once it is built), lets the test connect, then runs
it in a thread; everything is stopped and closed when the test ends.  ``Gcs`` is plain
pymavlink with MAVLink 2 from the first byte.
"""
from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.sim import SimConfig, Simulation

WAIT_S = 5.0


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Gcs:
    """A pymavlink client: MAVLink 2, given sysid/compid, every wait with a timeout."""

    def __init__(self, endpoint: str, sysid: int = 255, compid: int = 190, signing_key: bytes | None = None) -> None:
        self.conn: Any = mavutil.mavlink_connection(endpoint, source_system=sysid, source_component=compid)
        self.conn.mav = mavlink2.MAVLink(self.conn, srcSystem=sysid, srcComponent=compid)
        self.conn.mav.robust_parsing = True
        self.conn.WIRE_PROTOCOL_VERSION = "2.0"
        self.conn.first_byte = False
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self.mav: Any = self.conn.mav

    def close(self) -> None:
        self.conn.close()

    def wait(self, kind: str | list[str], timeout_s: float = WAIT_S, cond: Callable[[Any], bool] | None = None) -> Any:
        """First message of ``kind`` (from the vehicle unless it is forwarded) matching ``cond``."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            msg = self.conn.recv_match(type=kind, blocking=True, timeout=min(left, 0.2))
            if msg is not None and (cond is None or cond(msg)):
                return msg

    def drain(self) -> None:
        while self.conn.recv_match(blocking=False) is not None:
            pass

    def command(self, command: int, *params: float, timeout_s: float = WAIT_S, target: tuple[int, int] = (1, 1)) -> Any:
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(target[0], target[1], command, 0, *p)
        return self.wait("COMMAND_ACK", timeout_s, lambda m: m.command == command)

    def heartbeat(self) -> None:
        self.mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def override(self, **channels: int) -> None:
        values = [65535] * 8 + [0] * 10
        for key, value in channels.items():
            values[int(key[2:]) - 1] = value
        self.mav.rc_channels_override_send(1, 1, *values)

    def param(self, name: str, timeout_s: float = WAIT_S) -> Any:
        self.mav.param_request_read_send(1, 1, name.encode(), -1)
        return self.wait("PARAM_VALUE", timeout_s, lambda m: m.param_id == name)

    def set_param(self, name: str, value: float, timeout_s: float = WAIT_S) -> Any:
        self.mav.param_set_send(1, 1, name.encode(), value, mavlink2.MAV_PARAM_TYPE_REAL32)
        return self.wait("PARAM_VALUE", timeout_s, lambda m: m.param_id == name)


@dataclass
class RunningSitl:
    sim: Simulation
    tcp_port: int
    udp_ports: list[int]
    config: SimConfig
    _thread: threading.Thread | None = None
    _gcs: list[Gcs] = field(default_factory=list)

    @property
    def tcp(self) -> str:
        return f"tcp:127.0.0.1:{self.tcp_port}"

    def gcs(self, endpoint: str | None = None, **kwargs: Any) -> Gcs:
        g = Gcs(endpoint or self.tcp, **kwargs)
        self._gcs.append(g)
        return g

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self.sim.run, name="sitl", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self.sim.request_stop()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            if self._thread.is_alive():
                raise RuntimeError("SITL thread did not stop within 10 s")
        for g in self._gcs:
            g.close()
        self.sim.close()


@pytest.fixture
def start_sitl() -> Iterator[Callable[..., RunningSitl]]:
    """Factory: ``start_sitl(udp_links=0, run=True, **SimConfig fields)``."""
    running: list[RunningSitl] = []

    def factory(*, udp_links: int = 0, run: bool = True, **overrides: Any) -> RunningSitl:
        tcp_port = free_port()
        udp_ports = [free_port(socket.SOCK_DGRAM) for _ in range(udp_links)]
        endpoints = (f"tcpin:127.0.0.1:{tcp_port}", *(f"udpout:127.0.0.1:{p}" for p in udp_ports))
        defaults: dict[str, Any] = {"scenario": "open-water", "speedup": 10.0, "serial": ()}
        defaults.update(overrides)
        config = replace(SimConfig(endpoints=endpoints), **defaults)
        sim = Simulation(config)
        r = RunningSitl(sim, tcp_port, udp_ports, config)
        running.append(r)
        if run:
            r.start()
        return r

    try:
        yield factory
    finally:
        errors = []
        for r in running:
            try:
                r.stop()
            except RuntimeError as exc:
                errors.append(exc)
        if errors:
            raise errors[0]
