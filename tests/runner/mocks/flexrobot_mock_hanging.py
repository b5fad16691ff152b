"""Mock that never returns from do_step once t_k >= hang_at (a hung component)."""
import signal
import time

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real


class FlexrobotMockHanging(Fmi2Slave):
    """Pass-through ``y = u`` whose do_step blocks for ever at t >= hang_at.

    ``block_signals = 1`` also blocks every signal it can in the stuck call, like a component
    stuck in C code that never gives control back to Python.
    """

    author = "flexrobot tests"
    description = "blocks in do_step at t >= hang_at"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.hang_at = 0.5
        self.block_signals = 0
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("hang_at", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        self.register_variable(Integer("block_signals", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        if current_time >= self.hang_at - 1e-12:
            if self.block_signals:
                signal.pthread_sigmask(signal.SIG_BLOCK, set(signal.Signals) - {signal.SIGKILL, signal.SIGSTOP})
            while True:
                time.sleep(3600.0)
        self.y = self.u
        return True
