"""How a parameter is declared, and the one check every parameter goes through.

A stage's parameters are a frozen dataclass whose fields are declared with
:func:`param`: the default, the inclusive range, the unit, the ≤ 16-character name a
ground station sees (if any), a description and where the value comes from (the paper's
table, equation or section, or "ours")::

    @dataclass(frozen=True, slots=True)
    class HeadingGains(ParamSet):
        kp_pct_per_deg: float = param(0.45, lo=0.0, hi=10.0, unit="%/deg", gcs="HDG_KP",
                                      cite="paper: Table 2", doc="proportional gain")

Constructing such a dataclass checks every field against its declaration
(:func:`check_value`) and then the few rules that tie fields together (the class's
``_check``).  A bad value raises :class:`ParamError`, the one exception for a bad
parameter, whether it comes from a file, from a ground station or from code.  The file
format (``companion/io/params.py``), the ground-station table
(``companion/io/param_server.py``) and ``docs/parameters.md`` are all derived from these
declarations (:mod:`companion.params`).

This module is pure: no I/O, and nothing of ``companion.io``.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, fields
from typing import Any

#: The longest parameter name MAVLink's PARAM_VALUE/PARAM_SET carry (``param_id``, char[16]).
GCS_NAME_MAX = 16

KINDS = ("float", "int", "bool", "str", "floats", "sectors")


class ParamError(ValueError):
    """A parameter that cannot be applied: out of range, of the wrong type, unknown or inconsistent.

    Attributes
    ----------
    reason : str
        What is wrong, with the offending value.
    name : str or None
        Which parameter: ``section.key`` for a file, the ground-station name for a
        PARAM_SET, ``Class.field`` for a dataclass built in code; None for the file as a
        whole (not TOML, missing).
    file : str or None
        The parameter file (None when the value did not come from a file).
    line : int or None
        The 1-based line in ``file``, when known.
    """

    def __init__(self, reason: str, name: str | None = None, file: str | None = None, line: int | None = None,
                 *, owner: type | None = None, attr: str | None = None) -> None:
        self.reason, self.name, self.file, self.line = reason, name, file, line
        self.owner, self.attr = owner, attr  # the dataclass and field that refused it, for relocating
        super().__init__(self.text)

    @property
    def text(self) -> str:
        """``file:line: name: reason``, leaving out what is unknown."""
        where = ""
        if self.file is not None:
            where = f"{self.file}:{self.line}: " if self.line is not None else f"{self.file}: "
        return f"{where}{self.name}: {self.reason}" if self.name else f"{where}{self.reason}"

    def __str__(self) -> str:
        return self.text

    def __reduce__(self) -> tuple[Any, ...]:  # picklable across processes (the campaign's workers)
        return (_rebuild_param_error, (self.reason, self.name, self.file, self.line))

    def at(self, name: str | None = None, file: str | None = None, line: int | None = None) -> ParamError:
        """The same refusal, placed: a new error with ``name``/``file``/``line`` where given."""
        return ParamError(self.reason, name if name is not None else self.name, file if file is not None else self.file,
                          line if line is not None else self.line, owner=self.owner, attr=self.attr)


def _rebuild_param_error(reason: str, name: str | None, file: str | None, line: int | None) -> ParamError:
    return ParamError(reason, name, file, line)


@dataclass(frozen=True, slots=True)
class Param:
    """The declaration of one parameter (the metadata :func:`param` puts on a field)."""

    kind: str  # one of KINDS
    lo: float | None = None  # inclusive bounds (for "floats": of each element)
    hi: float | None = None
    unit: str = ""
    gcs: str | None = None  # the ground station's name (scalars only)
    cite: str = "ours"  # "paper: Table 2", "paper: eq. 6-7", ... or "ours"
    doc: str = ""
    choices: tuple[str, ...] = ()  # for "str"
    key: str | None = None  # the file's key, when it differs from the field name
    in_file: bool = True  # False: set by the program (a command-line option), not by the file
    lo_open: bool = False  # True: the value must exceed ``lo`` (a noise level, a time constant)

    def describe_range(self) -> str:
        """The allowed values as people read them: ``0 .. 10``, ``'a', 'b'``, ``true/false``."""
        if self.kind == "bool":
            return "true, false"
        if self.kind == "str":
            return ", ".join(repr(c) for c in self.choices)
        if self.kind == "sectors":
            return "[[start_deg, end_deg], ...]"
        lo, hi = _number_text(self.lo, self.kind), _number_text(self.hi, self.kind)
        if self.lo_open:
            text = f"> {lo}" + (f", <= {hi}" if self.hi is not None else "")
        elif self.lo is not None and self.hi is not None:
            text = f"{lo} .. {hi}"
        else:
            text = f">= {lo}" if self.lo is not None else f"<= {hi}"
        return f"[{text}, ...]" if self.kind == "floats" else text


def _number_text(x: float | None, kind: str) -> str:
    if x is None:
        return ""
    return str(int(x)) if kind == "int" else repr(float(x))


def param(default: Any, *, lo: float | None = None, hi: float | None = None, unit: str = "", gcs: str | None = None,
          cite: str = "ours", doc: str = "", choices: tuple[str, ...] = (), kind: str | None = None,
          key: str | None = None, in_file: bool = True, lo_open: bool = False) -> Any:
    """A dataclass field declaring one parameter (see the module docstring).

    ``kind`` follows from the default (bool, int, float, str); give it for tuples
    (``"floats"`` or ``"sectors"``).  Ranges are inclusive, but for ``lo_open``: the value
    must then exceed ``lo``.  Declaration mistakes (a GCS
    name longer than 16 characters, a default outside its own range) raise TypeError at
    import.
    """
    if kind is None:
        kind = ("bool" if isinstance(default, bool) else "int" if isinstance(default, int)
                else "float" if isinstance(default, float) else "str" if isinstance(default, str) else "")
    spec = Param(kind, lo, hi, unit, gcs, cite, doc, tuple(choices), key, in_file, lo_open)
    if lo_open and lo is None:
        raise TypeError("lo_open needs lo")
    if kind not in KINDS:
        raise TypeError(f"param kind must be one of {KINDS}, got {kind!r} for default {default!r}")
    if gcs is not None and (len(gcs) > GCS_NAME_MAX or kind not in ("float", "int", "bool")):
        raise TypeError(f"ground-station name {gcs!r}: at most {GCS_NAME_MAX} characters, scalars only")
    if kind == "str" and not choices:
        raise TypeError("a str parameter needs its choices")
    try:
        check_value(spec, default, "default")
    except ParamError as exc:
        raise TypeError(f"default {default!r} refused by its own declaration: {exc.reason}") from None
    return field(default=default, metadata={"param": spec})


def section(default: Any) -> Any:
    """A field holding a nested :class:`ParamSet` whose parameters join the enclosing section.

    :class:`companion.params.ThrustParams` keeps its limits and n0 schedule as nested
    dataclasses; the file lists ``[thrust] min_pct``, ``n0_pct``, ... side by side.
    """
    return field(default=default, metadata={"section": type(default)})


def subsection(default: Any) -> Any:
    """A field holding a nested :class:`ParamSet` that is a section of its own (``[boat]``, ...)."""
    return field(default=default, metadata={"subsection": type(default)})


def check_value(spec: Param, value: Any, name: str) -> Any:
    """Type and range check of one value against its declaration; return it in its kind's type.

    Numbers become ``float`` (``int`` for "int", where a float must be integral), lists
    become tuples.  Raises :class:`ParamError` (``name``, the reason with the value).
    """
    kind = spec.kind

    def in_range(x: float) -> float:
        if not math.isfinite(x):
            raise ParamError(f"must be finite, got {x}", name)
        shown = int(x) if kind == "int" else x
        if spec.lo_open and spec.lo is not None and not x > spec.lo:
            raise ParamError(f"must be > {_number_text(spec.lo, kind)}, got {shown}", name)
        if (spec.lo is not None and x < spec.lo) or (spec.hi is not None and x > spec.hi):
            if spec.hi is None:
                raise ParamError(f"must be >= {_number_text(spec.lo, kind)}, got {shown}", name)
            if spec.lo is None:
                raise ParamError(f"must be <= {_number_text(spec.hi, kind)}, got {shown}", name)
            raise ParamError(f"{shown} is outside [{_number_text(spec.lo, kind)}, {_number_text(spec.hi, kind)}]", name)
        return x

    def number(x: Any) -> float:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise ParamError(f"must be a number, got {x!r}", name)
        return float(x)

    if kind == "float":
        return in_range(number(value))
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or float(value) != int(value):
            raise ParamError(f"must be an integer, got {value!r}", name)
        return int(in_range(float(value)))
    if kind == "bool":
        if not isinstance(value, bool):
            raise ParamError(f"must be true or false, got {value!r}", name)
        return value
    if kind == "str":
        if not isinstance(value, str) or value not in spec.choices:
            raise ParamError(f"must be one of {', '.join(map(repr, spec.choices))}, got {value!r}", name)
        return value
    if kind == "floats":
        if not isinstance(value, (list, tuple)) or not value:
            raise ParamError(f"must be a non-empty list of numbers, got {value!r}", name)
        for x in value:
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise ParamError(f"must be a list of numbers, got element {x!r}", name)
        return tuple(in_range(float(x)) for x in value)
    if kind == "sectors":
        if not isinstance(value, (list, tuple)):
            raise ParamError(f"must be a list of [start_deg, end_deg] pairs, got {value!r}", name)
        out = []
        for pair in value:
            if (not isinstance(pair, (list, tuple)) or len(pair) != 2
                    or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in pair)):
                raise ParamError(f"must be a list of [start_deg, end_deg] pairs of finite angles, got element {pair!r}", name)
            out.append((float(pair[0]), float(pair[1])))
        return tuple(out)
    raise ParamError(f"unknown kind {kind!r}", name)  # pragma: no cover - refused by param()


@functools.cache
def declared_fields(cls: type) -> tuple[tuple[str, Param | None, type | None], ...]:
    """(field name, declaration, nested ParamSet class) of each field of a ParamSet class.

    Raises TypeError for a field declared neither with :func:`param` nor as a section:
    every parameter carries its declaration.
    """
    out = []
    for f in fields(cls):
        spec = f.metadata.get("param")
        nested = f.metadata.get("section") or f.metadata.get("subsection")
        if spec is None and nested is None:
            raise TypeError(f"{cls.__qualname__}.{f.name} is not declared with param() or section()")
        out.append((f.name, spec, nested))
    return tuple(out)


class ParamSet:
    """Base of the parameter dataclasses: construction validates every declared field.

    A subclass adds the rules that tie its fields together in ``_check`` (raising
    :class:`ParamError` named after the field to blame).
    """

    __slots__ = ()

    def __post_init__(self) -> None:
        cls = type(self)
        for attr, spec, nested in declared_fields(cls):  # type: ignore[arg-type]
            value = getattr(self, attr)
            if spec is not None:
                try:
                    typed = check_value(spec, value, attr)
                except ParamError as exc:
                    raise ParamError(exc.reason, f"{cls.__name__}.{attr}", owner=cls, attr=attr) from None
                if typed is not value and (type(typed) is not type(value) or typed != value):
                    object.__setattr__(self, attr, typed)  # 1 -> 1.0, [..] -> (..): one type per field
            elif not isinstance(value, nested):  # type: ignore[arg-type]
                raise ParamError(f"must be a {nested.__name__}, got {value!r}",  # type: ignore[union-attr]
                                 f"{cls.__name__}.{attr}", owner=cls, attr=attr)
        self._check()

    def _check(self) -> None:
        """Rules across fields (none by default)."""

    def _refuse(self, attr: str, reason: str) -> None:
        """Raise the :class:`ParamError` of a cross-field rule, blaming ``attr``."""
        cls = type(self)
        raise ParamError(reason, f"{cls.__name__}.{attr}", owner=cls, attr=attr)


__all__ = ["GCS_NAME_MAX", "KINDS", "Param", "ParamError", "ParamSet", "check_value", "declared_fields",
           "param", "section", "subsection"]
