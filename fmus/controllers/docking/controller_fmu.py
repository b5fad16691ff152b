"""Paper 2's two docking laws in one FMU: the Liapunov tracker and the vibration control.

The cascade tracker -> vibration -> plant needs the vibration law to cancel the tracker's
command *of the same sample* (paper 2, Eqs. 55/64: through ``u_r``, ``M2``, ``M3``). As two
FMUs this holds only in a zero-delay Gauss-Seidel order; a Jacobi master (libcosim, Ecos,
fmpy.ssp, ``flexrobot run --algorithm jacobi``) hands the vibration law the tracker's command
of the previous sample. In one FMU both laws run in one ``do_step(t_k, T)``, in that order, on
the same inputs at t_k: :meth:`TrackerFmu._do_step` then :meth:`VibrationFmu._do_step`, with
the tracker's fresh ``ur``, ``M2``, ``M3``. Both commands then carry the same delay in every
master; the vibration LQR's ``delay_compensation = predict`` (default) predicts the elastic
state over it.

Ports: the tracker's (:mod:`flexrobot.controllers.docking.tracker_fmu`) and the vibration FMU's
(:mod:`flexrobot.controllers.docking.vibration_fmu`) under their own names, without the vibration FMU's
``ur``, ``M2``, ``M3``, ``Fx`` ... ``M1`` inputs and ``u_*`` relays (internal here); one
``period_s`` (the old name ``T`` stays declared, deprecated), one ``model_signature`` and one
``t_sample``. Discrete-time, period ``period_s``: reads its inputs at t_k, publishes for
[t_k, t_k + T).

A master without initial propagation (fmpy.ssp sets every input to 0.0 before the first step)
hands the first sample nothing: if every input from the plant and the target reads exactly 0
at the first step, the FMU samples the *nominal* initial inputs instead and logs it once (a
warning): the plant at rest in the preset's initial configuration (the plant FMU's ``q0``
default, Eq. 72; its tip deflections and their rates from :meth:`RobotModel.outputs` with zero
input) and the target's pose of Eq. 71 at t_0 without noise or delay
(:func:`flexrobot.blocks.target.measure`). In a master that propagates, they are exactly the
values it would deliver; a zero command instead left the plant uncontrolled for two samples
(fmpy.ssp's docking tip peak 57 mm against 36 mm elsewhere).
"""

from __future__ import annotations

from flexrobot.fmi import PERIOD_NAME, FlexrobotSlave
from flexrobot.controllers.docking.tracker_fmu import TrackerFmu
from flexrobot.controllers.docking.vibration_fmu import RELAYED, VibrationFmu
from flexrobot.blocks.target import WORKSPACE as _WORKSPACE

__all__ = ["DockingControllerFmu"]

_INTERNAL = {"ur", "M2", "M3", "Fx", "Fy", "M0", "M1", PERIOD_NAME, "t_sample", "model_signature",
             *(f"u_{k}" for k in RELAYED)}


class DockingControllerFmu(FlexrobotSlave):
    """Liapunov tracker + disturbance compensation and LQR through piezo actuators, paper 2 (flexrobot)."""

    PERIOD_PORT = PERIOD_NAME
    NEEDS_CONNECTED_INPUTS = True
    RENAMED = {"T": PERIOD_NAME}
    PARAM_STARTS = VibrationFmu.PARAM_STARTS

    @classmethod
    def resolve_constants(cls, constants):
        return VibrationFmu.resolve_constants(constants)

    def ports(self):
        vib = tuple(p for p in VibrationFmu.ports(self) if p.name not in _INTERNAL)
        return (*TrackerFmu.ports(self), *vib)

    def _relay(self):
        pass  # no relay: the plant reads the tracker's outputs of this FMU directly

    def _initialize(self):
        TrackerFmu._initialize(self)
        VibrationFmu._initialize(self)

    def _unconnected(self) -> bool:
        """All the plant's and the target's inputs read exactly 0 at the first step: a master
        that sets every input to 0.0 before the first step (fmpy.ssp) and no value yet."""
        import numpy as np

        return self.tick == 0 and not any(np.any(getattr(self, n)) for n in ("qr", "qdr", "q", "qd", "yt"))

    def _sample_nominal_inputs(self, t: float) -> None:
        """Set the inputs to the nominal initial values (see the module docstring)."""
        import numpy as np

        from flexrobot.blocks.target import TargetParams, measure
        from flexrobot.robot.factories import model_for

        c = self.constants
        m = model_for(c["preset"], c["modes"], c["family"])
        q0 = np.asarray(m.q0, dtype=float)
        x0 = np.concatenate([q0, np.zeros_like(q0)])
        out = m.outputs(t, x0, np.zeros(len(m.input_names)), diagnostics=False)
        self.q[:], self.qd[:] = q0, 0.0
        self.qr[:], self.qdr[:] = q0[:6], 0.0
        self.qu[:] = (out["u12"], out["u23"])
        self.qdu[:] = (out["u12_dot"], out["u23_dot"])
        self.qddu[:] = (out["u12_ddot"], out["u23_ddot"])
        y, yd, ydd = measure(t, TargetParams(**{k: getattr(self._ws, k) for k in _WORKSPACE}), None)
        self.yt[:], self.ydt[:], self.yddt[:] = y, yd, ydd
        self.log_warning(f"{self.instance_name}: every input reads 0 at the first step (a master "
                         f"without initial propagation, e.g. fmpy.ssp): sampling the nominal initial "
                         f"inputs at t = {t:g} s instead (the plant at rest in the preset's initial "
                         f"configuration, the target's Eq. 71 pose)")

    def _do_step(self, t, h):
        if self._unconnected():
            self._sample_nominal_inputs(t)
        TrackerFmu._do_step(self, t, h)      # Fx ... M3, ur of this sample
        return VibrationFmu._do_step(self, t, h)  # tau cancelling them (reads self.ur, M2, M3)

    def _get_extra_state(self):
        return {**TrackerFmu._get_extra_state(self), **VibrationFmu._get_extra_state(self)}

    def _set_extra_state(self, state):
        TrackerFmu._set_extra_state(self, state)
        VibrationFmu._set_extra_state(self, state)
