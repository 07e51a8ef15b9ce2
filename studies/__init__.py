"""The shipped study files (YAML), installed as package data, and how a study's name or path
resolves to its file. Light on purpose (no Optuna, no numba): `gw-tune` refuses an unknown study
with this before it imports the libraries."""

from __future__ import annotations

import difflib
from importlib import resources
from pathlib import Path

BENCHMARK_FILES = ("benchmark.yaml",)
"""Shipped beside the studies but not a study (`gw-tune compare --benchmark`)."""


class UnknownStudy(ValueError):
    """No study file by that name or path; the message says which exist."""


def shipped() -> list[str]:
    """The names of the shipped studies."""
    return sorted(p.name[:-5] for p in resources.files("studies").iterdir()
                  if p.name.endswith(".yaml") and p.name not in BENCHMARK_FILES)


def find(study: str) -> Path:
    """A path to a YAML file, or the name of a study: `studies/NAME.yaml` in the current
    directory, else the shipped one (`final` → studies/final.yaml). Raises UnknownStudy."""
    path = Path(study)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.is_file():
            raise UnknownStudy(f"{study}: no such study file")
        return path
    local = Path("studies") / f"{study}.yaml"
    if local.is_file():
        return local
    packaged = resources.files("studies") / f"{study}.yaml"
    if packaged.is_file():
        return Path(str(packaged))
    names = shipped()
    close = difflib.get_close_matches(study, names, n=1, cutoff=0.6)  # as agent's did_you_mean
    hint = f" (did you mean `{close[0]}`?)" if close else ""
    raise UnknownStudy(f"unknown study {study!r}{hint}; shipped studies: {', '.join(names)} "
                       f"(or give a path to a YAML file)")
