"""flexrobot: FMI 2.0 co-simulation components for the flexible space robots of
NASA CR-195910 (Meirovitch & Lim; Chen & Meirovitch; Meirovitch & Stemple, 1994).

Layout (one import namespace):

- ``flexrobot.robot``        planar robot physics: parameters, presets, shape functions,
                             dynamics M(q), h(q, qd), K, E(q), kinematics, linearization
- ``flexrobot.plant``        plant FMU adapter
- ``flexrobot.controllers``  control laws and their FMU adapters
- ``flexrobot.blocks``       small signal blocks (actuators, samplers, target)
- ``flexrobot.runner``       the generic SSP co-simulation master and the CLI
"""

import os as _os

# The matrices here are small (N ≤ ~70): BLAS threads only add overhead, and on a loaded
# 2-core machine OpenBLAS's threads made a 42×42 expm 100× slower (19 ms against 0.18 ms,
# measured). Default to one thread unless the user chose otherwise; this must run before
# numpy is first imported to take effect.
for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

__version__ = "0.1.0"
