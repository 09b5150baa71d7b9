"""Value types passed between the companion's stages, and two small tools for their hot paths."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import TypeVar

from companion.param_schema import ParamSet, param

T = TypeVar("T")


def clamp(value: float, low: float, high: float) -> float:
    """``min(max(value, low), high)`` without the two built-in calls.

    The same comparisons in the same order as the built-ins, so the same object comes
    back: the same value and type, NaN and signed zeros included.
    """
    value = low if low > value else value
    return high if high < value else value


def frozen_constructor(cls: type[T]) -> Callable[..., T]:
    """A fast positional constructor of a frozen slots dataclass with no ``__post_init__``.

    The generated ``__init__`` of a frozen dataclass sets each field through
    ``object.__setattr__``, one call per field.  The function returned here creates the
    instance with ``object.__new__`` and sets the fields, in their order, straight through
    their slot descriptors: ``make(*values)`` is an object of ``cls`` equal to
    ``cls(*values)``, with the same fields, so equality, hashing, ``repr``, pickling and
    immutability are those of the class.  Every field is given, positionally (defaults do
    not apply).  Since the class has no ``__post_init__``, nothing is left unchecked.

    Raises
    ------
    TypeError
        If ``cls`` is not a frozen dataclass with slots, has a ``__post_init__`` (which this
        path would skip) or a field outside ``__init__``.
    """
    params = cls.__dict__.get("__dataclass_params__")
    if params is None or not params.frozen or "__slots__" not in cls.__dict__:
        raise TypeError(f"{cls.__qualname__} is not a frozen dataclass with slots")
    if hasattr(cls, "__post_init__") or not all(f.init for f in fields(cls)):  # type: ignore[arg-type]
        raise TypeError(f"{cls.__qualname__} has a __post_init__ or a field outside __init__")
    names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    body = "".join(f"    __set_{name}(__obj, {name})\n" for name in names)
    source = f"def make({', '.join(names)}, /):\n    __obj = __new(__cls)\n{body}    return __obj\n"
    namespace = {"__new": object.__new__, "__cls": cls, **{f"__set_{n}": getattr(cls, n).__set__ for n in names}}
    exec(source, namespace)  # unrolled, as dataclasses builds __init__
    make = namespace["make"]
    make.__qualname__ = f"frozen_constructor({cls.__qualname__})"
    make.__doc__ = f"``{cls.__qualname__}({', '.join(names)})``, without the per-field ``object.__setattr__`` calls."
    return make


@dataclass(frozen=True, slots=True)
class BoatDims(ParamSet):
    """Principal dimensions of the boat (Table 1, PASS Mk. I)."""

    length_m: float = param(1.2, lo=0.1, hi=50.0, unit="m", cite="paper: Table 1", doc="hull length overall")
    width_m: float = param(0.64, lo=0.05, hi=20.0, unit="m", cite="paper: Table 1", doc="hull width (beam)")
    height_m: float = param(0.44, lo=0.01, hi=20.0, unit="m", cite="paper: Table 1", doc="hull height")
    draft_m: float = param(0.08, lo=0.0, hi=10.0, unit="m", cite="paper: Table 1", doc="draft")


@dataclass(frozen=True, slots=True)
class FailsafeParams(ParamSet):
    """When sensors or the link count as lost (seconds of flight-controller time)."""

    lidar_timeout_s: float = param(0.5, lo=0.05, hi=60.0, unit="s", gcs="FS_LIDAR_S",
                                   doc="no scan for this long: no forward thrust until scans return (astern while going ahead, then n0 = 0)")
    gps_timeout_s: float = param(2.0, lo=0.1, hi=60.0, unit="s", gcs="FS_GPS_S", doc="no GPS fix for this long: stop")
    fc_heartbeat_timeout_s: float = param(3.0, lo=0.5, hi=60.0, unit="s", gcs="FS_FC_HB_S",
                                          doc="no flight-controller heartbeat for this long: stop sending, wait for it")
    use_lidar: bool = param(True, in_file=False, doc="a LiDAR is fitted (set by `companion run --lidar`, not by the file)")


@dataclass(frozen=True, slots=True)
class EstimationParams(ParamSet):
    """Which position estimate the controller uses: the Kalman filter, the paper's LPF, or raw fixes."""

    position_source: str = param("kf", choices=("kf", "lpf", "raw"), cite="ours (lpf: paper, eq. 6-7)",
                                 doc="kf: filterpy EKF fusing GPS and IMU; lpf: the paper's low-pass filter; raw: the fixes")
