"""3-D plant FMU: the seed's robots as 3-D flexible chains in quasi-coordinates (paper 3).

A thin adapter over :class:`flexrobot.robot3d.model.ChainModel`, with the conventions of the
planar :mod:`flexrobot.plant.plant_fmu`: the state equations q̇ = B(q) v,
M(q) v̇ + h(q, v) + K q_e = E(q) u (paper 3, Eqs. 57, 76) are integrated over each
communication step with the inputs held (restart at every communication point, publish the
state at t_k + h).

Build-time constants (fixed structure, in the FMU name): ``preset`` (lim1992 | chen1993),
``modes`` (functions per bending field), ``theory`` (euler-bernoulli | timoshenko),
``torsion`` (torsion functions, 0 = off), ``hinges`` (planar | spatial), ``attitude`` (euler |
quaternion), optional ``family`` (default: the preset's; Timoshenko uses "legendre"). See
:mod:`flexrobot.robot3d.presets` for every 3-D value the seed does not give.

Ports
-----
Inputs (Real, held over each step):
    ``Fx``, ``Fy``, ``Fz``   force on the base at O_1 (N; lim1992: base body axes, chen1993:
                             inertial axes); ``Mx``, ``My``, ``Mz`` external moment on the base,
                             base body axes (N m); ``T<i>_<axis>`` hinge torques on each hinge
                             rotation (N m); lim1992: ``torquer<j>_<x|y|z>`` point torquers on
                             the arms (N m); chen1993: ``piezo<j>_<y|z>`` piezoelectric pairs (N m)
Outputs (Real):
    ``q[i]``, ``v[i]``, ``vdot[i]``   coordinates, quasi-velocities, their rates (held input)
    ``xe``, ``ye``, ``ze``            end-effector point, inertial (m)
    ``ee_quat[1..4]``                 end-effector orientation, unit quaternion [w, x, y, z]
                                      (end-effector axes -> inertial)
    ``ee_R[1..9]``                    the same as a rotation matrix, row-major
    ``ee_vel[1..3]``, ``ee_omega[1..3]``   end-effector velocity (m/s), angular velocity (rad/s),
                                      inertial
    ``tip_uy[k]``, ``tip_uz[k]``, ``tip_twist[k]``   tip deflections (m) and twist (rad) of arm k,
                                      its body axes
    ``body_x[j]``, ``body_y[j]``, ``body_z[j]``   inertial drawing points (m)
    ``energy`` (J), ``p[1..3]`` (kg m/s), ``H[1..3]`` (kg m^2/s, about the inertial origin)
Parameters:
    ``q0[i]``, ``v0[i]``   initial state (default: the planar preset's initial configuration,
                           at rest, mapped to 3-D); ``method``, ``rtol``, ``atol``, ``max_step``;
    ``model_signature`` (String, fixed); ``kernel`` (String: ``compiled``, the bundled
    ``chain3d.c`` library, or ``numpy``, the reference; logged at initialization).
Hidden state: the integrator's (t, x, h_abs), part of get/set FMU state.

Failures (as the planar plant): a NaN/Inf input -> error; a non-finite state, a singular mass
matrix, an Euler-angle singularity (Euler option; message names the angles and the time) or
a solver failure -> fmi2Discard.
"""

from __future__ import annotations

import numpy as np

from flexrobot.errors import InvalidParameter
from flexrobot.fmi import Port, ports_from_names, rate_units
from flexrobot.fmi.continuous import ModelPlantSlave
from flexrobot.robot3d.factories import DEFAULTS, model3d_for

__all__ = ["Plant3dFmu"]


class Plant3dFmu(ModelPlantSlave):
    """3-D flexible space robot plant in quasi-coordinates (flexrobot)."""

    DEFAULT_METHOD = "DOP853"
    DEFAULT_RTOL = 1e-8
    DEFAULT_ATOL = 1e-10
    HAS_JACOBIAN = True          # the model's approximate stiff Jacobian, for Radau/BDF/LSODA

    @classmethod
    def resolve_constants(cls, constants):
        c = {**DEFAULTS, **dict(constants)}
        for key in ("preset", "modes"):
            if key not in c:
                raise KeyError(f"3-D plant FMU needs build constant {key!r}")
        m, x0 = model3d_for(c)
        c["model"] = {
            "nq": int(m.nq), "nv": int(m.nv), "n_flex": len(m.flex),
            "coord_names": list(m.coord_names), "velocity_names": list(m.velocity_names),
            "input_names": list(m.input_names), "input_descriptions": list(m.input_descriptions),
            "q0": [float(v) for v in x0[:m.nq]], "v0": [float(v) for v in x0[m.nq:]],
            "signature": str(m.signature), "n_body_points": int(m.n_body_points),
            "flex_names": [m.chain.bodies[i].name for i in sorted(m.flex)],
            "coord_units": list(m.coord_units), "velocity_units": list(m.velocity_units),
            "input_units": list(m.input_units),
        }
        c.setdefault("kernel", m.kernel)    # the path a build in this process bundles
        return c

    def ports(self):
        md = self.constants["model"]
        nq, nv, qn, vn = md["nq"], md["nv"], md["coord_names"], md["velocity_names"]
        nf, nb = md["n_flex"], md["n_body_points"]
        fl = md["flex_names"]
        inputs = ports_from_names(md["input_names"], "input", md["input_descriptions"], units=md["input_units"])
        self._input_ports = [p.name for p in inputs]
        qu, vu = md["coord_units"], md["velocity_units"]
        return (
            *inputs,
            Port("q", "output", size=nq, description=[f"coordinate {n} (m, rad, elastic units)" for n in qn], unit=qu),
            Port("v", "output", size=nv, description=[f"quasi-velocity {n} (body axes; m/s, rad/s)" for n in vn],
                 unit=vu),
            Port("vdot", "output", size=nv, description=[f"rate of {n} at the held input" for n in vn],
                 unit=rate_units(vu, 1)),
            Port("xe", "output", description="end-effector point x, inertial [m]", unit="m"),
            Port("ye", "output", description="end-effector point y, inertial [m]", unit="m"),
            Port("ze", "output", description="end-effector point z, inertial [m]", unit="m"),
            Port("ee_quat", "output", size=4, description=[f"end-effector orientation quaternion {c} (end-effector "
                                                           f"axes -> inertial)" for c in "wxyz"], unit="1"),
            Port("ee_R", "output", size=9, description=[f"end-effector rotation matrix R[{i // 3 + 1},{i % 3 + 1}] "
                                                        f"(end-effector axes -> inertial)" for i in range(9)], unit="1"),
            Port("ee_vel", "output", size=3, description=[f"end-effector velocity {c}, inertial [m/s]" for c in "xyz"],
                 unit="m/s"),
            Port("ee_omega", "output", size=3, unit="rad/s",
                 description=[f"end-effector angular velocity {c}, inertial [rad/s]" for c in "xyz"]),
            Port("tip_uy", "output", size=nf, description=[f"tip deflection u_y of {n}, its body axes [m]" for n in fl],
                 unit="m"),
            Port("tip_uz", "output", size=nf, description=[f"tip deflection u_z of {n}, its body axes [m]" for n in fl],
                 unit="m"),
            Port("tip_twist", "output", size=nf, description=[f"tip twist psi_x of {n} [rad]" for n in fl], unit="rad"),
            Port("body_x", "output", size=nb, description="inertial x of drawing points [m]", unit="m"),
            Port("body_y", "output", size=nb, description="inertial y of drawing points [m]", unit="m"),
            Port("body_z", "output", size=nb, description="inertial z of drawing points [m]", unit="m"),
            Port("energy", "output", description="kinetic plus strain energy [J]", unit="J"),
            Port("p", "output", size=3, description=[f"linear momentum {c}, inertial [kg m/s]" for c in "xyz"],
                 unit="kg.m/s"),
            Port("H", "output", size=3, unit="kg.m2/s",
                 description=[f"angular momentum {c} about the inertial origin [kg m2/s]" for c in "xyz"]),
            Port("q0", "parameter", size=nq, start=md["q0"], description=[f"initial value of {n}" for n in qn],
                 unit=qu),
            Port("v0", "parameter", size=nv, start=md["v0"], description=[f"initial value of {n}" for n in vn],
                 unit=vu),
            *self.integrator_ports(),
            Port("model_signature", "parameter", type="String", start=md["signature"],
                 description="model signature: chain, coordinates, parameter hash and core version (fixed)"),
            Port("kernel", "parameter", type="String", start=self.constants.get("kernel", "numpy"),
                 description="dynamics kernel in use: compiled (the bundled C library) or numpy (the "
                             "reference model); set numpy to force the reference. Logged at initialization"),
        )

    def _setup_model(self):
        if self.kernel not in ("compiled", "numpy"):
            raise InvalidParameter("kernel", self.kernel, "choose compiled or numpy", self.instance_name)
        self.model, _ = model3d_for(self.constants, kernel=self.kernel)
        self.log(f"{self.instance_name}: dynamics kernel {self.model.kernel}")
        self.check_model(self.model)

    def _x0(self):
        return np.concatenate([self.q0, self.v0])

    def _publish(self, t, x, u):
        from flexrobot.robot3d.rotations import matrix_to_quat

        out = self.model.outputs(t, x, u)
        self.q = np.array(out["q"], dtype=float)
        self.v = np.array(out["v"], dtype=float)
        self.vdot = np.array(out["vdot"], dtype=float)
        self.xe, self.ye, self.ze = (float(c) for c in out["ee_pos"])
        self.ee_R = np.array(out["ee_R"], dtype=float).reshape(9)
        self.ee_quat = matrix_to_quat(out["ee_R"])
        self.ee_vel = np.array(out["ee_vel"], dtype=float)
        self.ee_omega = np.array(out["ee_omega"], dtype=float)
        tip = out["tip"]
        self.tip_uy = tip[:, 0].copy()
        self.tip_uz = tip[:, 1].copy()
        self.tip_twist = tip[:, 2].copy()
        bp = out["body_points"]
        self.body_x, self.body_y, self.body_z = bp[:, 0].copy(), bp[:, 1].copy(), bp[:, 2].copy()
        self.energy = float(out["energy"])
        self.p = np.array(out["p"], dtype=float)
        self.H = np.array(out["H"], dtype=float)
