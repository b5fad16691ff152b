"""``flexrobot bench runner [--json] [--repeats N]``: master overhead in µs per FMU step.

Each master runs the same small pythonfmu FMUs, all in this one process:

- ``flexrobot``  -- our runner (:func:`flexrobot.runner.api.run_structure`, Gauss--Seidel);
- ``fmpy_ssp``   -- :func:`fmpy.ssp.simulation.simulate_ssp`;
- ``libcosim``   -- libcosimpy ``CosimExecution.from_ssp_file`` + ``simulate_until``;
- ``fmpy_loop``  -- a plain loop over :class:`fmpy.fmi2.FMU2Slave` (set inputs, ``doStep``,
  get outputs through fmpy's API): the floor for a Python master.

Scenes: ``noop`` (4 no-op FMUs, isolates the master) and ``gain-chain`` (4 gains in a chain,
one Real transfer per connection). Cost per FMU step is measured as the difference between
a long and a short run divided by the extra FMU steps, which removes instantiation and
initialization; the median over ``--repeats`` is reported, and ``--json`` prints
``{"us_per_fmu_step": {...}}`` with the mean over both scenes (``per_scene`` holds each).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

NOOP_SRC = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class FlexrobotBenchNoop(Fmi2Slave):
    """No-op benchmark FMU."""

    description = "no-op"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = 0.0
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        return True
'''

GAIN_SRC = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class FlexrobotBenchGain(Fmi2Slave):
    """Gain benchmark FMU: y = k*u + 1."""

    description = "gain"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k = 0.5
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("k", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.y = self.k * self.u + 1.0
        return True
'''

N_FMUS = 4
H = 0.001


def _build(tmp: Path) -> dict[str, Path]:
    from pythonfmu.builder import FmuBuilder

    out = {}
    for name, src in (("flexrobot_bench_noop", NOOP_SRC), ("flexrobot_bench_gain", GAIN_SRC)):
        script = tmp / f"{name}.py"
        script.write_text(src)
        out[name] = Path(FmuBuilder.build_FMU(script, dest=tmp / "fmus"))
    return out


def _scenes(tmp: Path, fmus: dict[str, Path]) -> dict[str, Path]:
    from flexrobot.runner.api import pack_scene
    from flexrobot.runner.sspwriter import Comp, write_scene

    noop = [Comp(f"n{i}", "resources/noop.fmu") for i in range(N_FMUS)]
    gains = [Comp("g0", "resources/gain.fmu", outputs={"y": "Real"})] + [
        Comp(f"g{i}", "resources/gain.fmu", inputs={"u": "Real"}, outputs={"y": "Real"})
        for i in range(1, N_FMUS)]
    chain = [(f"g{i - 1}", "y", f"g{i}", "u") for i in range(1, N_FMUS)]
    out = {}
    for name, comps, cons, fmu in (("noop", noop, [], fmus["flexrobot_bench_noop"]),
                                   ("gain-chain", gains, chain, fmus["flexrobot_bench_gain"])):
        folder = tmp / name
        src = "resources/noop.fmu" if name == "noop" else "resources/gain.fmu"
        write_scene(folder, name, fmus={src: fmu}, components=comps, connections=cons,
                    base_step=H, stop=1.0)
        out[name] = pack_scene(folder, tmp / f"{name}.ssp")
    return out


def _flexrobot(ssp: Path, steps: int) -> float:
    from flexrobot.runner.api import load_scene, open_scene, run_structure

    with open_scene(ssp) as ref:
        s = load_scene(ref, stop=steps * H)
        t = time.perf_counter()
        run_structure(s, quiet=True)
        return time.perf_counter() - t


def _fmpy_ssp(ssp: Path, steps: int) -> float:
    from fmpy.ssp.simulation import simulate_ssp

    t = time.perf_counter()
    simulate_ssp(str(ssp), stop_time=steps * H - H / 2, step_size=H)
    return time.perf_counter() - t


def _libcosim(ssp: Path, steps: int) -> float:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)
    t = time.perf_counter()
    ex = CosimExecution.from_ssp_file(str(ssp))
    ex.simulate_until(int(round(steps * H * 1e9)))
    dt = time.perf_counter() - t
    del ex
    return dt


def _fmpy_loop(ssp: Path, steps: int) -> float:
    import shutil
    import zipfile

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    with tempfile.TemporaryDirectory() as tmp:
        zipfile.ZipFile(ssp).extractall(tmp)
        fmu = next(Path(tmp, "resources").glob("*.fmu"))
        md = read_model_description(str(fmu))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        unzip = extract(str(fmu))
        t = time.perf_counter()
        slaves = []
        try:
            for i in range(N_FMUS):
                s = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                              modelIdentifier=md.coSimulation.modelIdentifier, instanceName=f"x{i}")
                s.instantiate()
                slaves.append(s)
                s.setupExperiment(startTime=0.0)
                s.enterInitializationMode()
                s.exitInitializationMode()
            if "u" in vr:
                u, y = [vr["u"]], [vr["y"]]
                for k in range(steps):
                    tk = k * H
                    prev = None
                    for s in slaves:
                        if prev is not None:
                            s.setReal(u, prev)
                        s.doStep(tk, H)
                        prev = s.getReal(y)
            else:
                for k in range(steps):
                    tk = k * H
                    for s in slaves:
                        s.doStep(tk, H)
        finally:
            for s in slaves:
                s.terminate()
                s.freeInstance()
            shutil.rmtree(unzip, ignore_errors=True)
        return time.perf_counter() - t


MASTERS = {"flexrobot": _flexrobot, "fmpy_ssp": _fmpy_ssp, "libcosim": _libcosim, "fmpy_loop": _fmpy_loop}


def measure(ssp: Path, master, short: int, long: int, repeats: int) -> float:
    """Median µs per FMU step from (long - short) runs."""
    vals = []
    for _ in range(repeats):
        a = master(ssp, short)
        b = master(ssp, long)
        vals.append((b - a) / ((long - short) * N_FMUS) * 1e6)
    return statistics.median(vals)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``flexrobot bench runner``."""
    from flexrobot.runner.cli import PlainHelpFormatter
    p = argparse.ArgumentParser(prog="flexrobot bench runner", description=__doc__.split("\n\n")[0], formatter_class=PlainHelpFormatter)
    p.add_argument("--json", action="store_true", help="print {'us_per_fmu_step': {...}}")
    p.add_argument("--repeats", "--repeat", type=int, default=5, help="interleaved repeats per configuration (medians)")
    p.add_argument("--steps", type=int, default=3000, help="extra macro steps of the long run")
    ns = p.parse_args(argv)
    per_scene: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory(prefix="flexrobot-bench-") as tmp:
        tmp = Path(tmp)
        fmus = _build(tmp)
        scenes = _scenes(tmp, fmus)
        for name, ssp in scenes.items():
            per_scene[name] = {m: measure(ssp, fn, 200, 200 + ns.steps, ns.repeats) for m, fn in MASTERS.items()}
    mean = {m: statistics.fmean(per_scene[s][m] for s in per_scene) for m in MASTERS}
    if ns.json:
        print(json.dumps({"us_per_fmu_step": {m: round(v, 3) for m, v in mean.items()},
                          "per_scene": {s: {m: round(v, 3) for m, v in d.items()} for s, d in per_scene.items()}},
                         indent=2))
        return 0
    cols = list(MASTERS)
    print(f"µs per FMU step (median of {ns.repeats}, {N_FMUS} FMUs, {ns.steps} extra steps)")
    print(f"{'scene':<12}" + "".join(f"{c:>12}" for c in cols)
          + f"{'/fmpy_ssp':>11}{'/libcosim':>11}{'/loop':>8}")
    for s, d in list(per_scene.items()) + [("mean", mean)]:
        f = d["flexrobot"]
        print(f"{s:<12}" + "".join(f"{d[c]:>12.2f}" for c in cols)
              + f"{f / d['fmpy_ssp']:>11.2f}{f / d['libcosim']:>11.2f}{f / d['fmpy_loop']:>8.2f}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
