"""Parameter store of the emulated flight controller (ArduPilot Rover 4.x, boat frame).

The store holds the parameters the emulation reads, under their current ArduPilot names,
with ArduPilot's defaults and MAVLink parameter types (``MAV_PARAM_TYPE``).  A few older
names that boats in the field still use are accepted as aliases:

- ``SYSID_MYGCS``   -> ``MAV_GCS_SYSID``  (same value)
- ``SYSID_THISMAV`` -> ``MAV_SYSID``      (same value)
- ``ARMING_CHECK``  -> ``ARMING_SKIPCHK`` (inverted meaning: ``ARMING_CHECK`` lists the
  checks to *run*, 1 = all; ``ARMING_SKIPCHK`` lists the checks to *skip*, 0 = none,
  -1 = all.  ``ARMING_CHECK = 0`` is stored as ``ARMING_SKIPCHK = -1`` and read back as 0.)

Defaults that differ from a stock Rover build, because this is the boat's firmware:
``SERVO1_FUNCTION = 73`` (throttle left) and ``SERVO3_FUNCTION = 74`` (throttle right)
instead of 26/70, and ``FRAME_CLASS = 2`` (boat).  ``RC1_DZ`` and ``RC3_DZ`` default to 30,
the dead zone Rover gives its steering and throttle channels.

Values are coerced the way ArduPilot's ``AP_Param::set_float`` does: integers are
truncated after adding 0.01 towards the sign, then limited to the type's range; floats
are rounded to 32-bit.

``.parm`` files (pymavlink ``mavparm`` / MAVProxy / Mission Planner): one ``NAME VALUE``
or ``NAME,VALUE`` per line (spaces or tabs between), ``#`` starts a comment.  A file
saved from a real vehicle names some 1000 parameters, most of which this emulation does
not model (batteries, compass, EKF …).  Loading it does what MAVProxy's ``param load``
does: the names the store models are set, the others are skipped, and one warning lists
them (:class:`ParmLoad`).  A malformed line (not ``NAME VALUE``, a name that cannot be an
ArduPilot name, a value that is not a finite number, an integer out of its type's range)
stops the load with :class:`ParamFileError` naming the file and line, and nothing of that
file is applied.

ArduPilot itself, reading a defaults file, skips a malformed line and goes on (upstream's
``motorboat.parm`` once held a line ``SIM_TIDE_0.5`` that no one noticed).  The SITL
refuses one instead: a user who loads a file wants to know that a line of it was lost.
"""
from __future__ import annotations

import logging
import math
import re
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "ALIASES",
    "MAV_PARAM_TYPE_INT8",
    "MAV_PARAM_TYPE_INT16",
    "MAV_PARAM_TYPE_INT32",
    "MAV_PARAM_TYPE_REAL32",
    "NUM_RC_CHANNELS",
    "NUM_SERVO_OUTPUTS",
    "PARAM_DEFS",
    "ParamDef",
    "ParamError",
    "ParamFileError",
    "ParamStore",
    "ParmLoad",
    "UnknownParamError",
    "parse_parm_text",
]

logger = logging.getLogger(__name__)

MAV_PARAM_TYPE_INT8 = 2
MAV_PARAM_TYPE_INT16 = 4
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9

NUM_SERVO_OUTPUTS = 16
NUM_RC_CHANNELS = 16
PARAM_NAME_MAX_LEN = 16

_INT_RANGES = {
    MAV_PARAM_TYPE_INT8: (-128, 127),
    MAV_PARAM_TYPE_INT16: (-32768, 32767),
    MAV_PARAM_TYPE_INT32: (-(2**31), 2**31 - 1),
}


class ParamError(ValueError):
    """A parameter name or value is not acceptable."""


class UnknownParamError(ParamError, KeyError):
    """No parameter of that name (nor alias) exists."""

    def __init__(self, name: str) -> None:
        super().__init__(f"unknown parameter {name!r}")
        self.name = name

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class ParamFileError(ParamError):
    """A ``.parm`` file has a bad line; nothing of it was applied."""

    def __init__(self, path: str, line_no: int, message: str) -> None:
        super().__init__(f"{path}:{line_no}: {message}")
        self.path = path
        self.line_no = line_no
        self.reason = message


@dataclass(frozen=True, slots=True)
class ParmLoad:
    """What loading one ``.parm`` file did.

    Attributes
    ----------
    source : str
        The file (or the name given for text).
    applied : int
        Entries set (names the store models, aliases included).
    skipped : tuple of str
        Names the store does not model, in file order, each once; they were not set.
    """

    source: str
    applied: int
    skipped: tuple[str, ...] = ()

    def warning(self, shown: int = 10) -> str | None:
        """One line about the skipped names (at most ``shown`` of them listed), or None."""
        if not self.skipped:
            return None
        names = ", ".join(self.skipped[:shown])
        more = f" and {len(self.skipped) - shown} more" if len(self.skipped) > shown else ""
        return (f"{self.source}: set {self.applied} parameter{'s' if self.applied != 1 else ''}; skipped "
                f"{len(self.skipped)} this SITL does not model: {names}{more}")


@dataclass(frozen=True, slots=True)
class ParamDef:
    """One parameter: name (<= 16 chars), MAV_PARAM_TYPE and default value."""

    name: str
    mav_type: int
    default: float

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= PARAM_NAME_MAX_LEN:
            raise ParamError(f"parameter name {self.name!r} must have 1..16 characters")
        if self.mav_type not in (*_INT_RANGES, MAV_PARAM_TYPE_REAL32):
            raise ParamError(f"parameter {self.name}: unsupported MAV_PARAM_TYPE {self.mav_type}")


def _defs() -> tuple[ParamDef, ...]:
    i8, i16, i32, f32 = MAV_PARAM_TYPE_INT8, MAV_PARAM_TYPE_INT16, MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32
    out: list[ParamDef] = [
        ParamDef("FORMAT_VERSION", i16, 16),
        ParamDef("FRAME_CLASS", i8, 2),
        ParamDef("FRAME_TYPE", i8, 0),
        ParamDef("INITIAL_MODE", i8, 0),
        ParamDef("MODE_CH", i8, 8),
        ParamDef("MODE1", i8, 0),
        ParamDef("MODE2", i8, 0),
        ParamDef("MODE3", i8, 0),
        ParamDef("MODE4", i8, 0),
        ParamDef("MODE5", i8, 0),
        ParamDef("MODE6", i8, 0),
        ParamDef("MAV_SYSID", i16, 1),
        ParamDef("MAV_GCS_SYSID", i16, 255),
        ParamDef("MAV_GCS_SYSID_HI", i16, 0),
        ParamDef("ARMING_SKIPCHK", i32, 0),
        ParamDef("ARMING_REQUIRE", i8, 1),
        ParamDef("PILOT_STEER_TYPE", i8, 0),
        ParamDef("CRUISE_SPEED", f32, 2.0),
        ParamDef("CRUISE_THROTTLE", i8, 50),
        ParamDef("WP_RADIUS", f32, 2.0),
        ParamDef("WP_SPEED", f32, 0.0),
        ParamDef("RTL_SPEED", f32, 0.0),
        ParamDef("MIS_DONE_BEHAVE", i8, 0),
        ParamDef("ATC_STR_ANG_P", f32, 2.0),
        ParamDef("ATC_STR_RAT_MAX", f32, 120.0),
        ParamDef("ATC_STR_RAT_FF", f32, 0.2),
        ParamDef("ATC_STR_RAT_P", f32, 0.2),
        ParamDef("ATC_SPEED_P", f32, 0.2),
        ParamDef("MOT_PWM_TYPE", i8, 0),
        ParamDef("MOT_SAFE_DISARM", i8, 0),
        ParamDef("MOT_THR_MIN", i16, 0),
        ParamDef("MOT_THR_MAX", i16, 100),
        ParamDef("MOT_SLEWRATE", i16, 100),
        ParamDef("MOT_THST_EXPO", f32, 0.0),
        ParamDef("MOT_STR_THR_MIX", f32, 0.5),
        ParamDef("MOT_THST_ASYM", f32, 1.0),
        ParamDef("FS_ACTION", i8, 2),
        ParamDef("FS_TIMEOUT", f32, 1.5),
        ParamDef("FS_THR_ENABLE", i8, 1),
        ParamDef("FS_THR_VALUE", i16, 910),
        ParamDef("FS_GCS_ENABLE", i8, 0),
        ParamDef("FS_GCS_TIMEOUT", f32, 5.0),
        ParamDef("FS_OPTIONS", i32, 0),
        ParamDef("RC_OVERRIDE_TIME", f32, 3.0),
        ParamDef("RC_OPTIONS", i32, 0),
        ParamDef("BRD_SAFETYOPTION", i16, 3),  # bit 3: safety on when disarmed (AP_BoardConfig)
        ParamDef("BRD_SAFETY_MASK", i32, 0),  # outputs that ignore the safety state
    ]
    for n in range(1, NUM_RC_CHANNELS + 1):
        out += [
            ParamDef(f"RC{n}_MIN", i16, 1100),
            ParamDef(f"RC{n}_TRIM", i16, 1500),
            ParamDef(f"RC{n}_MAX", i16, 1900),
            ParamDef(f"RC{n}_REVERSED", i8, 0),
            ParamDef(f"RC{n}_DZ", i16, 30 if n in (1, 3) else 0),
            ParamDef(f"RC{n}_OPTION", i16, 0),
        ]
    for n in range(1, NUM_SERVO_OUTPUTS + 1):
        function = {1: 73, 3: 74}.get(n, 0)
        out += [
            ParamDef(f"SERVO{n}_MIN", i16, 1100),
            ParamDef(f"SERVO{n}_MAX", i16, 1900),
            ParamDef(f"SERVO{n}_TRIM", i16, 1500),
            ParamDef(f"SERVO{n}_REVERSED", i8, 0),
            ParamDef(f"SERVO{n}_FUNCTION", i16, function),
        ]
    return tuple(out)


PARAM_DEFS: tuple[ParamDef, ...] = _defs()

#: Older names accepted on read, write and load, mapped to the current name.
ALIASES: Mapping[str, str] = {
    "SYSID_MYGCS": "MAV_GCS_SYSID",
    "SYSID_THISMAV": "MAV_SYSID",
    "ARMING_CHECK": "ARMING_SKIPCHK",
}
_INVERTED_ALIASES = frozenset({"ARMING_CHECK"})


def _to_int32(value: int) -> int:
    value &= 0xFFFFFFFF
    return value - (1 << 32) if value & 0x80000000 else value


def _float32(value: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


def _coerce(mav_type: int, value: float) -> float:
    """Value as ArduPilot would store it for this type (see module docstring)."""
    if mav_type == MAV_PARAM_TYPE_REAL32:
        return _float32(value)
    lo, hi = _INT_RANGES[mav_type]
    rounding = 0.01 if value >= 0 else -0.01
    return float(min(max(int(value + rounding), lo), hi))


def _parse_number(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"value {text!r} is not finite")
    return value


#: What an ArduPilot parameter name can be: a letter, then letters, digits and underscores.
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


def parse_parm_text(text: str, source: str = "<text>") -> list[tuple[str, float, int]]:
    """Split ``.parm`` text into ``(NAME, value, line_no)`` entries, without applying them.

    Raises
    ------
    ParamFileError
        On a line that is neither a comment, blank, nor ``NAME VALUE`` / ``NAME,VALUE``
        with a name of at most 16 letters, digits and underscores and a finite number.
    """
    entries: list[tuple[str, float, int]] = []
    for line_no, raw in enumerate(text.lstrip("\ufeff").splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.replace(",", " ").split()
        if len(fields) != 2:
            raise ParamFileError(source, line_no, f"expected 'NAME VALUE', got {raw.strip()!r}")
        name, value_text = fields
        if not _NAME_RE.match(name) or len(name) > PARAM_NAME_MAX_LEN:
            raise ParamFileError(source, line_no, f"bad parameter name {name!r} (up to 16 letters, digits and _)")
        try:
            value = _parse_number(value_text)
        except ValueError:
            raise ParamFileError(source, line_no, f"bad value {value_text!r} for {name}") from None
        entries.append((name.upper(), value, line_no))
    return entries


def _line_of_byte(raw: bytes, offset: int) -> int:
    """1-based line number of byte ``offset`` in ``raw``."""
    return raw.count(b"\n", 0, offset) + 1


class ParamStore:
    """Named parameters with MAVLink indices, types, aliases and ``.parm`` I/O.

    The index of a parameter (``PARAM_VALUE.param_index``) is its position in
    :data:`PARAM_DEFS`; aliases have no index of their own.  ``version`` increases on every
    change so that users can cache derived values.
    """

    def __init__(self, defs: Iterable[ParamDef] = PARAM_DEFS) -> None:
        self._defs: dict[str, ParamDef] = {}
        for d in defs:
            if d.name in self._defs:
                raise ParamError(f"duplicate parameter definition {d.name}")
            self._defs[d.name] = d
        self._names: tuple[str, ...] = tuple(self._defs)
        self._index = {name: i for i, name in enumerate(self._names)}
        self._values: dict[str, float] = {d.name: _coerce(d.mav_type, d.default) for d in self._defs.values()}
        self.version = 0

    # -- lookup ---------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        """Current names in index order."""
        return self._names

    @property
    def count(self) -> int:
        return len(self._names)

    def canonical(self, name: str) -> str:
        """The current name for ``name`` (which may be an alias); raises if unknown."""
        key = name.strip().upper()
        key = ALIASES.get(key, key)
        if key not in self._defs:
            raise UnknownParamError(name)
        return key

    def __contains__(self, name: object) -> bool:
        if not isinstance(name, str):
            return False
        try:
            self.canonical(name)
        except UnknownParamError:
            return False
        return True

    def index_of(self, name: str) -> int:
        return self._index[self.canonical(name)]

    def name_at(self, index: int) -> str:
        if not 0 <= index < len(self._names):
            raise ParamError(f"parameter index {index} out of range 0..{len(self._names) - 1}")
        return self._names[index]

    def mav_type(self, name: str) -> int:
        """MAV_PARAM_TYPE of ``name`` (aliases report their target's type)."""
        return self._defs[self.canonical(name)].mav_type

    def default(self, name: str) -> float:
        return _coerce(self._defs[self.canonical(name)].mav_type, self._defs[self.canonical(name)].default)

    # -- values ---------------------------------------------------------------------
    def get(self, name: str) -> float:
        """Value of ``name``; an inverted alias (``ARMING_CHECK``) is converted back."""
        value = self._values.get(name)
        if value is not None:  # fast path: an exact current name
            return value
        upper = name.strip().upper()
        value = self._values[self.canonical(name)]
        if upper in _INVERTED_ALIASES:
            return float(self._skip_to_check(int(value)))
        return value

    def get_int(self, name: str) -> int:
        return int(self.get(name))

    def _converted(self, name: str, value: float) -> tuple[str, float]:
        """(current name, stored value) for setting ``name`` to ``value``."""
        upper = name.strip().upper()
        key = self.canonical(name)
        if not math.isfinite(value):
            raise ParamError(f"value {value!r} for {name} is not finite")
        if upper in _INVERTED_ALIASES:
            value = float(self._check_to_skip(int(_coerce(MAV_PARAM_TYPE_INT32, value))))
        return key, _coerce(self._defs[key].mav_type, value)

    def set(self, name: str, value: float) -> float:
        """Set ``name`` (or an alias) and return the value as read back under ``name``."""
        key, stored = self._converted(name, value)
        if self._values[key] != stored:
            self._values[key] = stored
            self.version += 1
            logger.debug("param %s = %s", key, stored)
        return self.get(name)

    def apply(self, values: Mapping[str, float]) -> None:
        """Set several values at once: all are checked first, then all are applied."""
        converted = [self._converted(name, value) for name, value in values.items()]
        for key, stored in converted:
            if self._values[key] != stored:
                self._values[key] = stored
                self.version += 1

    def as_dict(self) -> dict[str, float]:
        return {name: self._values[name] for name in self._names}

    @staticmethod
    def _check_to_skip(check: int) -> int:
        # ARMING_CHECK bit 0 means "all checks"; otherwise each set bit enables one check.
        return 0 if check & 1 else _to_int32(~check)

    @staticmethod
    def _skip_to_check(skip: int) -> int:
        return 1 if skip == 0 else _to_int32(~skip) & ~1

    # -- files ----------------------------------------------------------------------
    def load_parm(self, path: str | Path, *, strict: bool = False) -> ParmLoad:
        """Apply a ``.parm`` file atomically, as MAVProxy's ``param load`` does.

        Names the store models are set; names it does not model are skipped and listed
        in one warning (or, with ``strict``, refused like a malformed line).

        Raises
        ------
        ParamFileError
            Malformed line or value (with file and line); nothing applied.
        OSError
            The file cannot be read.
        """
        source = str(path)
        try:
            text = Path(path).read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise ParamFileError(source, _line_of_byte(Path(path).read_bytes(), exc.start), "not UTF-8 text") from None
        return self.load_parm_text(text, source, strict=strict)

    def load_parm_text(self, text: str, source: str = "<text>", *, strict: bool = False) -> ParmLoad:
        """As :meth:`load_parm`, from text."""
        entries = parse_parm_text(text, source)
        staged: list[tuple[str, float]] = []
        skipped: dict[str, None] = {}
        for name, value, line_no in entries:
            try:
                staged.append(self._converted(name, value))
            except UnknownParamError:
                if strict:
                    raise ParamFileError(source, line_no, f"unknown parameter {name}") from None
                skipped[name] = None
                continue
            except ParamError as exc:
                raise ParamFileError(source, line_no, str(exc)) from None
            if name in ALIASES:
                continue
            d = self._defs[name]
            if d.mav_type != MAV_PARAM_TYPE_REAL32:
                lo, hi = _INT_RANGES[d.mav_type]
                if not (lo <= value <= hi):
                    raise ParamFileError(source, line_no, f"value {value:g} out of range {lo}..{hi} for {name}")
        for key, stored in staged:
            if self._values[key] != stored:
                self._values[key] = stored
                self.version += 1
        result = ParmLoad(source, len(staged), tuple(skipped))
        warning = result.warning()
        if warning is not None:
            logger.warning("%s", warning)
        else:
            logger.info("loaded %d parameters from %s", len(staged), source)
        return result

    def to_parm_text(self) -> str:
        """All parameters as ``.parm`` text, sorted by name (as MAVProxy writes them)."""
        lines = []
        for name in sorted(self._names):
            value = self._values[name]
            if self._defs[name].mav_type == MAV_PARAM_TYPE_REAL32:
                lines.append(f"{name:<16} {value:.9g}")
            else:
                lines.append(f"{name:<16} {int(value)}")
        return "\n".join(lines) + "\n"

    def save_parm(self, path: str | Path) -> None:
        """Write all parameters to ``path`` in ``.parm`` format (via a temporary file)."""
        target = Path(path)
        tmp = target.with_name(target.name + ".tmp")
        tmp.write_text(self.to_parm_text(), encoding="utf-8")
        tmp.replace(target)
        logger.info("saved %d parameters to %s", self.count, target)
