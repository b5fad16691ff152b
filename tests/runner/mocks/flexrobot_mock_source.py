"""Mock source: ``y = offset + slope * t_k`` (discrete; publishes over [t_k, t_k + h))."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class FlexrobotMockSource(Fmi2Slave):
    """Ramp source. Parameters offset, slope; output y."""

    author = "flexrobot tests"
    description = "ramp source y = offset + slope*t_k (discrete)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.offset = 1.0
        self.slope = 0.0
        self.y = 0.0
        self.register_variable(Real("offset", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.register_variable(Real("slope", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def exit_initialization_mode(self):
        self.y = self.offset

    def do_step(self, current_time, step_size):
        self.y = self.offset + self.slope * current_time
        return True
