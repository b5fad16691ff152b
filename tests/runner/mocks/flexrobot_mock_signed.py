"""Mock pass-through y = u carrying a String parameter ``model_signature``."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real, String


class FlexrobotMockSigned(Fmi2Slave):
    """Pass-through with a model signature."""

    author = "flexrobot tests"
    description = "pass-through with model_signature"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.model_signature = "sig-A"
        self.u = 0.0
        self.y = 0.0
        self.register_variable(String("model_signature", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.y = self.u
        return True
