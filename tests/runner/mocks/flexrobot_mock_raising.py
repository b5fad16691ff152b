"""Mock whose own Python code raises: do_step raises ValueError once t_k >= raise_at."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class FlexrobotMockRaising(Fmi2Slave):
    """Pass-through ``y = u`` that raises ``ValueError`` (not a returned status) at t >= raise_at."""

    author = "flexrobot tests"
    description = "raises ValueError at t >= raise_at"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.raise_at = 0.5
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("raise_at", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        if current_time >= self.raise_at - 1e-12:
            raise ValueError(f"math domain error at t={current_time:g} (raise_at={self.raise_at:g})")
        self.y = self.u
        return True
