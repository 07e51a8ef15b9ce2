"""Package boundaries: each package is used through its `__init__` (`__all__`), never through
another package's `_private` module, and the layers agent → tuning → reports → tracking → gw_tune
point one way. Inside tuning the same holds for its subpackages, spec → storages → samplers →
search → pick. Tests may reach into private modules; the packages may not."""

from __future__ import annotations

import ast
import importlib
import importlib.metadata
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("agent", "tuning", "reports", "tracking", "gw_tune")
"""Lowest first: a package may import only those before it (and itself)."""
SCRIPTS = "benchmarks"
"""Outside the layers: may use every package, through its public API."""
SUBPACKAGES = ("spec", "storages", "samplers", "search", "pick")
"""tuning's, lowest first: each may import only those before it, through their `__init__`."""
SHARED = ("tuning._lazy", "tuning._gate", "tuning._hold")
"""tuning's own helpers that every subpackage may use."""


def imports(source: str) -> list[tuple[int, str, list[str]]]:
    """(line, module, names) of every absolute import; `import a.b` gives ("a.b", [])."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            found.append((node.lineno, node.module, [alias.name for alias in node.names]))
    return found


def violations(package: str, where: str, source: str) -> list[str]:
    """What an import in `source` (a module of `package`, or of `tuning.SUB`) does wrong at the
    boundaries."""
    if package.startswith("tuning."):
        return subpackage_violations(package.split(".")[1], where, source)
    bad = []
    for line, module, names in imports(source):
        top, *rest = module.split(".")
        if top not in LAYERS or top == package:
            continue
        at = f"{where}:{line}"
        if package in LAYERS and LAYERS.index(top) > LAYERS.index(package):
            bad.append(f"{at}: {package} imports {module}, a layer above it")
        if any(part.startswith("_") for part in rest):
            bad.append(f"{at}: imports the private module {module}; use `from {top} import …`")
        elif rest:
            bad.append(f"{at}: imports the submodule {module}; use `from {top} import …`")
        public = set(importlib.import_module(top).__all__)
        for name in names:
            if name not in public:
                bad.append(f"{at}: `{name}` is not in {top}.__all__")
    return bad


def subpackage_violations(sub: str, where: str, source: str) -> list[str]:
    """What an import in a module of `tuning.<sub>` does wrong: tuning's public API from inside
    it, another subpackage's private module, a name outside its `__all__`, or one above it."""
    bad = []
    for line, module, names in imports(source):
        top, *rest = module.split(".")
        if top != "tuning" or module in SHARED or (rest and rest[0] == sub):
            continue
        at = f"{where}:{line}"
        if not rest:
            bad.append(f"{at}: tuning.{sub} imports tuning's public API; use the subpackage "
                       f"that holds the name")
            continue
        other = rest[0]
        if other not in SUBPACKAGES:
            bad.append(f"{at}: imports {module}, in no subpackage of tuning")
            continue
        if SUBPACKAGES.index(other) > SUBPACKAGES.index(sub):
            bad.append(f"{at}: tuning.{sub} imports tuning.{other}, a subpackage above it")
        if len(rest) > 1:
            bad.append(f"{at}: imports the private module {module}; use `from tuning.{other} "
                       f"import …`")
        public = set(importlib.import_module(f"tuning.{other}").__all__)
        for name in names:
            if name not in public:
                bad.append(f"{at}: `{name}` is not in tuning.{other}.__all__")
    return bad


def owner(path: Path) -> str:
    """The package a module belongs to at the boundaries: `tuning.SUB` inside a subpackage."""
    parts = path.relative_to(ROOT).parts
    if parts[0] == "tuning" and len(parts) > 2:
        return f"tuning.{parts[1]}"
    return parts[0]


def test_packages_use_each_other_only_through_their_public_api():
    bad = []
    for package in (*LAYERS, SCRIPTS):
        for path in sorted((ROOT / package).rglob("*.py")):
            bad += violations(owner(path), str(path.relative_to(ROOT)), path.read_text())
    assert not bad, "\n".join(bad)


def test_tuning_is_its_subpackages():
    """Every module of tuning but its `__init__` and shared helpers lives in a subpackage."""
    loose = {p.stem for p in (ROOT / "tuning").glob("*.py")} - {"__init__"}
    assert loose == {name.split(".")[1] for name in SHARED}
    assert {p.name for p in (ROOT / "tuning").iterdir() if (p / "__init__.py").is_file()} == \
        set(SUBPACKAGES)


@pytest.mark.parametrize("source, problem", [
    ("from tuning.storages._schema import ATTR_FAIL", "private module tuning.storages._schema"),
    ("import tuning.storages._rdb", "private module tuning.storages._rdb"),
    ("from tuning.storages import ATTR_FAIL", "`ATTR_FAIL` is not in tuning.storages.__all__"),
    ("from tuning.pick import choose", "a subpackage above it"),
    ("from tuning import StudySpec", "tuning's public API"),
])
def test_the_check_finds_each_kind_of_violation_inside_tuning(source, problem):
    found = violations("tuning.search", "x.py", source)
    assert any(problem in line for line in found), found


def test_the_check_allows_lower_subpackages_and_own_modules():
    source = ("from tuning.spec import StudySpec\nfrom tuning.storages import schema\n"
              "from tuning.search._objective import evaluate\n"
              "from tuning._lazy import lazy_exports")
    assert violations("tuning.search", "x.py", source) == []


@pytest.mark.parametrize("package", [*LAYERS, *(f"tuning.{sub}" for sub in SUBPACKAGES)])
def test_every_public_name_exists(package):
    module = importlib.import_module(package)
    exported = module.__all__
    assert exported and len(set(exported)) == len(exported)
    assert [name for name in exported if not hasattr(module, name)] == []


@pytest.mark.parametrize("source, problem", [
    ("from tuning.search._objective import ATTR_BASELINE",
     "private module tuning.search._objective"),
    ("import tuning.search._run", "private module tuning.search._run"),
    ("from tuning import ATTR_BASELINE", "`ATTR_BASELINE` is not in tuning.__all__"),
    ("from gw_tune import __version__", "a layer above it"),
    ("from tuning.schema import x", "submodule tuning.schema"),
])
def test_the_check_finds_each_kind_of_violation(source, problem):
    found = violations("reports", "x.py", source)
    assert any(problem in line for line in found), found


def test_the_check_allows_public_names_and_own_modules():
    source = "from tuning import feasible\nfrom reports._data import x\nfrom agent import Params"
    assert violations("reports", "x.py", source) == []


SCHEMA = "tuning/storages/_schema.py"


def attr_accesses(source: str) -> list[int]:
    """Lines that write a user attr, or read one by key, directly."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        writes = ("set_user_attr", "set_trial_user_attr")
        if isinstance(node, ast.Attribute) and node.attr in writes:
            lines.append(node.lineno)
        target = node.value if isinstance(node, ast.Subscript) else (
            node.func.value if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
            and node.func.attr == "get" else None)
        if isinstance(target, ast.Attribute) and target.attr == "user_attrs":
            lines.append(node.lineno)
    return lines


def test_only_the_schema_module_reads_or_writes_user_attrs():
    """Every user attr a stored study holds is named, written and read in its schema module."""
    bad = [f"{path.relative_to(ROOT)}:{line}" for package in LAYERS
           for path in sorted((ROOT / package).rglob("*.py"))
           if str(path.relative_to(ROOT)) != SCHEMA
           for line in attr_accesses(path.read_text())]
    assert not bad, "user attrs accessed outside tuning/storages/_schema.py: " + ", ".join(bad)
    sample = 't.set_user_attr("x", 1)\nt.user_attrs.get("x")\nt.user_attrs["y"]'
    assert sorted(attr_accesses(sample)) == [1, 2, 3]


GATES = ("tuning/samplers/_tpe_gate.py", "tuning/storages/_rdb_gate.py")
"""The only modules that may import Optuna's private names (`tuning._gate`: the version gate)."""
_PRIVATE_OPTUNA = re.compile(r"optuna(\.\w+)*\._\w*(\.\w+)*")


def private_optuna_uses(source: str) -> list[int]:
    """Lines that import an Optuna private module or name (`optuna.<…>._<…>`), or name one in a
    string (an `importlib.import_module` of it)."""
    lines = []
    for line, module, names in imports(source):
        if module.split(".")[0] == "optuna" and (
                _PRIVATE_OPTUNA.fullmatch(module) or any(n.startswith("_") for n in names)):
            lines.append(line)
    for node in ast.walk(ast.parse(source)):
        if (isinstance(node, ast.Constant) and isinstance(node.value, str)
                and _PRIVATE_OPTUNA.fullmatch(node.value)):
            lines.append(node.lineno)
    return lines


def test_only_the_gates_import_optunas_private_names():
    bad = [f"{path.relative_to(ROOT)}:{line}" for package in LAYERS
           for path in sorted((ROOT / package).rglob("*.py"))
           if str(path.relative_to(ROOT)) not in GATES
           for line in private_optuna_uses(path.read_text())]
    assert not bad, "Optuna's private names used outside the gates: " + ", ".join(bad)
    sample = ("from optuna.storages._rdb import models\nimport optuna.samplers._tpe.sampler\n"
              "from optuna.study import _multi_objective\nfrom optuna.trial import FrozenTrial\n"
              "importlib.import_module('optuna.storages._heartbeat')\n")
    assert private_optuna_uses(sample) == [1, 2, 3, 5]


def _distribution(requirement: str) -> str:
    return re.split(r"[\s;<>=!~\[(]", requirement, maxsplit=1)[0].lower().replace("_", "-")


def test_every_library_imported_is_declared():
    """Each top-level module the packages import is the standard library's, gw-tune's own, or
    comes with a distribution pyproject.toml declares (a dependency or an extra's)."""
    declared = {_distribution(r) for r in importlib.metadata.requires("gw-tune") or []}
    providers = importlib.metadata.packages_distributions()
    own = {*LAYERS, "studies"}
    bad = set()
    for package in LAYERS:
        for path in sorted((ROOT / package).rglob("*.py")):
            for _, module, _ in imports(path.read_text()):
                top = module.split(".")[0]
                if top in sys.stdlib_module_names or top in own or top == "__future__":
                    continue
                dists = {d.lower().replace("_", "-") for d in providers.get(top, [top])}
                if not dists & declared:
                    bad.add(f"{path.relative_to(ROOT)}: {top} ({', '.join(sorted(dists))})")
    assert not bad, "imported but not declared in pyproject.toml: " + "; ".join(sorted(bad))
