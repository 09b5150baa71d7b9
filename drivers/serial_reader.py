"""The pyserial plumbing shared by the line- and packet-based sensor readers.

A reader owns (or borrows) a port, and turns bytes into decoded items with a pure
parser whose ``feed(data, stamp_s)`` returns the items the bytes completed.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import serial


class SerialReader:
    """Reads a serial port (a device path, a pty or its symlink, a pyserial URL such as
    ``loop://``, or an already open port) through a parser.

    Parameters
    ----------
    port_or_url : str or serial.SerialBase
    baud : int
    parser : object with ``feed(data: bytes, stamp_s: float) -> list``
    clock : callable
        Returns the time stamp given to the items, s (default ``time.monotonic``).
    """

    def __init__(self, port_or_url: str | serial.SerialBase, baud: int, parser: Any,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if isinstance(port_or_url, serial.SerialBase):
            self.port = port_or_url
        else:
            self.port = serial.serial_for_url(port_or_url, baudrate=baud, timeout=0.05)
            self.port.reset_input_buffer()  # bytes that queued up before we opened are stale
        self._owns_port = not isinstance(port_or_url, serial.SerialBase)
        self.clock = clock
        self.parser = parser

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _read_items(self, timeout_s: float) -> list:
        """Read until at least one item is complete or ``timeout_s`` has passed."""
        if not (math.isfinite(timeout_s) and timeout_s >= 0.0):
            raise ValueError(f"timeout_s must be finite and >= 0, got {timeout_s!r}")
        deadline = time.monotonic() + timeout_s
        items: list = []
        while True:
            remaining = deadline - time.monotonic()
            self.port.timeout = max(0.0, min(0.05, remaining))
            data = self.port.read(max(1, self.port.in_waiting))
            if data:
                items += self.parser.feed(data, self.clock())
            if items or remaining <= 0.0:
                return items

    def close(self) -> None:
        """Close the port if this reader opened it."""
        if self._owns_port:
            self.port.close()
