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


@dataclass(frozen=True, slots=True)
class FailsafeParams:
    """When sensors or the link count as lost (seconds of flight-controller time)."""

    lidar_timeout_s: float = 0.5
    gps_timeout_s: float = 2.0
    fc_heartbeat_timeout_s: float = 3.0
    use_lidar: bool = True

    def __post_init__(self) -> None:
        for name in ("lidar_timeout_s", "gps_timeout_s", "fc_heartbeat_timeout_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be > 0, got {value}")


@dataclass(frozen=True, slots=True)
class EstimationParams:
    """Which position estimate the controller uses: the Kalman filter, the paper's LPF, or raw fixes."""

    position_source: str = "kf"

    def __post_init__(self) -> None:
        if self.position_source not in ("kf", "lpf", "raw"):
            raise ValueError(f"position_source must be 'kf', 'lpf' or 'raw', got {self.position_source!r}")
