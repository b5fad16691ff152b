"""Vibration-control FMU of the ``docking-3d`` scene: paper 2's compensation (Eq. 64) plus
per-sample DARE LQR (Eqs. 56-62, 67-69), in the plane and out of it.

Thin adapter over :class:`flexrobot.controllers.docking3d.vibration.Vibration3D`:

- in the plane, the planar :class:`flexrobot.controllers.docking.vibration.VibrationController`
  unchanged, fed with the in-plane part of the 3-D state and command
  (:func:`~flexrobot.controllers.docking3d.vibration.planar_projection`,
  :func:`~flexrobot.controllers.docking3d.vibration.planar_command`); its τ1, τ2 drive the bending
  moments about z (``piezo<j>_z``). Exact in the planar special case;
- out of the plane (``out_of_plane = lqr``, default), the same scheme on the u_z coordinates
  in the 3-D chain's coordinates (:class:`~flexrobot.controllers.docking3d.vibration.OutOfPlaneVibration`),
  through the moments about y (``piezo<j>_y``); ``out_of_plane = none`` leaves them zero.

Build-time constants: the 3-D plant's (as :mod:`.tracker3d_fmu`); the planar design model is
chen1993 with the plant's ``modes`` and ``family``.

Ports
-----
Inputs: ``q[1..nq]``, ``v[1..nv]``, ``vdot[1..nv]`` (plant), ``ur[1..nr]`` (tracker),
``M2``, ``M3`` (the elbow and wrist z torques ``T3_z``, ``T4_z`` from the tracker, N m).
Outputs: ``piezo<j>_y``, ``piezo<j>_z`` (N m, to the plant), ``tau_er[1..2m]``,
``tau_ee[1..2m]`` (N m), ``elastic_energy_inplane`` (J, of the projected planar state),
``riccati_iterations``, ``t_sample``.
Parameters (derived from :class:`~flexrobot.controllers.docking.vibration.VibrationParams`, as in
the planar adapter): ``period_s`` (the old name ``T`` stays declared, deprecated), ``compensation``
(modified | naive | none), ``model``, ``riccati``, ``riccati_tol``, ``warm_start``,
``q_weights[1..4]``, ``r_weight``, ``energy_bound_J``, ``out_of_plane`` (lqr | none),
``oop_riccati_tol`` (the out-of-plane law's Newton step tolerance, default 1e-10), ``model_signature``
(the 3-D plant's).

Failures: in-plane elastic energy above ``energy_bound_J`` or a non-finite state -> fmi2Discard
with a timed message; signature mismatch -> error at initialization.
"""

from __future__ import annotations

import numpy as np

from flexrobot.errors import IntegrationFailed
from flexrobot.fmi import (PERIOD_NAME, FlexrobotSlave, Port, params_from_slave, period_port, ports_from_names,
                           ports_from_params, rate_units, signature_port)
from flexrobot.controllers.docking.vibration import VibrationParams
from flexrobot.controllers.docking.vibration_fmu import energy_bound_port
from flexrobot.robot.factories import model_for_docking
from flexrobot.robot3d.factories import docking3d_models_for

__all__ = ["Docking3dVibrationFmu"]


def _models(c):
    """(the 3-D plant's chain model, the planar design model with the plant's modes and family)."""
    m, _, _ = docking3d_models_for(c)
    return m, model_for_docking(modes=int(c["modes"]), family=c["family"])


class Docking3dVibrationFmu(FlexrobotSlave):
    """Planar vibration control acting on the in-plane part of the 3-D docking robot (flexrobot)."""

    PERIOD_PORT = PERIOD_NAME
    NEEDS_CONNECTED_INPUTS = True
    RENAMED = {"T": PERIOD_NAME}

    @classmethod
    def resolve_constants(cls, constants):
        c = dict(constants)
        m, pm = _models(c)
        npz = len(m.chain.piezos)
        i0 = m.input_names.index("piezo1_y")
        c["model"] = {"nq": int(m.nq), "nv": int(m.nv), "nr": int(i0), "ne": int(pm.nA + pm.nB),
                      "signature": str(m.signature), "piezo_names": list(m.input_names[i0:i0 + 2 * npz]),
                      "piezo_descriptions": list(m.input_descriptions[i0:i0 + 2 * npz]),
                      "piezo_units": list(m.input_units[i0:i0 + 2 * npz]),
                      "coord_units": list(m.coord_units), "velocity_units": list(m.velocity_units)}
        return c

    def ports(self):
        md = self.constants.get("model") or {"nq": 0, "nv": 0, "nr": 0, "ne": 0, "signature": "",
                                             "piezo_names": [], "piezo_descriptions": [], "piezo_units": [],
                                             "coord_units": [], "velocity_units": []}
        nq, nv, nr, ne = md["nq"], md["nv"], md["nr"], md["ne"]
        outs = ports_from_names(md["piezo_names"], "output", md["piezo_descriptions"], units=md["piezo_units"])
        qu, vu = md["coord_units"], md["velocity_units"]
        self._out_ports = [p.name for p in outs]
        return (
            Port("q", "input", size=nq, description="3-D plant coordinates at t_k", unit=qu),
            Port("v", "input", size=nv, description="3-D plant quasi-velocities at t_k", unit=vu),
            Port("vdot", "input", size=nv, description="3-D plant published v' at t_k (naive compensation)",
                 unit=rate_units(vu, 1)),
            Port("ur", "input", size=nr, description="3-D tracker's rigid command u_r (v-space)",
                 unit=rate_units(vu[:nr], 1)),
            Port("M2", "input", description="elbow z torque T3_z from the tracker [N m] (planar M2)", unit="N.m"),
            Port("M3", "input", description="wrist z torque T4_z from the tracker [N m] (planar M3)", unit="N.m"),
            *outs,
            Port("tau_er", "output", size=ne, description="disturbance-rejection part of the in-plane tau [N m]",
                 unit="N.m"),
            Port("tau_ee", "output", size=ne, description="LQR part of the in-plane tau [N m]", unit="N.m"),
            Port("elastic_energy_inplane", "output", description="elastic energy of the projected planar state [J]",
                 unit="J"),
            Port("riccati_iterations", "output", type="Integer", description="Newton steps at this sample (0: exact)"),
            Port("t_sample", "output", description="time of the sample, s", unit="s"),
            period_port(1e-3),
            *ports_from_params(VibrationParams),
            energy_bound_port("in-plane elastic energy"),
            Port("out_of_plane", "parameter", type="String", start="lqr",
                 description="out-of-plane bending: lqr (compensation + LQR through piezo_y) | none"),
            Port("oop_riccati_tol", "parameter", start=1e-10, unit="1",
                 description="out-of-plane law: relative Newton step at which the warm-started Riccati "
                             "iteration stops (1e-12: the law as it was; 1e-10 halves its cost, P within "
                             "3.2e-9 of the exact DARE on docking-3d)"),
            signature_port(md["signature"], "the 3-D plant's model signature (fixed; must match the plant's)"),
        )

    def _initialize(self):
        from flexrobot.controllers.docking3d.vibration import Vibration3D

        m, pm = _models(self.constants)
        vp = params_from_slave(VibrationParams, self)
        self._pm = pm
        _, _, r = docking3d_models_for(self.constants)
        self._vib = Vibration3D(m, pm, vp, self.period_s, r.nq, r.nv, self.out_of_plane,
                                oop_newton_tol=float(self.oop_riccati_tol))
        self.t_sample = float("nan")

    def _do_step(self, t, h):
        from flexrobot.controllers.docking3d.vibration import planar_projection
        from flexrobot.controllers.docking.vibration import elastic_energy

        qp, qdp, _ = planar_projection(self._vib.model, self.q, self.v)
        Ee = elastic_energy(self._pm, qp, qdp)
        self.elastic_energy_inplane = Ee
        if not Ee <= self.energy_bound_J:
            raise IntegrationFailed(f"in-plane elastic state diverged: elastic energy {Ee:.3e} J above the bound "
                                    f"{self.energy_bound_J:.3g} J", t)
        vc = self._vib.inplane.vc
        before = vc.stats["newton_iterations"]
        out = self._vib.step(t, self.q, self.v, self.vdot, self.ur, self.M2, self.M3)
        for name, val in zip(self._out_ports, out["piezo"]):
            setattr(self, name, float(val))
        self.tau_er[:], self.tau_ee[:] = out["tau_er"], out["tau_ee"]
        self.riccati_iterations = int(vc.stats["newton_iterations"] - before)
        self.t_sample = float(t)
        return True

    def _get_extra_state(self):
        return {"vib": self._vib.get_state()}

    def _set_extra_state(self, state):
        self._vib.set_state(state["vib"])
