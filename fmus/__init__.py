"""flexrobot: FMI 2.0 co-simulation components for the flexible space robots of
NASA CR-195910 (Meirovitch & Lim; Chen & Meirovitch; Meirovitch & Stemple, 1994).

Layout (one import namespace):

- ``flexrobot.robot``, ``flexrobot.robot3d``  physics: parameters, presets, shape functions,
                             dynamics M(q), h(q, qd), K, E(q), kinematics, model factories
- ``flexrobot.numerics``     integrators, LQR and Riccati solvers, thread limits
- ``flexrobot.fmi``          the FMU adapter base (ports, checks, state) and the continuous slave
- ``flexrobot.plant``        plant FMU adapters
- ``flexrobot.controllers``  control laws and their FMU adapters, by scenario
- ``flexrobot.blocks``       small signal blocks (actuators, samplers, targets)
- ``flexrobot.build``        the FMU builder and registry
- ``flexrobot.studies``      reference loops, metrics, scene generators, sweeps, reports, benches
- ``flexrobot.runner``       the generic SSP co-simulation master (knows no robotics)
- ``flexrobot.cli``          the ``flexrobot`` command (runner + studies commands)

Importing this package changes nothing in the process (no environment variables): thread
limits are scoped, see :mod:`flexrobot.numerics.threads`.
"""

__version__ = "0.1.0"
