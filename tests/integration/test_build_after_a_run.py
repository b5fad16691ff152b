"""Building an FMU after a scene ran in the same process gives a loadable FMU.

Every pythonfmu FMU carries pythonfmu's sources (``resources/pythonfmu/``) but not its
``resources/binaries``. A host process that loads an FMU before importing pythonfmu itself gets
that embedded copy as ``pythonfmu``, and building with it wrote FMUs with no ``binaries/`` (the
next run: "Cannot find shared library"); seen with ``flexrobot build --if-stale`` after a run
in one test session. The builder now imports the installed pythonfmu (``_installed_pythonfmu``).
A fresh process, so that no earlier import in this session hides the fault.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.integration

SCRIPT = r"""
import sys, zipfile
import flexrobot.app
flexrobot.app.install()
from flexrobot.runner import run_scene
run_scene("maneuver-uncontrolled", stop=0.02)        # loads FMUs before pythonfmu is imported here
print("before:", "/resources/pythonfmu/" in sys.modules["pythonfmu"].__file__)
from flexrobot.build import build
fmu = build("sampler_lim1992", sys.argv[1])
print("binaries:", sorted(n for n in zipfile.ZipFile(fmu).namelist() if n.startswith("binaries/")))
print("after:", sys.modules["pythonfmu"].__file__)
"""


def test_an_fmu_built_after_a_run_in_the_same_process_has_its_binaries(tmp_path):
    from flexrobot.build import ensure_built
    from flexrobot.runner.scenes import resolve_scene
    from flexrobot.runner.structure import parse_scene

    for c in parse_scene(resolve_scene("maneuver-uncontrolled")).components:  # up to date: no build in the run
        ensure_built(os.path.splitext(os.path.basename(c.source))[0])
    r = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path)], capture_output=True, text=True,
                       env={**os.environ, "MPLBACKEND": "Agg"})
    assert r.returncode == 0, r.stderr[-3000:]
    lines = dict(ln.split(": ", 1) for ln in r.stdout.splitlines() if ": " in ln)
    assert lines["before"] == "True"  # the fault's precondition: an FMU's embedded copy is imported
    assert "binaries/linux64/FlexrobotSamplerLim1992.so" in lines["binaries"]
    assert "/resources/pythonfmu/" not in lines["after"]
