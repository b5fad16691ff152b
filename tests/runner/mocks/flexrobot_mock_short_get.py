"""Mock whose ``get_real`` answers with fewer values than asked for (a broken slave)."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class FlexrobotMockShortGet(Fmi2Slave):
    """Pass-through ``y = u`` whose ``get_real`` drops the last value when asked for several
    (one value alone is answered correctly: the builder reads the start values one by one)."""

    author = "flexrobot tests"
    description = "get_real returns one value too few when asked for several"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.y = self.u
        return True

    def get_real(self, vrs):
        values = super().get_real(vrs)
        return values[:-1] if len(vrs) > 1 else values
