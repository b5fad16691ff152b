"""Mock replacement gain: ``y = -k * u`` (same ports as the gain)."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class FlexrobotMockNegGain(Fmi2Slave):
    """Negated gain block. Parameter k; input u; output y."""

    author = "flexrobot tests"
    description = "negated gain y = -k*u (discrete)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k = 1.0
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("k", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.y = -self.k * self.u
        return True
