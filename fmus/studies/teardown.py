"""Exit codes of a host process after a run in which the plant discarded (issue 13 item 3).

``python -m flexrobot.studies.teardown --runs 20`` packs ``maneuver``, sets the plant's
``energy_bound`` to ``--energy-bound`` J (default 0.05 J: the plant refuses, fmi2Discard, the
first step whose energy exceeds it, the path a diverging loop takes), makes a second copy of
the archive whose FMUs carry pythonfmu's own export library instead of flexrobot's
(:func:`swap_export_library`), and runs each archive ``--runs`` times, interleaved, in a fresh
Ecos (ecospy) process: the run stops at the first non-finite value (after a discard every Real
output reads NaN), then terminates and frees the instances and exits. It prints the exit codes
per library, the load average and the wall time: an abort at exit (glibc heap corruption) is
rc 134 (or -6), a segfault -11.
"""

from __future__ import annotations

import argparse
import collections
import io
import os
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Iterable, Sequence

__all__ = ["swap_export_library", "run_once", "main"]

_HOST = """
import math, sys
from ecospy import EcosSimulation
ssp, bound = sys.argv[1], float(sys.argv[2])
sim = EcosSimulation(step_size=0.01, ssp_path=ssp)
steps, error = 0, None
try:
    sim.init()
    sim.set_real("plant::energy_bound", bound)     # read at every step: the next one over it discards
    for k in range(400):
        sim.step(1)
        steps += 1
        if not math.isfinite(sim.get_real("plant::xe")):
            error = f"plant.xe non-finite after the step ending at {0.01 * steps:.2f} s"
            break
finally:
    sim.terminate()
    sim.free()
print("STEPS", steps, "ERROR", error)
"""

def swap_export_library(ssp: str | os.PathLike, out: str | os.PathLike, library: bytes) -> Path:
    """Copy a packed scene, with every FMU's ``binaries/linux64/*.so`` replaced by ``library``.

    Parameters
    ----------
    ssp : path-like
        The ``.ssp`` archive.
    out : path-like
        The archive to write.
    library : bytes
        The export library to put into every FMU.

    Returns
    -------
    pathlib.Path
        ``out``.
    """
    out = Path(out)
    with zipfile.ZipFile(ssp) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            body = zin.read(item.filename)
            if item.filename.endswith(".fmu"):
                buf = io.BytesIO()
                with zipfile.ZipFile(io.BytesIO(body)) as fin, zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as fout:
                    for sub in fin.infolist():
                        data = fin.read(sub.filename)
                        if sub.filename.startswith("binaries/linux64/") and sub.filename.endswith(".so"):
                            data = library
                        fout.writestr(sub, data)
                body = buf.getvalue()
            zout.writestr(item, body)
    return out


def run_once(ssp: str | os.PathLike, energy_bound: float, timeout: float = 600.0) -> tuple[int, str]:
    """Run a packed maneuver scene once in a fresh ecospy process, the plant's ``energy_bound``
    set after initialization (Ecos does not apply a component's own ParameterBindings here).

    Parameters
    ----------
    ssp : path-like
        The ``.ssp`` archive.
    energy_bound : float
        The plant's divergence bound, J.
    timeout : float
        Seconds before the process is killed.

    Returns
    -------
    (int, str)
        The exit code and the last line of the output (stdout, else stderr).
    """
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    p = subprocess.run([sys.executable, "-c", _HOST, str(ssp), repr(float(energy_bound))], capture_output=True, text=True,
                       timeout=timeout, env=env)
    lines = (p.stdout.strip() or p.stderr.strip()).splitlines()
    return p.returncode, lines[-1] if lines else ""


def main(argv: Iterable[str] | None = None) -> int:
    """Measure the exit codes of ecospy after a plant discard, with each export library.

    Parameters
    ----------
    argv : iterable of str, optional
        ``--runs N`` (default 20), ``--scene`` (default ``maneuver``), ``--energy-bound J``
        (default 0.05; the plant then discards at t = 0.16 s).

    Returns
    -------
    int
        0.
    """
    import pythonfmu

    from flexrobot.app import install
    from flexrobot.build import export_library
    from flexrobot.runner.api import pack_scene

    install()      # the FMU builder as the scenes' resolver, the shipped scenes' folder

    ap = argparse.ArgumentParser(prog="python -m flexrobot.studies.teardown", description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--scene", default="maneuver")
    ap.add_argument("--energy-bound", type=float, default=0.05, help="the plant's energy_bound, J")
    ns = ap.parse_args(list(argv) if argv is not None else None)
    lib, why = export_library()
    if lib is None:
        print(f"no patched export library ({why}): nothing to compare")
        return 0
    upstream = Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64" / "libpythonfmu-export.so"
    with tempfile.TemporaryDirectory(prefix="flexrobot_teardown_") as tmp:
        ssp = pack_scene(ns.scene, Path(tmp) / "packed.ssp")
        variants = {"flexrobot": swap_export_library(ssp, Path(tmp) / "f.ssp", lib.read_bytes()),
                    "pythonfmu": swap_export_library(ssp, Path(tmp) / "p.ssp", upstream.read_bytes())}
        codes: dict[str, list[int]] = collections.defaultdict(list)
        last: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
        t0 = time.perf_counter()
        for _ in range(ns.runs):
            for name, path in variants.items():
                rc, tail = run_once(path, ns.energy_bound)
                codes[name].append(rc)
                last[name][tail[:120]] += 1
        wall = time.perf_counter() - t0
    print(f"scene {ns.scene} (plant energy_bound {ns.energy_bound:g} J) in ecospy, {ns.runs} runs per library, "
          f"interleaved; "
          f"wall {wall:.0f} s, load average {os.getloadavg()[0]:.2f}")
    print("| export library | exit 0 | aborted (rc) | runs |")
    print("|---|---|---|---|")
    for name in variants:
        c = codes[name]
        bad = collections.Counter(rc for rc in c if rc != 0)
        print(f"| {name} | {c.count(0)} | {sum(bad.values())} {dict(bad) if bad else ''} | {len(c)} |")
    for name in variants:
        for tail, n in last[name].most_common(3):
            print(f"  {name}: {n} x {tail}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
