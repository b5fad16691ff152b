"""Every Real of every registered FMU carries a unit, declared in ``UnitDefinitions`` with its SI
exponents, and every connection of every scene joins ports of the same unit (issue 13 item 1).

The model descriptions come from the adapters (``resolve_constants`` + ``to_xml``, the code the
build runs to write ``modelDescription.xml``), not from built FMUs: reading all of them costs
seconds, building them minutes.
"""

from __future__ import annotations

import functools
import importlib
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from flexrobot.build import REGISTRY
from flexrobot.fmi import BASE_UNITS, FRACTIONAL_UNITS, instantiate

ROOT = Path(__file__).resolve().parents[2]
NAMES = sorted(REGISTRY)


@functools.lru_cache(maxsize=None)
def description(name: str) -> ET.Element:
    """The model description the build writes for the registered FMU ``name``."""
    spec = REGISTRY[name]
    module, _, cls = spec.adapter.partition(":")
    adapter = getattr(importlib.import_module(module), cls)
    return instantiate(adapter, dict(spec.constants), instance_name=name).to_xml()


def reals(root: ET.Element) -> dict[str, str | None]:
    """name -> unit of every Real variable."""
    return {sv.get("name"): sv.find("Real").get("unit")
            for sv in root.iter("ScalarVariable") if sv.find("Real") is not None}


@pytest.mark.parametrize("name", NAMES)
def test_every_real_has_a_declared_unit_with_si_exponents(name):
    root = description(name)
    units = reals(root)
    assert units, f"{name}: no Real variables"
    missing = [v for v, u in units.items() if not u]
    assert not missing, f"{name}: {len(missing)} of {len(units)} Reals have no unit, e.g. {missing[:5]}"
    defs = {u.get("name"): u for u in root.iter("Unit")}
    undeclared = sorted(set(units.values()) - set(defs))
    assert not undeclared, f"{name}: units used but not in UnitDefinitions: {undeclared}"
    assert set(defs) == set(units.values()), f"{name}: unused UnitDefinitions {sorted(set(defs) - set(units.values()))}"
    for unit, el in defs.items():
        base = el.find("BaseUnit")
        if unit in FRACTIONAL_UNITS:     # a non-integer exponent: FMI 2.0 has no BaseUnit for it
            assert base is None, f"{name}: {unit} must not claim integer SI exponents"
            continue
        assert unit in BASE_UNITS, f"{name}: unit {unit!r} is outside the declared vocabulary"
        assert base is not None, f"{name}: unit {unit!r} has no BaseUnit"
        exps = {k: int(v) for k, v in base.attrib.items() if k not in ("factor", "offset")}
        assert exps == BASE_UNITS[unit] and (exps or unit == "1"), f"{name}: {unit}: BaseUnit {exps} != {BASE_UNITS[unit]}"


def test_elastic_coordinates_carry_the_unit_of_their_shape_functions():
    """lim1992's normalized functions phi = L^-1/2 g(x/L) are in m^-1/2, so its coordinates are in
    m^(3/2); chen1993's functions are dimensionless, so its coordinates are in m (docs/fmus.md)."""
    lim = reals(description("plant_lim1992_n5_quasi-comparison"))
    chen = reals(description("plant_chen1993_n5_interleaved"))
    assert [lim[f"q[{i}]"] for i in range(1, 8)] == ["m", "m", "rad", "rad", "rad", "rad", "m3/2"]
    assert (lim["q[16]"], lim["qd[16]"], lim["qdd[16]"]) == ("m3/2", "m3/2/s", "m3/2/s2")
    assert (chen["q[7]"], chen["qd[7]"], chen["qdd[7]"], chen["q[16]"]) == ("m", "m/s", "m/s2", "m")
    assert (lim["Fx1"], lim["M8"], chen["tau2[5]"], chen["energy"], lim["hz"]) == ("N", "N.m", "N.m", "J", "kg.m2/s")
    p3 = reals(description("plant3d_chen1993_n5_interleaved"))
    assert (p3["q[4]"], p3["q[1]"], p3["v[4]"], p3["vdot[1]"]) == ("1", "m", "rad/s", "m/s2")


def _connections(ssd: Path):
    root = ET.parse(ssd).getroot()
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription"}
    comps = {c.get("name"): Path(c.get("source")).stem for c in root.iter(f"{{{ns['ssd']}}}Component")}
    for c in root.iter(f"{{{ns['ssd']}}}Connection"):
        yield (comps[c.get("startElement")], c.get("startConnector"),
               comps[c.get("endElement")], c.get("endConnector"))


SCENES = sorted(ROOT.glob("ssp/*/*.ssd"))


@pytest.mark.parametrize("ssd", SCENES, ids=[f"{p.parent.name}/{p.name}" for p in SCENES])
def test_every_scene_connection_joins_ports_of_one_unit(ssd):
    wrong, n = [], 0
    for a, pa, b, pb in _connections(ssd):
        if a not in REGISTRY or b not in REGISTRY:
            continue
        ua, ub = reals(description(a)).get(pa), reals(description(b)).get(pb)
        if ua is None and ub is None:        # not Reals
            continue
        n += 1
        if ua != ub:
            wrong.append(f"{a}.{pa} [{ua}] -> {b}.{pb} [{ub}]")
    assert n > 0, f"{ssd}: no Real connection between registered FMUs"
    assert not wrong, f"{ssd}: {len(wrong)} of {n} connections join different units, e.g. " + "; ".join(wrong[:5])
