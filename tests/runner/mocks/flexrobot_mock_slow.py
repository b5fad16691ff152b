"""Mock that takes wall time: y = u + 1 after sleeping ``delay`` seconds in every do_step."""
import time

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class FlexrobotMockSlow(Fmi2Slave):
    """Pass-through ``y = u + 1`` whose do_step sleeps ``delay`` s (signals arrive inside it)."""

    author = "flexrobot tests"
    description = "y = u + 1, sleeping delay s per step"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.delay = 0.001
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("delay", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        time.sleep(self.delay)
        self.y = self.u + 1.0
        return True
