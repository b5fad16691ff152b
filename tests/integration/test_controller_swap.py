"""Swapping a controller (issue 13 item 5): a third-party pythonfmu controller that imports
nothing from flexrobot, swapped into ``maneuver`` with ``--replace``, against a monolithic
loop of the same law on the robot model; a wrong FMU gets one summary line first."""

from __future__ import annotations

import importlib.util
import logging
from pathlib import Path

import numpy as np
import pytest

from flexrobot.cli import main
from flexrobot.runner import run_scene

pytestmark = pytest.mark.integration
HERE = Path(__file__).resolve().parent / "thirdparty"
STOP = 4.0


def build(script: str, dest: Path) -> Path:
    from pythonfmu.builder import FmuBuilder

    return Path(FmuBuilder.build_FMU(HERE / script, dest=dest))


@pytest.fixture(scope="module")
def pd_fmu(tmp_path_factory):
    return build("pd_controller.py", tmp_path_factory.mktemp("pd"))


def pd_law():
    spec = importlib.util.spec_from_file_location("thirdparty_pd_controller", HERE / "pd_controller.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.law


def test_third_party_scripts_import_only_numpy_pythonfmu_and_the_stdlib():
    import ast
    import sys

    for f in HERE.glob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module]
                for name in names:
                    top = name.split(".")[0]
                    assert top in {"numpy", "pythonfmu"} or top in sys.stdlib_module_names, (f.name, name)


def ssd_bindings(comp: str) -> list[str]:
    """The variables the maneuver SSD binds on ``comp`` (e.g. period_s)."""
    from flexrobot.runner.scenes import resolve_scene
    from flexrobot.runner.structure import parse_scene

    (c,) = [c for c in parse_scene(resolve_scene("maneuver")).components if c.name == comp]
    return [b.variable for b in c.bindings]


def monolithic_pd(t_end: float):
    """The PD law of pd_controller.py closed around the robot model directly: the generator's
    nominal state and zero-order forces at t_k, the command held over [t_k, t_k+1] and the
    plant's integrator as the maneuver scene binds it (since issue 14: DOP853-fixed, 2.5 ms
    sub-steps, compiled whole steps; the adaptive-solver arguments are the plant's defaults)."""
    from flexrobot.controllers.maneuver.plan import Maneuver, nominal_state, zero_order_forces
    from flexrobot.numerics.integrator import Stepper
    from flexrobot.plant.plant_fmu import PlantFmu
    from flexrobot.robot.factories import model_for
    from flexrobot.runner.timegrid import TimeGrid
    from flexrobot.studies.maneuver.loop import ee_errors

    law = pd_law()
    model, man, T = model_for("lim1992", 5, "quasi-comparison"), Maneuver(), 0.01
    n = model.n
    from flexrobot.studies.maneuver.scenes import FIXED_MAX_STEP, FIXED_METHOD

    st = Stepper(model.derivatives, method=FIXED_METHOD, rtol=PlantFmu.DEFAULT_RTOL,
                 atol=PlantFmu.DEFAULT_ATOL, max_step=FIXED_MAX_STEP, jac=model.jacobian,
                 name="monolithic", max_internal_steps=PlantFmu.MAX_INTERNAL_STEPS,
                 whole_step=getattr(model, "whole_step", None))
    st.reset(0.0, np.concatenate([model.q0, model.qd0]))
    K = int(round(t_end / T))
    # the master's communication points and steps (flexrobot.runner.timegrid): this PD loop is
    # so sensitive that the last bit of t or h grows to 0.17 m over 4 s
    grid = TimeGrid(0.0, T)
    ts, X = grid.times(K + 1), [st.x.copy()]
    for k in range(K):
        t = grid.time(k)
        qn, qdn, qddn = nominal_state(model, man, t)
        F0, _ = zero_order_forces(model, qn, qdn, qddn)
        u = law(st.x[:n], st.x[n:], F0, qn[:6], qdn[:6])
        st.t = t
        X.append(st.step(grid.time(k + 1) - t, u).copy())
    X = np.array(X)
    return ts, X, ee_errors(model, man, ts, X)


def test_pd_swap_equals_the_monolithic_pd_loop(pd_fmu, caplog, capsys):
    with caplog.at_level(logging.WARNING, logger="flexrobot.runner"):
        r = run_scene("maneuver", replace={"controller": pd_fmu}, stop=STOP)
    dropped = [rec.getMessage() for rec in caplog.records if "dropped" in rec.getMessage()]
    assert len(dropped) == len(ssd_bindings("controller"))
    ts, X, err = monolithic_pd(STOP)
    from flexrobot.studies.maneuver.metrics import planned

    _, ref = planned(r, r.time)
    scene_err = np.hypot(r["plant.xe"] - ref[:, 0], r["plant.ye"] - ref[:, 1])
    assert len(scene_err) == len(err)
    diff = float(np.abs(scene_err - err).max())
    m = r.metrics
    after = ts >= 2.5 - 1e-9
    with capsys.disabled():
        print(f"\nPD swap, maneuver to {STOP} s: scene vs monolithic end-effector error (m)")
        print(f"  ee_error_max_m           {m['ee_error_max_m']:.12e}  {err.max():.12e}")
        print(f"  ee_error_settling_max_m  {m['ee_error_settling_max_m']:.12e}  {err[after].max():.12e}")
        print(f"  ee_error_end_m           {m['ee_error_end_m']:.12e}  {err[-1]:.12e}")
        print(f"  max |difference| over {len(err)} samples: {diff:.3e} m; "
              f"q[1..16] max |diff| {np.abs(np.column_stack([r[f'plant.q[{i}]'] for i in range(1, 17)]) - X[:, :16]).max():.3e}")
    assert diff <= 1e-9
    assert m["ee_error_max_m"] == pytest.approx(err.max(), abs=1e-9)
    assert m["ee_error_settling_max_m"] == pytest.approx(err[after].max(), abs=1e-9)
    # the metrics reflect the new law: not the LQR's
    lqr = run_scene("maneuver", stop=STOP).metrics
    with capsys.disabled():
        print(f"  (the scene's own LQR: ee_error_max_m {lqr['ee_error_max_m']:.6e})")
    assert abs(lqr["ee_error_max_m"] - m["ee_error_max_m"]) > 1e-3


def test_scene_bindings_the_replacement_lacks_are_dropped_with_one_warning_each(pd_fmu, caplog):
    with caplog.at_level(logging.WARNING, logger="flexrobot.runner"):
        r = run_scene("maneuver-alpha1", replace={"controller": pd_fmu}, stop=0.05)
    dropped = [rec.getMessage() for rec in caplog.records if "dropped" in rec.getMessage()]
    names = ssd_bindings("controller") + ["alpha"]                  # the SSD's, then the set's
    assert len(dropped) == len(names) and all("\n" not in d for d in dropped)
    for name, line in zip(names, dropped):
        assert f"controller.{name} = " in line and "ThirdPartyPdController.fmu has no variable" in line
    assert r.steps == 5
    # --set is the user's own word: a name the replacement lacks stays an error
    assert main(["run", "maneuver", "--replace", f"controller={pd_fmu}", "--set", "controller.alpha=1",
                 "--stop", "0.02", "--quiet"]) == 2


def test_a_wrong_fmu_gets_one_summary_line_first(tmp_path, capsys):
    wrong = build("wrong_controller.py", tmp_path)
    code = main(["run", "maneuver", "--replace", f"controller={wrong}", "--stop", "0.02", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    problems = [ln.strip()[2:] for ln in err.splitlines() if ln.strip().startswith("- ")]
    assert problems[0].startswith(f"{wrong.name} lacks 42 of the 54 inputs the scene wires, e.g. q[7]"), err
    assert sum("lacks" in p for p in problems) == 1
    assert len(problems) > 42                                   # then the details
