"""The shipped sweep studies (``flexrobot sweep --study NAME``): grid, fixed settings, metrics.

A study may derive settings from a grid point with an *expand* function
(``"module:function"``, ``f(settings) -> dict``), e.g. the base step and the controller's
communication step from the sample period T and the actuator time constant tau. Study
write-ups: ``docs/studies.md``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping

from flexrobot.errors import FlexrobotError

__all__ = ["Study", "STUDIES", "get", "names", "base_step_for"]


@dataclasses.dataclass(frozen=True)
class Study:
    name: str
    scene: str
    grid: tuple[str, ...]
    fixed: Mapping[str, str] = dataclasses.field(default_factory=dict)
    metrics: tuple[str, ...] = ()
    expand: str | None = None
    description: str = ""


def base_step_for(T: float, tau: float, ratio: int = 10) -> float:
    """Largest base step that divides T and is <= tau / ratio (T itself for tau = 0)."""
    if tau <= 0:
        return T
    n = math.ceil(T / (tau / ratio) - 1e-9)
    return T / max(1, n)


STUDIES: dict[str, Study] = {}


def add(study: Study) -> Study:
    STUDIES[study.name] = study
    return study


def get(name: str) -> Study:
    if name not in STUDIES:
        raise FlexrobotError(f"unknown study {name!r}; shipped: {names()}")
    return STUDIES[name]


def names() -> list[str]:
    return sorted(STUDIES)
