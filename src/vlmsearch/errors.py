"""Typed user-facing errors.

Every mistake a user can make (bad description, impossible scenario, bad
configuration, malformed VLM answer) raises a subclass of `VlmsearchError`. The
CLI turns these into one line on stderr and exit code 2.
"""

from __future__ import annotations

__all__ = [
    "CalibrationError",
    "ConfigError",
    "DescriptionError",
    "Engine3DError",
    "MapError",
    "ScenarioError",
    "VlmsearchError",
]


class VlmsearchError(Exception):
    """Base class of every error vlmsearch raises for a user mistake."""


class ConfigError(VlmsearchError, ValueError):
    """A configuration value is out of range or inconsistent."""


class DescriptionError(VlmsearchError, ValueError):
    """A target description has unknown or contradictory words."""


class ScenarioError(VlmsearchError, ValueError):
    """A scenario request cannot be satisfied (too many candidates, no distractor possible)."""


class CalibrationError(VlmsearchError, ValueError):
    """A calibration file is missing, corrupt, or made for another vocabulary/interface."""


class MapError(ConfigError):
    """A floor-plan map is missing, malformed, too large, or cannot hold the task."""


class Engine3DError(ConfigError):
    """The 3D world's engine cannot start: the ``3d`` extra or a system library is missing
    (`world3d.headless` names the package to install)."""
