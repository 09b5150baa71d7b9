"""The layering rules of the code base, checked on the source itself.

- ``sitl`` imports nothing from ``companion`` (the SITL stands alone, like a real boat), but
  ``sitl/vessels.py`` the rules of the road's pure geometry, ``companion/planning/colregs.py``
  (its give-way vessels judge an encounter as the companion does: one implementation).
- Only ``companion/io``, ``companion/app*``/``companion/cli`` and ``sitl`` import pymavlink.
- Only ``drivers`` and ``sitl`` import pyserial.
- The pure cores (estimation, perception, planning, control) import no I/O and no clock.
- The pure cores, the autopilot step and the parameter declarations import nothing of
  ``companion/io`` (relative imports included).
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


#: Modules of the pure side: they run in the harness as on the boat and must not reach the adapters.
PURE_MODULES = ("companion/autopilot.py", "companion/params.py", "companion/param_schema.py", "companion/types.py",
                "companion/frames.py", "companion/sensor_state.py")


def _module_of(path: Path) -> str:
    """The dotted module name of a file under ROOT (``companion/io/params.py`` -> ``companion.io.params``)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, module: str | None = None) -> set[str]:
    """Every module a file imports, relative imports resolved to absolute names.

    ``from . import x`` in ``companion/planning/zones.py`` gives ``companion.planning`` and
    ``companion.planning.x``; ``from ..io import params`` gives ``companion.io`` and
    ``companion.io.params`` (the imported names may be modules).
    """
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = (module or _module_of(path)).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                base = node.module or ""
            else:
                up = package[: len(package) - (node.level - 1)] if node.level > 1 else package
                base = ".".join(up + ([node.module] if node.module else []))
            if base:
                names.add(base)
                names.update(f"{base}.{alias.name}" for alias in node.names if alias.name != "*")
    return names


def _imports_io(path: Path, module: str | None = None) -> list[str]:
    return sorted(n for n in _imports(path, module) if n == "companion.io" or n.startswith("companion.io."))


def _top(names: set[str]) -> set[str]:
    return {n.split(".")[0] for n in names}


def _py_files(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


#: The one import of the companion in the SITL: the rules of the road's pure geometry, for its give-way vessels.
SITL_FROM_COMPANION = {"sitl/vessels.py": "companion.planning.colregs"}


def test_sitl_does_not_import_companion() -> None:
    offenders = {}
    for p in _py_files("sitl"):
        rel = p.relative_to(ROOT).as_posix()
        names = {n for n in _imports(p) if n.split(".")[0] == "companion"}
        allowed = SITL_FROM_COMPANION.get(rel)
        extra = sorted(n for n in names if allowed is None or not (n == allowed or n.startswith(allowed + ".")))
        if extra:
            offenders[rel] = extra
    assert offenders == {}
    # ... and that module brings nothing more of the companion with it than its parameter declarations
    colregs = ROOT / "companion" / "planning" / "colregs.py"
    assert {n for n in _imports(colregs) if n.split(".")[0] == "companion"} <= {
        "companion.param_schema", "companion.param_schema.ParamSet", "companion.param_schema.param",
        "companion.types", "companion.types.frozen_constructor"}


@pytest.mark.parametrize("core", CORES)
def test_pure_cores_import_no_io_and_no_clock(core: str) -> None:
    files = list((ROOT / "companion" / core).rglob("*.py"))
    assert files, f"companion/{core} has no modules"
    offenders = {str(p.relative_to(ROOT)): sorted(_top(_imports(p)) & FORBIDDEN_IN_CORES) for p in files}
    assert {k: v for k, v in offenders.items() if v} == {}


@pytest.mark.parametrize("where", CORES + PURE_MODULES)
def test_the_pure_side_imports_nothing_of_io(where: str) -> None:
    target = ROOT / "companion" / where if where in CORES else ROOT / where
    files = sorted(target.rglob("*.py")) if target.is_dir() else [target]
    assert files and all(f.exists() for f in files), where
    offenders = {p.relative_to(ROOT).as_posix(): _imports_io(p) for p in files}
    assert {k: v for k, v in offenders.items() if v} == {}


def test_relative_imports_are_resolved(tmp_path: Path) -> None:
    """The check sees through relative imports: ``from ..io import params`` in a core is caught."""
    probe = tmp_path / "probe.py"
    probe.write_text("from ..io import params\nfrom ..io.params import load_params\nfrom . import zones\nimport numpy\n",
                     encoding="utf-8")
    assert _imports_io(probe, "companion.planning.probe") == ["companion.io", "companion.io.params",
                                                               "companion.io.params.load_params"]
    assert {"companion.planning", "companion.planning.zones", "numpy"} <= _imports(probe, "companion.planning.probe")
    init = ROOT / "companion" / "io" / "__init__.py"
    assert _module_of(init) == "companion.io"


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
