"""The README and docs/ stay true: CI runs the README's test command verbatim; every shell command
in README.md and docs/*.md parses (gw-tune lines with the CLI's parser, benchmark lines with the
script's own); no sentence dates a measurement by a commit hash; docs/performance.md is what the
benchmarks' recorded results give."""

from __future__ import annotations

import argparse
import re
import runpy
import shlex
import sys
import tomllib
from pathlib import Path

import pytest

from gw_tune.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BENCHMARKS = ROOT / "benchmarks"
EXTRAS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
SHIPPED_STUDIES = {p.stem for p in (ROOT / "studies").glob("*.yaml")}


def fenced_commands(text: str) -> list[list[str]]:
    """The words of every `&&`-separated command in the text's ```bash blocks, without comments."""
    blocks = re.findall(r"```bash\n(.*?)```", text, flags=re.S)
    commands: list[list[str]] = []
    for line in (line for block in blocks for line in block.splitlines()):
        words: list[str] = []
        for word in [*shlex.split(line, comments=True), "&&"]:
            if word != "&&":
                words.append(word)
            elif words:
                commands.append(words)
                words = []
    return commands


def doc_commands() -> list[tuple[str, str]]:
    """(page, command) for every shell command of README.md and docs/*.md."""
    return [(str(page.relative_to(ROOT)), shlex.join(words))
            for page in PAGES for words in fenced_commands(page.read_text())]


COMMANDS = doc_commands()


def test_quick_start_has_two_commands_and_ci_runs_the_test_one():
    quick = README.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    setup, tests = re.findall(r"```bash\n(.*?)\n```", quick, flags=re.S)
    assert "--study final --trials 200" in setup and "pip install" in setup
    assert "pytest" in tests
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert tests.strip() in [line.strip() for line in ci], \
        ".ci/run must run the README's test command"


def test_the_readme_is_a_front_page():
    lines = README.splitlines()
    assert len(lines) <= 200
    first_screen = "\n".join(lines[:40])
    assert re.search(r"!\[[^\]]*\]\(docs/[^)]+\.png\)", first_screen), "no picture of a result"
    assert "gw-tune --study final --trials 200" in first_screen, "no main command"
    for link in re.findall(r"\]\((docs/[^)#]+)", README):
        assert (ROOT / link).exists(), f"README links to a missing {link}"


def anchors(page: Path) -> set[str]:
    """The anchors GitHub makes of a page's headings: lower case, punctuation dropped, spaces to
    hyphens."""
    headings = re.findall(r"^#+ (.+)$", page.read_text(), flags=re.M)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in headings}


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page):
    bad = []
    for target, anchor in re.findall(r"\]\(([^)#\s]*)(?:#([^)\s]*))?\)", page.read_text()):
        if "://" in target:
            continue
        path = page.parent / target if target else page
        if not path.exists():
            bad.append(target)
        elif anchor and path.suffix == ".md" and anchor not in anchors(path):
            bad.append(f"{target}#{anchor}")
    assert not bad, f"{page.name} links to what is not there: {bad}"


def test_every_page_is_checked_and_has_commands():
    pages = {page for page, _ in COMMANDS}
    assert {"README.md", "docs/tuning.md", "docs/benchmark.md", "docs/ablations.md"} <= pages


@pytest.mark.parametrize("page, command", COMMANDS, ids=[f"{p}: {c}"[:90] for p, c in COMMANDS])
def test_every_shell_command_in_the_docs_is_real(page, command, monkeypatch):
    words = shlex.split(command)
    program, args = words[0], words[1:]
    if program.endswith("gw-tune"):
        check_gw_tune(args)
    elif Path(program).name in ("python", "python3") and args[:1] == ["-m"]:
        check_module(args[1], args[2:])
    elif Path(program).name in ("python", "python3"):
        check_script(args[0], args[1:], monkeypatch)
    elif Path(program).name == "pip":
        check_pip(args)
    elif Path(program).name == "mlflow":  # the tracking server docs/tracking.md starts
        assert args[:1] == ["server"] and any(d.startswith("mlflow") for d in EXTRAS["mlflow"])
    elif Path(program).name in ("ruff", "mypy"):
        assert any(dep.startswith(Path(program).name) for dep in EXTRAS["lint"]), \
            f"{program} is not in the lint extra"
    else:
        pytest.fail(f"{page}: no check for this kind of command: {command}")


def check_gw_tune(args: list[str]) -> None:
    parsed = build_parser().parse_args(args)  # raises (exit 2) on an unknown option or command
    if (parsed.command or "run") == "run" and parsed.study:  # the main job's --study is a file
        assert parsed.study in SHIPPED_STUDIES or (ROOT / parsed.study).is_file(), parsed.study
    if getattr(parsed, "benchmark", None):
        assert (ROOT / parsed.benchmark).is_file(), parsed.benchmark


def check_module(module: str, args: list[str]) -> None:
    assert module in ("venv", "pytest"), module
    for arg in args:
        if not arg.startswith("-") and module == "pytest":
            assert (ROOT / arg.split("::")[0]).exists(), f"no test file {arg}"


class _Parsed(Exception):
    """Raised by the stand-in parse_args once the script's own parser has accepted the line."""


def check_script(script: str, args: list[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """Run the script's main() up to its argument parsing: its own parser must accept `args`."""
    path = ROOT / script
    assert path.is_file() and path.parent == BENCHMARKS, f"not a benchmark script: {script}"
    original = argparse.ArgumentParser.parse_args

    def parse(self: argparse.ArgumentParser, given: object = None, namespace: object = None):
        original(self, given, namespace)  # type: ignore[arg-type]  # SystemExit(2) if it refuses
        raise _Parsed

    monkeypatch.syspath_prepend(str(BENCHMARKS))
    monkeypatch.setattr(sys, "argv", [str(path), *args])
    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse)
    module = runpy.run_path(str(path), run_name="benchmark")
    with pytest.raises(_Parsed):
        module["main"]()


def check_pip(args: list[str]) -> None:
    assert args[0] == "install", args
    for arg in args[1:]:
        if arg.startswith("-"):
            continue
        target, _, extras = arg.partition("[")
        assert target == ".", f"installs something other than this project: {arg}"
        for extra in extras.rstrip("]").split(","):
            assert not extra or extra in EXTRAS, f"no extra {extra!r} in pyproject.toml"


@pytest.mark.parametrize("command", [
    "gw-tune --study final --trails 200",             # a misspelt option
    "gw-tune --study nosuch --trials 5",              # no such study file
    "gw-tune reprot --study final",                   # no such command
    "python benchmarks/agent_speed.py --itrations 5",  # the script's parser refuses it
    "python benchmarks/nosuch.py",
    ".venv/bin/pip install -q -e '.[nosuch]'",
    "curl https://example.org",                       # a kind of command nothing checks
])
def test_the_check_refuses_what_is_wrong(command, monkeypatch):
    with pytest.raises((Exception, SystemExit, pytest.fail.Exception)):  # noqa: B017
        test_every_shell_command_in_the_docs_is_real("x.md", command, monkeypatch)


# ----------------------------------------------------------------------------- no commit dates

HASH = re.compile(r"\b(?=[0-9a-f]*[0-9])(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}\b")
"""A git commit hash (abbreviated or not): hex digits with at least one digit and one letter."""


def prose_lines(page: Path) -> list[tuple[int, str]]:
    """(number, line) of the page outside fenced code blocks; in docs/performance.md without the
    header lines benchmarks/perf_tables.py writes (`Machine: … · commit: …`), which name the
    commit a table was measured at by design."""
    lines, fenced = [], False
    for number, line in enumerate(page.read_text().splitlines(), 1):
        if line.startswith("```"):
            fenced = not fenced
        elif not fenced and not (page.name == "performance.md" and line.startswith("Machine: ")):
            lines.append((number, line))
    return lines


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_sentence_dates_a_measurement_by_a_commit(page):
    found = [f"{page.name}:{n}: {HASH.search(line).group()}"  # type: ignore[union-attr]
             for n, line in prose_lines(page) if HASH.search(line)]
    assert not found, "commit hashes in prose (give the figure, not its history): " + \
        ", ".join(found)


def test_the_hash_pattern():
    assert HASH.search("at 9544f6e the") and HASH.search("(e71fbd2)")
    assert not HASH.search("draws 200000–200029, 1,000,000 steps, a decade, deadbeef")


# ----------------------------------------------------------------------------- performance page

def perf_tables() -> dict:
    return runpy.run_path(str(BENCHMARKS / "perf_tables.py"), run_name="perf_tables")


def test_the_performance_page_is_generated_from_the_recorded_results():
    assert (ROOT / "docs" / "performance.md").read_text() == perf_tables()["render"](), \
        "docs/performance.md is stale: run python benchmarks/perf_tables.py"


def test_every_benchmark_has_json_output_and_a_table():
    tables = perf_tables()["BENCHMARKS"]
    scripts = {p.stem for p in BENCHMARKS.glob("*.py")} - {"perf_tables"}
    assert scripts == set(tables)
    for name in scripts:
        assert '"--json"' in (BENCHMARKS / f"{name}.py").read_text(), f"{name}.py has no --json"


def test_each_table_renders_a_benchmarks_own_output():
    """The renderers read what the scripts print: a tpe_ask and a cli_latency output as printed."""
    tables = perf_tables()["BENCHMARKS"]
    ask = {"calls": 3, "trials": {"100": {"optuna": {"min_ms": 4.0, "median_ms": 4.5},
                                          "ours": {"min_ms": 3.0, "median_ms": 3.0}}}}
    assert "| 100 | 4.00 ms / 4.50 ms | 3.00 ms / 3.00 ms | 1.50× |" in tables["tpe_ask"][3]([ask])
    figures = {k: {"min_s": 0.1, "median_s": 0.2, "max_s": 0.3}
               for k in ("help", "config_error", "studies", "show")}
    latency = {"trials": 1000, "journal_mb": 27.0, "figures": figures,
               "targets": {"help": 0.3, "config_error": 0.5, "studies": 1.0, "show": 1.0}}
    text = tables["cli_latency"][3]([latency, latency])
    assert "| `gw-tune --help` | 0.10 / 0.20 / 0.30 s | ≤ 0.3 s |" in text
