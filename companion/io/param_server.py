"""The companion's parameters over the MAVLink parameter protocol, as component 191.

A ground station lists them (PARAM_REQUEST_LIST), reads one (PARAM_REQUEST_READ, by name
or index) and sets one (PARAM_SET).  A set is validated exactly like the file (types,
ranges, cross-checks); an accepted value is applied at once and saved to the parameter
file when there is one; a refused value is answered with the unchanged value and a
STATUSTEXT giving the reason, as ArduPilot does.

Who may set them: any system by default; with ``companion run --gcs-sysid N`` (or
``fc``: the flight controller's ``MAV_GCS_SYSID``) only system N.  A PARAM_SET from
another system is ignored, with no reply (a log line once per system); reads stay open.
Over a signed link (``--signing-key``) pymavlink has already refused what is unsigned,
badly signed or replayed (an old timestamp), so neither reaches this server.
"""
from __future__ import annotations

import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil

from companion.io.mavlink_codec import param_id_text
from companion.io.params import save_to_file
from companion.param_schema import ParamError
from companion.params import (
    GCS_BY_NAME,
    GCS_ENTRIES,
    CompanionParams,
    Entry,
    with_changes,
)

mavlink = mavutil.mavlink
logger = logging.getLogger(__name__)

#: The parameters a ground station lists, in index order (derived from the declarations).
ENTRIES: tuple[Entry, ...] = GCS_ENTRIES
INDEX: dict[str, int] = {e.gcs: i for i, e in enumerate(ENTRIES)}  # type: ignore[misc]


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
    """Validate one ground-station set and return the new parameters (ParamError naming ``name`` if refused)."""
    entry = GCS_BY_NAME.get(name)
    if entry is None:
        raise ParamError("unknown parameter", name)
    value = from_float32(value)
    kind = entry.spec.kind
    if not math.isfinite(value):
        raise ParamError(f"must be finite, got {value}", name)
    typed: Any = float(value)
    if kind == "bool":
        typed = value != 0.0
    elif kind == "int":
        if value != int(value):
            raise ParamError(f"must be an integer, got {value}", name)
        typed = int(value)
    try:
        return with_changes(params, {entry.section: {entry.key: typed}})
    except ParamError as exc:
        raise exc.at(name=name) from None


class ParamServer:
    """Answers the parameter protocol for the companion component.

    Parameters
    ----------
    link : FcLink
    get_params, set_params : callables
        Read and replace the live parameters (the runtime applies them at once).
    path : Path, optional
        The parameter file accepted sets are saved to.
    set_from : callable, optional
        ``set_from()`` is the only system id whose PARAM_SET is taken, or None for any.

    Attributes
    ----------
    ignored_sets : int
        PARAM_SETs ignored because they came from another system.
    """

    def __init__(self, link: Any, get_params: Callable[[], CompanionParams], set_params: Callable[[CompanionParams], None],
                 path: Path | None = None, set_from: Callable[[], int | None] | None = None) -> None:
        self.link, self.get_params, self.set_params, self.path = link, get_params, set_params, path
        self.set_from = set_from
        self.ignored_sets = 0
        self._ignored_from: set[int] = set()

    def _for_us(self, msg: Any) -> bool:
        own = self.link.master.mav.srcSystem
        return msg.target_system in (0, own) and msg.target_component in (0, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)

    def _send_value(self, index: int) -> None:
        entry = ENTRIES[index]
        value = float(entry.value(self.get_params()))
        self.link.send(self.link.master.mav.param_value_encode(
            entry.gcs.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32, len(ENTRIES), index))  # type: ignore[union-attr]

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
            elif name in INDEX:
                self._send_value(INDEX[name])
            return True
        if name not in INDEX:
            return True  # not ours: ArduPilot stays silent on unknown names
        allowed = self.set_from() if self.set_from is not None else None
        sender = msg.get_srcSystem()
        if allowed is not None and sender != allowed:
            self.ignored_sets += 1
            if sender not in self._ignored_from:
                self._ignored_from.add(sender)
                logger.warning("PARAM_SET %s from system %d ignored: parameters are set only from system %d",
                               name, sender, allowed)
            return True
        try:
            new = apply_set(self.get_params(), name, float(msg.param_value))
        except ParamError as exc:
            logger.warning("parameter set refused: %s", exc)
            self.link.statustext(f"{name} refused: {exc.reason}"[:50], mavlink.MAV_SEVERITY_WARNING)
        else:
            self.set_params(new)
            entry = GCS_BY_NAME[name]
            logger.info("parameter %s set to %g", name, from_float32(float(msg.param_value)))
            if self.path is not None:
                try:
                    save_to_file(self.path, entry.section, entry.key, entry.value(new))
                except OSError as exc:
                    logger.warning("could not save %s to %s: %s", name, self.path, exc)
        self._send_value(INDEX[name])
        return True

