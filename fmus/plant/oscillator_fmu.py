"""Demo FMU: a damped mass-spring oscillator (exercises the adapter base, integrator and build).

Equation: ``mass * a + damping * v + stiffness * x = F``, state ``[x, v]``. With F = 0 and
damping^2 < 4 mass stiffness the exact solution is
``x(t) = e^{-zeta w t} (x0 cos(wd t) + (v0 + zeta w x0)/wd sin(wd t))``, w = sqrt(k/m),
zeta = c / (2 sqrt(k m)), wd = w sqrt(1 - zeta^2).

Ports
-----
Inputs:
    ``F``             force on the mass along x, N (held over each communication step)
Outputs:
    ``x``, ``v``, ``a``  position (m), velocity (m/s), acceleration (m/s^2) along x
    ``energy``        kinetic + spring energy, J
Parameters:
    ``x0``, ``v0``    initial position (m) and velocity (m/s)
    ``mass`` (kg), ``damping`` (N s/m), ``stiffness`` (N/m)
    ``method``, ``rtol``, ``atol``, ``max_step``  integrator settings (see :mod:`.continuous`)
Hidden state:
    the stepper's ``(t, [x, v], h_abs)``.
"""

from __future__ import annotations

import numpy as np

from flexrobot.errors import InvalidParameter
from flexrobot.fmi import Port
from flexrobot.fmi.continuous import ContinuousSlave

__all__ = ["OscillatorFmu"]


class OscillatorFmu(ContinuousSlave):
    """Damped mass-spring oscillator (flexrobot demo FMU)."""

    HAS_JACOBIAN = True

    def ports(self):
        return (
            Port("F", "input", unit="N", description="force on the mass along the inertial x axis, N"),
            Port("x", "output", unit="m", description="position of the mass along the inertial x axis, m"),
            Port("v", "output", unit="m/s", description="velocity of the mass along x, m/s"),
            Port("a", "output", unit="m/s2", description="acceleration of the mass along x, m/s^2"),
            Port("energy", "output", unit="J", description="kinetic plus spring energy, J"),
            Port("x0", "parameter", unit="m", start=float(self.constants.get("x0", 1.0)),
                 description="initial position, m"),
            Port("v0", "parameter", unit="m/s", start=0.0, description="initial velocity, m/s"),
            Port("mass", "parameter", unit="kg", start=1.0, description="mass, kg"),
            Port("damping", "parameter", unit="N.s/m", start=0.1, description="viscous damping coefficient, N s/m"),
            Port("stiffness", "parameter", unit="N/m", start=4.0, description="spring stiffness, N/m"),
            *self.integrator_ports(),
        )

    def _check_parameters(self) -> None:
        super()._check_parameters()
        for field in ("mass", "stiffness"):
            if not getattr(self, field) > 0.0:
                raise InvalidParameter(field, getattr(self, field), "must be > 0", self.instance_name)

    def _x0(self):
        return np.array([self.x0, self.v0])

    def _input_vector(self):
        return np.array([self.F])

    def _rhs(self, t, x, u):
        return np.array([x[1], (u[0] - self.damping * x[1] - self.stiffness * x[0]) / self.mass])

    def _jacobian(self, t, x, u):
        return np.array([[0.0, 1.0], [-self.stiffness / self.mass, -self.damping / self.mass]])

    def _publish(self, t, x, u):
        self.x, self.v = float(x[0]), float(x[1])
        self.a = float(self._rhs(t, x, u)[1])
        self.energy = 0.5 * self.mass * self.v ** 2 + 0.5 * self.stiffness * self.x ** 2
