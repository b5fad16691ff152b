"""Vibration-control FMU (paper 2, Secs. 5-6): compensation Q_er (Eq. 55 or 64) plus a per-sample
DARE-based LQR (Eqs. 56-62 / 67-69), realized by the piezoelectric moments τ1, τ2.

Thin adapter over :class:`flexrobot.controllers.docking.vibration.VibrationController`. Build-time
constants: ``preset`` (chen1993), ``modes``, ``family`` (the plant's; the ``model_signature``
parameter must match the plant's). Sampled with period ``period_s`` (T; the old name ``T`` stays declared, deprecated); computes at t_k and holds.

Ports
-----
Inputs: ``q[1..N]``, ``qd[1..N]``, ``qdd[1..N]`` (plant outputs at t_k; qdd is used by the
naive compensation only), ``ur[1..6]`` (tracker), ``M2``, ``M3`` (tracker's hinge torques, N m),
``Fx``, ``Fy``, ``M0``, ``M1`` (the tracker's other commands).

The cascade tracker -> vibration -> plant (paper 2, Eqs. 55/64): τ must cancel the disturbance
of the tracker's command *of the same sample*. So the tracker's commands reach the plant
through this FMU: outputs ``u_Fx``, ``u_Fy``, ``u_M0`` ... ``u_M3`` relay the inputs of the
sample whose τ is published beside them. In a zero-delay Gauss-Seidel order (tracker ->
vibration -> plant) nothing changes; in a Jacobi master both paths carry the same delay.
Outputs: ``tau1[1..m]``, ``tau2[1..m]`` (N m, to the plant), ``tau_er[1..2m]``
(disturbance-rejection part, Fig. 8), ``tau_ee[1..2m]`` (LQR part, Fig. 9), ``Qer[1..2m]``,
``Qee[1..2m]``, ``elastic_energy`` (J), ``riccati_iterations`` (Newton steps this sample;
0 = exact solve), ``t_sample`` (s).
Parameters (derived from :class:`~flexrobot.controllers.docking.vibration.VibrationParams`): ``period_s``, ``compensation`` (modified | naive | none), ``model`` (auto | eq56 | eq67 |
eq69), ``riccati`` (newton | exact), ``riccati_tol``, ``warm_start`` (auto | predict | nearest | local | previous), ``q_weights[1..4]`` (Eq. 76),
``r_weight``, ``delay_compensation`` (predict | none; this FMU starts at predict, see
:attr:`VibrationFmu.PARAM_STARTS`), ``disturbance_gain``, ``energy_bound_J`` (divergence test),
``model_signature``.
Hidden state: the last three samples' Riccati solutions (warm start) and solver statistics.

Failures: elastic energy above ``energy_bound_J`` or a non-finite state -> fmi2Discard with a
timed message ("diverged"); a failed Riccati solve -> error.
"""

from __future__ import annotations

import numpy as np

from flexrobot.errors import IntegrationFailed
from flexrobot.fmi import (GENERALIZED_FORCE_UNITS, PERIOD_NAME, FlexrobotSlave, Port, params_from_slave, period_port,
                           ports_from_params, rate_units, signature_port)
from flexrobot.controllers.docking.vibration import VibrationController, VibrationParams
from flexrobot.robot.factories import model_for

__all__ = ["VibrationFmu", "energy_bound_port"]

#: the tracker's commands the vibration FMU relays to the plant with the tau that cancels them
RELAYED = ("Fx", "Fy", "M0", "M1", "M2", "M3")


def energy_bound_port(what: str) -> Port:
    """The divergence bound shared by the planar and 3-D vibration adapters.

    Parameters
    ----------
    what : str
        The energy the bound applies to, for the description.

    Returns
    -------
    Port
        ``energy_bound_J``, J, start 1e4.
    """
    return Port("energy_bound_J", "parameter", start=1e4, unit="J",
                description=f"divergence bound on the {what}, J (a step above it is discarded)")


class VibrationFmu(FlexrobotSlave):
    """Disturbance compensation + sampled LQR through piezo actuators, paper 2 (flexrobot)."""

    PERIOD_PORT = PERIOD_NAME
    NEEDS_CONNECTED_INPUTS = True
    RENAMED = {"T": PERIOD_NAME}
    #: starts that deliberately differ from the law's defaults: an FMU runs under an FMI
    #: master, whose command acts one sample after the state it reads (the law's default,
    #: ``none``, is the zero-delay reference loop's)
    PARAM_STARTS = {"delay_compensation": "predict"}

    @classmethod
    def resolve_constants(cls, constants):
        c = dict(constants)
        m = model_for(c["preset"], c["modes"], c["family"])
        c["model"] = {"n": int(m.n), "nA": int(m.nA), "nB": int(m.nB), "signature": str(m.signature),
                      "coord_units": list(m.coord_units)}
        return c

    def ports(self):
        md = self.constants.get("model", {"n": 16, "nA": 5, "nB": 5, "signature": ""})
        n, nA, nB = md["n"], md["nA"], md["nB"]
        ne = nA + nB
        qu = md.get("coord_units") or ["m", "m"] + ["rad"] * 4 + ["m"] * ne
        qe = [GENERALIZED_FORCE_UNITS[u] for u in qu[n - ne:]]
        return (
            Port("q", "input", size=n, description="plant generalized coordinates at t_k", unit=qu),
            Port("qd", "input", size=n, description="plant generalized velocities at t_k", unit=rate_units(qu, 1)),
            Port("qdd", "input", size=n, description="plant accelerations published at t_k (naive compensation)",
                 unit=rate_units(qu, 2)),
            Port("ur", "input", size=6, description="tracker's u_r (Eq. 64)", unit=rate_units(qu[:6], 2)),
            Port("M2", "input", description="hinge torque M2 from the tracker [N m]", unit="N.m"),
            Port("M3", "input", description="hinge torque M3 from the tracker [N m]", unit="N.m"),
            Port("Fx", "input", description="tracker's base thrust Fx [N] (relayed to u_Fx)", unit="N"),
            Port("Fy", "input", description="tracker's base thrust Fy [N] (relayed to u_Fy)", unit="N"),
            Port("M0", "input", description="tracker's base torque M0 [N m] (relayed to u_M0)", unit="N.m"),
            Port("M1", "input", description="tracker's shoulder torque M1 [N m] (relayed to u_M1)", unit="N.m"),
            *(Port(f"u_{k}", "output", description=f"the tracker's {k} of the sample this tau cancels, "
                                                    f"relayed to the plant [{'N' if k[0] == 'F' else 'N m'}]",
                   unit="N" if k[0] == "F" else "N.m")
              for k in RELAYED),
            Port("tau1", "output", size=nA, description="piezo moment on arm 1 [N m]", unit="N.m"),
            Port("tau2", "output", size=nB, description="piezo moment on arm 2 [N m]", unit="N.m"),
            Port("tau_er", "output", size=ne, description="disturbance-rejection part of tau [N m]", unit="N.m"),
            Port("tau_ee", "output", size=ne, description="LQR part of tau [N m]", unit="N.m"),
            Port("Qer", "output", size=ne, description="compensation Q_er (Eq. 55/64), generalized force on the "
                                                        "elastic coordinates", unit=qe),
            Port("Qee", "output", size=ne, description="LQR force Q_ee (Eq. 61), generalized force on the elastic "
                                                        "coordinates", unit=qe),
            Port("elastic_energy", "output", description="elastic energy at t_k [J]", unit="J"),
            Port("riccati_iterations", "output", type="Integer", description="Newton steps at this sample (0: exact)"),
            Port("t_sample", "output", description="time of the sample, s", unit="s"),
            period_port(1e-3),
            *ports_from_params(VibrationParams, start=self.PARAM_STARTS),
            energy_bound_port("elastic energy"),
            signature_port(md["signature"]),
        )

    def _initialize(self):
        c = self.constants
        self._m = model_for(c["preset"], c["modes"], c["family"])
        self._vc = VibrationController(self._m, params_from_slave(VibrationParams, self), self.period_s)
        self.t_sample = float("nan")
        self._relay()

    def _relay(self):
        for k in RELAYED:
            setattr(self, f"u_{k}", float(getattr(self, k)))

    def _do_step(self, t, h):
        from flexrobot.controllers.docking.vibration import elastic_energy

        q, qd = np.asarray(self.q, float), np.asarray(self.qd, float)
        Ee = elastic_energy(self._m, q, qd)
        self.elastic_energy = Ee
        if not Ee <= self.energy_bound_J:
            raise IntegrationFailed(f"elastic state diverged: elastic energy {Ee:.3e} J above the bound "
                                    f"{self.energy_bound_J:.3g} J", t)
        before = dict(self._vc.stats)
        out = self._vc.step(t, q, qd, self.qdd, self.ur, self.M2, self.M3)
        nA = self._m.nA
        self.tau1[:], self.tau2[:] = out["tau"][:nA], out["tau"][nA:]
        self.tau_er[:], self.tau_ee[:] = out["tau_er"], out["tau_ee"]
        self.Qer[:], self.Qee[:] = out["Qer"], out["Qee"]
        self.riccati_iterations = int(self._vc.stats["newton_iterations"] - before["newton_iterations"])
        self.t_sample = float(t)
        self._relay()
        return True

    def _get_extra_state(self):
        return {"vc": self._vc.get_state()}

    def _set_extra_state(self, state):
        self._vc.set_state(state["vc"])
