"""The docs are written by the tools: provenance, generated README blocks, no dangling links."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from flexrobot.studies.docs import BLOCK, DOCS_RESULTS, END, PROVENANCE_RE

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"


def _block(text: str, name: str) -> str:
    start = BLOCK.format(name=name)
    i = text.index(start) + len(start)
    return text[i:text.index(END, i)].strip("\n")


def _pages():
    return sorted(DOCS_RESULTS.rglob("*.md"))


def test_readme_is_short_and_has_two_quick_start_blocks():
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 300
    sec = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    assert len(re.findall(r"```sh\n(.*?)```", sec, flags=re.S)) == 2


def test_every_results_page_has_its_provenance():
    pages = _pages()
    assert {p.parent.name for p in pages} >= {"maneuver", "docking", "table2", "main-job"}
    for p in pages:
        m = PROVENANCE_RE.match(p.read_text(encoding="utf-8"))
        assert m, f"{p.relative_to(ROOT)} lacks the provenance header"
        assert m.group(1).startswith("flexrobot report")


def test_every_number_of_the_readme_results_table_is_in_a_page():
    table = _block(README.read_text(encoding="utf-8"), "results")
    rows = [r for r in table.splitlines() if r.startswith("|") and not r.startswith("|---")][1:]
    assert len(rows) >= 4
    pages_text = "\n".join(p.read_text(encoding="utf-8") for p in _pages())
    numbers = [n for r in rows for n in re.findall(r"(?<![\w.])\d+\.\d+(?:e-?\d+)?", r.split("|")[2])]
    assert numbers
    for n in numbers:
        assert n in pages_text, f"README results number {n} appears in no page under docs/results/"


def _links(md: Path):
    text = md.read_text(encoding="utf-8")
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+://", target) or target.startswith("#"):
            continue
        yield target.split("#")[0]


@pytest.mark.parametrize("md", [README, *sorted((ROOT / "docs").rglob("*.md"))],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_no_dangling_links(md):
    missing = [t for t in _links(md) if t and not (md.parent / t).exists()]
    assert not missing, f"{md.relative_to(ROOT)}: dangling links {missing}"


# The README's main job and its expected output: tests/integration/test_readme_recipes.py runs the
# Quick start's command in a temporary folder and compares its lines with the generated block.
