"""The layering rules of the code base, checked on the source itself.

- ``sitl`` imports nothing from ``companion`` (the SITL stands alone, like a real boat).
- Only ``companion/io``, ``companion/app*``/``companion/cli`` and ``sitl`` import pymavlink.
- Only ``drivers`` and ``sitl`` import pyserial.
- The pure cores (estimation, perception, planning, control) import no I/O and no clock.
- Only ``companion/view/server.py`` imports aiohttp.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORES = ("estimation", "perception", "planning", "control")
FORBIDDEN_IN_CORES = {"pymavlink", "serial", "socket", "time", "datetime", "subprocess", "threading"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _top(names: set[str]) -> set[str]:
    return {n.split(".")[0] for n in names}


def _py_files(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def test_sitl_does_not_import_companion() -> None:
    offenders = [str(p.relative_to(ROOT)) for p in _py_files("sitl") if "companion" in _top(_imports(p))]
    assert offenders == []


@pytest.mark.parametrize("core", CORES)
def test_pure_cores_import_no_io_and_no_clock(core: str) -> None:
    files = list((ROOT / "companion" / core).rglob("*.py"))
    assert files, f"companion/{core} has no modules"
    offenders = {str(p.relative_to(ROOT)): sorted(_top(_imports(p)) & FORBIDDEN_IN_CORES) for p in files}
    assert {k: v for k, v in offenders.items() if v} == {}


def test_pymavlink_only_at_the_edges() -> None:
    allowed = ("companion/io/", "companion/app", "companion/cli", "companion/runtime", "sitl/", "benchmarks/")
    offenders = []
    for pkg in ("companion", "drivers"):
        for p in _py_files(pkg):
            rel = p.relative_to(ROOT).as_posix()
            if "pymavlink" in _top(_imports(p)) and not rel.startswith(allowed):
                offenders.append(rel)
    assert offenders == []


def test_pyserial_only_in_drivers_and_sitl() -> None:
    offenders = [
        p.relative_to(ROOT).as_posix()
        for p in _py_files("companion")
        if "serial" in _top(_imports(p))
    ]
    assert offenders == []


def test_aiohttp_only_in_the_view_server() -> None:
    """The live view's web server is the one place that imports aiohttp (loaded only with --view)."""
    offenders = [
        p.relative_to(ROOT).as_posix()
        for pkg in ("companion", "drivers", "sitl")
        for p in _py_files(pkg)
        if "aiohttp" in _top(_imports(p)) and p.relative_to(ROOT).as_posix() != "companion/view/server.py"
    ]
    assert offenders == []
    assert "aiohttp" in _top(_imports(ROOT / "companion" / "view" / "server.py"))


def test_rosbags_only_in_the_bag_reader() -> None:
    """ROS bags are read in one place (companion/io/ros_bag.py, for ``companion replay``); the runtime never loads rosbags."""
    offenders = [
        p.relative_to(ROOT).as_posix()
        for pkg in ("companion", "drivers", "sitl")
        for p in _py_files(pkg)
        if "rosbags" in _top(_imports(p)) and p.relative_to(ROOT).as_posix() != "companion/io/ros_bag.py"
    ]
    assert offenders == []
    done = subprocess.run([sys.executable, "-c", "import sys, companion.app, companion.replay, companion.cli; "
                           "print('rosbags' in sys.modules)"], capture_output=True, text=True, cwd=ROOT, check=True)
    assert done.stdout.strip() == "False"
