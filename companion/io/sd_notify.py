"""systemd's notify protocol, from the companion's control loop (standard library only).

Under a ``Type=notify`` unit systemd passes ``$NOTIFY_SOCKET``, a unix datagram socket
(a path, or an abstract name written with a leading ``@``), and, with ``WatchdogSec=``,
``$WATCHDOG_USEC`` (and ``$WATCHDOG_PID``).  The companion sends, as ``sd_notify(3)``
describes:

- ``READY=1`` once it is connected to the flight controller and its loop starts;
- ``WATCHDOG=1`` from the loop itself, every half watchdog period: a loop that hangs
  stops sending it, and systemd kills the process (``WatchdogSignal=``, SIGABRT) and
  restarts it (``Restart=on-failure`` or ``on-watchdog``);
- ``STATUS=...`` with what it is doing (engaged, released, why), shown by
  ``systemctl status``;
- ``STOPPING=1`` when it shuts down.

Without ``$NOTIFY_SOCKET`` nothing is sent; without ``$WATCHDOG_USEC`` (or with a
``$WATCHDOG_PID`` that is another process's) no ``WATCHDOG=1``.  A send that fails is
logged once and never stops the loop.  :class:`Notifier` takes the time as an argument.
"""
from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping

__all__ = ["Notifier", "notify_address"]

logger = logging.getLogger(__name__)


def notify_address(value: str) -> str | bytes:
    """The ``connect`` address of a ``$NOTIFY_SOCKET`` value.

    ``@name`` is Linux's abstract namespace: a leading NUL byte and no file.
    """
    if value.startswith("@"):
        return b"\0" + value[1:].encode("utf-8")
    return value


class Notifier:
    """Sends systemd notifications; does nothing when not started by systemd.

    Parameters
    ----------
    environ : mapping, optional
        Where ``NOTIFY_SOCKET``, ``WATCHDOG_USEC`` and ``WATCHDOG_PID`` are read (the
        process environment by default).
    pid : int, optional
        This process's id, compared with ``WATCHDOG_PID``.

    Attributes
    ----------
    enabled : bool
        ``$NOTIFY_SOCKET`` is set.
    watchdog_period_s : float or None
        How often ``WATCHDOG=1`` goes out: half of ``$WATCHDOG_USEC``; None: never.
    """

    def __init__(self, environ: Mapping[str, str] | None = None, pid: int | None = None) -> None:
        env = os.environ if environ is None else environ
        self._address = notify_address(env["NOTIFY_SOCKET"]) if env.get("NOTIFY_SOCKET") else None
        self.enabled = self._address is not None
        self.watchdog_period_s: float | None = None
        usec = env.get("WATCHDOG_USEC", "")
        watchdog_pid = env.get("WATCHDOG_PID", "")
        own_pid = os.getpid() if pid is None else pid
        if self.enabled and usec.isdigit() and int(usec) > 0 and (not watchdog_pid or watchdog_pid == str(own_pid)):
            self.watchdog_period_s = int(usec) * 1e-6 / 2.0
        self._sock: socket.socket | None = None
        self._last_watchdog_s: float | None = None
        self._failed = False
        self.sent = 0

    def send(self, *fields: str) -> bool:
        """Send one datagram of ``KEY=VALUE`` lines; False when not sent."""
        if self._address is None:
            return False
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.sendto("\n".join(fields).encode("utf-8", "replace"), self._address)
        except OSError as exc:
            if not self._failed:
                self._failed = True
                logger.warning("systemd notification to %r failed: %s", self._address, exc)
            return False
        self.sent += 1
        return True

    def ready(self, status: str) -> None:
        """``READY=1`` with a status line."""
        self.send("READY=1", f"STATUS={status}")

    def status(self, text: str) -> None:
        self.send(f"STATUS={text}")

    def stopping(self, status: str) -> None:
        self.send("STOPPING=1", f"STATUS={status}")

    def watchdog(self, now_s: float) -> None:
        """``WATCHDOG=1`` when half a watchdog period has passed since the last (host time ``now_s``)."""
        period = self.watchdog_period_s
        if period is None:
            return
        last = self._last_watchdog_s
        if last is None or now_s - last >= period or now_s < last:
            self._last_watchdog_s = now_s
            self.send("WATCHDOG=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
