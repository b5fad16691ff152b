"""Mock no-op FMU (benchmark of master overhead)."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class FlexrobotMockNoop(Fmi2Slave):
    """Does nothing; one output y held at 0."""

    author = "flexrobot tests"
    description = "no-op"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = 0.0
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        return True
