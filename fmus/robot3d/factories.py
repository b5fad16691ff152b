"""Model factories of the 3-D chain: the core ChainModel and its default initial state for a set of FMU build constants (no pythonfmu)."""

from __future__ import annotations

import numpy as np

__all__ = ["DEFAULTS", "model3d_for", "PLANT3D_CONSTANTS", "CHAIN_KEYS", "docking3d_models", "docking3d_models_for"]


DEFAULTS = dict(theory="euler-bernoulli", torsion=0, hinges="spatial", attitude="quaternion", family=None)


def model3d_for(constants, kernel=None):
    """The core 3-D model and its default initial state for a set of build constants.

    Parameters
    ----------
    constants : Mapping
        Build constants of a 3-D plant FMU: ``preset``, ``modes`` and optionally ``theory``,
        ``torsion``, ``hinges``, ``attitude`` and ``family`` (defaults :data:`DEFAULTS`; a
        Timoshenko chain without a family gets ``legendre``).
    kernel : {None, "compiled", "numpy"}, optional
        The returned model's dynamics (:class:`~flexrobot.robot3d.model.ChainModel`'s
        ``kernel``; None: the environment decides).

    Returns
    -------
    (ChainModel, numpy.ndarray)
        The chain model and its initial state: the planar preset's initial configuration
        at rest.
    """
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot.presets import preset
    from flexrobot.robot3d.model import ChainModel
    from flexrobot.robot3d.presets import chain_from_planar, planar_state

    c = {**DEFAULTS, **constants}
    fam = c["family"]
    if fam is None and c["theory"] == "timoshenko":
        fam = "legendre"
    p = preset(c["preset"], modes=int(c["modes"]))
    ch = chain_from_planar(p, theory=c["theory"], torsion=int(c["torsion"]), hinges="planar",
                           attitude=c["attitude"])
    # the default state: the planar preset's initial configuration at rest (all hinge
    # rotations after the first about z are zero there)
    pm = RobotModel(p)
    qd = np.zeros(pm.n)
    x0_planar = planar_state(ChainModel(ch), p, pm.q0, qd)
    if fam is not None or c["hinges"] != "planar":
        from flexrobot.robot3d.presets import HINGE_SETS
        from flexrobot.robot3d.spec import FlexibleBody3D, Hinge3D
        import dataclasses
        bodies = tuple(dataclasses.replace(b, family=fam) if (fam and isinstance(b, FlexibleBody3D)) else b
                       for b in ch.bodies)
        axes = HINGE_SETS[c["hinges"]]
        hinges = tuple(Hinge3D(a, offset=h.offset) for a, h in zip(axes, ch.hinges))
        ch3 = dataclasses.replace(ch, bodies=bodies, hinges=hinges, name=f"{p.preset}-3d-{c['hinges']}")
        m_planar = ChainModel(ch)
        m = ChainModel(ch3, kernel=kernel)
        x0 = _remap(m_planar, m, x0_planar)
    else:
        m = ChainModel(ch, kernel=kernel)
        x0 = x0_planar
    return m, x0


def _remap(src, dst, x):
    """Carry a state between chains that differ only in hinge axes and bases: rigid part by the
    first rotation of each hinge (z), elastic coordinates only if the layouts agree (else 0)."""
    q = dst.q0.copy()
    q[:3 + dst.na] = x[:3 + src.na]
    for k in range(len(dst.hq)):
        q[dst.hq[k].start] = x[src.hq[k].start]
    for i in dst.eq:
        if dst.eq[i].stop - dst.eq[i].start == src.eq[i].stop - src.eq[i].start \
                and dst.chain.bodies[i].family == src.chain.bodies[i].family:
            q[dst.eq[i]] = x[src.eq[i]]
    return np.concatenate([q, np.zeros(dst.nv)])


#: build constants of the scene's plant (``plant3d_chen1993_n5_interleaved``)
PLANT3D_CONSTANTS = dict(preset="chen1993", modes=5, family="interleaved", theory="euler-bernoulli", torsion=0,
                         hinges="spatial", attitude="quaternion")


def docking3d_models(constants=None):
    """(plant ChainModel, its Eq. 72 initial state x0, rigid ChainModel of the tracker).

    Parameters
    ----------
    constants : Mapping, optional
        The plant's build constants (default :data:`PLANT3D_CONSTANTS`); the rigid model
        uses the same with ``modes = 0``.

    Returns
    -------
    (ChainModel, numpy.ndarray, ChainModel)
    """
    from flexrobot.robot3d.factories import model3d_for

    c = dict(PLANT3D_CONSTANTS if constants is None else constants)
    model, x0 = model3d_for(c)
    rigid, _ = model3d_for({**c, "modes": 0, "family": None})
    return model, x0, rigid


#: the build constants that define a 3-D chain
CHAIN_KEYS = ("preset", "modes", "family", "theory", "torsion", "hinges", "attitude")


def docking3d_models_for(constants):
    """:func:`docking3d_models` of an FMU's build constants (the chain keys :data:`CHAIN_KEYS`
    only; the others, e.g. the embedded port data, are ignored).

    Parameters
    ----------
    constants : Mapping
        The FMU's build constants.

    Returns
    -------
    tuple
        (plant ChainModel, its Eq. 72 initial state, rigid ChainModel of the tracker).
    """
    return docking3d_models({k: constants[k] for k in CHAIN_KEYS if k in constants})
