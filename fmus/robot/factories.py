"""Model factories of the planar robot: the core RobotModel of an FMU variant's build constants (no pythonfmu)."""

from __future__ import annotations

import numpy as np

__all__ = ["model_for", "model_for_docking"]


def model_for(preset_name: str, modes: int, family: str, kernel: str | None = None):
    """The core model of a plant variant (imports the physics lazily); ``kernel``: compiled,
    numpy or None (the compiled kernel when it loads, :mod:`flexrobot.kernel`)."""
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot.presets import preset

    return RobotModel(preset(preset_name, modes=int(modes), family=family), kernel=kernel)


def model_for_docking(modes: int = 5, family: str = "interleaved", **overrides):
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot.presets import preset

    return RobotModel(preset("chen1993", modes=modes, family=family, **overrides))
