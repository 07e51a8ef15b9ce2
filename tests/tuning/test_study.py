"""A tiny real study end to end, on real storages: counts, values, constraints, attrs,
determinism."""

from __future__ import annotations

import math

import pandas as pd
import pytest
import scipy.stats
from optuna.trial import TrialState

from agent import Params, run_suite
from tuning import (
    Progress,
    load,
    load_study,
    open_storage,
    run_study,
    runs_frame,
    trial_params,
    wall_time,
)
from tuning.storages._schema import SURPLUS


@pytest.fixture(params=["journal", "sqlite"])
def storage_url(request, tmp_path) -> str:
    if request.param == "journal":
        return str(tmp_path / "s.journal")
    return f"sqlite:///{tmp_path / 's.db'}"


def test_tiny_study_end_to_end(write_study, storage_url):
    spec = load_study(str(write_study()))
    result = run_study(spec, storage_url=storage_url, trials=6)
    study = load(open_storage(storage_url), spec.name)
    complete = study.get_trials(states=(TrialState.COMPLETE,))
    assert result.complete == len(complete) == 6 and result.new_complete == 6
    assert study.metric_names == ["MH", "MWG"]

    for trial in complete:
        params = spec.params_from(trial.params)
        assert trial_params(trial) == params
        direct = run_suite(params, iterations=spec.suite.iterations, draws=spec.suite.draws,
                           seed=spec.suite.seed, envs=spec.suite.envs)
        assert trial.values == [pytest.approx(direct.MH.mean(), abs=0),
                                pytest.approx(direct.MWG.mean(), abs=0)]
        stored = runs_frame(trial)
        cols = ["draw", "env", "MH", "MWG", "FH", "HSD", "NI", "WGFP", "died"]
        pd.testing.assert_frame_equal(stored[cols], direct[cols], check_dtype=False)
        # `deaths: 0` is judged as a rate: the one-sided 95 % Clopper–Pearson lower bound of
        # k deaths in n runs (the Beta(k, n − k + 1) 5 % quantile), scaled back to runs.
        k, n = int(direct.died.sum()), len(direct)
        lower = scipy.stats.beta.ppf(0.05, k, n - k + 1) if k else 0.0
        assert trial.constraints == {"deaths": pytest.approx(n * lower, abs=1e-9)}
        assert (trial.constraints["deaths"] > 0) == (k > 0)
        assert wall_time(trial) > 0

    feasible = {t.number for t in complete if t.constraints["deaths"] <= 0}
    assert {t.number for t in study.best_trials} <= feasible
    infeasible = [t for t in complete if t.constraints["deaths"] > 0]
    assert all(t.number not in {b.number for b in study.best_trials} for t in infeasible)


def test_baselines_run_first_and_once(write_study, journal):
    spec = load_study(str(write_study()))
    run_study(spec, storage_url=journal, trials=4)
    run_study(spec, storage_url=journal, trials=5)  # resuming enqueues nothing again
    study = load(open_storage(journal), spec.name)
    baselines = [(t.number, t.user_attrs.get("baseline"))
                 for t in study.trials if "baseline" in t.user_attrs]
    assert baselines == [(0, "paper-final"), (1, "initial")]
    pf = Params.preset("paper-final")
    assert study.trials[0].params == pytest.approx(spec.optuna_values(pf))
    assert len(study.get_trials(states=(TrialState.COMPLETE,))) == 5


def test_finished_study_does_nothing(write_study, journal, cli):
    path = write_study()
    assert cli("--study", path, "--trials", 3, "--storage", journal)[0] == 0
    code, out, err = cli("--study", path, "--trials", 3, "--storage", journal)
    assert code == 0 and "nothing to do" in err and "3 complete" in out


def test_same_seed_same_trials(write_study, tmp_path):
    spec = load_study(str(write_study()))
    seen = []
    for run in ("a", "b"):
        url = str(tmp_path / f"{run}.journal")
        run_study(spec, storage_url=url, trials=8)
        trials = load(open_storage(url), spec.name).get_trials(states=(TrialState.COMPLETE,))
        seen.append([(t.params, t.values) for t in trials])
    assert seen[0] == seen[1]
    other = load_study(str(write_study(sampler={"name": "tpe", "seed": 4,
                                                "options": {"n_startup_trials": 3}})))
    run_study(other, storage_url=str(tmp_path / "c.journal"), trials=8)
    trials = load(open_storage(str(tmp_path / "c.journal")),
                  other.name).get_trials(states=(TrialState.COMPLETE,))
    assert [t.params for t in trials][2:] != [p for p, _ in seen[0]][2:]  # past the two baselines


def test_failing_trial_keeps_reason_and_study_goes_on(write_study, journal):
    """A suggestion the agent refuses fails that trial with its reason; the others complete."""
    search = {"tau_c": {"type": "float", "low": 2.5, "high": 4.0},
              "beta_l": {"type": "categorical", "choices": [1.0, 4.0]},
              "beta_s": {"type": "categorical", "choices": [0.5, 1.5]}}
    spec = load_study(str(write_study(search=search, baselines=[],
                                      sampler={"name": "random", "seed": 1})))
    run_study(spec, storage_url=journal, trials=4)
    study = load(open_storage(journal), spec.name)
    failed = study.get_trials(states=(TrialState.FAIL,))
    assert failed, "expected some beta_s >= beta_l suggestions"
    assert all("beta_s < beta_l" in t.user_attrs["fail_reason"] for t in failed)
    assert len(study.get_trials(states=(TrialState.COMPLETE,))) == 4


def test_infinite_objective_fails_the_trial(write_study, journal, monkeypatch):
    """inf is accepted by Optuna as COMPLETE: the objective must refuse it itself."""
    import tuning.search._objective as objective

    real = objective.aggregate
    monkeypatch.setattr(objective, "aggregate", lambda runs: {**real(runs), "MWG": math.inf})
    spec = load_study(str(write_study(baselines=[])))
    summary = run_study(spec, storage_url=journal, trials=1)
    study = load(open_storage(journal), spec.name)
    assert summary.complete == 0
    reasons = {t.user_attrs["fail_reason"] for t in study.get_trials(states=(TrialState.FAIL,))}
    assert reasons and all("MWG is not finite" in r for r in reasons)


def test_surplus_trials_are_not_counted_as_failures(write_study, journal):
    """A trial that ran fine but came after other hosts completed the count is stored FAIL
    `surplus`; the summary, the progress line and the last failure tell it apart."""
    spec = load_study(str(write_study(baselines=[])))
    result = run_study(spec, storage_url=journal, trials=2)
    study = load(open_storage(journal), spec.name)
    for reason in ("objective MH is not finite: [nan]", SURPLUS):
        trial = study.ask()
        study._storage.set_trial_user_attr(trial._trial_id, "fail_reason", reason)
        study.tell(trial, state=TrialState.FAIL)
    again = run_study(spec, storage_url=journal, trials=2)  # nothing to do: the summary only
    assert (result.failed, again.failed, again.surplus) == (0, 1, 1)
    assert again.last_failure == "objective MH is not finite: [nan]"
    line = Progress(2).line(study, 1.0, 2)
    assert "· 1 failed · 1 surplus ·" in line, line
