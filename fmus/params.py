"""Parameter metadata for the laws' frozen dataclasses: one source for defaults, units and meaning.

A law declares each parameter once, in its dataclass::

    @dataclass(frozen=True)
    class TrackerParams:
        beta: float = param(20.0, "1/s", "beta of Eq. 29b")
        delta: tuple = param((20.0,) * 3, "1/s2", "delta_i of Eqs. 44-50")
        lengths: tuple = param((2.5, 10.0, 10.0, 2.0), "m", "link lengths", port=False)

and an FMU adapter derives its parameter ports from it with
:func:`flexrobot.fmi.ports_from_params` (and converts its parameter values back with
:func:`flexrobot.fmi.params_from_slave`). This module is a leaf: it imports nothing of
flexrobot, so the physics and the laws may use it without pulling in pythonfmu.

Metadata keys (all optional): ``unit`` (an FMI unit name, ``"1"`` for dimensionless),
``description``, ``type`` (``Real`` | ``Integer`` | ``Boolean`` | ``String``; default from the
default value), ``names`` (a tuple field exposed as named scalar ports, e.g.
``("xe_i", "ye_i", "thetae_i")``) and ``port`` (False: internal, never an FMU parameter).
"""

from __future__ import annotations

import dataclasses
from typing import Any

__all__ = ["param", "UNIT", "DESCRIPTION"]

UNIT = "unit"
DESCRIPTION = "description"


def param(default: Any, unit: str | None = None, description: str = "", *, names: tuple | None = None,
          type: str | None = None, port: bool = True) -> Any:
    """A dataclass field carrying its unit and description (see the module docstring).

    Parameters
    ----------
    default : scalar or tuple
        The default value (a tuple is stored as is; it is immutable).
    unit : str, optional
        FMI unit of the value (of every element for a tuple): ``m``, ``rad``, ``s``, ``1/s``,
        ``N.m``, ..., ``"1"`` for dimensionless; None for strings and integers without a unit.
    description : str
        Meaning, with the seed's equation number.
    names : tuple of str, optional
        Expose a tuple field as one scalar port per element under these names.
    type : str, optional
        FMI type; default from the default value (float: Real, int: Integer, bool: Boolean,
        str: String, tuple: Real vector).
    port : bool
        False for an internal parameter that no FMU exposes.

    Returns
    -------
    dataclasses.Field
    """
    meta = {UNIT: unit, DESCRIPTION: description, "names": names, "type": type, "port": port}
    return dataclasses.field(default=default, metadata=meta)
