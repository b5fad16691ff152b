"""Structural scene variants as deltas on a base :class:`~flexrobot.runner.sspwriter.Scene`.

The shipped variants (``ssp/maneuver/actuators.ssd``, ``actuators-nodelay.ssd``,
``tiny-payload.ssd``, ``ssp/docking-case2/actuators*.ssd``) are built by the scenario generators
(``flexrobot.studies.maneuver.scenes``, ``flexrobot.studies.docking.scenes``) from their base
scene with these functions and written by ``python -m flexrobot.studies.scenes``; so a variant
follows its scene (same components, parameters and metrics hook; only the delta differs).

:func:`with_actuator`, for a plant ``plant`` and an actuator FMU with ``channels`` channels:

- every connection ``X.c -> plant.p`` (p a plant input, channel i in the plant's input order)
  becomes ``X.c -> actuator.u[i]`` and ``actuator.y[i] -> plant.p``;
- a component ``actuator`` is added (parameters given), stepped right before the plant;
- the base step becomes ``base_step`` (at most tau/10 for the smallest tau of the studies);
  the components that keep their sampling period get ``flexrobot:Decimation factor = period /
  base_step``, derived from the period they bind (``Comp.period``); others (signal generators)
  are re-parameterized to the base step.

Why the generators run at the base step: in this runner (libcosim semantics) a decimated
component publishes when its step *ends*. A decimated reference generator would therefore
reach a decimated controller one sample late. The controllers themselves are decimated, so
their commands reach the actuator one controller sample later than in the undecimated scene:
the variant at tau = 0 is the reference the actuator lag is compared with (docs/studies.md).
The ``-nodelay`` variants (``publish="start"``) remove that computational delay.
"""

from __future__ import annotations

from typing import Mapping, Sequence

from flexrobot.runner.sspwriter import Comp, Scene

#: base step of the actuators variants: tau/10 for the smallest nonzero tau of the studies
#: (10 ms); the studies change it with T (``flexrobot.studies.sweeps.base_step_T``)
BASE_STEP = {"maneuver": 0.001, "docking-case2": 0.001}
#: the actuator lag of the shipped variants, s
DEFAULT_TAU = 0.02


def _rebind(comp: Comp, name: str, value) -> None:
    """Bind ``comp.name = value``, moved to the end of the component's parameter list."""
    comp.params.pop(name, None)
    comp.params[name] = value


def with_actuator(base: Scene, *, plant: str, actuator_fmu: str, channels: int, base_step: float,
                  decimated: Sequence[str], at_base_step: Sequence[str], actuator_params: Mapping,
                  description: str, metrics_function: str | None = None, publish: str = "end",
                  suffix: str = "actuators") -> Scene:
    """The scene ``base`` with an actuator block between the commands and the plant.

    Parameters
    ----------
    base : Scene
        Not modified.
    plant : str
        The plant component; all its inputs go through the actuator, in its input order.
    actuator_fmu : str
        FMU name (``resources/<actuator_fmu>.fmu``).
    channels : int
        The actuator FMU's channel count; must equal the plant's number of inputs.
    base_step : float
        The variant's base step, s.
    decimated : sequence of str
        Components that keep the sampling period they bind; they get ``flexrobot:Decimation
        factor = period / base_step`` (derived by the writer).
    at_base_step : sequence of str
        Components re-parameterized to run at the base step (their period := ``base_step``).
    actuator_params : mapping
        The actuator's parameters (name -> value), in order.
    description : str
    metrics_function : str, optional
        ``flexrobot.studies.sweeps.<metrics_function>`` replaces the scene's metrics hook
        (the scene's metrics plus actuator effort and a stable flag); other attributes stay.
    publish : {"end", "start"}
        ``flexrobot:Decimation publish=`` of the decimated components: ``"end"`` (the runner's
        default, nothing written) or ``"start"`` (they publish right after their step starts:
        no computational delay, see ``docs/ssp-dialect.md``).
    suffix : str
        The variant's name is ``<base.name>-<suffix>``.

    Returns
    -------
    Scene

    Raises
    ------
    ValueError
        The channel count differs from the plant's inputs; ``publish`` is unknown; a named
        component is absent or has no period parameter.
    """
    if publish not in ("end", "start"):
        raise ValueError(f"publish = {publish!r}: expected 'end' or 'start'")
    s = base.copy()
    pl = s.component(plant)
    plant_inputs = list(pl.inputs)
    if len(plant_inputs) != channels:
        raise ValueError(f"scene {base.name!r}: plant has {len(plant_inputs)} inputs, the actuator FMU "
                         f"{channels} channels")
    act = Comp("actuator", f"resources/{actuator_fmu}.fmu",
               inputs={f"u[{i}]": "Real" for i in range(1, channels + 1)},
               outputs={f"y[{i}]": "Real" for i in range(1, channels + 1)}, params=dict(actuator_params))
    s.components.insert(s.components.index(pl), act)
    conns = []
    for con in s.connections:
        se, sc, ee, ec = con[:4]
        if ee == plant and ec in plant_inputs:
            i = plant_inputs.index(ec) + 1
            conns += [(se, sc, "actuator", f"u[{i}]", *con[4:]), ("actuator", f"y[{i}]", plant, ec)]
        else:
            conns.append(con)
    s.connections = conns
    if s.order:
        order = [c for c in s.order if c != "actuator"]
        order.insert(order.index(plant), "actuator")
        s.order = order
    s.base_step = float(base_step)
    for name in decimated:
        c = s.component(name)
        if c.period is None:
            raise ValueError(f"scene {base.name!r}: component {name!r} has no period parameter to decimate")
        _rebind(c, c.period, c.params[c.period])
        c.rate = "decimation"
        c.publish = None if publish == "end" else publish
    for name in at_base_step:
        c = s.component(name)
        if c.period is None:
            raise ValueError(f"scene {base.name!r}: component {name!r} has no period parameter")
        _rebind(c, c.period, float(base_step))
    if metrics_function and s.metrics:
        s.metrics = {**s.metrics, "module": "flexrobot.studies.sweeps", "function": metrics_function}
    s.description = description
    s.name = f"{base.name}-{suffix}"
    return s


def with_fmus(base: Scene, *, fmus: Mapping[str, str], suffix: str, description: str) -> Scene:
    """The scene ``base`` with other FMUs behind some components (same connectors,
    parameters, order and metrics hook).

    Parameters
    ----------
    base : Scene
        Not modified.
    fmus : mapping
        Component name -> new FMU name (``resources/<fmu>.fmu``).
    suffix : str
        The variant's name is ``<base.name>-<suffix>``.
    description : str

    Returns
    -------
    Scene
    """
    s = base.copy()
    for name, fmu in fmus.items():
        s.component(name).source = f"resources/{fmu}.fmu"
    s.description = description
    s.name = f"{base.name}-{suffix}"
    return s
