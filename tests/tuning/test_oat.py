"""`sampler: oat`, the paper's one-at-a-time procedure: its grids and rule, and on real storages
that every trial is a one-parameter change of its incumbent in the configured order, that it is
deterministic, resumes from the stored trials, and stays correct with two workers on PostgreSQL."""

from __future__ import annotations

import copy
import itertools
import math

import optuna
import pytest
import yaml
from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution
from optuna.study import StudyDirection
from optuna.trial import TrialState, create_trial

from tests.conftest import one_line_error
from tuning import load, load_study, open_storage, parse_study, run_study
from tuning.samplers._oat import Rule, default_order, distribution, grid, start_values
from tuning.storages._schema import ATTR_OAT, worker_of

from .conftest import TINY, gw_tune_subprocess

FINAL_ORDER = ["tau_r_gap", "tau_c", "attentional_limit", "stm_capacity", "beta_s", "ltm_capacity",
               "beta_l_gap", "lambda_l", "lambda_m", "lambda_h", "eta"]
ORDER = ["attentional_limit", "lambda_h", "tau_c", "tau_r_gap"]
"""A non-default order for TINY's space (its default is tau_r_gap, tau_c, attentional_limit,
lambda_h)."""
TOLERANCE = 0.02


def oat(**options) -> dict:
    return {"name": "oat", "seed": 0, "options": options}


def oat_trials(study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
    return [t for t in study.trials if ATTR_OAT in t.user_attrs]


def check_one_at_a_time(study: optuna.Study, spec, order: list[str]) -> None:
    """Each tagged trial changes its incumbent in exactly its step's parameter, the one `order`
    names for that step; the start point (no incumbent yet) equals the start values."""
    start, _ = start_values(spec)
    trials = study.trials
    for t in oat_trials(study):
        tag = t.user_attrs[ATTR_OAT]
        if tag["converged"]:
            continue
        assert tag["param"] == order[tag["step"] % len(order)], (t.number, tag)
        incumbent = start if tag["incumbent"] is None else trials[tag["incumbent"]].params
        assert tag["incumbent"] is None or trials[tag["incumbent"]].state == TrialState.COMPLETE
        assert tag["incumbent"] is None or tag["incumbent"] < t.number
        assert incumbent == tag["base"]
        changed = [k for k in t.params if t.params[k] != incumbent[k]]
        if tag["start"]:
            assert changed == [] and t.params == start
        else:
            assert changed == [tag["param"]], (t.number, changed, tag)


# ----------------------------------------------------------------------------- the study file

@pytest.mark.parametrize("options, message", [
    ({"point": 3},
     r"unknown key `sampler.options.point` \(did you mean `sampler.options.points`\?\)"),
    ({"points": 1}, r"`sampler.options.points`: must be an integer >= 2, got 1"),
    ({"points": 2.5}, r"`sampler.options.points`: must be an integer >= 2"),
    ({"tolerance": -0.1}, r"`sampler.options.tolerance`: must be >= 0"),
    ({"tolerance": "wide"}, r"`sampler.options.tolerance`: must be a finite number"),
    ({"order": "tau_c"}, r"`sampler.options.order`: must be a list"),
    ({"order": ["tau_r", "tau_c", "attentional_limit", "lambda_h"]},
     r"'tau_r' is not a searched parameter \(did you mean `tau_r_gap`\?\)"),
    ({"order": ["tau_c", "attentional_limit", "lambda_h"]}, r"it leaves out tau_r_gap"),
    ({"order": ["tau_c", "tau_c", "tau_r_gap", "attentional_limit", "lambda_h"]},
     r"it names tau_c twice"),
])
def test_oat_options_are_checked(options, message):
    data = {**copy.deepcopy(TINY), "sampler": oat(**options)}
    with pytest.raises(ValueError, match=message):
        parse_study(data, source="s.yaml")


def test_bad_oat_option_is_one_line_exit_2(write_study, journal, cli):
    path = write_study(sampler=oat(order=["tau_c"]))
    rc, _, err = cli("--study", path, "--storage", journal, "--trials", 3)
    assert rc == 2 and "`sampler.options.order`" in one_line_error(err) and str(path) in err


def test_default_order_is_the_papers_in_optuna_names():
    assert list(default_order(load_study("final").search)) == FINAL_ORDER
    assert list(default_order(load_study("smoke").search)) == ["tau_r_gap", "tau_c",
                                                               "attentional_limit", "lambda_h"]


def test_start_is_the_initial_preset_clipped_into_the_ranges():
    values, notes = start_values(load_study("final"))
    assert values == {"tau_c": 3.0, "tau_r_gap": 1.0, "attentional_limit": 2, "stm_capacity": 3,
                      "ltm_capacity": 2, "beta_s": 2.0, "beta_l_gap": 2.0, "lambda_l": 0.05,
                      "lambda_m": 0.1, "lambda_h": 0.2, "eta": 0.05} and notes == []
    data = copy.deepcopy(TINY)
    data["search"]["tau_c"] = {"type": "float", "low": 3.2, "high": 4.0}  # initial's τc is 3
    values, notes = start_values(parse_study(data, source="s.yaml"))
    assert values["tau_c"] == 3.2 and len(notes) == 1 and "tau_c 3 lies outside" in notes[0]


# ----------------------------------------------------------------------------- grids and the rule

def test_first_sweep_spreads_the_points_over_the_range_with_the_current_value():
    assert grid(FloatDistribution(2.5, 4.0), 3.0, 0, 5) == [3.0, 2.5, 3.25, 3.625, 4.0]
    assert grid(FloatDistribution(2.5, 4.0), 3.25, 0, 5) == [3.25, 2.5, 2.875, 3.625, 4.0]
    log = grid(FloatDistribution(0.01, 1.0, log=True), 0.1, 0, 3)
    assert log[0] == 0.1 and log[1:] == [0.01, 1.0]
    assert grid(IntDistribution(1, 5), 2, 0, 5) == [2, 1, 3, 4, 5]  # <= points values: all
    # 1, 3.25, 5.5, 7.75, 10 rounded
    assert grid(IntDistribution(1, 10), 3, 0, 5) == [3, 1, 5, 8, 10]
    assert grid(CategoricalDistribution([1, 4, 9]), 4, 0, 2) == [4, 1, 9]
    stepped = grid(FloatDistribution(0.0, 1.0, step=0.25), 0.5, 0, 3)
    assert stepped == [0.5, 0.0, 1.0]


def test_later_sweeps_narrow_around_the_incumbent_inside_the_range():
    assert grid(FloatDistribution(0.0, 4.0), 1.0, 1, 5) == [1.0, 0.0, 0.5, 1.5, 2.0]
    assert grid(FloatDistribution(0.0, 4.0), 3.9, 1, 3) == [3.9, 2.0, 3.0]  # kept inside
    assert grid(IntDistribution(1, 5), 5, 1, 5) == [5, 3, 4]
    assert grid(IntDistribution(1, 5), 5, 3, 5) == [5]


def measured(mh: float, mwg: float, excess: float = 0.0) -> optuna.trial.FrozenTrial:
    return create_trial(values=[mh, mwg], params={}, distributions={},
                        system_attrs={"constraints:deaths": excess})


DIRECTIONS = [StudyDirection.MAXIMIZE, StudyDirection.MINIMIZE]


def test_rule_feasible_first_then_lowest_mwg_mh_breaking_near_ties():
    rule = Rule(primary=1, secondary=0, tolerance=0.05)
    assert measured(9, 1).constraints == {"deaths": 0.0}
    # a much lower MWG loses to any feasible point
    assert rule.best([measured(8, 2.0), measured(9.9, 0.5, excess=1.0)], DIRECTIONS) == 0
    # MWG 1.80 vs 1.83 is a tie within 0.05: the higher MH wins
    points = [measured(8.0, 1.80), measured(9.0, 1.83), measured(9.9, 1.90)]
    assert rule.best(points, DIRECTIONS) == 1
    # exact ties keep the first (the incumbent's point comes first)
    assert rule.best([measured(8.0, 1.8), measured(8.0, 1.8)], DIRECTIONS) == 0
    # nothing feasible: the smallest excess
    assert rule.best([measured(9, 1, excess=2.0), measured(7, 3, excess=0.5)], DIRECTIONS) == 1


# ----------------------------------------------------------------------------- real studies

def independent_incumbents(study: optuna.Study, spec, order: list[str]) -> dict[int, int | None]:
    """Per step, the incumbent the paper's rule gives from the previous step's points (the grid
    around the incumbent, looked up among the trials), computed here from the trials' values:
    feasible first, lowest MWG, MWG within the tolerance broken by the highest MH."""
    space = {p.optuna_name: distribution(p) for p in spec.search}
    by_values = {}
    for t in study.trials:
        if t.state == TrialState.COMPLETE:
            by_values.setdefault(tuple(sorted(t.params.items())), t)
    start, _ = start_values(spec)
    base, incumbent = start, by_values.get(tuple(sorted(start.items())))
    expected: dict[int, int | None] = {}
    for step in itertools.count():
        expected[step] = incumbent.number if incumbent else None
        name = order[step % len(order)]
        values = grid(space[name], base[name], step // len(order),
                      spec.sampler.options.get("points", 5))
        points = [by_values.get(tuple(sorted({**base, name: v}.items()))) for v in values]
        if None in points:  # the step still running
            return expected
        feasible = [t for t in points if all(v <= 0 for v in t.constraints.values())] or points
        low = min(t.values[1] for t in feasible)
        incumbent = max((t for t in feasible if t.values[1] <= low + TOLERANCE),
                        key=lambda t: (t.values[0], -points.index(t)))
        base = incumbent.params
    raise AssertionError("unreachable")


def test_each_trial_changes_its_incumbent_in_one_parameter_in_the_configured_order(
        write_study, journal):
    """The issue's test, on a tiny suite, with a non-default order."""
    spec = load_study(str(write_study(sampler=oat(order=ORDER, tolerance=TOLERANCE))))
    run_study(spec, storage_url=journal, trials=40)
    study = load(open_storage(journal), spec.name)
    tagged = oat_trials(study)
    assert len(tagged) == 40 - 2  # all but the two baselines, which come first
    check_one_at_a_time(study, spec, ORDER)
    steps = [t.user_attrs[ATTR_OAT]["step"] for t in tagged]
    assert steps == sorted(steps) and max(steps) >= len(ORDER), "at least one full sweep"
    assert [t.user_attrs[ATTR_OAT]["param"] for t in tagged][:4] == ["attentional_limit"] * 4
    assert not any(t.user_attrs[ATTR_OAT]["speculative"] for t in tagged)
    # the initial baseline is the start point's measurement: no trial repeats it
    first = tagged[0].user_attrs[ATTR_OAT]
    assert first["incumbent"] == 1 and not first["start"]
    # the incumbent of each step is the best of the previous step by the paper's rule
    recorded = {t.user_attrs[ATTR_OAT]["step"]: t.user_attrs[ATTR_OAT]["incumbent"] for t in tagged}
    expected = independent_incumbents(study, spec, ORDER)
    assert {s: expected[s] for s in recorded} == recorded
    assert len(set(expected.values())) > 1, "the incumbent never moved: the test shows nothing"
    # no point is measured twice
    keys = [tuple(sorted(t.params.items())) for t in study.trials]
    assert len(keys) == len(set(keys))


def test_without_an_initial_baseline_the_start_point_is_the_first_trial(write_study, journal):
    spec = load_study(str(write_study(sampler=oat(), baselines=[])))
    run_study(spec, storage_url=journal, trials=8)
    study = load(open_storage(journal), spec.name)
    first = study.trials[0].user_attrs[ATTR_OAT]
    assert first["start"] and first["incumbent"] is None and first["param"] == "tau_r_gap"
    check_one_at_a_time(study, spec, list(default_order(spec.search)))
    assert all(t.user_attrs[ATTR_OAT]["incumbent"] == 0 for t in study.trials[1:5])


def params_sequence(url: str, name: str) -> list[dict]:
    return [t.params for t in load(open_storage(url), name).trials]


def test_same_seed_same_trials_and_a_resumed_study_continues_where_it_stopped(write_study,
                                                                              tmp_path):
    """One run of 30 trials, the same again in another storage, and 11 + 19 in a third (the
    second session replays the stored trials): the same 30 points in the same order."""
    spec = load_study(str(write_study(sampler=oat(points=4))))
    urls = [str(tmp_path / f"{k}.journal") for k in ("a", "b", "c")]
    run_study(spec, storage_url=urls[0], trials=30)
    run_study(spec, storage_url=urls[1], trials=30)
    run_study(spec, storage_url=urls[2], trials=11)
    assert len(params_sequence(urls[2], spec.name)) == 11
    run_study(spec, storage_url=urls[2], trials=30)
    runs = [params_sequence(url, spec.name) for url in urls]
    assert len(runs[0]) == 30 and runs[0] == runs[1] == runs[2]


def test_sigkilled_study_resumes_to_the_same_points(write_study, tmp_path):
    """Killed mid-trial, then resumed: the lost trial is proposed again and the complete trials
    are the same points, in the same order, as an uninterrupted run's."""
    from .test_workers import SLOWER, kill_mid_search, trials_of

    spec = load_study(str(write_study(suite=SLOWER, sampler=oat())))
    killed, whole = str(tmp_path / "killed.journal"), str(tmp_path / "whole.journal")
    args = ["--study", spec.path, "--trials", 12, "--no-confirm", "-q"]
    kill_mid_search([*args, "--storage", killed], tmp_path, killed, spec.name)
    for url in (killed, whole):
        proc = gw_tune_subprocess(*args, "--storage", url, cwd=tmp_path)
        assert proc.wait(timeout=300) == 0, proc.communicate()
    done = [[t.params for t in trials_of(url, spec.name) if t.state == TrialState.COMPLETE]
            for url in (killed, whole)]
    assert len(done[0]) == 12 and done[0] == done[1]


def test_final_space_runs_resumes_and_reports(tmp_path, cli):
    """The final study's space and default order on a tiny suite, through the CLI."""
    data = load_study("final").to_dict()
    data.update(name="oat-final", sampler=oat(),
                suite={"envs": ["ES20M5", "ES20M20"], "draws": 2, "iterations": 40, "seed": 3},
                confirm={"candidates": 3, "block": 2, "blocks": 2, "reference": "paper-final"})
    del data["fixed"]["iterations"]  # the suite's T
    path = tmp_path / "oat-final.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    url = str(tmp_path / "oat.journal")
    assert cli("--study", path, "--storage", url, "--trials", 14, "--no-confirm")[0] == 0
    rc, out, err = cli("--study", path, "--storage", url, "--trials", 30)
    assert rc == 0 and "pick: trial" in out, err
    study = load(open_storage(url), "oat-final")
    spec = load_study(str(path))
    check_one_at_a_time(study, spec, FINAL_ORDER)
    params = [t.user_attrs[ATTR_OAT]["param"] for t in oat_trials(study)]
    seen = list(dict.fromkeys(params))
    assert seen == FINAL_ORDER[:len(seen)] and len(seen) >= 6
    report = tmp_path / "report"
    rc, out, err = cli("report", "--study", "oat-final", "--storage", url, "--out", report, "-q")
    assert rc == 0 and (report / "index.html").is_file(), err
    assert "oat (seed 0" in (report / "summary.csv").read_text()


def test_running_trials_claim_their_points(write_study, journal):
    """In one process, trials asked and not yet told: a running baseline (whose params are only
    partly stored yet) and a running OAT trial both keep later proposals off their points."""
    from tuning.samplers._oat import oat_sampler
    from tuning.search._objective import suggest

    spec = load_study(str(write_study(sampler=oat())))
    run_study(spec, storage_url=journal, trials=1)  # trial 0: the paper-final baseline
    study = load(open_storage(journal), spec.name)
    study.sampler = oat_sampler(spec)
    start, _ = start_values(spec)
    baseline = study.ask()  # the initial baseline, i.e. the start point
    assert study.trials[baseline.number].system_attrs["fixed_params"] == start
    baseline.suggest_float("tau_c", 2.5, 4.0)  # one of its params stored, the others not yet
    first = study.ask()
    first_params = suggest(first, spec.search)
    second = study.ask()
    second_params = suggest(second, spec.search)
    assert start != first_params != second_params != start
    tags = [study.trials[n].user_attrs[ATTR_OAT] for n in (first.number, second.number)]
    assert [t["step"] for t in tags] == [0, 0] and tags[0]["base"] == tags[1]["base"] == start


def test_two_workers_on_postgresql_stay_one_at_a_time(write_study, pg_url, tmp_path):
    """Two processes share the study: every proposal is a one-parameter change of the incumbent
    it names, a COMPLETE earlier trial; both workers ran trials; nothing failed."""
    spec = load_study(str(write_study(sampler=oat(order=ORDER))))
    proc = gw_tune_subprocess("--study", spec.path, "--trials", 36, "--workers", 2, "--storage",
                              pg_url, "--no-confirm", "-q", cwd=tmp_path)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    study = optuna.load_study(study_name=spec.name, storage=pg_url)
    states = [t.state for t in study.trials]
    assert states.count(TrialState.COMPLETE) >= 36 and TrialState.FAIL not in states
    check_one_at_a_time(study, spec, ORDER)
    assert len({worker_of(t) for t in study.trials}) == 2
    steps = [t.user_attrs[ATTR_OAT]["step"] for t in oat_trials(study)]
    assert max(steps) >= len(ORDER)
    keys = [tuple(sorted(t.params.items())) for t in study.trials]
    assert len(keys) == len(set(keys)), "a point was measured twice"


def test_converged_discrete_space_keeps_proposing_one_parameter_changes(write_study, journal):
    """Only integers: the windows shrink to single values, the procedure converges, and the
    trials go on as seeded one-parameter changes of the final incumbent."""
    search = {"attentional_limit": {"type": "int", "low": 1, "high": 3},
              "stm_capacity": {"type": "int", "low": 2, "high": 4}}
    spec = load_study(str(write_study(search=search, baselines=[], sampler=oat())))
    run_study(spec, storage_url=journal, trials=25)
    study = load(open_storage(journal), spec.name)
    tags = [t.user_attrs[ATTR_OAT] for t in study.trials]
    assert any(t["converged"] for t in tags) and not tags[0]["converged"]
    converged = [t for t in study.trials if t.user_attrs[ATTR_OAT]["converged"]]
    final = converged[0].user_attrs[ATTR_OAT]["base"]
    for t in converged:
        assert sum(t.params[k] != final[k] for k in final) <= 1
    assert math.isfinite(study.trials[-1].values[0])
