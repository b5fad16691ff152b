"""Mock that dereferences a null pointer in do_step once t_k >= crash_at (a crashing component)."""
import atexit
import ctypes

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real


class FlexrobotMockSegfault(Fmi2Slave):
    """Pass-through ``y = u`` that reads address 0 (SIGSEGV) at t >= crash_at.

    ``crash_at_exit = 1``: the process segfaults when its interpreter exits instead (an atexit
    handler registered at initialization), after a complete run.
    """

    author = "flexrobot tests"
    description = "SIGSEGV in do_step at t >= crash_at"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.crash_at = 0.5
        self.crash_at_exit = 0
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("crash_at", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        self.register_variable(Integer("crash_at_exit", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def exit_initialization_mode(self):
        if self.crash_at_exit:
            atexit.register(ctypes.string_at, 0)

    def do_step(self, current_time, step_size):
        if current_time >= self.crash_at - 1e-12:
            ctypes.string_at(0)
        self.y = self.u
        return True
