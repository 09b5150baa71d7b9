"""``boat-sitl``: the SITL's command line, plus ``boat-sitl experiment NAME``.

``sitl`` imports nothing from ``companion``, so the experiments, which join the two, cannot
live in :data:`sitl.cli.SUBCOMMANDS`.  This module is the ``boat-sitl`` console script
instead: it handles ``experiment ...`` itself and hands every other command line to
:func:`sitl.cli.main` unchanged::

    boat-sitl experiment NAME [--json] [--plot OUT] [--seed S] [options of NAME]
    boat-sitl experiment --list
    boat-sitl --scenario towing-tank-1 ...      # the SITL, exactly as sitl.cli

``--json`` prints one JSON object (the experiment's keys); otherwise a table puts
our figures next to the paper's.  ``--plot OUT`` draws the experiment's figures into
``OUT`` (a PNG file; an experiment that draws several names them after it).
The scenario experiments (``towing-tank-1``, ``towing-tank-2``, ``kaboat``) also take
``--mavlink``: the same run over real MAVLink, the SITL (lockstep, as fast as it goes) and
``companion run`` as processes, next to the in-process figures of the same seed
(:func:`experiments.navigation.mavlink_navigation`).

The registry
------------
:data:`EXPERIMENTS` maps a name to an :class:`experiments.common.Experiment`, that is
``(run, print_table, plot[, add_arguments, help])`` with ``run(args) -> dict``.  It is
filled by :func:`load_experiments` from the dict ``EXPERIMENTS`` of every module in
:data:`EXPERIMENT_MODULES`; a module that does not exist yet is skipped.  The modules are
imported only when an experiment is asked for, so the plain SITL starts as fast as ever.
To add experiments, write a module with such a dict (``experiments/navigation.py`` is
already listed) or call :func:`register`; ``docs/experiments.md`` shows an example.
"""
from __future__ import annotations

import argparse
import importlib
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from experiments.common import Experiment, ExperimentError, public

__all__ = ["EXPERIMENTS", "EXPERIMENT_MODULES", "experiment_main", "load_experiments", "main", "register"]

PROG = "boat-sitl experiment"

#: Modules whose ``EXPERIMENTS`` dict is merged into :data:`EXPERIMENTS`, in this order.
EXPERIMENT_MODULES: list[str] = ["experiments.turning", "experiments.gps", "experiments.navigation", "experiments.moving",
                                  "experiments.tilt", "experiments.soak", "experiments.track_error", "experiments.imazu"]

#: Name -> :class:`~experiments.common.Experiment`; filled by :func:`load_experiments`.
EXPERIMENTS: dict[str, Experiment] = {}

_loaded = False


def register(name: str, experiment: Experiment, replace: bool = False) -> None:
    """Add ``experiment`` under ``name``.

    Raises
    ------
    ExperimentError
        If ``name`` is empty or already taken (unless ``replace``), or ``experiment`` is
        not an :class:`~experiments.common.Experiment`.
    """
    if not name or not isinstance(name, str):
        raise ExperimentError(f"an experiment needs a non-empty name, got {name!r}")
    if not isinstance(experiment, Experiment):
        raise ExperimentError(f"experiment {name!r} must be an experiments.common.Experiment, got {type(experiment).__name__}")
    if name in EXPERIMENTS and not replace and EXPERIMENTS[name] is not experiment:
        raise ExperimentError(f"experiment {name!r} is already registered")
    EXPERIMENTS[name] = experiment


def load_experiments() -> dict[str, Experiment]:
    """Import the modules of :data:`EXPERIMENT_MODULES` once and register their experiments."""
    global _loaded
    if not _loaded:
        for module_name in EXPERIMENT_MODULES:
            try:
                module = importlib.import_module(module_name)
            except ModuleNotFoundError as exc:
                if exc.name == module_name:  # not written yet; an import error inside it is real
                    continue
                raise
            for name, experiment in getattr(module, "EXPERIMENTS", {}).items():
                register(name, experiment)
        _loaded = True
    return EXPERIMENTS


def _parser(name: str, experiment: Experiment) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=f"{PROG} {name}", description=experiment.help or None)
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    parser.add_argument("--plot", metavar="OUT", help="draw the figures into OUT (PNG)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulation's noise (default 0)")
    if experiment.add_arguments is not None:
        experiment.add_arguments(parser)
    return parser


def _usage(registry: dict[str, Experiment]) -> str:
    lines = [f"usage: {PROG} NAME [--json] [--plot OUT] [--seed S] [options]", "", "experiments:"]
    width = max((len(n) for n in registry), default=0)
    lines += [f"  {name.ljust(width)}  {exp.help}" for name, exp in registry.items()]
    return "\n".join(lines)


def experiment_main(argv: Sequence[str]) -> int:
    """``boat-sitl experiment NAME ...``; returns the exit status (2 for a usage error)."""
    args = list(argv)
    registry = load_experiments()
    if not args or args[0] in ("-h", "--help", "--list"):
        print(_usage(registry))
        return 0 if args else 2
    name, rest = args[0], args[1:]
    experiment = registry.get(name)
    if experiment is None:
        print(f"{PROG}: error: unknown experiment {name!r}; known: {', '.join(registry)}", file=sys.stderr)
        return 2
    parser = _parser(name, experiment)
    try:
        options = parser.parse_args(rest)
    except SystemExit as exc:  # --help, or a bad option (argparse printed why)
        return exc.code if isinstance(exc.code, int) else 2
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        result: dict[str, Any] = experiment.run(options)
    except ValueError as exc:
        print(f"{PROG} {name}: error: {exc}", file=sys.stderr)
        return 2
    if options.json:
        print(json.dumps(public(result)))
    else:
        experiment.print_table(result)
    if options.plot:
        if experiment.plot is None:
            print(f"{PROG} {name}: nothing to plot", file=sys.stderr)
        else:
            for path in experiment.plot(result, Path(options.plot)):
                print(f"plot: {path}", file=sys.stderr if options.json else sys.stdout)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``boat-sitl``: experiments here, everything else to :func:`sitl.cli.main`."""
    from sitl.cli import main as sitl_main, run_guarded

    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] == "experiment":
        return run_guarded("boat-sitl", lambda: experiment_main(args[1:]))
    return sitl_main(args, _truth_view)


def _truth_view(address: str, token_path: str | None, sim: Any) -> Any:
    """``boat-sitl --view``: the ground-truth view, imported only when asked for (aiohttp)."""
    from experiments.truth_view import start_truth_view

    return start_truth_view(address, token_path, sim)


if __name__ == "__main__":
    sys.exit(main())
