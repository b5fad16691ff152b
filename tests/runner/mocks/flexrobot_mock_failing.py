"""Mock that fails mid-run: do_step returns False (fmi2Discard) once t_k >= fail_at."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status


class FlexrobotMockFailing(Fmi2Slave):
    """Pass-through y = u that discards its step at t >= fail_at (with an error log)."""

    author = "flexrobot tests"
    description = "fails at t >= fail_at"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.fail_at = 0.5
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("fail_at", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        if current_time >= self.fail_at - 1e-12:
            self.log(f"deliberate failure at t={current_time:g}", status=Fmi2Status.error)
            return False
        self.y = self.u
        return True
