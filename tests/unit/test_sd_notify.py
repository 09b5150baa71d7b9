"""systemd's notify protocol (companion.io.sd_notify) over real unix datagram sockets."""
from __future__ import annotations

import os
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from companion.io.sd_notify import Notifier, notify_address


@pytest.fixture
def path_socket(tmp_path: Path) -> Iterator[tuple[str, socket.socket]]:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    path = str(tmp_path / "notify")
    sock.bind(path)
    sock.settimeout(1.0)
    try:
        yield path, sock
    finally:
        sock.close()


@pytest.fixture
def abstract_socket() -> Iterator[tuple[str, socket.socket]]:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    name = f"pass-companion-test-{os.getpid()}"
    sock.bind(b"\0" + name.encode())
    sock.settimeout(1.0)
    try:
        yield "@" + name, sock
    finally:
        sock.close()


def _drain(sock: socket.socket) -> list[str]:
    out = []
    sock.settimeout(0.05)
    while True:
        try:
            out.append(sock.recv(4096).decode())
        except (TimeoutError, BlockingIOError):
            return out


def test_abstract_names_start_with_a_nul_byte() -> None:
    assert notify_address("@systemd/notify") == b"\0systemd/notify"
    assert notify_address("/run/systemd/notify") == "/run/systemd/notify"


@pytest.mark.parametrize("which", ["path", "abstract"])
def test_ready_status_and_stopping_arrive_as_datagrams(which: str, request: pytest.FixtureRequest) -> None:
    address, sock = request.getfixturevalue(f"{which}_socket")
    n = Notifier({"NOTIFY_SOCKET": address})
    n.ready("connected")
    n.status("Companion engaged")
    n.stopping("bye")
    n.close()
    assert _drain(sock) == ["READY=1\nSTATUS=connected", "STATUS=Companion engaged", "STOPPING=1\nSTATUS=bye"]


def test_the_watchdog_goes_out_at_half_the_period(path_socket: tuple[str, socket.socket]) -> None:
    address, sock = path_socket
    n = Notifier({"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "2000000"})
    assert n.watchdog_period_s == pytest.approx(1.0)
    # a loop iterating every 0.125 s for 3 s: WATCHDOG=1 at 0, 1, 2 and 3 s
    for i in range(25):
        n.watchdog(100.0 + 0.125 * i)
    n.close()
    assert _drain(sock) == ["WATCHDOG=1"] * 4


def test_no_watchdog_without_watchdog_usec_or_for_another_pid(path_socket: tuple[str, socket.socket]) -> None:
    address, sock = path_socket
    plain = Notifier({"NOTIFY_SOCKET": address})
    plain.watchdog(1.0)
    other = Notifier({"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "1000000", "WATCHDOG_PID": "1"}, pid=4242)
    assert other.watchdog_period_s is None
    other.watchdog(1.0)
    mine = Notifier({"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "1000000", "WATCHDOG_PID": "4242"}, pid=4242)
    mine.watchdog(1.0)
    for each in (plain, other, mine):
        each.close()
    assert _drain(sock) == ["WATCHDOG=1"]


def test_without_notify_socket_nothing_is_sent() -> None:
    n = Notifier({"WATCHDOG_USEC": "1000000"})
    assert not n.enabled and n.watchdog_period_s is None
    n.ready("x")
    n.watchdog(0.0)
    assert n.sent == 0


def test_a_socket_that_is_gone_does_not_stop_the_caller(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    n = Notifier({"NOTIFY_SOCKET": str(tmp_path / "nobody-listens"), "WATCHDOG_USEC": "1000000"})
    n.ready("x")
    n.watchdog(0.0)
    n.watchdog(1.0)
    n.close()
    assert n.sent == 0
    assert sum("systemd notification" in r.message for r in caplog.records) == 1  # said once
