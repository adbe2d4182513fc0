"""The 3D world's settings: the ``engine3d`` preset section (``world.engine=miniworld``,
docs/world3d.md). Its own module beside `vlmsearch.config`, which re-exports it."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

from vlmsearch.errors import ConfigError

__all__ = ["Engine3DConfig"]


def _int(value: Any, name: str, lo: int, hi: int) -> None:
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Integral)
        or not lo <= int(value) <= hi
    ):
        raise ConfigError(f"{name} must be an integer from {lo} to {hi}, got {value!r}")


def _real(value: Any, name: str, lo: float, hi: float) -> None:
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if not (ok and math.isfinite(value) and lo <= value <= hi):
        raise ConfigError(f"{name} must be a finite number in [{lo:g}, {hi:g}], got {value!r}")


@dataclass(frozen=True)
class Engine3DConfig:
    """The 3D world's settings (``world.engine=miniworld``, docs/world3d.md); read by no
    other engine. Ranges are checked here (one-line `ConfigError`), so ``--set`` fails
    before any world is built.

    cell_size_m:   metres per grid cell (0.25–5).
    views:         views of the panorama around the robot, 360°/views each (3–12).
    frame_width, frame_height: pixels of one view (16–1280).
    cam_height_m:  camera height above the floor (0.05–5 m, below `wall_height_m`).
    wall_height_m: the walls' height (0.5–10 m).
    max_range_m:   how far a view observes cells (metres from the eye to a cell's centre);
                   None: the reach of the sensor footprint, ``sensor.radius`` · √2 cells.
                   The observed cells are also clipped to that footprint (the planner's
                   sensor model), so a wider view needs a larger ``sensor.radius``.
    detector_*:    `world3d.detector.DetectorConfig`'s fields (its module doc has the model).
    """

    cell_size_m: float = 1.0
    views: int = 4
    frame_width: int = 160
    frame_height: int = 120
    cam_height_m: float = 0.6
    wall_height_m: float = 2.0
    max_range_m: float | None = None
    detector_min_share: float = 0.3
    detector_p_max: float = 0.95
    detector_half_distance_m: float = 6.0
    detector_steepness: float = 3.0
    detector_share_exponent: float = 1.0
    detector_false_alarm_rate: float = 0.1
    detector_box_noise: float = 0.05

    def __post_init__(self) -> None:
        _real(self.cell_size_m, "engine3d.cell_size_m", 0.25, 5.0)
        _int(self.views, "engine3d.views", 3, 12)
        _int(self.frame_width, "engine3d.frame_width", 16, 1280)
        _int(self.frame_height, "engine3d.frame_height", 16, 1280)
        _real(self.wall_height_m, "engine3d.wall_height_m", 0.5, 10.0)
        _real(self.cam_height_m, "engine3d.cam_height_m", 0.05, 5.0)
        if self.cam_height_m >= self.wall_height_m:
            raise ConfigError(
                f"engine3d.cam_height_m={self.cam_height_m:g} must be below "
                f"engine3d.wall_height_m={self.wall_height_m:g} (it would see over the walls)"
            )
        if self.max_range_m is not None:
            _real(self.max_range_m, "engine3d.max_range_m", 0.1, 1000.0)
        _real(self.detector_min_share, "engine3d.detector_min_share", 0.0, 1.0)
        _real(self.detector_p_max, "engine3d.detector_p_max", 0.0, 1.0)
        _real(self.detector_half_distance_m, "engine3d.detector_half_distance_m", 1e-3, 1e3)
        _real(self.detector_steepness, "engine3d.detector_steepness", 1e-3, 100.0)
        _real(self.detector_share_exponent, "engine3d.detector_share_exponent", 0.0, 100.0)
        _real(self.detector_false_alarm_rate, "engine3d.detector_false_alarm_rate", 0, 100)
        _real(self.detector_box_noise, "engine3d.detector_box_noise", 0.0, 1.0)

    def max_range(self, sensor_radius: int) -> float:
        """`max_range_m`, or the footprint's reach ``sensor_radius`` · √2 cells (metres)."""
        if self.max_range_m is not None:
            return float(self.max_range_m)
        return max(int(sensor_radius), 1) * math.sqrt(2.0) * self.cell_size_m + 1e-6
