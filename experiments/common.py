"""What the experiments share: the registry entry, metrics with known answers, tables.

An experiment is three functions (:class:`Experiment`):

- ``run(args) -> dict``: runs it fast-time for ``args.seed`` and returns its figures.  Keys
  beginning with ``_`` hold what only the plot needs (time series, arrays) and are left out
  of ``--json`` and of the table;
- ``print_table(result)``: prints our figures next to the paper's;
- ``plot(result, out_path) -> list[Path]``: draws the figures into ``out_path`` (a PNG
  file, or a directory when there are several), or ``None`` when there is nothing to draw;

plus, optionally, ``add_arguments(parser)`` for the experiment's own options.  Each module
of experiments publishes a dict ``EXPERIMENTS`` of name -> :class:`Experiment`;
:mod:`experiments.cli` merges them (``docs/experiments.md``, "Adding an experiment").

The metric functions are pure and work on plain arrays, so tests can check them on signals
whose answers are known by hand.
"""
from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from sitl.calibration import PAPER_GPS_FIGURES_M, PAPER_TURNING_TEST, step_response_figures

__all__ = [
    "Experiment",
    "add_gains_argument",
    "companion_params",
    "ExperimentError",
    "PAPER_GPS_FIGURES_M",
    "PAPER_TURNING_TEST",
    "along_track_error_m",
    "json_safe",
    "max_radius_m",
    "print_table",
    "public",
    "rms_m",
    "step_response_figures",
]


class ExperimentError(ValueError):
    """A bad argument to an experiment or a metric (the message names the value)."""


class Experiment(NamedTuple):
    """A registered experiment (see the module docstring).

    Attributes
    ----------
    run : callable
        ``run(args: argparse.Namespace) -> dict``; ``args`` has at least ``seed`` (int).
    print_table : callable
        ``print_table(result: dict) -> None``.
    plot : callable or None
        ``plot(result: dict, out_path: pathlib.Path) -> list[pathlib.Path]``.
    add_arguments : callable or None
        ``add_arguments(parser: argparse.ArgumentParser) -> None``, the experiment's own
        options (``--seed``, ``--json`` and ``--plot`` are common to all).
    help : str
        One line for ``boat-sitl experiment --list``.
    """

    run: Callable[[argparse.Namespace], dict[str, Any]]
    print_table: Callable[[dict[str, Any]], None]
    plot: Callable[[dict[str, Any], Path], list[Path]] | None = None
    add_arguments: Callable[[argparse.ArgumentParser], None] | None = None
    help: str = ""


def add_gains_argument(parser: argparse.ArgumentParser) -> None:
    """``--gains params|paper|tuned``: which heading-PID gains the companion runs with.

    ``params`` (the default) takes ``[heading_pid]`` of the parameter file; ``paper`` and
    ``tuned`` are :data:`companion.control.pid.GAIN_PRESETS` (Table 2 with eq. 2's
    derivative of the error, and the companion's tuned defaults).
    """
    from companion.control.pid import GAIN_PRESETS

    parser.add_argument("--gains", choices=("params", *GAIN_PRESETS), default="params",
                        help="heading PID gains: the parameter file's, the paper's (Table 2) or ours (default params)")


def companion_params(args: argparse.Namespace) -> Any:
    """The companion's parameters for an experiment: ``args.params`` (a TOML path, or the
    shipped file) with the heading gains of ``args.gains`` (see :func:`add_gains_argument`)."""
    from dataclasses import replace

    from companion.control.pid import heading_gains_preset
    from companion.io.params import load_params

    params = load_params(getattr(args, "params", None))
    gains = getattr(args, "gains", "params")
    if gains in (None, "params"):
        return params
    return replace(params, heading_pid=heading_gains_preset(gains))


def json_safe(value: Any) -> Any:
    """``value`` with non-finite floats as ``None`` and numpy scalars as Python numbers."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def public(result: dict[str, Any]) -> dict[str, Any]:
    """The result without its private (``_``-prefixed) keys, at every level, JSON-safe."""

    def strip(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if not str(k).startswith("_")}
        return value

    return json_safe(strip(result))


def rms_m(error_north_m: Sequence[float] | np.ndarray, error_east_m: Sequence[float] | np.ndarray) -> float:
    """Root-mean-square horizontal error, m.

    Parameters
    ----------
    error_north_m, error_east_m : array_like, shape (n,)
        Estimate minus truth, per sample.

    Returns
    -------
    float
        ``sqrt(mean(dn² + de²))``.

    Raises
    ------
    ExperimentError
        If the arrays are empty or of different lengths.
    """
    dn, de = _pair(error_north_m, error_east_m)
    return float(np.sqrt(np.mean(dn * dn + de * de)))


def max_radius_m(error_north_m: Sequence[float] | np.ndarray, error_east_m: Sequence[float] | np.ndarray) -> float:
    """Largest horizontal distance from the truth, m (Fig. 6's circle)."""
    dn, de = _pair(error_north_m, error_east_m)
    return float(np.max(np.hypot(dn, de)))


def along_track_error_m(
    est_north_m: np.ndarray,
    est_east_m: np.ndarray,
    true_north_m: np.ndarray,
    true_east_m: np.ndarray,
    vel_north_m_s: np.ndarray,
    vel_east_m_s: np.ndarray,
    min_speed_m_s: float = 0.2,
) -> np.ndarray:
    """Along-track error of each estimate: (estimate − truth) · unit velocity, m.

    Positive is ahead of the boat, negative behind it; the lag of a filter is minus the
    mean of this.  Samples slower than ``min_speed_m_s`` (no direction of travel) are
    ``nan``.

    Parameters
    ----------
    est_north_m, est_east_m, true_north_m, true_east_m : np.ndarray, shape (n,)
        Estimated and true positions, local NED, m.
    vel_north_m_s, vel_east_m_s : np.ndarray, shape (n,)
        True velocity over ground, m/s.
    min_speed_m_s : float
        Slower samples give ``nan``.

    Returns
    -------
    np.ndarray, shape (n,)
    """
    en, ee = _pair(est_north_m, est_east_m)
    tn, te = _pair(true_north_m, true_east_m)
    vn, ve = _pair(vel_north_m_s, vel_east_m_s)
    if not (en.size == tn.size == vn.size):
        raise ExperimentError(f"estimate, truth and velocity must be equally long, got {en.size}, {tn.size}, {vn.size}")
    speed = np.hypot(vn, ve)
    out = np.full(en.size, np.nan)
    moving = speed >= min_speed_m_s
    out[moving] = ((en - tn)[moving] * vn[moving] + (ee - te)[moving] * ve[moving]) / speed[moving]
    return out


def _pair(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    if x.ndim != 1 or x.shape != y.shape or x.size == 0:
        raise ExperimentError(f"need two non-empty 1-D arrays of equal length, got shapes {x.shape} and {y.shape}")
    return x, y


def _cell(value: Any, digits: int) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(value)
    if isinstance(value, float):
        return "inf" if math.isinf(value) else f"{value:.{digits}f}"
    return str(value)


def print_table(title: str, header: Sequence[str], rows: Sequence[Sequence[Any]], digits: int = 2) -> None:
    """Print a plain table: a title line, a header and aligned rows (``None`` prints ``-``)."""
    cells = [[str(h) for h in header]] + [[_cell(v, digits) for v in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    print(title)
    for k, row in enumerate(cells):
        print("  " + "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(row, widths))))
        if k == 0:
            print("  " + "  ".join("-" * w for w in widths))
