"""One version, from the installed distribution's metadata; the library never imports the CLI."""

from __future__ import annotations

import ast
from importlib import metadata
from pathlib import Path

import pytest

import gw_tune
from gw_tune.cli import main
from tuning.search._provenance import provenance

ROOT = Path(__file__).resolve().parents[1]


def test_the_version_comes_from_the_distribution(capsys):
    version = metadata.version("gw-tune")
    assert gw_tune.__version__ == version == provenance()["gw_tune"]
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.strip() == f"gw-tune {version}"


def imported_modules(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
    return names


@pytest.mark.parametrize("package", ["agent", "tuning", "reports"])
def test_library_packages_do_not_import_the_cli_package(package):
    upward = {str(p.relative_to(ROOT)) for p in (ROOT / package).rglob("*.py")
              if any(m == "gw_tune" or m.startswith("gw_tune.") for m in imported_modules(p))}
    assert not upward
