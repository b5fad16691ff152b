"""Model factories of the planar robot: the core RobotModel of an FMU variant's build constants (no pythonfmu)."""

from __future__ import annotations

import numpy as np

__all__ = ["model_for", "model_for_docking"]


def model_for(preset_name: str, modes: int, family: str, kernel: str | None = None, stiffening: str = "none"):
    """The core model of a plant variant (imports the physics lazily); ``kernel``: compiled,
    numpy or None (the compiled kernel when it loads, :mod:`flexrobot.kernel`).

    Parameters
    ----------
    preset_name : str
        The robot preset (``lim1992``, ``chen1993`` or a derived preset).
    modes : int
        Shape functions per arm (both arms).
    family : str
        Shape-function family (``clamped-free``, ``quasi-comparison``, ``interleaved``...).
    kernel : {"compiled", "numpy"}, optional
        The dynamics kernel (:func:`flexrobot.kernel.select`; a stiffened model always runs
        on numpy).
    stiffening : {"none", "foreshortening"}
        Geometric stiffening of the arms (:mod:`flexrobot.robot.stiffening`); ``"none"`` is
        the paper's model.

    Returns
    -------
    flexrobot.robot.model.RobotModel

    Raises
    ------
    InvalidParameter
        An unknown preset, family or stiffening option, or an invalid kernel choice.
    """
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot.presets import preset

    return RobotModel(preset(preset_name, modes=int(modes), family=family), kernel=kernel, stiffening=stiffening)


def model_for_docking(modes: int = 5, family: str = "interleaved", **overrides):
    """The planar model of the docking robot (preset ``chen1993``, paper 2).

    Parameters
    ----------
    modes : int
        Shape functions per arm (default 5).
    family : str
        Shape-function family (default ``"interleaved"``).
    **overrides
        :class:`~flexrobot.robot.params.RobotParams` fields to override (SI units).

    Returns
    -------
    flexrobot.robot.model.RobotModel
        With the default kernel choice (:func:`flexrobot.kernel.select`).

    Raises
    ------
    InvalidParameter
        An override that is not a ``RobotParams`` field, or an invalid value.
    """
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot.presets import preset

    return RobotModel(preset("chen1993", modes=modes, family=family, **overrides))
