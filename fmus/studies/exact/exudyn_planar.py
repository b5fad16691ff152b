"""A geometrically exact reference of paper 2's robot: Exudyn ANCF cables (issue 15, item 3).

The robot of the ``chen1993`` preset (paper 2 §7, Eq. 70) built from Exudyn's
``ObjectANCFCable2D`` elements (Gerstmayr's absolute nodal coordinate formulation: exact
planar kinematics, axial strain and bending curvature of the centre line), for the torque
case of issue 15:

* base: a rigid body, m0 = 40 kg, J0 = I_x + I_y = 416.666 kg·m² about its centre, at the
  origin; hinge 1 at (0, L0 = 2.5 m) in the base frame;
* arms: 10 m, ρA = 1 kg/m, EI = 1e4 N·m², n_el cable elements each, axial stiffness EA
  (default 1e9 N: nearly inextensible);
* end-effector: a uniform bar, m3 = 2 kg, L3 = 2 m, centroidal inertia m3 L3²/12, hinged at
  its near end; the reported point is its far end;
* frames: an arm's frame is its root tangent (the clamped hub is the root node's slope, which
  carries the joint torque); joint 2 joins arm 1's tip node to arm 2's root node, joint 3
  arm 2's tip node to the bar (revolute joints, ``ObjectJointRevolute2D``); joints 2 and 3
  are free, so arm 2's angle measured from arm 1's tip tangent (paper 2, Eq. 18) needs no
  torque element;
* load: M1(t) = 100 s sin(πt) N·m for t ≤ 2 s, then 0 (s = ``torque_scale``), +M1 on arm 1's
  root (a rigid marker on the first element, orientation from its slope) and −M1 on the
  base; no gravity, the robot floats;
* start: at rest and undeformed at θ0 = 0, θ1 = π/2, θ2 = 0.4775π, θ3 = π/4 (paper 2,
  Eq. 72 with the base moved to the origin): the end-effector starts at
  (2.120483, 23.889242) m.

Numerics (the pitfalls of issue 15): implicit generalized-α, spectral radius ρ∞ = 0.9, full
Newton (Jacobian every iteration); Newton's absolute tolerance 4 × 2.5e-14·EA·(n_el/16)^1.5
(4 × the round-off floor of the residual, which grows with EA); the outputs are sampled by
sensors after each step (a pre-step user function would see the step's end time with the
state still at its start).

Exudyn is a test extra (``pip install flexrobot[test]``) and is imported lazily: this module
is for tests and benches only, never for an FMU.
"""

from __future__ import annotations

import math

import numpy as np

#: the torque case: M1 = TORQUE_AMPLITUDE sin(πt) for t ≤ TORQUE_DURATION
TORQUE_AMPLITUDE = 100.0
TORQUE_DURATION = 2.0
#: start of the rigid coordinates (paper 2, Eq. 72, base at the origin): θ0, θ1, θ2, θ3
THETA0 = (0.0, 0.5 * math.pi, 0.4775 * math.pi, 0.25 * math.pi)
#: end-effector start, base at the origin [m] (issue 15)
EE_START = (2.120483, 23.889242)


def torque(t: float, scale: float = 1.0) -> float:
    """M1(t) of the torque case [N m]: 100 s sin(πt) for 0 ≤ t ≤ 2 s, else 0."""
    return scale * TORQUE_AMPLITUDE * math.sin(math.pi * t) if 0.0 <= t <= TORQUE_DURATION else 0.0


def newton_abs_tolerance(EA: float, n_el: int) -> float:
    """Newton's absolute residual tolerance, 4 × the round-off floor 2.5e-14·EA·(n_el/16)^1.5."""
    return 4.0 * 2.5e-14 * EA * (n_el / 16.0) ** 1.5


def _import_exudyn():
    try:
        import exudyn
        import exudyn.itemInterface as ii
    except ImportError as exc:                       # pragma: no cover - depends on the host
        raise ImportError("the exact reference needs Exudyn: pip install 'flexrobot[test]' "
                          "(exudyn 1.13)") from exc
    return exudyn, ii


def robot_data():
    """The chen1993 preset's parameters used by the reference (one source of truth)."""
    from ...robot.presets import preset
    p = preset("chen1993")
    return dict(m0=p.base_mass, J0=p.base_J, L0=p.hinge_y, L1=p.arm1_length, L2=p.arm2_length,
                rhoA1=p.arm1_mass / p.arm1_length, rhoA2=p.arm2_mass / p.arm2_length,
                EI1=p.arm1_EI, EI2=p.arm2_EI, m3=p.ee_mass, L3=p.ee_length,
                J3=p.ee_mass * p.ee_length ** 2 / 12.0)


def simulate_torque_case(n_el: int = 32, h: float = 2e-3, stop: float = 5.0, torque_scale: float = 1.0,
                         EA: float = 1e9, rho_inf: float = 0.9, sample: float | None = None,
                         modified_newton: bool = False) -> dict:
    """Run the torque case on the ANCF model; return the sampled trajectory.

    Parameters
    ----------
    n_el : int
        Cable elements per arm.
    h : float
        Time step of the generalized-α integrator [s].
    stop : float
        End time [s].
    torque_scale : float
        Factor s on the torque, M1 = 100 s sin(πt) [-].
    EA : float
        Axial stiffness of the arms [N].
    rho_inf : float
        Spectral radius at infinity of generalized-α.
    sample : float, optional
        Sampling period of the returned arrays [s] (a multiple of ``h``; default every step).
    modified_newton : bool
        Use modified Newton (Jacobian kept between iterations); the reference uses full Newton.

    Returns
    -------
    dict of ndarray
        ``t`` [s]; ``ee_x``, ``ee_y`` the end-effector point [m] (base started at the origin);
        ``u12``, ``u23`` the tip deflections normal to each arm's root tangent [m]; ``a12``,
        ``a23`` the tips' displacements along the root tangents minus the arm lengths [m]
        (the foreshortening plus the axial strain); ``theta1``, ``theta2`` the root-tangent
        angles [rad]; ``base_x``, ``base_y``, ``theta0`` the base pose; and ``cpu`` the
        process time of the solve [s] (a scalar), ``exudyn_version``.
    """
    import time

    exu, ii = _import_exudyn()
    d = robot_data()
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()

    # --- base ----------------------------------------------------------------------------
    nBase = mbs.AddNode(ii.NodeRigidBody2D(referenceCoordinates=[0.0, 0.0, THETA0[0]]))
    oBase = mbs.AddObject(ii.ObjectRigidBody2D(physicsMass=d["m0"], physicsInertia=d["J0"], nodeNumber=nBase))

    # --- arms ----------------------------------------------------------------------------
    def add_arm(start, theta, L, rhoA, EI):
        c, s = math.cos(theta), math.sin(theta)
        le = L / n_el
        nodes = [mbs.AddNode(ii.NodePoint2DSlope1(referenceCoordinates=[start[0] + i * le * c,
                                                                          start[1] + i * le * s, c, s]))
                 for i in range(n_el + 1)]
        elems = [mbs.AddObject(ii.ObjectANCFCable2D(physicsLength=le, physicsMassPerLength=rhoA,
                                                    physicsBendingStiffness=EI, physicsAxialStiffness=EA,
                                                    nodeNumbers=[nodes[i], nodes[i + 1]]))
                 for i in range(n_el)]
        return nodes, elems, (start[0] + L * c, start[1] + L * s)

    hinge1 = (-math.sin(THETA0[0]) * d["L0"], math.cos(THETA0[0]) * d["L0"])
    n1, e1, tip1 = add_arm(hinge1, THETA0[1], d["L1"], d["rhoA1"], d["EI1"])
    n2, e2, tip2 = add_arm(tip1, THETA0[2], d["L2"], d["rhoA2"], d["EI2"])

    # --- end-effector bar (node at its centre) --------------------------------------------
    c3, s3 = math.cos(THETA0[3]), math.sin(THETA0[3])
    half = 0.5 * d["L3"]
    nEE = mbs.AddNode(ii.NodeRigidBody2D(referenceCoordinates=[tip2[0] + half * c3, tip2[1] + half * s3, THETA0[3]]))
    oEE = mbs.AddObject(ii.ObjectRigidBody2D(physicsMass=d["m3"], physicsInertia=d["J3"], nodeNumber=nEE))

    # --- joints ----------------------------------------------------------------------------
    def node_marker(n):
        return mbs.AddMarker(ii.MarkerNodePosition(nodeNumber=n))

    mHinge = mbs.AddMarker(ii.MarkerBodyPosition(bodyNumber=oBase, localPosition=[0.0, d["L0"], 0.0]))
    mbs.AddObject(ii.ObjectJointRevolute2D(markerNumbers=[mHinge, node_marker(n1[0])]))
    mbs.AddObject(ii.ObjectJointRevolute2D(markerNumbers=[node_marker(n1[-1]), node_marker(n2[0])]))
    mEEnear = mbs.AddMarker(ii.MarkerBodyPosition(bodyNumber=oEE, localPosition=[-half, 0.0, 0.0]))
    mbs.AddObject(ii.ObjectJointRevolute2D(markerNumbers=[node_marker(n2[-1]), mEEnear]))

    # --- joint torque M1: +M1 on arm 1's root, −M1 on the base -----------------------------
    mRoot = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=e1[0], localPosition=[0.0, 0.0, 0.0]))
    mBaseR = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=oBase, localPosition=[0.0, 0.0, 0.0]))

    def load_arm(mbs_, t, load):
        return [0.0, 0.0, torque(t, torque_scale)]

    def load_base(mbs_, t, load):
        return [0.0, 0.0, -torque(t, torque_scale)]

    mbs.AddLoad(ii.LoadTorqueVector(markerNumber=mRoot, loadVector=[0, 0, 0], loadVectorUserFunction=load_arm))
    mbs.AddLoad(ii.LoadTorqueVector(markerNumber=mBaseR, loadVector=[0, 0, 0], loadVectorUserFunction=load_base))

    # --- sensors (sampled after each step) --------------------------------------------------
    OVT = exu.OutputVariableType
    sens = {
        "ee": mbs.AddSensor(ii.SensorBody(bodyNumber=oEE, localPosition=[half, 0.0, 0.0],
                                          outputVariableType=OVT.Position, storeInternal=True, writeToFile=False)),
        "base": mbs.AddSensor(ii.SensorNode(nodeNumber=nBase, outputVariableType=OVT.Coordinates,
                                            storeInternal=True, writeToFile=False)),
    }
    ref = {}
    for name, n in (("r1", n1[0]), ("t1", n1[-1]), ("r2", n2[0]), ("t2", n2[-1])):
        ref[name] = np.asarray(mbs.GetNode(n)["referenceCoordinates"], float)
        sens[name] = mbs.AddSensor(ii.SensorNode(nodeNumber=n, outputVariableType=OVT.Coordinates,
                                                 storeInternal=True, writeToFile=False))
    mbs.Assemble()

    steps = int(round(stop / h))
    ss = exu.SimulationSettings()
    ti = ss.timeIntegration
    ti.numberOfSteps = steps
    ti.endTime = steps * h
    ti.verboseMode = 0
    ti.generalizedAlpha.spectralRadius = rho_inf
    ti.generalizedAlpha.computeInitialAccelerations = True
    ti.newton.useModifiedNewton = modified_newton
    ti.newton.absoluteTolerance = newton_abs_tolerance(EA, n_el)
    ti.adaptiveStep = False
    ss.solutionSettings.writeSolutionToFile = False
    ss.solutionSettings.sensorsWritePeriod = h if sample is None else sample
    ss.displayStatistics = False
    ss.displayComputationTime = False
    c0 = time.process_time()
    ok = mbs.SolveDynamic(ss, solverType=exu.DynamicSolverType.GeneralizedAlpha)
    cpu = time.process_time() - c0
    if not ok:
        raise RuntimeError(f"Exudyn's generalized-α solve failed (n_el={n_el}, h={h}, EA={EA})")

    data = {k: mbs.GetSensorStoredData(v) for k, v in sens.items()}
    t = data["ee"][:, 0]
    out = {"t": t, "ee_x": data["ee"][:, 1], "ee_y": data["ee"][:, 2]}
    b = data["base"]                                 # the base's reference is (0, 0, θ0)
    out["base_x"], out["base_y"], out["theta0"] = b[:, 1], b[:, 2], b[:, 3] + THETA0[0]
    for k, (root, tip, L) in enumerate((("r1", "t1", d["L1"]), ("r2", "t2", d["L2"])), start=1):
        # sensors give the nodal coordinates [x, y, x', y'] relative to the reference ones
        r, tp = data[root].copy(), data[tip].copy()
        r[:, 1:] += ref[root]
        tp[:, 1:] += ref[tip]
        # coordinates [x, y, x', y']: the root tangent is the slope vector of the root node
        sl = r[:, 3:5] / np.linalg.norm(r[:, 3:5], axis=1)[:, None]
        dx, dy = tp[:, 1] - r[:, 1], tp[:, 2] - r[:, 2]
        out[f"theta{k}"] = np.unwrap(np.arctan2(sl[:, 1], sl[:, 0]))
        tag = "u12" if k == 1 else "u23"
        out[tag] = -sl[:, 1] * dx + sl[:, 0] * dy
        out["a" + tag[1:]] = sl[:, 0] * dx + sl[:, 1] * dy - L
    out["cpu"] = cpu
    out["exudyn_version"] = exu.__version__
    return out
