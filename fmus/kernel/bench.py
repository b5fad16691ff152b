"""Cost of the compiled planar kernel against the numpy reference model.

``python -m flexrobot.kernel.bench [--repeats R] [--quick]`` prints three tables:

1. **Right-hand side** (µs per evaluation of ``RobotModel.derivatives``, and of M, h at once)
   for lim1992 and chen1993 with 5 modes per arm (N = 16), the same chen1993 robot with rigid
   arms (no modes) and with geometric stiffening (``stiffening="foreshortening"``), and a few
   other mode counts, numpy beside compiled, CPU time (``time.process_time``) and wall time.
2. **One step call**: µs per ``Stepper.step`` of one RK4 or DOP853-fixed sub-step, numpy (a
   Python loop of 4 or 12 right-hand sides) beside compiled (one call), and the compiled cost
   per right-hand side that implies.
3. **Whole runs** of the torque case (:func:`torque_case`): seconds of CPU per simulated
   second for RK4 and DOP853-fixed through :class:`~flexrobot.plant.integrator.Stepper`,
   numpy (a Python loop of right-hand sides) beside compiled (one call per step), with the
   end-effector difference between the two.

Every figure is the median of ``--repeats`` interleaved repeats (numpy, compiled, numpy, ...),
and the load average is printed before and after. Nothing here asserts a timing.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time

import numpy as np

#: the torque case of issue 14: paper 2's robot from rest, undeformed, at Eq. 72's rigid
#: configuration; M1 = 100 sin(πt) N·m for t ≤ 2 s, then 0; 5 s
TORQUE_AMPLITUDE = 100.0
TORQUE_END = 2.0
TORQUE_DURATION = 5.0


def torque_input(model, t: float) -> np.ndarray:
    """F at time t of the torque case: M1 = 100 sin(π t) N·m for t ≤ 2 s, else 0 (chen1993
    inputs, paper 2 Eq. 18)."""
    u = np.zeros(len(model.input_names))
    if t <= TORQUE_END:
        u[model.input_names.index("M1")] = TORQUE_AMPLITUDE * math.sin(math.pi * t)
    return u


def torque_case(model, method: str = "RK4", T: float = 2.5e-3, max_step: float = 0.0,
                duration: float = TORQUE_DURATION):
    """Run the torque case in-process, the input held at its value at each communication point
    (as a co-simulation master holds it), integrated by the plant's
    :class:`~flexrobot.plant.integrator.Stepper` (with ``model.whole_step`` when the model has
    the compiled kernel).

    Parameters
    ----------
    model : RobotModel
        A chen1993 model (any modes, family, kernel).
    method : str
        ``RK4`` or ``DOP853-fixed`` (or any Stepper method).
    T : float
        Communication step, s.
    max_step : float
        Largest sub-step, s (0: one sub-step per communication step).

    Returns
    -------
    t : ndarray (K + 1,)
        Communication points, s (integer ticks: t_k = k T).
    X : ndarray (K + 1, 2N)
        State [q, q̇] at the communication points.
    ee : ndarray (K + 1, 2)
        End-effector position (xe, ye), m (paper 2, Eq. 34), from the numpy kinematics.
    """
    from flexrobot.numerics.integrator import Stepper
    from flexrobot.robot.configs import configuration

    if model.params.actuators != "chen1993":
        raise ValueError("the torque case drives paper 2's robot (chen1993 actuators)")
    K = round(duration / T)
    N = model.n
    x0 = np.concatenate([configuration(model, "initial"), np.zeros(N)])
    st = Stepper(model.derivatives, method=method, max_step=max_step, name="torque case",
                 whole_step=model.whole_step)
    st.reset(0.0, x0)
    X = np.empty((K + 1, 2 * N))
    X[0] = x0
    for k in range(K):
        t = k * T
        st.t = t
        X[k + 1] = st.step(T, torque_input(model, t))
    ee = np.array([model.end_effector(x[:N])[:2] for x in X])
    return np.arange(K + 1) * T, X, ee


def _timed(fn, number: int) -> tuple[float, float]:
    """(CPU, wall) seconds per call of ``fn`` over ``number`` calls."""
    c0, w0 = time.process_time(), time.perf_counter()
    for _ in range(number):
        fn()
    return (time.process_time() - c0) / number, (time.perf_counter() - w0) / number


def _loadavg() -> str:
    try:
        return " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        return "n/a"


def bench_state(model, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A fixed, moving, deformed state and a nonzero input (x, u)."""
    rng = np.random.default_rng(seed)
    N = model.n
    q = np.array(model.q0, float)
    q[6:] = 1e-3
    x = np.concatenate([q, 0.05 * rng.standard_normal(N)])
    return x, rng.standard_normal(len(model.input_names))


def rhs_table(variants, repeats: int, number: int):
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot.presets import preset

    rows = []
    for name, modes, family, stiffening in variants:
        p = preset(name, modes=modes, family=family)
        models = {k: RobotModel(p, kernel=k, stiffening=stiffening) for k in ("numpy", "compiled")}
        x, u = bench_state(models["numpy"])
        N = models["numpy"].n
        res = {(k, f): ([], []) for k in models for f in ("rhs", "Mh")}
        for _ in range(repeats):                           # interleaved repeats
            for k, m in models.items():
                for f, fn in (("rhs", lambda m=m: m.derivatives(0.0, x, u)),
                              ("Mh", lambda m=m: m.mass_and_h(x[:N], x[N:]))):
                    c, w = _timed(fn, number)
                    res[(k, f)][0].append(c)
                    res[(k, f)][1].append(w)
        med = {key: (statistics.median(v[0]) * 1e6, statistics.median(v[1]) * 1e6) for key, v in res.items()}
        label = f"{name} n{modes} {family}" + (" stiffened" if stiffening != "none" else "")
        rows.append((label, N, med))
    return rows


def step_call_table(methods, repeats: int, number: int, h: float = 1e-3):
    """µs (CPU, wall) per ``Stepper.step(h, u)`` of one sub-step, chen1993 n5 at the bench state."""
    from flexrobot.numerics.integrator import Stepper
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot.presets import preset

    p = preset("chen1993")
    models = {k: RobotModel(p, kernel=k) for k in ("numpy", "compiled")}
    x, u = bench_state(models["numpy"])
    rows = []
    for method in methods:
        steppers = {}
        for k, m in models.items():
            st = Stepper(m.derivatives, method=method, whole_step=m.whole_step)
            st.reset(0.0, x)
            steppers[k] = st

        res = {k: ([], []) for k in models}
        for _ in range(repeats):
            for k, st in steppers.items():
                def one(st=st):
                    st.t, st.x = 0.0, x
                    st.step(h, u)
                c, w = _timed(one, number)
                res[k][0].append(c * 1e6)
                res[k][1].append(w * 1e6)
        rows.append((method, {k: (statistics.median(v[0]), statistics.median(v[1])) for k, v in res.items()}))
    return rows


def step_table(configs, repeats: int, duration: float):
    from flexrobot.robot.model import RobotModel
    from flexrobot.robot.presets import preset

    p = preset("chen1993")
    rows = []
    for method, T, max_step, stiffening in configs:
        models = {k: RobotModel(p, kernel=k, stiffening=stiffening) for k in ("numpy", "compiled")}
        cpu = {k: [] for k in models}
        wall = {k: [] for k in models}
        ee = {}
        for _ in range(repeats):
            for k, m in models.items():
                c0, w0 = time.process_time(), time.perf_counter()
                _, _, ee[k] = torque_case(m, method, T, max_step, duration)
                cpu[k].append((time.process_time() - c0) / duration)
                wall[k].append((time.perf_counter() - w0) / duration)
        diff = float(np.max(np.hypot(*(ee["numpy"] - ee["compiled"]).T)))
        rows.append((method + (" stiff." if stiffening != "none" else ""), T, max_step, {k: (statistics.median(cpu[k]), statistics.median(wall[k]))
                                           for k in models}, diff))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m flexrobot.kernel.bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="interleaved repeats (median)")
    ap.add_argument("--number", type=int, default=2000, help="calls per right-hand-side timing")
    ap.add_argument("--quick", action="store_true", help="N = 16 only, 1 s of the torque case")
    ns = ap.parse_args(argv)
    from flexrobot.kernel import status

    st = status()
    print(f"compiled kernel: {st['path']} ({'loaded' if st['compiled'] else 'NOT loaded: ' + str(st['reason'])})")
    print(f"load average before: {_loadavg()}")
    variants = [("lim1992", 5, "quasi-comparison", "none"), ("chen1993", 5, "interleaved", "none"),
                ("chen1993", 0, "interleaved", "none"), ("chen1993", 5, "interleaved", "foreshortening")]
    if not ns.quick:
        variants += [("chen1993", 2, "clamped-free", "none"), ("lim1992", 10, "clamped-free", "none"),
                     ("lim1992", 5, "quasi-comparison", "foreshortening")]
    print(f"\nright-hand side and (M, h): µs per call, median of {ns.repeats} interleaved repeats of {ns.number} calls")
    print(f"{'variant':44s} {'N':>3s} | {'rhs numpy cpu':>13s} {'wall':>7s} | {'rhs C cpu':>9s} {'wall':>7s} | "
          f"{'M,h numpy cpu':>13s} {'M,h C cpu':>9s} | {'rhs speed-up':>12s}")
    for label, N, med in rhs_table(variants, ns.repeats, ns.number):
        rn, rc, mn, mc = med[("numpy", "rhs")], med[("compiled", "rhs")], med[("numpy", "Mh")], med[("compiled", "Mh")]
        print(f"{label:44s} {N:3d} | {rn[0]:13.2f} {rn[1]:7.2f} | {rc[0]:9.2f} {rc[1]:7.2f} | "
              f"{mn[0]:13.2f} {mc[0]:9.2f} | {rn[0] / rc[0]:11.1f}x")
    print(f"\none Stepper.step of 1 ms (one sub-step), chen1993 n5: µs per call, median of {ns.repeats} "
          f"interleaved repeats of {max(1, ns.number // 10)} calls")
    print(f"{'method':13s} | {'numpy cpu':>10s} {'wall':>8s} | {'compiled cpu':>12s} {'wall':>8s} | {'per rhs C cpu':>13s} | "
          f"{'speed-up':>8s}")
    for method, med in step_call_table(("RK4", "DOP853-fixed"), ns.repeats, max(1, ns.number // 10)):
        n, c = med["numpy"], med["compiled"]
        stages = 4 if method == "RK4" else 12
        print(f"{method:13s} | {n[0]:10.1f} {n[1]:8.1f} | {c[0]:12.1f} {c[1]:8.1f} | {c[0] / stages:13.2f} | "
              f"{n[0] / c[0]:7.1f}x")
    duration = 1.0 if ns.quick else TORQUE_DURATION
    # DOP853-fixed at 10 ms is beyond its stability limit here (elastic modes up to ~800 rad/s)
    configs = [("RK4", 2.5e-3, 0.0, "none"), ("RK4", 1e-3, 0.0, "none"), ("DOP853-fixed", 5e-3, 0.0, "none"),
               ("DOP853-fixed", 1e-3, 0.0, "none"), ("RK4", 1e-3, 0.0, "foreshortening")]
    print(f"\ntorque case (chen1993 n5 interleaved; 'stiff.': with foreshortening, {duration:g} s): CPU (wall) s "
          f"per simulated second, "
          f"median of {ns.repeats} interleaved repeats")
    print("(a whole run: the stepping loop, the input and the end-effector per step; 'µs/step' is the compiled "
          "run's CPU per communication step)")
    print(f"{'method':13s} {'T [s]':>7s} | {'numpy':>17s} | {'compiled':>17s} | {'µs/step':>8s} | {'speed-up':>8s} | "
          f"{'max |Δee| [m]':>13s}")
    for method, T, max_step, med, diff in step_table(configs, ns.repeats, duration):
        n, c = med["numpy"], med["compiled"]
        print(f"{method:13s} {T:7.1e} | {n[0]:8.4f} ({n[1]:6.4f}) | {c[0]:8.4f} ({c[1]:6.4f}) | {c[0] * T * 1e6:8.1f} | "
              f"{n[0] / c[0]:7.1f}x | {diff:13.2e}")
    print(f"\nload average after: {_loadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
