"""`aim.beat`: paired constraints against a baseline on the search draws steer the search."""

from __future__ import annotations

import re

import pytest

from agent import Params
from tuning import evaluate, load, open_storage, parse_study, run_race, run_study
from tuning.pick._confirm import select_candidates

from .conftest import TINY


def aimed(**changes) -> dict:
    return {**TINY, "name": "aimed", "constraints": {}, "aim": {"beat": "paper-final"}, **changes}


def test_aim_adds_one_paired_constraint_per_objective(tmp_path):
    spec = parse_study(aimed(), source="aimed.yaml")
    storage = str(tmp_path / "s.journal")
    study = run_study(spec, storage_url=storage, trials=10).study
    reference = evaluate(spec, spec.params_from(spec.optuna_values(Params.load("paper-final"))))[1]
    names = {"MH_vs_paper-final", "MWG_vs_paper-final"}
    for t in study.get_trials(deepcopy=False):
        assert set(t.constraints) == names
        mh, mwg = t.values
        assert t.constraints["MH_vs_paper-final"] == pytest.approx(reference["MH"] - mh)
        assert t.constraints["MWG_vs_paper-final"] == pytest.approx(mwg - reference["MWG"])
    baseline = next(t for t in study.trials if t.user_attrs.get("baseline") == "paper-final")
    assert all(v == 0 for v in baseline.constraints.values())  # at least as good as itself
    # Dominated by the reference on the search draws = infeasible there.
    feasible = [t for t in study.trials
                if t.values[0] >= reference["MH"] and t.values[1] <= reference["MWG"]]
    assert {t.number for t in study.best_trials} <= {t.number for t in feasible}


def test_aim_constraints_do_not_keep_trials_out_of_the_race(tmp_path):
    spec = parse_study(aimed(confirm={"candidates": 20}), source="aimed.yaml")
    study = run_study(spec, storage_url=str(tmp_path / "s.journal"), trials=10).study
    candidates, _ = select_candidates(study, spec)
    searched = [c for c in candidates if c.origin.startswith("search")]
    assert len(searched) == 8  # every non-baseline trial, whether it beat the reference or not
    assert any(max(study.trials[c.trial].constraints.values()) > 0 for c in searched)
    race, pick = run_race(spec, load(open_storage(str(tmp_path / "s.journal")), "aimed"))
    assert pick.trial in {e.trial for e in race.entries}


def test_aim_is_part_of_the_fingerprint_and_absent_leaves_it_as_it_was():
    plain = parse_study({**TINY, "name": "aimed"}, source="a.yaml")
    with_aim = parse_study(aimed(constraints=TINY["constraints"]), source="a.yaml")
    assert plain.fingerprint != with_aim.fingerprint
    assert "aim" not in plain.meaning()  # studies made before `aim` keep their fingerprints
    again = parse_study(with_aim.to_dict(), source="again.yaml")  # the stored definition
    assert again.aim == "paper-final" and again.fingerprint == with_aim.fingerprint


@pytest.mark.parametrize("body, message", [
    ({"aim": {"beat": "paper-finale"}},
     r"`aim.beat`: must be one of the study's baselines \(paper-final, initial\), got "
     r"'paper-finale' \(did you mean `paper-final`\?\)"),
    ({"aim": {"beats": "paper-final"}}, r"unknown key `aim.beats` \(did you mean `aim.beat`\?\)"),
    ({"aim": "paper-final"}, r"`aim`: must be a mapping"),
])
def test_bad_aim_keys_exit_2(write_study, cli, body, message):
    code, out, err = cli("--study", str(write_study(**body)), "--trials", "2")
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1
    assert re.search(message, err), err
