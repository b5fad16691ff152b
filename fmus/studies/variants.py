"""Write a scene's ``actuators`` variant: the actuator block between the commands and the plant.

``python3 -m flexrobot.studies.variants`` regenerates ``ssp/maneuver/actuators.ssd`` and
``ssp/docking-case2/actuators.ssd`` from the scenes' ``SystemStructure.ssd`` (so the variant
follows the scene: same components, parameters and metrics hook; only the structure differs),
and ``actuators-nodelay.ssd`` beside each: the same with the decimated controllers publishing
when their step starts (``flexrobot:Decimation publish="start"``), i.e. without the
computational delay described below; and ``maneuver/tiny-payload.ssd``, the maneuver scene on
the FMUs of the derived preset ``lim1992tiny`` (:func:`preset_variant`).

The transformation, for a plant ``plant`` and an actuator FMU with ``channels`` channels:

- every connection ``X.c -> plant.p`` (p a plant input, channel i in the plant's input order)
  becomes ``X.c -> actuator.u[i]`` and ``actuator.y[i] -> plant.p``;
- a component ``actuator`` is added (parameters given), stepped right before the plant;
- the base step becomes ``base_step`` (at most tau/10 for the smallest tau of the studies),
  and the components that keep the scene's sample period T get ``flexrobot:Decimation
  factor = T / base_step``; others (signal generators) are re-parameterized to the base step.

Why the generators run at the base step: in this runner (libcosim semantics) a decimated
component publishes when its step *ends*. A decimated reference generator would therefore
reach a decimated controller one sample late. The controllers themselves are decimated, so
their commands reach the actuator one controller sample later than in the undecimated scene:
the variant at tau = 0 is the reference the actuator lag is compared with (docs/studies.md).
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path
from typing import Mapping, Sequence

from lxml import etree

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
      "flexrobot": "urn:flexrobot:ssp:1"}


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _set_param(comp, name: str, kind: str, value: str) -> None:
    """Set (or add) an inline parameter of a component."""
    params = comp.find("ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/ssv:ParameterSet/"
                       "ssv:Parameters", NS)
    if params is None:
        pb = comp.find("ssd:ParameterBindings", NS)
        if pb is None:
            pb = etree.Element(_q("ssd", "ParameterBindings"))
            conns = comp.find("ssd:Connectors", NS)
            conns.addnext(pb)
        b = etree.SubElement(pb, _q("ssd", "ParameterBinding"))
        v = etree.SubElement(b, _q("ssd", "ParameterValues"))
        ps = etree.SubElement(v, _q("ssv", "ParameterSet"), version="1.0", name=f"{comp.get('name')}-parameters")
        params = etree.SubElement(ps, _q("ssv", "Parameters"))
    for p in params.findall("ssv:Parameter", NS):
        if p.get("name") == name:
            params.remove(p)
    p = etree.SubElement(params, _q("ssv", "Parameter"), name=name)
    etree.SubElement(p, _q("ssv", kind), value=value)


def _annotations(comp):
    ann = comp.find("ssd:Annotations", NS)
    if ann is None:
        ann = etree.SubElement(comp, _q("ssd", "Annotations"))
    return ann


def actuator_variant(src: Path, dst: Path, *, plant: str, actuator_fmu: str, channels: int, base_step: float,
                     decimated: Mapping[str, str], at_base_step: Mapping[str, str],
                     actuator_params: Sequence[tuple[str, str, str]], description: str,
                     metrics_function: str | None = None, publish: str = "end",
                     suffix: str = "actuators") -> Path:
    """Write the variant SSD (see the module docstring).

    Parameters
    ----------
    decimated : {component: period parameter name}
        Components kept at the scene's period T (read from their parameter or its FMU default
        ``default_period``); they get ``flexrobot:Decimation factor = T / base_step``.
    at_base_step : {component: period parameter name}
        Components re-parameterized to run at the base step.
    actuator_params : [(name, type, value)]
    publish : {"end", "start"}
        ``flexrobot:Decimation publish=`` of the decimated components: ``"end"`` (the runner's
        default, nothing written) or ``"start"`` (they publish right after their step starts:
        no computational delay, see ``docs/ssp-dialect.md``).
    suffix : str
        The variant's name suffix (``<scene>-<suffix>``).
    """
    if publish not in ("end", "start"):
        raise ValueError(f"publish = {publish!r}: expected 'end' or 'start'")
    tree = etree.parse(str(src))
    root = tree.getroot()
    system = root.find("ssd:System", NS)
    elements = system.find("ssd:Elements", NS)
    comps = {c.get("name"): c for c in elements.findall("ssd:Component", NS)}
    pl = comps[plant]
    plant_inputs = [c.get("name") for c in pl.findall("ssd:Connectors/ssd:Connector", NS) if c.get("kind") == "input"]
    if len(plant_inputs) != channels:
        raise ValueError(f"{src}: plant has {len(plant_inputs)} inputs, the actuator FMU {channels} channels")
    # the actuator component, before the plant
    act = etree.Element(_q("ssd", "Component"), name="actuator", source=f"resources/{actuator_fmu}.fmu")
    cons = etree.SubElement(act, _q("ssd", "Connectors"))
    for kind, base in (("input", "u"), ("output", "y")):
        for i in range(1, channels + 1):
            c = etree.SubElement(cons, _q("ssd", "Connector"), name=f"{base}[{i}]", kind=kind)
            etree.SubElement(c, _q("ssc", "Real"))
    for name, kind, value in actuator_params:
        _set_param(act, name, kind, value)
    pl.addprevious(act)
    # rewire
    conns = system.find("ssd:Connections", NS)
    for c in list(conns.findall("ssd:Connection", NS)):
        if c.get("endElement") == plant and c.get("endConnector") in plant_inputs:
            i = plant_inputs.index(c.get("endConnector")) + 1
            p = c.get("endConnector")
            c.set("endElement", "actuator")
            c.set("endConnector", f"u[{i}]")
            new = etree.Element(_q("ssd", "Connection"), startElement="actuator", startConnector=f"y[{i}]",
                                endElement=plant, endConnector=p)
            new.tail = c.tail
            c.addnext(new)
    # order: actuator right before the plant
    for a in system.findall("ssd:Annotations/ssc:Annotation/flexrobot:StepOrder", NS):
        order = [s.strip() for s in a.get("components").split(",") if s.strip() != "actuator"]
        order.insert(order.index(plant), "actuator")
        a.set("components", ",".join(order))
    # rates
    base_el = root.find("ssd:DefaultExperiment//osp:FixedStepAlgorithm", NS)
    T = float(base_el.get("baseStepSize"))
    base_el.set("baseStepSize", repr(float(base_step)))
    factor = T / base_step
    if abs(factor - round(factor)) > 1e-9:
        raise ValueError(f"base step {base_step} does not divide the scene's period {T}")
    for name, pname in decimated.items():
        ann = _annotations(comps[name])
        a = etree.SubElement(ann, _q("ssc", "Annotation"), type="org.flexrobot")
        dec = etree.SubElement(a, _q("flexrobot", "Decimation"), factor=str(int(round(factor))))
        if publish != "end":
            dec.set("publish", publish)
        _set_param(comps[name], pname, "Real", repr(T))
    for name, pname in at_base_step.items():
        _set_param(comps[name], pname, "Real", repr(float(base_step)))
    if metrics_function:  # our wrapper: the scene's metrics plus actuator effort and a stable flag
        for a in system.findall("ssd:Annotations/ssc:Annotation/flexrobot:Metrics", NS):
            a.set("module", "flexrobot.studies.sweeps")
            a.set("function", metrics_function)
    system.set("description", description)
    root.set("name", f"{root.get('name')}-{suffix}")
    system.set("name", f"{system.get('name')}-{suffix}")
    etree.indent(tree, space="  ")
    dst.write_bytes(etree.tostring(tree, xml_declaration=True, encoding="UTF-8", pretty_print=True))
    return dst


def preset_variant(src: Path, dst: Path, *, fmus: Mapping[str, str], stem: str, description: str) -> Path:
    """Write a variant SSD whose components use other FMUs (same connectors, parameters,
    order and metrics hook); ``fmus`` maps a component name to its new FMU name."""
    tree = etree.parse(str(src))
    root = tree.getroot()
    system = root.find("ssd:System", NS)
    comps = {c.get("name"): c for c in system.findall("ssd:Elements/ssd:Component", NS)}
    for name, fmu in fmus.items():
        if name not in comps:
            raise ValueError(f"{src}: no component {name!r} (have {sorted(comps)})")
        comps[name].set("source", f"resources/{fmu}.fmu")
    system.set("description", description)
    root.set("name", f"{root.get('name')}-{stem}")
    system.set("name", f"{system.get('name')}-{stem}")
    etree.indent(tree, space="  ")
    dst.write_bytes(etree.tostring(tree, xml_declaration=True, encoding="UTF-8", pretty_print=True))
    return dst


#: base step of both variants: tau/10 for the smallest nonzero tau of the studies (10 ms);
#: the studies change it with T (``sweep_studies.base_step_for``)
BASE_STEP = {"maneuver": 0.001, "docking-case2": 0.001}
DEFAULT_TAU = 0.02


def write_all(ssp: Path | None = None) -> list[Path]:
    from flexrobot.runner.scenes import ssp_dir

    ssp = Path(ssp) if ssp is not None else ssp_dir()
    out = []
    metrics = {"maneuver": "maneuver_metrics", "docking-case2": "docking_metrics"}
    acts = [("order", "Integer", "1"), ("tau", "Real", repr(DEFAULT_TAU))]
    for stem, publish, delay in (("actuators", "end", ""),
                                 ("actuators-nodelay", "start",
                                  "; the controllers publish when their step starts (no computational delay)")):
        out.append(actuator_variant(
            ssp / "maneuver" / "SystemStructure.ssd", ssp / "maneuver" / f"{stem}.ssd", plant="plant",
            actuator_fmu="actuator_lim1992", channels=10, base_step=BASE_STEP["maneuver"],
            decimated={"controller": "period_s"}, at_base_step={"generator": "period_s"}, actuator_params=acts,
            metrics_function=metrics["maneuver"], publish=publish, suffix=stem,
            description=f"paper 1 maneuver with actuator dynamics (first-order lag, tau = {DEFAULT_TAU} s) between "
                        f"the LQR and the plant; base step {BASE_STEP['maneuver']} s, controller T = 0.01 s{delay}"))
        out.append(actuator_variant(
            ssp / "docking-case2" / "SystemStructure.ssd", ssp / "docking-case2" / f"{stem}.ssd", plant="plant",
            actuator_fmu="actuator_chen1993", channels=16, base_step=BASE_STEP["docking-case2"],
            decimated={"tracker": "T", "vibration": "T"}, at_base_step={"target": "T"}, actuator_params=acts,
            metrics_function=metrics["docking-case2"], publish=publish, suffix=stem,
            description=f"paper 2 docking Case 2 with actuator dynamics (first-order lag, tau = {DEFAULT_TAU} s) "
                        f"between the controllers and the plant; base step {BASE_STEP['docking-case2']} s, "
                        f"controller T = 1 ms{delay}"))
    # the near-singular mass matrix hard case: the maneuver with a tiny payload (preset lim1992tiny)
    tiny = "lim1992tiny_n5_quasi-comparison"
    out.append(preset_variant(
        ssp / "maneuver" / "SystemStructure.ssd", ssp / "maneuver" / "tiny-payload.ssd",
        fmus={"generator": f"maneuver_generator_{tiny}", "controller": f"maneuver_lqr_{tiny}",
              "plant": f"plant_{tiny}"}, stem="tiny-payload",
        description="paper 1 maneuver with a tiny payload (m4 = 1e-4 kg, J2 = 3e-3 kg m2, preset lim1992tiny): "
                    "generator -> discrete LQR (alpha = 0.1) -> plant, T = 0.01 s, 4 s"))
    return out


if __name__ == "__main__":  # pragma: no cover
    for p in write_all(Path(sys.argv[1]) if len(sys.argv) > 1 else None):
        print(p)
