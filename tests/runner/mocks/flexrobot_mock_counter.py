"""Mock counter: records when it was stepped (decimation checks).

Outputs ``n`` (steps taken), ``last_t`` (t of the last do_step), ``last_h`` (its step size)
and ``held_u`` (the input it read at the last step, for zero-order-hold checks).
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Integer, Real


class FlexrobotMockCounter(Fmi2Slave):
    """Step counter."""

    author = "flexrobot tests"
    description = "records its step times"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.n = 0
        self.last_t = -1.0
        self.last_h = 0.0
        self.held_u = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Integer("n", causality=Fmi2Causality.output))
        self.register_variable(Real("last_t", causality=Fmi2Causality.output))
        self.register_variable(Real("last_h", causality=Fmi2Causality.output))
        self.register_variable(Real("held_u", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.n += 1
        self.last_t = current_time
        self.last_h = step_size
        self.held_u = self.u
        return True
