"""FMU adapters of paper 1's maneuver: generator, discrete LQR and pass-through.

All three are **discrete-time** components with period ``period_s`` (T). The LQR and the
pass-through read their inputs in ``do_step(t_k, T)`` and publish, for [t_k, t_k + T), outputs
computed from those inputs and from t_k (k = round(t/T)). The generator is a pure time source:
it publishes the nominal *at* t_0 after initialization and *at* t_k + T after
``do_step(t_k, T)``, the FMI output semantics of a value that depends on time only. Build-time constants ``preset``,
``modes``, ``family`` fix the robot model; each FMU carries the robot's ``model_signature`` so
the runner refuses to wire it to a different plant.

Maneuver parameters, shared by the generator and the LQR (both must be given the same values;
the LQR checks the generator's F0 against its own design and fails with a timed error if they
disagree): ``xe_i``, ``ye_i``, ``thetae_i``, ``xe_f``, ``ye_f``, ``thetae_f`` (paper 1 §8 poses,
m and rad), ``tf`` (s), ``platform_x``, ``platform_y``, ``platform_theta`` (the prescribed,
fixed platform pose), ``elbow`` (±1, inverse-kinematics branch) and ``max_jm_condition`` (the
largest condition number of J_M accepted on the path, default 100: a path through a
near-singular configuration fails with the time instead of commanding huge torques).

``maneuver_generator``
    Outputs ``F0[i]`` (zero-order actuator forces, in the plant's input order; paper 1 Eq. 31),
    ``q_nom[1..6]``, ``qd_nom[1..6]``, ``qdd_nom[1..6]`` (zero-order rigid coordinates, Eq. 45),
    ``xe_ref``, ``ye_ref``, ``thetae_ref`` (the planned end-effector pose).
``maneuver_lqr``
    Inputs ``q[i]``, ``qd[i]`` (plant state at t_k), ``F0[i]``, ``q_nom[1..6]``, ``qd_nom[1..6]``
    (from the generator). Outputs the total command F = F0 + F1o + F1c under the plant's input
    names (``Fx1``, ``Fy1``, ``M1`` … ``M8``), and ``F1o[i]``, ``F1c[i]`` for diagnosis.
    Parameters ``alpha`` (per sample), ``q_weight``, ``r_weight``, ``pn_weight``, ``horizon``,
    ``schedule`` (infinite | paper), ``feedforward`` (mass-weighted | pinv | none); the design
    (:func:`flexrobot.controllers.maneuver.lqr_design.design`) runs at initialization.
``maneuver_passthrough``
    The LQR's ports, commanding F = F0 only (open loop): the uncontrolled scene.
"""

from __future__ import annotations

import numpy as np

from flexrobot.errors import InvalidParameter, SingularConfiguration
from flexrobot.fmi import (PERIOD_NAME, FlexrobotSlave, Port, params_from_slave, period_port, ports_from_names,
                           ports_from_params, rate_units, signature_port)
from flexrobot.controllers.maneuver.lqr_design import LqrParams
from flexrobot.controllers.maneuver.plan import Maneuver
from flexrobot.robot.factories import model_for

N_RIGID = 6


class _ManeuverBase(FlexrobotSlave):
    """Shared ports and set-up of the maneuver components."""

    PERIOD_PORT = PERIOD_NAME

    @classmethod
    def resolve_constants(cls, constants):
        c = dict(constants)
        for key in ("preset", "modes", "family"):
            if key not in c:
                raise KeyError(f"maneuver FMU needs build constant {key!r}")
        m = model_for(c["preset"], c["modes"], c["family"])
        c["model"] = {"n": int(m.n), "input_names": list(m.input_names),
                      "input_descriptions": list(m.input_descriptions),
                      "coord_names": list(m.coord_names), "signature": str(m.signature),
                      "coord_units": list(m.coord_units), "input_units": list(m.input_units)}
        return c

    def maneuver_ports(self):
        return (
            period_port(0.01),
            *ports_from_params(Maneuver),
            signature_port(self.constants["model"]["signature"],
                           "robot model signature (fixed; the runner refuses a mismatched plant)"),
        )

    def _maneuver(self):
        if int(self.elbow) not in (-1, 1):
            raise InvalidParameter("elbow", int(self.elbow), "must be +1 or -1")
        return params_from_slave(Maneuver, self)

    def _setup(self):
        from flexrobot.controllers.maneuver.lqr_design import ticks
        c = self.constants
        self.model = model_for(c["preset"], c["modes"], c["family"])
        self.man = self._maneuver()
        self.kf = ticks(self.man.tf, float(self.period_s))


class ManeuverGeneratorFmu(_ManeuverBase):
    """Paper 1 maneuver generator: zero-order trajectory, inverse kinematics and dynamics (discrete-time)."""

    def ports(self):
        md = self.constants["model"]
        m = len(md["input_names"])
        rn = md["coord_names"][:N_RIGID]
        ru, fu = md["coord_units"][:N_RIGID], md["input_units"]
        return (
            Port("F0", "output", size=m, description=[f"zero-order {d}" for d in md["input_descriptions"]], unit=fu),
            Port("q_nom", "output", size=N_RIGID, description=[f"zero-order {n}" for n in rn], unit=ru),
            Port("qd_nom", "output", size=N_RIGID, description=[f"zero-order rate of {n}" for n in rn],
                 unit=rate_units(ru, 1)),
            Port("qdd_nom", "output", size=N_RIGID, description=[f"zero-order acceleration of {n}" for n in rn],
                 unit=rate_units(ru, 2)),
            Port("xe_ref", "output", description="planned end-effector x [m]", unit="m"),
            Port("ye_ref", "output", description="planned end-effector y [m]", unit="m"),
            Port("thetae_ref", "output", description="planned end-effector angle [rad]", unit="rad"),
            *self.maneuver_ports(),
        )

    def _initialize(self):
        self._setup()
        self._publish(self.start_time)

    def _publish(self, t):
        from flexrobot.controllers.maneuver.plan import nominal_state, zero_order_forces
        try:
            q, qd, qdd = nominal_state(self.model, self.man, t)
        except SingularConfiguration as exc:
            raise SingularConfiguration(str(exc)) from None
        F0, _ = zero_order_forces(self.model, q, qd, qdd)
        self.F0[:] = F0
        self.q_nom[:], self.qd_nom[:], self.qdd_nom[:] = q[:N_RIGID], qd[:N_RIGID], qdd[:N_RIGID]
        X, _, _ = self.man.pose(t)
        self.xe_ref, self.ye_ref, self.thetae_ref = (float(v) for v in X)

    def _do_step(self, t, h):
        # a pure time source: after do_step(t_k, h) it publishes its value *for t_k + h*, so
        # that every master (Jacobi or Gauss-Seidel) hands the LQR the nominal of the same
        # instant as the plant state it reads (the generator steps after the LQR in a
        # zero-delay Gauss-Seidel order). t + h is the master's next communication point (exact
        # under libcosim's and flexrobot's h_k = t_{k+1} - t_k), not the float (k + 1) * T
        self._publish(t + h)
        return True


class _CommandBase(_ManeuverBase):
    """Ports shared by the LQR and its pass-through replacement."""

    def command_ports(self):
        md = self.constants["model"]
        n, m, cn = md["n"], len(md["input_names"]), md["coord_names"]
        rn = cn[:N_RIGID]
        qu, fu = md["coord_units"], md["input_units"]
        outs = ports_from_names(md["input_names"], "output", [f"command {d}" for d in md["input_descriptions"]],
                                units=fu)
        return (
            Port("q", "input", size=n, description=[f"plant coordinate {c} at t_k" for c in cn], unit=qu),
            Port("qd", "input", size=n, description=[f"plant rate of {c} at t_k" for c in cn], unit=rate_units(qu, 1)),
            Port("F0", "input", size=m, description=[f"zero-order {d}" for d in md["input_descriptions"]], unit=fu),
            Port("q_nom", "input", size=N_RIGID, description=[f"zero-order {c}" for c in rn], unit=qu[:N_RIGID]),
            Port("qd_nom", "input", size=N_RIGID, description=[f"zero-order rate of {c}" for c in rn],
                 unit=rate_units(qu[:N_RIGID], 1)),
            *outs,
            Port("F1o", "output", size=m, description=[f"feedforward part of {nm}" for nm in md["input_names"]],
                 unit=fu),
            Port("F1c", "output", size=m, description=[f"feedback part of {nm}" for nm in md["input_names"]],
                 unit=fu),
        )

    def _bind_outputs(self):
        # vector outputs (tau1[1], ...) are stored as arrays: keep (name, index) pairs
        self._out_slots = []
        counts: dict = {}
        for nm in self.constants["model"]["input_names"]:
            base = nm.split("[")[0]
            if "[" in nm:
                self._out_slots.append((base, counts.get(base, 0)))
                counts[base] = counts.get(base, 0) + 1
            else:
                self._out_slots.append((base, None))

    def _write(self, F, F1o, F1c):
        for (base, i), v in zip(self._out_slots, F):
            if i is None:
                setattr(self, base, float(v))
            else:
                getattr(self, base)[i] = float(v)
        self.F1o[:] = F1o
        self.F1c[:] = F1c


class ManeuverPassthroughFmu(_CommandBase):
    """Open-loop pass-through (F = F0): the LQR's replacement in the uncontrolled scene (discrete-time)."""

    def ports(self):
        return (*self.command_ports(), *self.maneuver_ports())

    def _initialize(self):
        self._setup()
        self._bind_outputs()
        self._write(self.F0, np.zeros_like(self.F0), np.zeros_like(self.F0))

    def _do_step(self, t, h):
        self._write(self.F0, np.zeros_like(self.F0), np.zeros_like(self.F0))
        return True


class ManeuverLqrFmu(_CommandBase):
    """Paper 1 discrete time-varying LQR with prescribed degree of stability plus feedforward (discrete-time)."""

    NEEDS_CONNECTED_INPUTS = True

    def ports(self):
        return (
            *self.command_ports(),
            *self.maneuver_ports(),
            *ports_from_params(LqrParams),
            Port("f0_tolerance", "parameter", start=1e-6, unit="1",
                 description="largest accepted difference between the generator's F0 and this design's, "
                             "relative to max(1, |F0|) (N, N m below 1)"),
        )

    def _initialize(self):
        from flexrobot.controllers.maneuver.lqr_design import design
        self._setup()
        self._bind_outputs()
        p = params_from_slave(LqrParams, self)
        self.design = design(self.model, self.man, float(self.period_s), p.alpha, p.q_weight, p.r_weight,
                             p.pn_weight, p.horizon, p.schedule, p.feedforward)
        if p.delay_compensation not in ("none", "predict"):
            raise InvalidParameter("delay_compensation", p.delay_compensation, "choose 'none' or 'predict'")
        # the inputs do not hold connected values yet: publish the command at x = x0 (F1c = 0)
        self._apply(self.start_time, initial=True)

    def _apply(self, t, initial=False):
        """Publish the command F = F0 + F1o + G (x − x0) (see :meth:`_command`)."""
        d = self.design
        N = self.constants["model"]["n"]
        k = int(round(t / d.T))
        kn = min(k, d.k_f)
        predict = str(self.delay_compensation) == "predict"
        unconnected = (not initial and k == 0 and not np.any(self.F0) and not np.any(self.q)
                       and not np.any(self.qd))
        if not initial and not unconnected:
            self._check_f0(t, k)
        if initial or unconnected:
            # initialization, or a master that sets every input to 0 before the first step
            # (fmpy.ssp): the command at x = x0 (F1c = 0) for the interval it will act on
            j = min(k + 1, d.k_f) if (predict and not initial) else kn
            F0, F1o = d.F0[j], d.F1o[j]
            F1c = np.zeros_like(F0)
        elif predict:
            # one-step prediction (a full-sample computation delay): the command published now
            # acts over [t_{k+1}, t_{k+2}); predict x_{k+1} from x_k and the command u_k the plant
            # applies over [t_k, t_{k+1}] (the last one published), on the first-order model
            # (Eqs. 49-53) about the design's nominal, whose residual E0 F1o cancels
            j = min(k + 1, d.k_f)
            x = np.concatenate([self.q, self.qd])
            dx = d.Phi[kn] @ (x - d.x0[kn]) + d.Gam[kn] @ (self._last_command - d.F0[kn] - d.F1o[kn])
            if self._predicted is not None:
                # the last prediction's miss estimates the part of the persistent disturbance
                # that E0 F1o leaves uncancelled (low-passed: gain ``disturbance_gain`` per sample)
                self._w = self._w + float(self.disturbance_gain) * ((x - d.x0[kn]) - self._predicted)
            dx = dx + self._w
            self._predicted = dx
            G = d.G[min(k + 1, len(d.G) - 1)]
            F0, F1o = d.F0[j], d.F1o[j]
            F1c = G @ dx
        else:
            # F0 and the nominal x0 as *received* from the generator (for t_k, see its docs)
            F0 = np.asarray(self.F0, float)
            x0 = np.zeros(2 * N)
            x0[:N_RIGID] = self.q_nom
            x0[N:N + N_RIGID] = self.qd_nom
            x = np.concatenate([self.q, self.qd])
            G = d.G[min(k, len(d.G) - 1)]
            F1c = G @ (x - x0)
            F1o = d.F1o[kn]
        if initial or unconnected:
            self._predicted = None
            self._w = np.zeros(2 * N)
        F = F0 + F1o + F1c
        self._last_command = F
        self._write(F, F1o, F1c)

    def _check_f0(self, t, k):
        """The generator publishes F0 for t_k (a pure time source, published after its step at
        t_{k-1}, or at initialization for k = 0): it must equal this design's F0 at t_k."""
        d = self.design
        F0 = np.asarray(self.F0, float)
        ref = d.F0[min(k, d.k_f)]
        gap = float(np.max(np.abs(F0 - ref)))
        tol = float(self.f0_tolerance) * max(1.0, float(np.max(np.abs(ref))))
        if gap > tol:
            ahead = float(np.max(np.abs(F0 - d.F0[min(k + 1, d.k_f)])))
            if not np.any(F0):
                hint = (": every F0 input reads 0.0 -- the inputs are not connected (this law needs a "
                        "maneuver generator's F0, q_nom, qd_nom and a plant's q, qd)")
            elif ahead <= tol and k < d.k_f:
                hint = (" (it matches t_{k+1}: the generator stepped before this LQR in a Gauss-Seidel "
                        "order; step it after the plant)")
            else:
                hint = ": give both the same maneuver parameters"
            raise InvalidParameter("F0", gap, f"the generator's zero-order forces differ from this LQR's "
                                   f"design at t_k = {t:.6g} s by {gap:.3g}{hint}")

    def _do_step(self, t, h):
        self._apply(self.tick * float(self.period_s))
        return True

    def _get_extra_state(self):
        return {"last_command": np.array(self._last_command),
                "predicted": None if self._predicted is None else np.array(self._predicted)}

    def _set_extra_state(self, state):
        self._last_command = np.array(state["last_command"])
        self._predicted = None if state["predicted"] is None else np.array(state["predicted"])
