"""docs/model.md defines every id the code cites: `§4.12`, readings `[A13]`, and departures `[D1]`.

In this repository `§` and `[A..]`/`[D..]` always refer to docs/model.md.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODEL_DOC = ROOT / "docs" / "model.md"
SOURCES = ["agent", "tuning", "reports", "gw_tune", "studies", "benchmarks", "tests", "docs", ".ci",
           "README.md", "pyproject.toml"]

DEFINED = re.compile(r"^#{2,3} (§\d+(?:\.\d+)?|\[[AD]\d+\])[ \n]", re.M)
SECTION = re.compile(r"§(\d+(?:\.\d+)?)(?:\s*[-–]\s*(\d+(?:\.\d+)?))?")
READINGS = re.compile(r"\[([AD]\d+(?:\s*[-–,]\s*[AD]?\d+)*)\]")


def defined_ids() -> list[str]:
    return DEFINED.findall(MODEL_DOC.read_text())


def cited_ids(text: str) -> set[str]:
    """Every id cited in text; `[A13-A15]` cites A13, A14 and A15, `§1.2–1.4` its two ends."""
    ids = {f"§{end}" for match in SECTION.findall(text) for end in match if end}
    for group in READINGS.findall(text):
        for part in re.split(r"\s*,\s*", group):
            ends = re.split(r"\s*[-–]\s*", part)
            kind = ends[0][0]
            first, last = int(ends[0][1:]), int(ends[-1].lstrip("AD"))
            ids |= {f"[{kind}{n}]" for n in range(first, last + 1)}
    return ids


def source_files() -> list[Path]:
    files = []
    for name in SOURCES:
        path = ROOT / name
        files += [path] if path.is_file() else [p for p in path.rglob("*") if p.is_file()
                                                 and p.suffix in (".py", ".md", ".yaml", "")
                                                 and "__pycache__" not in p.parts]
    return [f for f in files if f != MODEL_DOC]


def test_ids_are_defined_once():
    ids = defined_ids()
    assert len(ids) == len(set(ids)), sorted(i for i in ids if ids.count(i) > 1)
    assert {"§4", "§4.1", "§4.15", "[A1]", "[A32]", "[D1]"} <= set(ids)


def test_the_fifteen_steps_are_sections_in_order():
    steps = [i for i in defined_ids() if i.startswith("§4.")]
    assert steps == [f"§4.{n}" for n in range(1, 16)]


def test_cited_ids_are_parsed():
    assert cited_ids("x [A13-A15] y [A20, A30] §1.2–1.4 §6 [D2]") == {
        "[A13]", "[A14]", "[A15]", "[A20]", "[A30]", "§1.2", "§1.4", "§6", "[D2]"}


@pytest.mark.parametrize("path", source_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_cited_id_is_in_the_model_doc(path):
    text = path.read_text(errors="replace")
    undefined = cited_ids(text) - set(defined_ids())
    where = path.relative_to(ROOT)
    assert not undefined, f"{where} cites {sorted(undefined)}, not defined in docs/model.md"


def test_the_code_cites_the_model_doc_not_an_outside_file():
    offenders = [str(p.relative_to(ROOT)) for p in source_files()
                 if "MODEL.md" in p.read_text(errors="replace") and p != Path(__file__)]
    assert not offenders
