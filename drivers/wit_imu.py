"""WitMotion WT901 / JY901 serial AHRS driver: bytes -> packets -> :class:`ImuSample`.

Wire format: 11-byte packets ``0x55 type w0 w1 w2 w3 sum`` with four little-endian int16
words and ``sum`` the low byte of the sum of the first ten bytes.  Types: 0x51
acceleration (``w / 32768 * 16 g``, g = 9.8 m/s^2), 0x52 angular velocity
(``w / 32768 * 2000 deg/s``), 0x53 angle (``w / 32768 * 180 deg``: roll X, pitch Y,
yaw Z), 0x54 magnetic field (raw counts); word 3 is the temperature in 0.01 degC
(0x51, 0x52, 0x54) or a version number (0x53 on current firmware).

The cycle::

    bytes --WitPacketParser--> WitPacket (checksum good)
          --WitImuParser--> one ImuSample per angle packet (0x53), with the acceleration
                            and angular velocity packets of the same output cycle (the
                            module writes 0x51, 0x52, 0x53, 0x54 in that order)

Frames.  The module's axes are right-handed X forward, Y left, Z up, and its Euler
angles are Z-Y-X, so yaw grows **counter-clockwise** seen from above.  Mounted with X
toward the bow and Z up, the FRD/NED values are::

    roll_rad    =  roll_wit               (starboard down positive)
    pitch_rad   = -pitch_wit              (bow up positive)
    heading_rad = -yaw_wit, wrapped to [-pi, pi)   (clockwise from north)
    vector_frd  = (x_wit, -y_wit, -z_wit) (rates and specific force)

The zero of the yaw is the module's: magnetic north with the 9-axis algorithm and a
calibrated magnetometer, the power-on heading with the 6-axis algorithm.

Resynchronisation: after a bad checksum the parser drops only the ``0x55`` it tried and
searches again from the next byte, so a good packet that starts inside a damaged one is
still found.  Nothing here raises on bad bytes.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import serial

from drivers.serial_reader import SerialReader

__all__ = [
    "ImuSample",
    "WitImuParser",
    "WitImuReader",
    "WitPacket",
    "WitPacketParser",
    "WitStats",
    "WIT_G_M_S2",
    "decode_wit_packet",
]

WIT_HEADER = 0x55
WIT_ACCEL = 0x51
WIT_GYRO = 0x52
WIT_ANGLE = 0x53
WIT_MAG = 0x54
WIT_TYPES = range(0x50, 0x5B)  # time, acc, gyro, angle, mag, port, pressure, gps, ...
WIT_PACKET_BYTES = 11
WIT_G_M_S2 = 9.8
"""The g of the WitMotion datasheet ("g is gravity acceleration, 9.8 m/s^2")."""
ACCEL_M_S2_PER_LSB = 16.0 * WIT_G_M_S2 / 32768.0
GYRO_RAD_S_PER_LSB = math.radians(2000.0 / 32768.0)
ANGLE_RAD_PER_LSB = math.radians(180.0 / 32768.0)


@dataclass(frozen=True, slots=True)
class WitPacket:
    """One checked packet.

    Attributes
    ----------
    kind : int
        Packet type, 0x50..0x5A.
    words : tuple of 4 int
        The signed 16-bit data words, as sent.
    """

    kind: int
    words: tuple[int, int, int, int]


@dataclass(frozen=True, slots=True)
class ImuSample:
    """Attitude, rates and specific force of one output cycle, in NED/FRD.

    Attributes
    ----------
    stamp_s : float
        The caller's clock when the angle packet arrived, s.
    roll_rad : float
        Roll, starboard down positive, rad.
    pitch_rad : float
        Pitch, bow up positive, rad.
    heading_rad : float
        Heading, clockwise from north seen from above, in [-pi, pi) rad (the module's
        yaw, counter-clockwise, negated).
    gyro_frd_rad_s : tuple of 3 float or None
        Body rates about the FRD axes, rad/s; None if the cycle's 0x52 packet was lost.
    accel_frd_m_s2 : tuple of 3 float or None
        Specific force along the FRD axes, m/s^2 (level at rest: about (0, 0, -9.8));
        None if the cycle's 0x51 packet was lost.
    temperature_c : float or None
        Module temperature from the 0x51 packet, degC.
    """

    stamp_s: float
    roll_rad: float
    pitch_rad: float
    heading_rad: float
    gyro_frd_rad_s: tuple[float, float, float] | None
    accel_frd_m_s2: tuple[float, float, float] | None
    temperature_c: float | None = None


@dataclass(frozen=True, slots=True)
class WitStats:
    """What the parser has seen so far.

    Attributes
    ----------
    packets_ok : int
        Packets with a good checksum.
    packets_bad : int
        Candidate packets (``0x55`` and a known type) whose checksum failed.
    bytes_skipped : int
        Bytes not part of any good packet.
    samples : int
        Samples emitted.
    """

    packets_ok: int = 0
    packets_bad: int = 0
    bytes_skipped: int = 0
    samples: int = 0


def _wrap_pi(angle_rad: float) -> float:
    wrapped = (angle_rad + math.pi) % (2.0 * math.pi) - math.pi
    return -math.pi if wrapped >= math.pi else wrapped


def decode_wit_packet(packet: bytes) -> WitPacket | None:
    """Check and decode exactly 11 bytes; None if the header, type or checksum is wrong."""
    if len(packet) != WIT_PACKET_BYTES or packet[0] != WIT_HEADER or packet[1] not in WIT_TYPES:
        return None
    if sum(packet[:10]) & 0xFF != packet[10]:
        return None
    words = tuple(int.from_bytes(packet[i : i + 2], "little", signed=True) for i in (2, 4, 6, 8))
    return WitPacket(packet[1], words)  # type: ignore[arg-type]


class WitPacketParser:
    """Resumable parser of a WitMotion byte stream into checked :class:`WitPacket`."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.packets_ok = 0
        self.packets_bad = 0
        self.bytes_skipped = 0

    def feed(self, data: bytes) -> list[WitPacket]:
        """Take the next chunk of the stream; return the good packets completed in it."""
        self._buf += data
        packets: list[WitPacket] = []
        buf = self._buf
        pos = 0
        while True:
            start = buf.find(WIT_HEADER, pos)
            if start < 0:
                self.bytes_skipped += len(buf) - pos
                pos = len(buf)
                break
            self.bytes_skipped += start - pos
            pos = start
            if len(buf) - pos < 2:
                break
            if buf[pos + 1] not in WIT_TYPES:
                self.bytes_skipped += 1
                pos += 1
                continue
            if len(buf) - pos < WIT_PACKET_BYTES:
                break
            packet = decode_wit_packet(bytes(buf[pos : pos + WIT_PACKET_BYTES]))
            if packet is None:
                self.packets_bad += 1
                self.bytes_skipped += 1
                pos += 1  # a good packet may start inside this one
                continue
            packets.append(packet)
            self.packets_ok += 1
            pos += WIT_PACKET_BYTES
        del buf[:pos]
        return packets


class WitImuParser:
    """Resumable parser: bytes in, one :class:`ImuSample` per angle packet out."""

    def __init__(self) -> None:
        self.packets = WitPacketParser()
        self._accel: tuple[float, float, float] | None = None
        self._gyro: tuple[float, float, float] | None = None
        self._temperature_c: float | None = None
        self._samples = 0

    @property
    def stats(self) -> WitStats:
        """Counts so far."""
        return WitStats(
            packets_ok=self.packets.packets_ok,
            packets_bad=self.packets.packets_bad,
            bytes_skipped=self.packets.bytes_skipped,
            samples=self._samples,
        )

    def feed(self, data: bytes, stamp_s: float) -> list[ImuSample]:
        """Take the next chunk of the stream; return the samples completed in it.

        Parameters
        ----------
        data : bytes
            Any bytes.
        stamp_s : float
            The caller's clock, s, given to every sample completed in this chunk.

        Returns
        -------
        list of ImuSample
        """
        samples: list[ImuSample] = []
        for packet in self.packets.feed(data):
            w0, w1, w2, w3 = packet.words
            if packet.kind == WIT_ACCEL:  # first of a cycle: drop a stale gyro packet
                self._gyro = None
                self._accel = (
                    w0 * ACCEL_M_S2_PER_LSB,
                    -w1 * ACCEL_M_S2_PER_LSB,
                    -w2 * ACCEL_M_S2_PER_LSB,
                )
                self._temperature_c = w3 / 100.0
            elif packet.kind == WIT_GYRO:
                self._gyro = (
                    w0 * GYRO_RAD_S_PER_LSB,
                    -w1 * GYRO_RAD_S_PER_LSB,
                    -w2 * GYRO_RAD_S_PER_LSB,
                )
            elif packet.kind == WIT_ANGLE:
                samples.append(
                    ImuSample(
                        stamp_s=stamp_s,
                        roll_rad=w0 * ANGLE_RAD_PER_LSB,
                        pitch_rad=-w1 * ANGLE_RAD_PER_LSB,
                        heading_rad=_wrap_pi(-w2 * ANGLE_RAD_PER_LSB),
                        gyro_frd_rad_s=self._gyro,
                        accel_frd_m_s2=self._accel,
                        temperature_c=self._temperature_c,
                    )
                )
                self._accel = self._gyro = self._temperature_c = None
        self._samples += len(samples)
        return samples


class WitImuReader(SerialReader):
    """A WT901 on a serial port (or any pyserial URL), read into :class:`ImuSample`.

    Parameters
    ----------
    port_or_url : str or serial.SerialBase
        Device path, pty (or its symlink), pyserial URL, or an open port.
    baud : int
        Baud rate; a WT901 ships at 9600 (enough for 0x51-0x53 at up to about 25 Hz).
    clock : callable
        Returns the time stamp for samples, s (default ``time.monotonic``).
    """

    def __init__(
        self,
        port_or_url: str | serial.SerialBase,
        baud: int = 9600,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(port_or_url, baud, WitImuParser(), clock)

    def read_samples(self, timeout_s: float) -> list[ImuSample]:
        """Read until at least one ImuSample is complete or ``timeout_s`` has passed (empty if none)."""
        return self._read_items(timeout_s)
