"""NMEA 0183 GPS driver: bytes -> sentences (pynmea2) -> :class:`GpsFix`.

The cycle::

    bytes from the port --NmeaLineSplitter--> candidate lines "$....*hh"
          --pynmea2.parse (checksum required)--> GGA / RMC / VTG
          --NmeaGpsParser--> one GpsFix per GGA, with speed and course from the RMC/VTG
                             of the same epoch

Nothing here raises on bad input: garbage bytes, overlong or truncated lines, bad or
missing checksums and unknown sentences are skipped and counted in
:attr:`NmeaGpsParser.stats`, and parsing resumes at the next ``$``.  Every ``$`` starts a
new sentence (it cannot occur inside one), so junk never swallows the good sentence that
follows it.

Epochs: a receiver writes its sentences of one fix together; u-blox writes RMC, VTG and
then GGA.  A fix is emitted on each GGA (which carries the fix quality, satellites, HDOP
and altitude).  Speed and course come from an RMC of the same UTC time and a VTG that
followed it; with no such RMC/VTG (lost, or a receiver that writes GGA first) they are
None.  The time stamp ``stamp_s`` is the caller's clock at reception, not the GPS time.
"""

from __future__ import annotations

import datetime as _dt
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import pynmea2
import serial

from drivers.serial_reader import SerialReader

__all__ = [
    "GpsFix",
    "NmeaGpsParser",
    "NmeaGpsReader",
    "NmeaLineSplitter",
    "NmeaStats",
    "M_S_PER_KNOT",
    "parse_sentence",
]

_log = logging.getLogger(__name__)

M_S_PER_KNOT = 1852.0 / 3600.0
"""m/s in one knot."""

MAX_SENTENCE_CHARS = 120
"""Longest line accepted, ``$`` to checksum (NMEA allows 82 with CR LF; some receivers
write longer proprietary sentences)."""


@dataclass(frozen=True, slots=True)
class GpsFix:
    """One GPS epoch.

    Attributes
    ----------
    stamp_s : float
        The caller's clock when the GGA arrived, s.
    lat_deg, lon_deg : float or None
        WGS-84 latitude (north positive) and longitude (east positive), degrees; None
        without a fix.
    alt_m : float or None
        Altitude above mean sea level, m.
    fix_quality : int
        GGA quality: 0 none, 1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float, 6 dead reckoning.
    num_sats : int
        Satellites used.
    hdop : float or None
        Horizontal dilution of precision.
    speed_m_s : float or None
        Speed over ground, m/s (from RMC or VTG of the same epoch).
    course_deg : float or None
        Course over ground -- the direction of motion, not the heading -- degrees
        clockwise from true north, in [0, 360).
    fix_valid : bool
        Quality > 0, a position present, and the epoch's RMC (if any) not void.
    utc_time_of_day_s : float or None
        UTC time of the fix, seconds since midnight (from GGA).
    utc_s : float or None
        UTC time of the fix, POSIX seconds, when an RMC of the epoch gave the date.
    """

    stamp_s: float
    lat_deg: float | None
    lon_deg: float | None
    alt_m: float | None
    fix_quality: int
    num_sats: int
    hdop: float | None
    speed_m_s: float | None
    course_deg: float | None
    fix_valid: bool
    utc_time_of_day_s: float | None = None
    utc_s: float | None = None


@dataclass(frozen=True, slots=True)
class NmeaStats:
    """What the parser has seen so far.

    Attributes
    ----------
    sentences_ok : int
        Sentences with a good checksum that pynmea2 parsed.
    sentences_bad : int
        Lines starting with ``$`` rejected: bad or missing checksum, not parseable,
        overlong, or cut short by the next ``$``.
    sentences_ignored : int
        Good sentences of other types (GSA, GSV, ...).
    bytes_skipped : int
        Bytes outside any line (between a line end and the next ``$``), and bytes of
        rejected lines.
    fixes : int
        Fixes emitted.
    """

    sentences_ok: int = 0
    sentences_bad: int = 0
    sentences_ignored: int = 0
    bytes_skipped: int = 0
    fixes: int = 0


class NmeaLineSplitter:
    """Resumable splitter of a byte stream into candidate ``$...`` lines.

    A line runs from ``$`` to CR or LF.  A ``$`` inside a line abandons the line so far
    (a truncated sentence) and starts a new one; a line longer than
    :data:`MAX_SENTENCE_CHARS` or holding non-printable bytes is abandoned.
    """

    def __init__(self) -> None:
        self._line = bytearray()
        self._in_line = False
        self.bytes_skipped = 0
        self.lines_abandoned = 0

    def feed(self, data: bytes) -> list[str]:
        """Take the next chunk of the stream; return the lines completed in it.

        Parameters
        ----------
        data : bytes
            Any bytes; a sentence may be split across calls.

        Returns
        -------
        list of str
            Complete lines, ``$`` included, line end excluded (ASCII only).
        """
        lines: list[str] = []
        for byte in data:
            if byte == 0x24:  # '$'
                if self._in_line:
                    self._abandon()
                self._in_line = True
                self._line = bytearray(b"$")
            elif not self._in_line:
                if byte not in (0x0D, 0x0A):  # the LF after a CR is no junk
                    self.bytes_skipped += 1
            elif byte in (0x0D, 0x0A):
                lines.append(self._line.decode("ascii"))
                self._in_line = False
                self._line = bytearray()
            elif 0x20 <= byte < 0x7F and len(self._line) < MAX_SENTENCE_CHARS:
                self._line.append(byte)
            else:
                self._abandon()
                self.bytes_skipped += 1
        return lines

    def _abandon(self) -> None:
        self.lines_abandoned += 1
        self.bytes_skipped += len(self._line)
        self._in_line = False
        self._line = bytearray()


def parse_sentence(line: str) -> pynmea2.NMEASentence | None:
    """Parse one line with pynmea2, insisting on a correct checksum.

    Parameters
    ----------
    line : str
        ``$..XXX,...*hh`` without the line end.

    Returns
    -------
    pynmea2.NMEASentence or None
        None for a missing or wrong checksum, or a line pynmea2 cannot parse.
    """
    try:
        return pynmea2.parse(line, check=True)
    except (ValueError, TypeError, IndexError, KeyError, AttributeError):
        # pynmea2.ParseError is a ValueError; some proprietary sentence classes index
        # their fields while being built and fail on short ones
        return None


def _float(text: object) -> float | None:
    if not isinstance(text, str) or not text:
        return None
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def _int(text: object, default: int = 0) -> int:
    if not isinstance(text, str) or not text:
        return default
    try:
        return int(text)
    except ValueError:
        return default


def _time_of_day_s(text: object) -> float | None:
    """``hhmmss[.ss]`` -> seconds since midnight, or None."""
    if not isinstance(text, str) or len(text) < 6 or not text[:6].isdigit():
        return None
    frac = _float("0" + text[6:]) if text[6:] else 0.0
    if frac is None:
        return None
    hours, minutes, seconds = int(text[0:2]), int(text[2:4]), int(text[4:6])
    if hours > 23 or minutes > 59 or seconds > 60:
        return None
    return hours * 3600.0 + minutes * 60.0 + seconds + frac


def _date_posix_s(text: object) -> float | None:
    """``ddmmyy`` -> POSIX seconds of that UTC midnight, or None.

    Two-digit years 80..99 are 1980..1999 (GPS time starts in 1980), 00..79 are 2000..2079.
    """
    if not isinstance(text, str) or len(text) != 6 or not text.isdigit():
        return None
    yy = int(text[4:6])
    try:
        date = _dt.date((1900 if yy >= 80 else 2000) + yy, int(text[2:4]), int(text[0:2]))
    except ValueError:
        return None
    return (date - _dt.date(1970, 1, 1)).days * 86_400.0


def _lat_lon(sentence: pynmea2.NMEASentence) -> tuple[float | None, float | None]:
    """Signed degrees from pynmea2's degree-minute fields; None if a field is empty."""
    if not sentence.lat or not sentence.lon or sentence.lat_dir not in ("N", "S"):
        return None, None
    if sentence.lon_dir not in ("E", "W"):
        return None, None
    try:
        lat, lon = float(sentence.latitude), float(sentence.longitude)
    except (ValueError, TypeError):
        return None, None
    if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90.0 and abs(lon) <= 180.0):
        return None, None
    return lat, lon


class NmeaGpsParser:
    """Resumable parser: bytes in, :class:`GpsFix` out (one per GGA)."""

    def __init__(self) -> None:
        self._splitter = NmeaLineSplitter()
        self._ok = 0
        self._bad = 0
        self._ignored = 0
        self._fixes = 0
        self._rmc_time: float | None = None
        self._rmc_date_s: float | None = None
        self._rmc_valid: bool | None = None
        self._speed_m_s: float | None = None
        self._course_deg: float | None = None

    @property
    def stats(self) -> NmeaStats:
        """Counts so far."""
        return NmeaStats(
            sentences_ok=self._ok,
            sentences_bad=self._bad + self._splitter.lines_abandoned,
            sentences_ignored=self._ignored,
            bytes_skipped=self._splitter.bytes_skipped,
            fixes=self._fixes,
        )

    def feed(self, data: bytes, stamp_s: float) -> list[GpsFix]:
        """Take the next chunk of the stream; return the fixes completed in it.

        Parameters
        ----------
        data : bytes
            Any bytes.
        stamp_s : float
            The caller's clock, s, given to every fix completed in this chunk.

        Returns
        -------
        list of GpsFix
        """
        fixes: list[GpsFix] = []
        for line in self._splitter.feed(data):
            sentence = parse_sentence(line)
            if sentence is None:
                self._bad += 1
                continue
            self._ok += 1
            kind = getattr(sentence, "sentence_type", "")
            try:
                if kind == "GGA":
                    fixes.append(self._on_gga(sentence, stamp_s))
                elif kind == "RMC":
                    self._on_rmc(sentence)
                elif kind == "VTG":
                    self._on_vtg(sentence)
                else:
                    self._ignored += 1
            except (ValueError, TypeError, AttributeError, IndexError) as exc:
                # a sentence with a good checksum but nonsense fields
                _log.debug("NMEA sentence %r skipped: %s", line, exc)
                self._ok -= 1
                self._bad += 1
        self._fixes += len(fixes)
        return fixes

    def _on_rmc(self, sentence: pynmea2.NMEASentence) -> None:
        self._rmc_time = _time_of_day_s(sentence.data[0] if sentence.data else None)
        self._rmc_date_s = _date_posix_s(sentence.data[8] if len(sentence.data) > 8 else None)
        self._rmc_valid = sentence.data[1] == "A" if len(sentence.data) > 1 else None
        knots = _float(sentence.data[6] if len(sentence.data) > 6 else None)
        self._speed_m_s = None if knots is None else knots * M_S_PER_KNOT
        course = _float(sentence.data[7] if len(sentence.data) > 7 else None)
        self._course_deg = None if course is None else course % 360.0

    def _on_vtg(self, sentence: pynmea2.NMEASentence) -> None:
        data = sentence.data
        course = _float(data[0]) if data else None
        kmh = _float(data[6]) if len(data) > 6 else None
        knots = _float(data[4]) if len(data) > 4 else None
        if kmh is not None:
            self._speed_m_s = kmh / 3.6
        elif knots is not None:
            self._speed_m_s = knots * M_S_PER_KNOT
        if course is not None:
            self._course_deg = course % 360.0
        if self._rmc_time is None:
            self._rmc_time = math.nan  # a VTG with no RMC: belongs to the next GGA

    def _on_gga(self, sentence: pynmea2.NMEASentence, stamp_s: float) -> GpsFix:
        data = sentence.data
        time_s = _time_of_day_s(data[0] if data else None)
        quality = _int(data[5] if len(data) > 5 else None)
        lat, lon = _lat_lon(sentence)
        same_epoch = self._rmc_time is not None and (
            math.isnan(self._rmc_time)
            or (time_s is not None and abs(self._rmc_time - time_s) < 0.005)
        )
        speed = self._speed_m_s if same_epoch else None
        course = self._course_deg if same_epoch else None
        rmc_valid = self._rmc_valid if same_epoch else None
        utc_s = None
        if same_epoch and self._rmc_date_s is not None and time_s is not None:
            utc_s = self._rmc_date_s + time_s
        self._rmc_time = self._rmc_date_s = self._rmc_valid = None
        self._speed_m_s = self._course_deg = None
        return GpsFix(
            stamp_s=stamp_s,
            lat_deg=lat,
            lon_deg=lon,
            alt_m=_float(data[8] if len(data) > 8 else None) if lat is not None else None,
            fix_quality=quality,
            num_sats=_int(data[6] if len(data) > 6 else None),
            hdop=_float(data[7] if len(data) > 7 else None),
            speed_m_s=speed,
            course_deg=course,
            fix_valid=quality > 0 and lat is not None and rmc_valid is not False,
            utc_time_of_day_s=time_s,
            utc_s=utc_s,
        )


class NmeaGpsReader(SerialReader):
    """A GPS on a serial port (or any pyserial URL), read into :class:`GpsFix`.

    Parameters
    ----------
    port_or_url : str or serial.SerialBase
        A device path (``/dev/ttyUSB0``, a pty or its symlink), a pyserial URL
        (``loop://``), or an already open port.
    baud : int
        Baud rate.  10 Hz of RMC+VTG+GGA is about 1.9 kB/s: more than 9600 baud carries,
        so a 10 Hz receiver is usually set to 38400 or 115200.
    clock : callable
        Returns the time stamp for fixes, s (default ``time.monotonic``).
    """

    def __init__(
        self,
        port_or_url: str | serial.SerialBase,
        baud: int = 115200,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(port_or_url, baud, NmeaGpsParser(), clock)

    def read_fixes(self, timeout_s: float) -> list[GpsFix]:
        """Read until at least one GpsFix is complete or ``timeout_s`` has passed (empty if none)."""
        return self._read_items(timeout_s)
