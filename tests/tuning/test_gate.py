"""The version gate (`tuning._gate`): on an Optuna the speedups were not tested on, or with
GW_TUNE_STOCK_OPTUNA=1, gw-tune builds Optuna's own TPESampler and RDBStorage, says so in one
`warning:` line, and stores the same trials as with its speedups."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import optuna
import pytest
import yaml
from optuna.trial import TrialState

import tuning._gate
from tuning import build_sampler, load_study, open_storage
from tuning._gate import STOCK_VARIABLE, StockOptunaWarning, use_speedups
from tuning.samplers._handover import Handover

from .test_workers import trials_of

ROOT = Path(__file__).resolve().parents[2]
UNTESTED = "5.99.0"

# gw-tune's command line on an Optuna that reports `version`, and (with `moved`) whose private
# Parzen-estimator module is gone, as a release that reorganised it would leave it.
CLI = """import sys, runpy, optuna
optuna.__version__ = sys.argv.pop(1)
if sys.argv.pop(1) == "moved":
    import optuna.samplers._tpe as tpe
    del tpe.parzen_estimator
    sys.modules["optuna.samplers._tpe.parzen_estimator"] = None
runpy.run_module("gw_tune.cli", run_name="__main__")
"""


def run(study: Path, storage: str, cwd: Path, *, version: str | None = None, moved: bool = False,
        stock: bool = False) -> str:
    """The README's main command (without its race) on `study`; its stderr."""
    env = {k: v for k, v in os.environ.items() if k != STOCK_VARIABLE}
    if stock:
        env[STOCK_VARIABLE] = "1"
    args = ["--study", str(study), "--trials", "8", "--storage", storage, "--no-confirm"]
    command = ([sys.executable, "-c", CLI, version or optuna.__version__,
                "moved" if moved else "-", *args] if version or moved
               else [sys.executable, "-m", "gw_tune.cli", *args])
    proc = subprocess.run(command, cwd=cwd, env={**env, "PYTHONPATH": str(ROOT)},
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return proc.stderr


def stored(url: str, name: str) -> list[tuple]:
    trials = trials_of(url, name)
    assert sum(t.state == TrialState.COMPLETE for t in trials) == 8
    return [(t.number, t.state, t.params, t.values) for t in trials]


def gate_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if "Optuna speedups are off" in line]


def test_the_stock_path_gives_the_same_trials_on_a_journal(write_study, tmp_path):
    path = write_study()
    name = yaml.safe_load(path.read_text())["name"]
    ours, untested, moved = (str(tmp_path / f"{k}.journal") for k in ("ours", "untested", "moved"))
    assert gate_lines(run(path, ours, tmp_path)) == []
    (line,) = gate_lines(run(path, untested, tmp_path, version=UNTESTED))
    assert line.startswith("warning: ") and f"Optuna {UNTESTED} is not a version" in line
    assert f"{STOCK_VARIABLE}=0" in line  # how to override it
    (line,) = gate_lines(run(path, moved, tmp_path, moved=True))  # import survives a move
    assert "has moved the internals" in line
    assert stored(untested, name) == stored(ours, name) == stored(moved, name)


def test_the_stock_path_gives_the_same_trials_on_postgresql(write_study, tmp_path, pg_url):
    data = yaml.safe_load(write_study().read_text())
    names = [data["name"], f"{data['name']}-stock"]
    stock = write_study(names[1], **{k: v for k, v in data.items() if k != "name"})
    assert gate_lines(run(tmp_path / f"{names[0]}.yaml", pg_url, tmp_path)) == []
    (line,) = gate_lines(run(stock, pg_url, tmp_path, stock=True))
    assert f"{STOCK_VARIABLE}=1 is set" in line and f"Optuna {optuna.__version__}'s own" in line
    assert stored(pg_url, names[0]) == stored(pg_url, names[1])


@pytest.fixture
def stock(monkeypatch):
    """GW_TUNE_STOCK_OPTUNA=1, its warning not yet given in this process."""
    monkeypatch.setenv(STOCK_VARIABLE, "1")
    monkeypatch.setattr(tuning._gate, "_warned", False)


def test_the_stock_path_builds_optunas_own_classes(stock, write_study, pg_url):
    """Only the TPE and RDB speedups are swapped: the final study's GP hands over to Optuna's
    TPESampler, a PostgreSQL URL opens Optuna's RDBStorage; one warning for both."""
    final = load_study(str(ROOT / "studies" / "final.yaml"))
    with pytest.warns(StockOptunaWarning) as warned:
        sampler = build_sampler(final.sampler, 0, final)
        assert isinstance(sampler, Handover) and sampler.until == 200
        assert type(sampler.first) is optuna.samplers.GPSampler
        assert type(sampler.then) is optuna.samplers.TPESampler
        assert type(build_sampler(load_study(str(write_study())).sampler, 0)) \
            is optuna.samplers.TPESampler
        storage = open_storage(pg_url)
        assert type(storage) is optuna.storages.RDBStorage
    assert sum(w.category is StockOptunaWarning for w in warned) == 1
    storage.engine.dispose()


def test_the_speedups_are_built_on_a_tested_optuna(monkeypatch, pg_url):
    from tuning.samplers._tpe import TPESampler
    from tuning.storages._rdb import BulkRDBStorage

    monkeypatch.delenv(STOCK_VARIABLE, raising=False)
    final = load_study(str(ROOT / "studies" / "final.yaml"))
    assert type(build_sampler(final.sampler, 0, final).then) is TPESampler
    storage = open_storage(pg_url)
    assert type(storage) is BulkRDBStorage
    storage.engine.dispose()


@pytest.mark.parametrize(("variable", "version", "importable", "speedups"), [
    (None, "tested", True, True),
    ("1", "tested", True, False),
    (None, UNTESTED, True, False),
    ("0", UNTESTED, True, True),  # forced on
    ("0", "tested", False, False),  # their imports failed: nothing to force
])
def test_the_gate_opens_only_on_a_tested_optuna(variable, version, importable, speedups,
                                                 monkeypatch):
    monkeypatch.setattr(tuning._gate, "_warned", False)
    if variable is None:
        monkeypatch.delenv(STOCK_VARIABLE, raising=False)
    else:
        monkeypatch.setenv(STOCK_VARIABLE, variable)
    monkeypatch.setattr(optuna, "__version__", "5.1.0" if version == "tested" else version)
    if speedups:
        assert use_speedups(("5.1.0",), lambda: importable)
    else:
        with pytest.warns(StockOptunaWarning):
            assert not use_speedups(("5.1.0",), lambda: importable)
