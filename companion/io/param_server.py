"""The companion's parameters over the MAVLink parameter protocol, as component 191.

A ground station lists them (PARAM_REQUEST_LIST), reads one (PARAM_REQUEST_READ, by name
or index) and sets one (PARAM_SET).  A set is validated exactly like the file (types,
ranges, cross-checks); an accepted value is applied at once and saved to the parameter
file when there is one; a refused value is answered with the unchanged value and a
STATUSTEXT giving the reason, as ArduPilot does.
"""
from __future__ import annotations

import logging
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil

from companion.io.mavlink_codec import param_id_text
from companion.io.params import SCHEMA, THRUST_KEYS, CompanionParams, ParamsError, params_from_mapping

mavlink = mavutil.mavlink
logger = logging.getLogger(__name__)


def _entries() -> list[tuple[str, str, str, str]]:
    """(gcs_name, section, key, kind) in a stable order."""
    out = []
    for section, keys in SCHEMA.items():
        for key, spec in keys.items():
            if spec.gcs_name is not None:
                out.append((spec.gcs_name, section, key, spec.kind))
    return out


ENTRIES = _entries()
BY_NAME = {e[0]: e for e in ENTRIES}


def param_value(params: CompanionParams, section: str, key: str) -> float:
    stage = getattr(params, section)
    if section == "thrust":
        part, attr = THRUST_KEYS[key]
        return float(getattr(getattr(stage, part) if part else stage, attr))
    return float(getattr(stage, key))


def from_float32(value: float) -> float:
    """The decimal a ground station meant: the shortest one that rounds to the same float32.

    PARAM_SET carries a float32, so 0.7 arrives as 0.699999988079071; without this the
    params file would keep that, and a later read would show it.
    """
    if not math.isfinite(value):
        return value
    f32 = np.float32(value)
    if not np.isfinite(f32):
        return value
    return float(np.format_float_positional(f32, unique=True, trim="-"))


def apply_set(params: CompanionParams, name: str, value: float) -> CompanionParams:
    """Validate one ground-station set and return the new parameters (ParamsError if refused)."""
    entry = BY_NAME.get(name)
    if entry is None:
        raise ParamsError("<ground station>", None, f"unknown parameter {name}")
    _, section, key, kind = entry
    value = from_float32(value)
    if not math.isfinite(value):
        raise ParamsError("<ground station>", None, f"{name} must be finite, got {value}")
    if kind == "int" and value != int(value):
        raise ParamsError("<ground station>", None, f"{name} must be an integer, got {value}")
    typed: Any = bool(value != 0.0) if kind == "bool" else (int(value) if kind == "int" else float(value))
    return params_from_mapping({section: {key: typed}}, "<ground station>", "", base=params)


def save_to_file(path: Path, section: str, key: str, value: Any) -> None:
    """Rewrite one ``key = value`` line of the TOML file in place, keeping its comment."""
    text = path.read_text(encoding="utf-8")
    lines = text.splitlines(keepends=True)
    current = ""
    literal = ("true" if value else "false") if isinstance(value, bool) else repr(float(value))
    header = re.compile(r"^\s*\[\s*([A-Za-z0-9_.\-]+)\s*\]")
    for i, line in enumerate(lines):
        m = header.match(line)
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
        m = header.match(line)
        if m and m.group(1) == section:
            lines.insert(i + 1, f"{key} = {literal}\n")
            path.write_text("".join(lines), encoding="utf-8")
            return
    path.write_text(text + ("" if text.endswith("\n") or not text else "\n") + f"\n[{section}]\n{key} = {literal}\n", encoding="utf-8")


class ParamServer:
    """Answers the parameter protocol for the companion component.

    Parameters
    ----------
    link : FcLink
    get_params, set_params : callables
        Read and replace the live parameters (the runtime applies them at once).
    path : Path, optional
        The parameter file accepted sets are saved to.
    """

    def __init__(self, link: Any, get_params: Callable[[], CompanionParams], set_params: Callable[[CompanionParams], None],
                 path: Path | None = None) -> None:
        self.link, self.get_params, self.set_params, self.path = link, get_params, set_params, path

    def _for_us(self, msg: Any) -> bool:
        own = self.link.master.mav.srcSystem
        return msg.target_system in (0, own) and msg.target_component in (0, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)

    def _send_value(self, index: int) -> None:
        name, section, key, _ = ENTRIES[index]
        value = param_value(self.get_params(), section, key)
        self.link.send(self.link.master.mav.param_value_encode(
            name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32, len(ENTRIES), index))

    def handle(self, msg: Any) -> bool:
        """Handle a parameter message if it is for the companion; True when handled."""
        kind = msg.get_type()
        if kind not in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET") or not self._for_us(msg):
            return False
        if kind == "PARAM_REQUEST_LIST":
            for i in range(len(ENTRIES)):
                self._send_value(i)
            return True
        name = param_id_text(msg.param_id)
        if kind == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                if msg.param_index < len(ENTRIES):
                    self._send_value(msg.param_index)
            elif name in BY_NAME:
                self._send_value(ENTRIES.index(BY_NAME[name]))
            return True
        if name not in BY_NAME:
            return True  # not ours: ArduPilot stays silent on unknown names
        try:
            new = apply_set(self.get_params(), name, float(msg.param_value))
        except ParamsError as exc:
            logger.warning("parameter set refused: %s", exc.reason)
            self.link.statustext(f"{name} refused: {exc.reason}"[:50], mavlink.MAV_SEVERITY_WARNING)
        else:
            self.set_params(new)
            _, section, key, kind_ = BY_NAME[name]
            logger.info("parameter %s set to %g", name, from_float32(float(msg.param_value)))
            if self.path is not None:
                try:
                    value = param_value(new, section, key)
                    save_to_file(self.path, section, key, bool(value) if kind_ == "bool" else value)
                except OSError as exc:
                    logger.warning("could not save %s to %s: %s", name, self.path, exc)
        self._send_value(ENTRIES.index(BY_NAME[name]))
        return True

