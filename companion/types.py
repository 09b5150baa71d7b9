"""Value types passed between the companion's stages."""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class BoatDims:
    """Principal dimensions of the boat (Table 1, PASS Mk. I)."""

    length_m: float = 1.2
    width_m: float = 0.64
    height_m: float = 0.44
    draft_m: float = 0.08

    def __post_init__(self) -> None:
        for name in ("length_m", "width_m", "height_m", "draft_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
