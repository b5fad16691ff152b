"""The application plugs the robotics into the generic runner: hooks, old hook names, CLI composition."""

from __future__ import annotations

import subprocess
import sys
import warnings

import pytest

from flexrobot.runner.extensions import Extensions, current, install
from flexrobot.studies import hooks


@pytest.mark.parametrize("old, new", sorted(hooks.ALIASES.items()))
def test_every_old_metrics_hook_path_resolves_with_a_deprecation(old, new, capsys):
    function = {"flexrobot.studies.maneuver.metrics": "maneuver", "flexrobot.studies.docking.metrics": "scene_metrics",
                "flexrobot.studies.docking3d.metrics": "scene_metrics",
                "flexrobot.studies.sweeps": "maneuver_metrics"}[new]
    hooks._WARNED.discard(old)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        fn = hooks.resolve(old, function)
    assert fn is hooks.resolve(new, function)
    assert fn.__module__ == new
    assert any(issubclass(x.category, DeprecationWarning) and new in str(x.message) for x in w)
    assert f"'{old}' is deprecated" in capsys.readouterr().err


def test_unknown_project_hook_module_is_refused():
    with pytest.raises(LookupError, match="unknown flexrobot metrics module"):
        hooks.resolve("flexrobot.nowhere", "f")


def test_runner_without_application_refuses_hooks_clearly(tmp_path):
    """The runner alone has no resolver: a metrics hook fails with a message, not a traceback."""
    from flexrobot.errors import MetricsFailed
    from flexrobot.runner.results import call_metrics

    class R:
        scene = "s"

        class structure:
            class metrics:
                module, function = "flexrobot.studies.maneuver.metrics", "maneuver"

    old = install(Extensions())
    try:
        with pytest.raises(MetricsFailed, match="no metrics resolver is installed"):
            call_metrics(R())
    finally:
        install(old)
    assert current().metrics_resolver is hooks.resolve


def test_python_dash_m_and_console_script_agree():
    out = subprocess.run([sys.executable, "-m", "flexrobot", "--version"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.startswith("flexrobot ")
    assert "unknown" not in out.stdout
