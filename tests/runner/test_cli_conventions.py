"""The CLI's conventions (issue 16, "The CLI"): help for every command, plain-text help with every
option described, ``python -m flexrobot``, a light ``--help``, "did you mean", one spelling."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from flexrobot.cli import BENCH_TARGETS, REPORT_TARGETS, build_parser, main

COMMANDS = ["run", "scenes", "validate", "pack", "sweep", "modes", "build", "bench", "report"]
TARGETS = [("bench", t) for t in sorted(BENCH_TARGETS)] + [("report", t) for t in sorted(REPORT_TARGETS)]


class _Captured(Exception):
    pass


def target_parser(kind: str, target: str, monkeypatch) -> argparse.ArgumentParser:
    """The argparse parser a bench/report target's main builds (captured at parse_args)."""
    seen = []

    def capture(self, *a, **k):
        seen.append(self)
        raise _Captured

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", capture)
    with pytest.raises(_Captured):
        (BENCH_TARGETS if kind == "bench" else REPORT_TARGETS)[target]([])
    monkeypatch.undo()
    return seen[0]


def all_parsers(monkeypatch):
    top = build_parser()
    out = [("flexrobot", top)]
    for action in top._actions:
        if isinstance(action, argparse._SubParsersAction):
            out += [(f"flexrobot {name}", p) for name, p in action.choices.items()]
    out += [(f"flexrobot {k} {t}", target_parser(k, t, monkeypatch)) for k, t in TARGETS]
    return out


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_prints_its_help(command, capsys):
    assert main([command, "--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: flexrobot {command}")


@pytest.mark.parametrize("kind, target", TARGETS)
def test_every_target_prints_its_help(kind, target, capsys):
    assert main([kind, target, "--help"]) == 0
    assert f"usage: flexrobot {kind} {target}" in capsys.readouterr().out


def test_bench_and_report_without_a_target_list_the_targets(capsys):
    assert main(["bench"]) == 2
    out = capsys.readouterr().out
    assert all(t in out for t in BENCH_TARGETS)
    assert main(["report", "manuver"]) == 2
    assert "did you mean 'maneuver'?" in capsys.readouterr().err


def test_help_is_plain_text_and_every_option_is_described(monkeypatch):
    undescribed, markup = [], []
    for name, parser in all_parsers(monkeypatch):
        text = parser.format_help()
        if "``" in text or ":func:`" in text or ":class:`" in text:
            markup.append(name)
        for a in parser._actions:
            if a.option_strings and not (a.help and a.help.strip()) and a.help != argparse.SUPPRESS:
                undescribed.append(f"{name} {'/'.join(a.option_strings)}")
    assert markup == []
    assert undescribed == [], undescribed


def test_python_dash_m_flexrobot():
    r = subprocess.run([sys.executable, "-m", "flexrobot", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.startswith("flexrobot "), r.stderr
    r = subprocess.run([sys.executable, "-m", "flexrobot", "run", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "usage: flexrobot run" in r.stdout


HEAVY = ("scipy", "matplotlib", "fmpy", "lxml")


@pytest.mark.parametrize("args", [["--help"], ["--version"], []])
def test_help_and_version_import_nothing_heavy(args):
    code = ("import sys\nfrom flexrobot.cli import main\n"
            "try:\n    rc = main(%r)\nexcept SystemExit as e:\n    rc = e.code\n"
            "print([m for m in %r if m in sys.modules])\n" % (args, HEAVY))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[]"


def test_modes_choices_match_the_physics():
    from flexrobot.robot.presets import PRESETS
    from flexrobot.robot.shapes import FAMILIES
    from flexrobot.studies import modes

    assert list(modes.PRESET_NAMES) == list(PRESETS)
    assert list(modes.FAMILY_NAMES) == list(FAMILIES)


def test_mistyped_scene_name_gets_did_you_mean(capsys):
    assert main(["run", "manuver"]) == 2
    err = capsys.readouterr().err
    assert "did you mean 'maneuver'?" in err and "Traceback" not in err


def test_repeats_is_the_one_spelling_and_repeat_an_alias(monkeypatch):
    for kind, target in TARGETS:
        p = target_parser(kind, target, monkeypatch)
        flags = {s for a in p._actions for s in a.option_strings}
        assert "--repeat" not in flags or "--repeats" in flags, (kind, target)
    p = target_parser("bench", "plant", monkeypatch)
    assert p.parse_args(["--repeat", "3"]).repeat == p.parse_args(["--repeats", "3"]).repeat == 3
