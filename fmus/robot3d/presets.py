"""3-D versions of the seed's robots, built from the planar presets of
:mod:`flexrobot.robot.presets`, and the maps between planar and 3-D states and inputs.

The seed gives no 3-D data. Every value added here (stated again in docs/plant3d.md):

* arms: the planar EI is taken for both bending planes (EI_y = EI_z); the cross-section is
  a thin-walled circular aluminium tube (E = 70 GPa, G = 26 GPa, ρ = 2700 kg/m³, shear factor
  k = 0.5) whose EI and mass per length are the planar ones (:func:`tube_section`); that fixes
  GJ, kGA and the section inertias ∫ρη²dA = ∫ρζ²dA;
* base: ∫z² dm = min(∫x² dm, ∫y² dm) (planar data give only ∫x², ∫y²); its centroid and the
  first hinge lie in the z = 0 plane;
* end-effector: ∫x² = ∫y² = ∫z² = J/2 about its centroid (the planar model splits its polar
  inertia J the same way between ∫x² and ∫y²);
* hinges: ``"planar"`` — one rotation about z per hinge (the planar robot); ``"spatial"`` —
  shoulder "zy" (azimuth, elevation), elbow "zy", wrist "zyx";
* chen1993's piezoelectric pairs at the planar positions, one pair (about y and z) each;
  lim1992's torquers M5…M8 at the planar positions, 3 components each.
"""

from __future__ import annotations

import math

import numpy as np

from flexrobot.errors import InvalidParameter
from flexrobot.robot.params import RobotParams
from flexrobot.robot.presets import preset as planar_preset
from flexrobot.robot3d.rotations import euler_matrix, matrix_to_quat
from flexrobot.robot3d.spec import Chain3D, FlexibleBody3D, Hinge3D, RigidBody3D

HINGE_SETS = {"planar": ("z", "z", "z"), "spatial": ("zy", "zy", "zyx")}

#: aluminium tube data used to complete the arms' cross-sections
ALUMINIUM = dict(E=70e9, G=26e9, rho=2700.0, k=0.5)


def tube_section(EI: float, mass_per_length: float, E=ALUMINIUM["E"], G=ALUMINIUM["G"],
                 rho=ALUMINIUM["rho"], k=ALUMINIUM["k"]) -> dict:
    """Section data of a thin-walled circular tube with bending stiffness EI and mass per length
    ρA: I = EI/E, A = ρA/ρ, radius² = 2I/A, polar I_p = 2I.

    Returns GJ = G I_p, kGA_y = kGA_z = k G A, rho_Iy = rho_Iz = ρ I."""
    I = EI / E
    A = mass_per_length / rho
    return dict(GJ=G * 2 * I, kGA_y=k * G * A, kGA_z=k * G * A, rho_Iy=rho * I, rho_Iz=rho * I)


def chain_from_planar(p: RobotParams, theory: str = "euler-bernoulli", torsion: int = 0,
                      modes_z: int | None = None, hinges: str = "planar", attitude: str = "euler",
                      rotatory_inertia: bool | None = None, section: dict | None = None,
                      name: str | None = None) -> Chain3D:
    """The 3-D chain of a planar preset's robot: base, arm A, arm B, end-effector.

    ``torsion`` is the number of torsion functions (0: off); ``modes_z`` the number of
    out-of-plane bending functions (default: as many as in-plane)."""
    if hinges not in HINGE_SETS:
        raise InvalidParameter("hinges", hinges, f"choose from {sorted(HINGE_SETS)}")
    jxx, jyy = p.base_Jxx, p.base_Jyy
    base = RigidBody3D("base", p.base_mass, (p.base_cx, p.base_cy, 0.0), (jxx, jyy, min(jxx, jyy)))
    arms = []
    for k, (L, m, EI, n) in enumerate(((p.arm1_length, p.arm1_mass, p.arm1_EI, p.modes1),
                                       (p.arm2_length, p.arm2_mass, p.arm2_EI, p.modes2))):
        mu = m / L
        sec = dict(section) if section else tube_section(EI, mu)
        arms.append(FlexibleBody3D(f"arm{k + 1}", L, mu, EI, EI, theory=theory, modes_y=n,
                                   modes_z=n if modes_z is None else modes_z, modes_torsion=int(torsion),
                                   rotatory_inertia=rotatory_inertia, family=p.family,
                                   normalized=p.normalized, **sec))
    half = 0.5 * p.ee_J
    ee = RigidBody3D("end_effector", p.ee_mass, (p.ee_cx, 0.0, 0.0), (half, half, half))
    axes = HINGE_SETS[hinges]
    hs = (Hinge3D(axes[0], offset=(p.hinge_x, p.hinge_y, 0.0)), Hinge3D(axes[1]), Hinge3D(axes[2]))
    if p.actuators == "lim1992":
        tq = tuple((1 if j < 2 else 2, x) for j, x in enumerate(p.torquer_positions))
        pz, frame = (), "body"
    else:
        tq = ()
        pz = tuple((1, x) for x in p.piezo_positions1) + tuple((2, x) for x in p.piezo_positions2)
        frame = "inertial"
    return Chain3D(name or f"{p.preset}-3d-{hinges}", (base, arms[0], arms[1], ee), hs, attitude=attitude,
                   base_force_frame=frame, torquers=tq, piezos=pz, ee_point=(p.ee_length, 0.0, 0.0),
                   meta={"planar_preset": p.preset})


def preset3d(name: str, modes: int | None = None, family: str | None = None, **kw) -> Chain3D:
    """3-D chain of a named planar preset (``lim1992`` | ``chen1993``); ``kw`` go to
    :func:`chain_from_planar`."""
    return chain_from_planar(planar_preset(name, modes=modes, family=family), **kw)


# ----------------------------------------------------------------------------------------
# planar <-> 3-D maps (planar special case)
# ----------------------------------------------------------------------------------------
def planar_state(model, p: RobotParams, q, qd) -> np.ndarray:
    """3-D state x = [q, v] of a planar state (q, q̇) of :class:`flexrobot.robot.model.RobotModel`
    for a chain built by :func:`chain_from_planar` with ``hinges="planar"``.

    Planar angles are absolute; 3-D hinge angles are relative to the predecessor's tip
    cross-section: θ_B − θ_A − Φ_A'(ℓ)η_A (paper 2's M2 coordinate), and so on."""
    q = np.asarray(q, float)
    qd = np.asarray(qd, float)
    nA, nB = p.modes1, p.modes2
    etaA, etaB = q[6:6 + nA], q[6 + nA:]
    detaA, detaB = qd[6:6 + nA], qd[6 + nA:]
    fa, fb = model.flex[1], model.flex[2]
    sA = fa.by.eval(p.arm1_length, 1)
    sB = fb.by.eval(p.arm2_length, 1)
    X = np.zeros(model.nq)
    V = np.zeros(model.nv)
    X[0:2] = q[0:2]
    th0 = q[2]
    if model.na == 4:
        X[3:7] = matrix_to_quat(euler_matrix((2,), (th0,)))
    else:
        X[3:6] = 0.0
        ax = model.base_axes
        if ax[0] != 2:
            raise InvalidParameter("euler_axes", model.chain.euler_axes, "planar map needs a z-first sequence")
        X[3] = th0
    X[model.hq[0]] = q[3] - th0
    X[model.hq[1]] = q[4] - q[3] - sA @ etaA
    X[model.hq[2]] = q[5] - q[4] - sB @ etaB
    X[model.eq[1]][:0] = 0
    X[model.eq[1].start + fa.sl["uy"].start:model.eq[1].start + fa.sl["uy"].stop] = etaA
    X[model.eq[2].start + fb.sl["uy"].start:model.eq[2].start + fb.sl["uy"].stop] = etaB
    c, s = math.cos(th0), math.sin(th0)
    V[0] = c * qd[0] + s * qd[1]
    V[1] = -s * qd[0] + c * qd[1]
    V[5] = qd[2]
    V[model.hv[0]] = qd[3] - qd[2]
    V[model.hv[1]] = qd[4] - qd[3] - sA @ detaA
    V[model.hv[2]] = qd[5] - qd[4] - sB @ detaB
    V[model.ev[1].start + fa.sl["uy"].start:model.ev[1].start + fa.sl["uy"].stop] = detaA
    V[model.ev[2].start + fb.sl["uy"].start:model.ev[2].start + fb.sl["uy"].stop] = detaB
    return np.concatenate([X, V])


def planar_inputs(model, p: RobotParams, F) -> np.ndarray:
    """3-D input vector of a planar input vector F (order of the planar model's input_names)."""
    F = np.asarray(F, float)
    u = np.zeros(model.nu)
    u[0], u[1] = F[0], F[1]                     # Fx1, Fy1 (body) or Fx, Fy (inertial)
    u[5] = F[2]                                 # M1 / M0: external moment on the base, about z
    u[6], u[7], u[8] = F[3], F[4], F[5]         # hinge torques
    if p.actuators == "lim1992":
        for j in range(4):                      # torquers M5..M8, about z
            u[9 + 3 * j + 2] = F[6 + j]
    else:
        n = p.modes1 + p.modes2
        for j in range(n):                      # piezo pairs, bending about z
            u[9 + 2 * j + 1] = F[6 + j]
    return u
