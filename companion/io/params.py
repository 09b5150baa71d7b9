"""Reading the companion's parameter file (``params/boat.toml``) and writing one.

The keys, their types and ranges are declared on the stages' dataclasses and gathered in
:data:`companion.params.SCHEMA`; this module only reads TOML and says where in the file a
refused value stands.  Loading is all or nothing: unknown sections or keys, wrong types,
out-of-range values and inconsistent groups raise :class:`ParamError` with the file, the
line, the key and the reason, and no value is applied.  Keys left out take their defaults.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

from companion.param_schema import ParamError
from companion.params import SCHEMA, CompanionParams, with_changes

_HEADER = re.compile(r"^\s*\[\s*([A-Za-z0-9_.\-]+)\s*\]")
_ASSIGNMENT = re.compile(r"^\s*([A-Za-z0-9_\-]+)\s*=")


def _locate(text: str) -> dict[tuple[str, str | None], int]:
    """Line numbers of section headers (key None) and of ``key =`` lines, 1-based."""
    where: dict[tuple[str, str | None], int] = {}
    section = ""
    for number, line in enumerate(text.splitlines(), start=1):
        m = _HEADER.match(line)
        if m:
            section = m.group(1)
            where.setdefault((section, None), number)
            continue
        m = _ASSIGNMENT.match(line)
        if m:
            where.setdefault((section, m.group(1)), number)
    return where


def _line_of(name: str | None, lines: dict[tuple[str, str | None], int]) -> int | None:
    """The line of ``section.key`` (or of its section's header), or of ``section``."""
    if not name:
        return None
    section, _, key = name.partition(".")
    return lines.get((section, key or None), lines.get((section, None)))


def params_from_mapping(data: Any, path: str | None = None, text: str = "",
                        base: CompanionParams | None = None) -> CompanionParams:
    """Validate a parsed mapping of sections and build :class:`CompanionParams` from it.

    ``path`` and ``text`` (the file's text, for line numbers) place a refusal in the file.
    """
    base = base if base is not None else CompanionParams()
    if not isinstance(data, dict):
        raise ParamError("the file must be a table of sections", None, path)
    try:
        return with_changes(base, data)
    except ParamError as exc:
        raise exc.at(file=path, line=_line_of(exc.name, _locate(text))) from None


def load_params(path: str | Path | None = None) -> CompanionParams:
    """Load and validate a parameter file (default: the shipped ``params/boat.toml``)."""
    if path is None:
        from params import DEFAULT_PARAMS_PATH

        path = DEFAULT_PARAMS_PATH
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ParamError("no such file", None, str(p)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParamError(f"cannot read: {exc}", None, str(p)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise ParamError(f"not valid TOML: {exc}", None, str(p), int(m.group(1)) if m else None) from None
    return params_from_mapping(data, str(p), text)


def toml_literal(value: Any) -> str:
    """A value as TOML writes it (``true``, ``0.7``, ``3``, ``"ahead"``, ``[1.0, 2.0]``, ``[[170.0, 190.0]]``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(toml_literal(v) for v in value) + "]"
    raise TypeError(f"no TOML literal for {value!r}")


def dump_params(params: CompanionParams) -> str:
    """Every key of ``params`` as a TOML file that :func:`load_params` reads back equal."""
    out: list[str] = []
    for section, keys in SCHEMA.items():
        out.append(f"[{section}]")
        out.extend(f"{key} = {toml_literal(entry.value(params))}" for key, entry in keys.items())
        out.append("")
    return "\n".join(out)


def save_to_file(path: Path, section: str, key: str, value: Any) -> None:
    """Rewrite one ``key = value`` line of the TOML file in place, keeping its comment."""
    text = path.read_text(encoding="utf-8")
    lines = text.splitlines(keepends=True)
    current = ""
    literal = toml_literal(value)
    for i, line in enumerate(lines):
        m = _HEADER.match(line)
        if m:
            current = m.group(1)
            continue
        m = re.match(rf"^(\s*{re.escape(key)}\s*=\s*)([^#\n]*?)(\s*(#.*)?)(\n?)$", line)
        if current == section and m:
            lines[i] = f"{m.group(1)}{literal}{m.group(3)}{m.group(5)}"
            path.write_text("".join(lines), encoding="utf-8")
            return
    # Not in the file: add it under its section (or a new one).
    for i, line in enumerate(lines):
        m = _HEADER.match(line)
        if m and m.group(1) == section:
            lines.insert(i + 1, f"{key} = {literal}\n")
            path.write_text("".join(lines), encoding="utf-8")
            return
    path.write_text(text + ("" if text.endswith("\n") or not text else "\n") + f"\n[{section}]\n{key} = {literal}\n",
                    encoding="utf-8")


def _plain(value: Any) -> Any:
    return [_plain(v) for v in value] if isinstance(value, (tuple, list)) else value


def params_to_mapping(params: CompanionParams) -> dict[str, dict[str, Any]]:
    """Every declared key of ``params`` as a mapping of sections, as a params file holds it.

    The inverse of :func:`params_from_mapping` (tuples become lists): the replay log keeps
    the parameters a run used this way, and ``params_from_mapping`` rebuilds them.
    """
    return {section: {key: _plain(entry.value(params)) for key, entry in keys.items()} for section, keys in SCHEMA.items()}


__all__ = ["dump_params", "load_params", "params_from_mapping", "params_to_mapping", "save_to_file", "toml_literal"]
