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

__version__ = "0.1.0"
