"""Write SSDs in our dialect (see ``docs/ssp-dialect.md``) from plain Python data.

Used by the tests and the benchmark; scene authors may use it to generate scenes.

Examples
--------
>>> xml = ssd_xml("demo", base_step=0.01, stop=1.0,
...               components=[Comp("src", "resources/src.fmu", outputs={"y": "Real"}),
...                           Comp("g", "resources/g.fmu", inputs={"u": "Real"}, outputs={"y": "Real"},
...                                params={"k": 2.0})],
...               connections=[("src", "y", "g", "u")])
>>> "osp:FixedStepAlgorithm" in xml
True
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr


@dataclass
class Comp:
    """A component to write.

    ``params`` values: float -> Real, bool -> Boolean, int -> Integer, str -> String.
    ``step_size_hint`` writes ``osp:StepSizeHint``; ``decimation`` writes ours.
    """

    name: str
    source: str
    inputs: dict = field(default_factory=dict)
    outputs: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)
    step_size_hint: float | None = None
    decimation: int | None = None
    param_source: str | None = None  # external .ssv binding instead of inline values


def _ptype(v) -> str:
    if isinstance(v, bool):
        return "Boolean"
    if isinstance(v, int):
        return "Integer"
    if isinstance(v, float):
        return "Real"
    return "String"


def _pval(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def ssv_xml(name: str, params: dict, description: str | None = None) -> str:
    """An ``.ssv`` file: ``params`` maps names to values."""
    desc = f" description={quoteattr(description)}" if description else ""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"'
             f' version="1.0" name={quoteattr(name)}{desc}>', "  <ssv:Parameters>"]
    for k, v in params.items():
        lines.append(f"    <ssv:Parameter name={quoteattr(k)}><ssv:{_ptype(v)} value={quoteattr(_pval(v))}/>"
                     f"</ssv:Parameter>")
    lines += ["  </ssv:Parameters>", "</ssv:ParameterSet>", ""]
    return "\n".join(lines)


def ssd_xml(name: str, *, components: list[Comp], connections: list[tuple],
            base_step: float | None = 0.01, stop: float | None = 1.0, start: float = 0.0,
            order: list[str] | None = None, metrics: dict | None = None,
            description: str = "") -> str:
    """Return SSD text.

    ``connections``: ``(start, startConnector, end, endConnector)`` or with a fifth item
    ``(factor, offset)`` for an ``ssc:LinearTransformation``.
    """
    o = ['<?xml version="1.0" encoding="UTF-8"?>',
         '<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"',
         '    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"',
         '    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"',
         '    xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations"',
         '    xmlns:flexrobot="urn:flexrobot:ssp:1"',
         f'    version="1.0" name={quoteattr(name)}>',
         f'  <ssd:System name={quoteattr(name)} description={quoteattr(description)}>',
         "    <ssd:Elements>"]
    for c in components:
        o.append(f"      <ssd:Component name={quoteattr(c.name)} source={quoteattr(c.source)}>")
        if c.inputs or c.outputs:
            o.append("        <ssd:Connectors>")
            for kind, ports in (("input", c.inputs), ("output", c.outputs)):
                for pn, pt in ports.items():
                    o.append(f"          <ssd:Connector name={quoteattr(pn)} kind=\"{kind}\"><ssc:{pt}/></ssd:Connector>")
            o.append("        </ssd:Connectors>")
        if c.params or c.param_source:
            o.append("        <ssd:ParameterBindings>")
            if c.param_source:
                o.append(f"          <ssd:ParameterBinding source={quoteattr(c.param_source)}/>")
            else:
                o.append("          <ssd:ParameterBinding><ssd:ParameterValues>")
                o.append(f"            <ssv:ParameterSet version=\"1.0\" name={quoteattr(c.name + '-parameters')}>"
                         "<ssv:Parameters>")
                for k, v in c.params.items():
                    o.append(f"              <ssv:Parameter name={quoteattr(k)}><ssv:{_ptype(v)} "
                             f"value={quoteattr(_pval(v))}/></ssv:Parameter>")
                o.append("            </ssv:Parameters></ssv:ParameterSet>")
                o.append("          </ssd:ParameterValues></ssd:ParameterBinding>")
            o.append("        </ssd:ParameterBindings>")
        anns = []
        if c.step_size_hint is not None:
            anns.append(f'          <ssc:Annotation type="com.opensimulationplatform">'
                        f'<osp:StepSizeHint value="{c.step_size_hint!r}"/></ssc:Annotation>')
        if c.decimation is not None:
            anns.append(f'          <ssc:Annotation type="org.flexrobot">'
                        f'<flexrobot:Decimation factor="{int(c.decimation)}"/></ssc:Annotation>')
        if anns:
            o += ["        <ssd:Annotations>", *anns, "        </ssd:Annotations>"]
        o.append("      </ssd:Component>")
    o.append("    </ssd:Elements>")
    if connections:
        o.append("    <ssd:Connections>")
        for con in connections:
            se, sc, ee, ec = con[:4]
            attrs = (f"startElement={quoteattr(se)} startConnector={quoteattr(sc)} "
                     f"endElement={quoteattr(ee)} endConnector={quoteattr(ec)}")
            if len(con) > 4 and con[4] is not None:
                f, off = con[4]
                o.append(f"      <ssd:Connection {attrs}><ssc:LinearTransformation factor=\"{f!r}\" "
                         f"offset=\"{off!r}\"/></ssd:Connection>")
            else:
                o.append(f"      <ssd:Connection {attrs}/>")
        o.append("    </ssd:Connections>")
    sys_anns = []
    if order:
        sys_anns.append(f'<flexrobot:StepOrder components={quoteattr(",".join(order))}/>')
    if metrics:
        attrs = " ".join(f"{k}={quoteattr(str(v))}" for k, v in metrics.items())
        sys_anns.append(f"<flexrobot:Metrics {attrs}/>")
    if sys_anns:
        # the SSP 1.0 schema allows one element per ssc:Annotation: one annotation each
        o += ["    <ssd:Annotations>",
              *[f'      <ssc:Annotation type="org.flexrobot">{a}</ssc:Annotation>' for a in sys_anns],
              "    </ssd:Annotations>"]
    o.append("  </ssd:System>")
    de = f'startTime="{start!r}"' + (f' stopTime="{stop!r}"' if stop is not None else "")
    if base_step is not None:
        o += [f"  <ssd:DefaultExperiment {de}>", "    <ssd:Annotations>",
              '      <ssc:Annotation type="com.opensimulationplatform">',
              f'        <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="{base_step!r}"/></osp:Algorithm>',
              "      </ssc:Annotation>", "    </ssd:Annotations>", "  </ssd:DefaultExperiment>"]
    else:
        o.append(f"  <ssd:DefaultExperiment {de}/>")
    o += ["</ssd:SystemStructureDescription>", ""]
    return "\n".join(o)


def write_scene(folder: str | Path, name: str | None = None, *, fmus: dict | None = None,
                ssd_name: str = "SystemStructure.ssd", **kwargs) -> Path:
    """Write ``folder/SystemStructure.ssd`` (and copy ``fmus`` {source: path} into place)."""
    import shutil

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for src, path in (fmus or {}).items():
        dest = folder / src
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, dest)
    p = folder / ssd_name
    p.write_text(ssd_xml(name or folder.name, **kwargs))
    return p
