"""Reading stored studies cheaply: `studies` and `show` load only what they print (no model, no
SciPy, pandas or SQLAlchemy), the Pareto set without copying every trial, the listing's table
without pandas."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import optuna
import pandas as pd
import pytest

from gw_tune._base import text_table
from tuning.storages._inspect import feasible_front

OLD_JOURNAL = Path(__file__).parent / "data" / "v0.2-json-columns.journal"
HEAVY = ("numba", "scipy", "pandas", "sqlalchemy", "agent._kernel", "tuning.pick._confirm")


@pytest.mark.parametrize("command", [["studies"], ["show", "--study", "old-format"],
                                     ["show", "--study", "old-format", "--format", "json"]])
def test_studies_and_show_import_only_what_they_need(tmp_path, command):
    journal = tmp_path / "s.journal"
    shutil.copy(OLD_JOURNAL, journal)
    code = ("import sys; from gw_tune.cli import main; "
            f"code = main({[*command, '--storage', str(journal)]!r}); "
            f"print('\\nLOADED', [m for m in {HEAVY!r} if m in sys.modules]); sys.exit(code)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.rstrip().endswith("LOADED []"), done.stdout[-300:]
    if "json" in command:
        info = json.loads(done.stdout[:done.stdout.rindex("LOADED")])
        assert info["counts"]["complete"] == 5 and info["pick"]["trial"] == 2


@pytest.mark.parametrize("objectives", [1, 2, 3])
def test_the_feasible_front_is_optunas_best_trials(objectives):
    rng = np.random.default_rng(objectives)
    directions = ["maximize", "minimize", "maximize"][:objectives]
    for constrained in (False, True):
        study = optuna.create_study(directions=directions)
        for _ in range(400):  # few distinct values: ties and duplicates on the front
            values = [float(v) for v in rng.integers(0, 6, size=objectives)]
            attrs = {"constraints": [float(rng.integers(-3, 2))]} if constrained else {}
            study.add_trial(optuna.trial.create_trial(values=values, system_attrs=attrs))
        study.add_trial(optuna.trial.create_trial(state=optuna.trial.TrialState.FAIL))
        assert [t.number for t in feasible_front(study)] == \
            sorted(t.number for t in study.best_trials)


def test_the_listing_prints_as_pandas_did():
    rows = [{"study": "a", "complete": 5, "failed": 0, "fingerprint": None},
            {"study": "longer-name", "complete": 1000, "failed": 12, "fingerprint": "bc86f21c"}]
    columns = ["study", "complete", "failed", "fingerprint"]
    assert text_table(rows[1:], columns) == \
        pd.DataFrame(rows[1:], columns=columns).to_string(index=False)
    assert text_table(rows, columns).splitlines()[1].split() == ["a", "5", "0", "None"]
