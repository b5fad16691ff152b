"""Plant FMU: the planar flexible space robot of paper 1 (``lim1992``) or paper 2 (``chen1993``).

A thin adapter over :class:`flexrobot.robot.model.RobotModel`: the equations of motion
``M(q) q̈ + h(q, q̇) + K q = E(q) F`` (paper 1, Eq. 28; paper 2, Eq. 21) are integrated over
each communication step with the input F held (continuous-time rule: restart at every
communication point, publish the state at t_k + h).

Build-time constants (fixed structure, encoded in the FMU name
``plant_<preset>_n<modes>_<family>``): ``preset`` (lim1992 | chen1993), ``modes`` (shape
functions per arm), ``family`` (clamped-free | quasi-comparison | interleaved), and optionally
``stiffening`` (none | foreshortening: the *default* of the ``stiffening`` parameter; a plant
built with ``foreshortening`` carries its own name, ``..._stiffened``, in the registry, so a
scene that names it means the stiffened robot in every master). At build time
:meth:`PlantFmu.resolve_constants` evaluates the model once and embeds its port data (names,
descriptions, default state, signature), so instantiation is cheap; the model itself is
constructed in ``exit_initialization_mode`` and its signature is checked against the embedded
one.

Ports
-----
Inputs (Real, held over each step; meaning, frame and unit in each description):
    lim1992: ``Fx1``, ``Fy1`` (platform thrusters along the *platform body* axes, N),
    ``M1`` ... ``M8`` (torquers, N m) -- paper 1, Eqs. 19-24.
    chen1993: ``Fx``, ``Fy`` (base thrust along the *inertial* axes, N), ``M0`` ... ``M3``
    (N m), ``tau1[1..m]``, ``tau2[1..m]`` (piezoelectric actuators) -- paper 2, Eq. 18.
Outputs (Real):
    ``q[i]``, ``qd[i]``, ``qdd[i]``   configuration vector in the seed's order, its rates and
                                      accelerations (at the held input), i = 1..N
    ``xe``, ``ye``, ``thetae``, ``xe_dot``, ``ye_dot``, ``thetae_dot``   end-effector pose and
                                      rates, inertial (m, rad, m/s, rad/s)
    ``u12``, ``u23`` (+ ``_dot``, ``_ddot``)   elastic tip deflections of the arms, m (normal to
                                      the root tangent, with and without stiffening)
    ``a12``, ``a23``                  axial shortening of the arms' tips along their root
                                      tangents, a = -1/2 int_0^L (u')^2 dx, m (0 with
                                      ``stiffening = none``); the joint and end-effector
                                      outputs include it when the option is on
    ``body_x[j]``, ``body_y[j]``      inertial points along every body (for drawing), m
    ``energy`` (J), ``px``, ``py`` (kg m/s), ``hz`` (kg m^2/s, about the inertial origin)
Parameters:
    ``q0[i]``, ``qd0[i]``   initial state (defaults: the preset's initial configuration at rest)
    ``method`` (String), ``rtol``, ``atol``, ``max_step`` (s; 0 = unlimited)   integrator
    ``input_hold`` (String, ``zero`` | ``first``)   inputs held over a step (default), or
                                          extrapolated linearly from the previous communication
                                          point (torque-driven runs; never for held commands),
                                          see :mod:`flexrobot.fmi.continuous`
    ``stiffening`` (String, ``none`` | ``foreshortening``)   geometric stiffening of the arms
                                          (:mod:`flexrobot.robot.stiffening`; Kane, Ryan &
                                          Banerjee 1987); ``none`` is the paper's model. Both
                                          run on the compiled kernel (``kernel``)
    ``model_signature`` (String, fixed)   preset, basis, modes, parameter hash, core version,
                                          then the declared fidelity part
                                          `` | fidelity: stiffening=...`` of the build default
                                          (absent for ``none``); the runner refuses to wire
                                          components whose identity parts differ and ignores
                                          the fidelity part (controllers designed on the
                                          paper's model drive the stiffened plant)
Hidden state:
    the integrator's ``(t, [q, q̇], h_abs)`` (part of get/set FMU state).

Default integrator (by measurement, ``flexrobot bench plant``): DOP853 at rtol 1e-8,
atol 1e-10. At T = 0.01 s over the 4 s benchmark it has an end-effector error of ~1e-9 m
(lim1992) / ~1e-10 m (chen1993) and runs faster than real time on an idle 2-core machine.
DOP853 beats RK45 by ~2x in wall time at equal rtol with 100x smaller error; Radau/BDF
cost 5-10x more (each Jacobian is ~60 finite-difference q̈ solves); LSODA is slower and
less accurate; fixed-step RK4 needs ``max_step`` <= 5e-4 s to stay near 1e-6 m. The
fastest configuration meeting 1e-6 m at T = 0.01 s is DOP853 at rtol 1e-6 (errors
6e-8 / 9e-9 m, ~30% cheaper); the default keeps two more digits of margin for closed loops.

Failures: a NaN/Inf input or parameter -> error (logged with status fmi2Error, the step is
refused); a non-finite state, a singular mass matrix or a solver failure -> fmi2Discard. See
:mod:`flexrobot.fmi` for how pythonfmu 0.7 reports these.
"""

from __future__ import annotations

import numpy as np

from flexrobot.errors import IntegrationFailed, InvalidParameter, SignatureMismatch
from flexrobot.fmi import Port, ports_from_names, rate_units
from flexrobot.fmi.continuous import ModelPlantSlave
from flexrobot.robot.factories import model_for
from flexrobot.robot.model import fidelity_suffix, signature_identity
from flexrobot.robot.stiffening import STIFFENING

__all__ = ["PlantFmu", "SCALAR_OUTPUTS"]

#: scalar outputs, in port order
SCALAR_OUTPUTS = ("xe", "ye", "thetae", "xe_dot", "ye_dot", "thetae_dot",
                  "u12", "u23", "u12_dot", "u23_dot", "u12_ddot", "u23_ddot")
#: the shortening outputs (0 without stiffening)
SHORTENING_OUTPUTS = ("a12", "a23")
SHORTENING_DESCRIPTIONS = {
    "a12": "axial shortening of arm 1 (A) at its tip, along its root tangent, -1/2 int_0^L (u')^2 dx [m] "
           "(0 with stiffening = none)",
    "a23": "axial shortening of arm 2 (B) at its tip, along its root tangent [m] (0 with stiffening = none)",
}
DIAGNOSTICS = ("energy", "px", "py", "hz")
#: FMI units of the scalar outputs and diagnostics
OUTPUT_UNITS = {"xe": "m", "ye": "m", "thetae": "rad", "xe_dot": "m/s", "ye_dot": "m/s", "thetae_dot": "rad/s",
                "u12": "m", "u23": "m", "u12_dot": "m/s", "u23_dot": "m/s", "u12_ddot": "m/s2", "u23_ddot": "m/s2",
                "energy": "J", "px": "kg.m/s", "py": "kg.m/s", "hz": "kg.m2/s"}
#: outputs computed only when a host reads them (the drawing points and the momentum)
LAZY_OUTPUTS = ("body_x", "body_y", "px", "py", "hz")


class PlantFmu(ModelPlantSlave):
    """Planar flexible space robot plant (flexrobot)."""

    DEFAULT_METHOD = "DOP853"
    DEFAULT_RTOL = 1e-8
    DEFAULT_ATOL = 1e-10
    HAS_JACOBIAN = True
    #: DOP853 at the default tolerances needs ~20 internal steps per 0.01 s here, ~30 for the
    #: stiff-arm hard case (EI × 100, 8 modes); 5000 in one communication step means the
    #: solution is blowing up (a diverging closed loop): fail it with the time
    MAX_INTERNAL_STEPS = 5000

    @classmethod
    def resolve_constants(cls, constants):
        c = dict(constants)
        for key in ("preset", "modes", "family"):
            if key not in c:
                raise KeyError(f"plant FMU needs build constant {key!r}")
        c.setdefault("stiffening", "none")
        m = model_for(c["preset"], c["modes"], c["family"], stiffening=c["stiffening"])
        c["model"] = {
            "n": int(m.n),
            "coord_names": list(m.coord_names),
            "input_names": list(m.input_names),
            "input_descriptions": list(m.input_descriptions),
            "q0": [float(v) for v in m.q0],
            "qd0": [float(v) for v in m.qd0],
            "signature": str(m.signature),
            "identity": signature_identity(str(m.signature)),
            "n_body_points": int(m.n_body_points),
            "output_descriptions": {k: str(v) for k, v in m.output_descriptions.items()},
            "coord_units": list(m.coord_units),
            "input_units": list(m.input_units),
        }
        c.setdefault("kernel", m.kernel)    # the path a build in this process bundles
        return c

    # ------------------------------------------------------------------ ports
    def ports(self):
        md = self.constants["model"]
        n, names, od = md["n"], md["coord_names"], md["output_descriptions"]

        def per_coord(key, what):
            return [f"{what} of {names[i]}: {od[key]}" for i in range(n)]

        inputs = ports_from_names(md["input_names"], "input", md["input_descriptions"], units=md["input_units"])
        self._input_ports = [p.name for p in inputs]
        nb = md["n_body_points"]
        qu = md["coord_units"]
        return (
            *inputs,
            Port("q", "output", size=n, description=per_coord("q", "coordinate"), unit=qu),
            Port("qd", "output", size=n, description=per_coord("qd", "rate"), unit=rate_units(qu, 1)),
            Port("qdd", "output", size=n, description=per_coord("qdd", "acceleration"), unit=rate_units(qu, 2)),
            *(Port(k, "output", description=od[k], unit=OUTPUT_UNITS[k]) for k in SCALAR_OUTPUTS),
            *(Port(k, "output", description=SHORTENING_DESCRIPTIONS[k], unit="m") for k in SHORTENING_OUTPUTS),
            Port("body_x", "output", size=nb, description=od["body_x"], unit="m"),
            Port("body_y", "output", size=nb, description=od["body_y"], unit="m"),
            *(Port(k, "output", description=od[k], unit=OUTPUT_UNITS[k]) for k in DIAGNOSTICS),
            Port("q0", "parameter", size=n, start=md["q0"], unit=qu,
                 description=[f"initial value of {names[i]} (units of q)" for i in range(n)]),
            Port("qd0", "parameter", size=n, start=md["qd0"], unit=rate_units(qu, 1),
                 description=[f"initial rate of {names[i]} (units of q per s)" for i in range(n)]),
            *self.integrator_ports(),
            *self.input_hold_ports(),
            Port("energy_bound", "parameter", start=1e6, unit="J",
                 description="divergence bound on the energy, J: a step ending above it is discarded "
                             "(fmi2Discard with the time) instead of publishing a diverged state"),
            Port("stiffening", "parameter", type="String", start=self.constants.get("stiffening", "none"),
                 description="geometric stiffening of the arms: none (the paper's linear-elastic model) or "
                             "foreshortening (second-order axial shortening, Kane, Ryan & Banerjee 1987)"),
            Port("model_signature", "parameter", type="String", start=md["signature"],
                 description="model signature: preset, basis, mode counts, parameter hash and core "
                             "version, then ' | fidelity: stiffening=...' of the build default (fixed; the "
                             "runner refuses components whose parts before ' | fidelity: ' differ)"),
            Port("kernel", "parameter", type="String", start=self.constants.get("kernel", "numpy"),
                 description="dynamics kernel in use: compiled (the bundled C library) or numpy (the "
                             "reference model); set numpy to force the reference. Logged at initialization"),
        )

    # ------------------------------------------------------------------ hooks
    def _setup_model(self):
        c = self.constants
        if self.kernel not in ("compiled", "numpy"):
            raise InvalidParameter("kernel", self.kernel, "choose compiled or numpy", self.instance_name)
        stiffening = getattr(self, "stiffening", "none")
        if stiffening not in STIFFENING:
            raise InvalidParameter("stiffening", stiffening, f"choose one of {', '.join(STIFFENING)}",
                                   self.instance_name)
        self.model = model_for(c["preset"], c["modes"], c["family"], kernel=self.kernel, stiffening=stiffening)
        self.log(f"{self.instance_name}: dynamics kernel {self.model.kernel}, stiffening {stiffening}")
        md = self.constants["model"]
        expected = md.get("identity", signature_identity(md["signature"])) + fidelity_suffix(stiffening)
        if self.model.signature != expected:
            raise SignatureMismatch(f"bundled core gives signature {self.model.signature!r}, the FMU was "
                                    f"built as {expected!r}")
        self._n = self.model.n

    def _x0(self):
        return np.concatenate([self.q0, self.qd0])

    def __getattr__(self, name):
        # only reached when normal lookup fails: a lazy output not computed since the last step
        lazy = self.__dict__.get("_lazy_state")
        if name in LAZY_OUTPUTS and lazy is not None:
            # the drawing points and the momentum each when first asked for (a scene that draws
            # the robot reads body_x and body_y at every step, and rarely the momentum)
            n = self._n
            q, qd = lazy[:n], lazy[n:]
            if name in ("body_x", "body_y"):
                bx, by = self.model.body_points(q)
                self.__dict__.update(body_x=bx, body_y=by)
            else:
                px, py, hz = self.model.momentum(q, qd)
                self.__dict__.update(px=float(px), py=float(py), hz=float(hz))
            return self.__dict__[name]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def _publish_is_quiet(self):
        # the compiled kernel's outputs are one C call and Python floats (it raises on failure)
        return self.model.kernel == "compiled"

    def _publish(self, t, x, u):
        out = self.model.outputs(t, x, u, diagnostics=False)
        energy = out["energy"]
        if not energy <= float(self.energy_bound):
            # the integrator accepted the step, but the state has left any physical range (an
            # explicit method beyond its stability limit, or a diverging closed loop)
            raise IntegrationFailed(f"energy {energy:.3g} J exceeds the divergence bound "
                                    f"energy_bound = {float(self.energy_bound):.3g} J", t)
        d = self.__dict__           # plain attributes: pythonfmu's getters read them by name
        # q, qd, qdd: fresh float arrays from either model (RobotModel.outputs, PlanarKernel.outputs)
        d["q"], d["qd"], d["qdd"] = out["q"], out["qd"], out["qdd"]
        for k in SCALAR_OUTPUTS:
            d[k] = float(out[k])
        for k in SHORTENING_OUTPUTS:          # absent from the paper's model (and the compiled kernel)
            d[k] = float(out.get(k, 0.0))
        d["energy"] = float(energy)
        # body points and momentum: computed from this state when first read (__getattr__);
        # x is the stepper's state (ContinuousSlave publishes nothing else), which the stepper
        # replaces and never mutates
        for k in LAZY_OUTPUTS:
            d.pop(k, None)
        d["_lazy_state"] = x
