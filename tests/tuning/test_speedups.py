"""The two speed-ups that stand in for Optuna parts: they must behave exactly like those parts.

`tuning.samplers._tpe.TPESampler` (with `tuning.samplers._parzen`'s numerics) must sample what
`optuna.samplers.TPESampler` samples, and `tuning.storages._rdb.BulkRDBStorage` must store what
`optuna.storages.RDBStorage` stores. Both override private methods of Optuna 5; these tests are
what tells a new Optuna release broke them.
"""

from __future__ import annotations

import copy
import datetime
import math
import multiprocessing
import uuid

import numpy as np
import optuna
import pytest
from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution
from optuna.storages import RDBStorage
from optuna.study import StudyDirection
from optuna.study._multi_objective import _fast_non_domination_rank
from optuna.trial import FrozenTrial, TrialState

from tuning.samplers import _parzen, _tpe
from tuning.samplers._tpe import TPESampler, nondomination_rank
from tuning.storages import schema
from tuning.storages._rdb import BulkRDBStorage, SamplerRows
from tuning.storages._trials import RDBTrialStore, TrialStore, ahead_of


def _drive(sampler: optuna.samplers.BaseSampler, directions: list[str], n: int) -> list[dict]:
    """n trials of a study with every kind of parameter, a constraint, failures, pruned trials
    and trials left running (the constant liar sees them); returns the sampled parameters."""
    study = optuna.create_study(directions=directions, sampler=sampler)
    noise = np.random.default_rng(7)
    sampled, running = [], []
    for i in range(n):
        trial = study.ask()
        params = {"x": trial.suggest_float("x", -3, 3),
                  "lr": trial.suggest_float("lr", 1e-3, 1.0, log=True),
                  "k": trial.suggest_int("k", 1, 9, step=2),
                  "q": trial.suggest_float("q", 0, 1, step=0.1),
                  "c": trial.suggest_categorical("c", ["a", "b", "c"])}
        sampled.append(params)
        if i % 11 == 5:
            running.append(trial)  # told later: RUNNING while others are sampled
            continue
        if i % 13 == 7:
            study.tell(trial, state=TrialState.FAIL)
            continue
        trial.set_constraint("limit", float(noise.normal() - 0.8))
        if i % 17 == 3:  # pruned, at some step or before any (some infeasible too)
            if i % 34 == 3 and len(directions) == 1:  # Optuna reports one objective only
                trial.report(params["x"] + noise.normal(), step=int(noise.integers(1, 4)))
            study.tell(trial, state=TrialState.PRUNED)
            continue
        y = params["x"] ** 2 + math.log(params["lr"]) + params["k"] + (params["c"] == "b")
        values = [y + noise.normal(), -y + params["q"] + noise.normal()][:len(directions)]
        study.tell(trial, values)
        if len(running) > 2:
            study.tell(running.pop(0), state=TrialState.FAIL)
    return sampled


@pytest.mark.parametrize("compiled_from", [0, 10**12], ids=["compiled", "numpy"])
@pytest.mark.parametrize("directions", [["maximize", "minimize"], ["minimize"]])
def test_the_cached_tpe_samples_exactly_what_optunas_tpe_samples(directions, compiled_from,
                                                                 monkeypatch):
    monkeypatch.setattr(_parzen, "COMPILED_FROM", compiled_from)  # both log-density paths
    monkeypatch.setattr(_tpe, "RANKED_FROM", compiled_from)  # both ranking paths
    ours = _drive(TPESampler(multivariate=True, seed=3, n_startup_trials=5), directions, 120)
    optunas = _drive(optuna.samplers.TPESampler(multivariate=True, seed=3, n_startup_trials=5),
                     directions, 120)
    assert ours == optunas


def _points(kind: int, n: int, rng: np.random.Generator) -> np.ndarray:
    if kind == 0:  # ties in each objective and duplicated points
        return rng.integers(0, 5, size=(n, 2)).astype(float)
    if kind == 1:  # a long front: nearly every point on it
        x = rng.normal(size=n)
        return np.column_stack([x, -x + 0.01 * rng.normal(size=n)])
    v = np.round(rng.normal(size=(n, 2)), 1)  # zeros of both signs, infinities
    v[rng.random(n) < 0.2] = 0.0
    v[rng.random(n) < 0.1] *= -1
    v[rng.random(n) < 0.05, 0] = np.inf
    return v


@pytest.mark.parametrize("kind", [0, 1, 2])
def test_the_two_objective_rank_is_optunas(kind, monkeypatch):
    monkeypatch.setattr(_tpe, "RANKED_FROM", 0)  # the compiled path for every size
    rng = np.random.default_rng(kind)
    for _ in range(300):
        lvals = _points(kind, int(rng.integers(1, 200)), rng)
        for n_below in {1, 2, int(rng.integers(1, len(lvals) + 1)), len(lvals), len(lvals) + 3}:
            ours = nondomination_rank(lvals, n_below)
            assert ours.dtype == np.int64
            np.testing.assert_array_equal(ours, _fast_non_domination_rank(lvals, n_below=n_below))


@pytest.mark.parametrize("directions", [["maximize", "minimize"], ["minimize"], ["maximize"]])
def test_the_split_puts_the_trials_where_optunas_split_does(directions):
    """Few complete trials, many pruned and infeasible ones: every cut reaches all of them."""
    rng = np.random.default_rng(len(directions))
    study = optuna.create_study(directions=directions)
    x = FloatDistribution(0, 1)
    for i in range(200):
        state = [TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL, TrialState.RUNNING][
            int(rng.choice(4, p=[0.3, 0.4, 0.1, 0.2]))]
        steps = ({int(s): float(rng.integers(0, 3)) for s in rng.integers(0, 3, 2)}
                 if state == TrialState.PRUNED and len(directions) == 1 and i % 3 else {})
        study.add_trial(optuna.trial.create_trial(
            state=state, params={"x": float(rng.random())}, distributions={"x": x},
            values=(list(rng.integers(0, 4, len(directions)).astype(float))
                    if state == TrialState.COMPLETE else None),
            intermediate_values=steps,
            system_attrs={"constraints:c": float(rng.choice([-1.0, 0.0, 0.5, 2.0]))}))
    me = study.ask()._cached_frozen_trial  # noqa: SLF001
    trials = [t for t in study.get_trials(states=(TrialState.COMPLETE, TrialState.PRUNED,
                                                  TrialState.RUNNING)) if t.number != me.number]
    sampler = TPESampler(multivariate=True)
    view = sampler._view(study, me)
    for n_below in range(len(trials) + 2):
        theirs = optuna.samplers._tpe.sampler._split_trials(study, trials, n_below)
        ours = sampler._split(study, view, n_below)
        assert [[view.trial(p).number for p in side] for side in ours] == \
            [[t.number for t in side] for side in theirs]


def test_one_cached_tpe_on_two_studies_in_turn_samples_what_optunas_does():
    def run(sampler):
        return [_drive(sampler, ["maximize", "minimize"], n) for n in (30, 40, 30)]

    assert run(TPESampler(multivariate=True, seed=5, n_startup_trials=5)) == \
        run(optuna.samplers.TPESampler(multivariate=True, seed=5, n_startup_trials=5))


def test_the_cached_tpe_follows_a_search_space_that_changes():
    def run(sampler):
        study = optuna.create_study(sampler=sampler)
        out = []
        for i in range(40):
            trial = study.ask()
            x = trial.suggest_float("x", 0, 1)
            y = trial.suggest_float("y", 0, 1) if i >= 20 else 0.0  # a parameter from trial 20 on
            out.append((x, y))
            study.tell(trial, (x - 0.3) ** 2 + y)
        return out

    assert run(TPESampler(multivariate=True, seed=1, n_startup_trials=4)) == \
        run(optuna.samplers.TPESampler(multivariate=True, seed=1, n_startup_trials=4))


# ----------------------------------------------------------------------------- bulk RDB storage

def _template(state: TrialState, values: list[float] | None, **extra) -> FrozenTrial:
    start = datetime.datetime(2026, 12, 13, 10, 0, 0, 123456)
    return FrozenTrial(
        number=0, state=state, value=None, values=values, datetime_start=start,
        datetime_complete=start + datetime.timedelta(seconds=2) if state.is_finished() else None,
        params={"x": 0.25, "k": 3, "c": "b"},
        distributions={"x": FloatDistribution(0, 1), "k": IntDistribution(1, 9, step=2),
                       "c": CategoricalDistribution(["a", "b"])},
        user_attrs={"result": {"runs": {"MH": [1.5, 2.5]}, "worker": "w"}, "tag": None},
        system_attrs={"constraints:limit": -0.5}, intermediate_values=extra.get("steps", {}),
        trial_id=0)


TEMPLATES = [
    _template(TrialState.COMPLETE, [9.5, 1.75]),
    _template(TrialState.COMPLETE, [math.inf, -math.inf]),
    _template(TrialState.FAIL, None),
    _template(TrialState.RUNNING, None),
    _template(TrialState.PRUNED, None, steps={1: 0.5, 2: math.nan, 3: math.inf}),
]


def _comparable(trial: FrozenTrial) -> tuple:
    return (trial.number, trial.state, trial.values, trial.params, trial.distributions,
            trial.user_attrs, trial.system_attrs, trial.intermediate_values.keys(),
            [v if not math.isnan(v) else "nan" for v in trial.intermediate_values.values()],
            trial.datetime_start, trial.datetime_complete)


@pytest.fixture(params=["postgresql", "sqlite"])
def rdb_url(request, tmp_path):
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'bulk.db'}"
    return request.getfixturevalue("pg_url")


def _study(storage: RDBStorage) -> int:
    return storage.create_new_study([StudyDirection.MAXIMIZE, StudyDirection.MINIMIZE],
                                    f"bulk-{uuid.uuid4().hex[:8]}")


def test_bulk_storage_stores_what_optunas_storage_stores(rdb_url):
    bulk, plain = BulkRDBStorage(rdb_url), RDBStorage(rdb_url)
    study_bulk, study_plain = _study(bulk), _study(plain)
    try:
        for template in TEMPLATES:
            returned = bulk._create_new_trial(study_bulk, template_trial=template)
            ours = bulk.get_trial(returned._trial_id)
            optunas = plain.get_trial(plain.create_new_trial(study_plain, template_trial=template))
            assert _comparable(ours) == _comparable(optunas)
            assert _comparable(returned) == _comparable(ours)
            assert returned.user_attrs is not template.user_attrs  # a copy, as Optuna's
    finally:
        bulk.delete_study(study_bulk)
        plain.delete_study(study_plain)


def test_bulk_storage_numbers_trials_like_optuna_when_both_write_one_study(rdb_url):
    bulk, plain = BulkRDBStorage(rdb_url), RDBStorage(rdb_url)
    study = _study(bulk)
    try:
        for i in range(6):
            writer = bulk if i % 2 else plain
            writer.create_new_trial(study, template_trial=TEMPLATES[0])
            if i == 3:
                plain.create_new_trial(study)  # a plain RUNNING trial between them
        assert [t.number for t in bulk.get_all_trials(study)] == list(range(7))
    finally:
        bulk.delete_study(study)


def test_bulk_storage_refuses_an_incompatible_distribution_like_optuna(rdb_url):
    bulk = BulkRDBStorage(rdb_url)
    study = _study(bulk)
    try:
        bulk.create_new_trial(study, template_trial=TEMPLATES[0])
        other = BulkRDBStorage(rdb_url)  # a second process: it has checked nothing yet
        clash = copy.copy(TEMPLATES[0])
        clash.params = {**clash.params, "c": 1.0}
        clash.distributions = {**clash.distributions, "c": FloatDistribution(0, 2)}
        with pytest.raises(ValueError, match="Cannot set different distribution kind"):
            other.create_new_trial(study, template_trial=clash)
        assert len(bulk.get_all_trials(study)) == 1  # nothing half-written
    finally:
        bulk.delete_study(study)



def _write_trials(url: str, study: int, n: int) -> None:
    storage = BulkRDBStorage(url)
    for _ in range(n):
        storage.create_new_trial(study, template_trial=TEMPLATES[0])


def test_bulk_storage_numbers_stay_unique_when_processes_write_at_once(rdb_url):
    bulk = BulkRDBStorage(rdb_url)
    study = _study(bulk)
    bulk.engine.dispose()  # no connection of this process crosses the fork
    try:
        context = multiprocessing.get_context("fork")
        writers = [context.Process(target=_write_trials, args=(rdb_url, study, 15))
                   for _ in range(3)]
        for w in writers:
            w.start()
        for w in writers:
            w.join(120)
        assert [w.exitcode for w in writers] == [0, 0, 0]
        assert sorted(t.number for t in bulk.get_all_trials(study)) == list(range(45))
    finally:
        bulk.delete_study(study)


# ----------------------------------------------------------------------------- the light read

def _without_results(trial: FrozenTrial) -> tuple:
    view = copy.copy(trial)
    view.user_attrs = {k: v for k, v in trial.user_attrs.items() if k != "result"}
    return _comparable(view)


def test_sampler_rows_read_what_optuna_reads_but_the_results(rdb_url):
    """Read after read, while another process's trials arrive and change state: every trial as
    Optuna's own storage reads it, without the per-run metrics."""
    bulk, plain = BulkRDBStorage(rdb_url), RDBStorage(rdb_url)
    study = _study(bulk)
    rows = SamplerRows(bulk, study, omit=("result",))
    try:
        assert rows.read() == []
        running = plain.create_new_trial(study, template_trial=TEMPLATES[3])
        for template in TEMPLATES:
            plain.create_new_trial(study, template_trial=template)
        waiting = plain.create_new_trial(study)
        plain.set_trial_state_values(waiting, TrialState.WAITING)
        for step in range(3):
            read = rows.read()
            optunas = RDBStorage(rdb_url).get_all_trials(study)
            assert [_comparable(t) for t in read] == [_without_results(t) for t in optunas]
            assert all("result" not in t.user_attrs for t in read)
            if step == 0:  # the unfinished ones change: they are read again
                plain.set_trial_user_attr(running, "late", 1)
                plain.set_trial_state_values(running, TrialState.COMPLETE, [1.0, 2.0])
                plain.set_trial_state_values(waiting, TrialState.RUNNING)
            if step == 1:
                plain.set_trial_state_values(waiting, TrialState.PRUNED)
        assert [t.state for t in read][:1] == [TrialState.COMPLETE]
    finally:
        bulk.delete_study(study)


def test_sampler_rows_take_this_process_trials_from_what_it_wrote(rdb_url):
    """A trial this process wrote is not read back (a mark only the written copy has shows it)
    but numbered as the storage numbered it, between other processes' trials."""
    bulk, plain = BulkRDBStorage(rdb_url), RDBStorage(rdb_url)
    study = _study(bulk)
    rows = SamplerRows(bulk, study, omit=("result",))
    try:
        plain.create_new_trial(study, template_trial=TEMPLATES[0])
        rows.read()
        mine = copy.copy(TEMPLATES[0])
        mine._trial_id = bulk.create_new_trial(study, template_trial=mine)
        mine.number = 99  # the writer's own numbering (a search's shadow study)
        mine.user_attrs = {**mine.user_attrs, "only-in-memory": True}
        rows.wrote(mine)
        plain.create_new_trial(study, template_trial=TEMPLATES[1])
        read = rows.read()
        assert [t.number for t in read] == [0, 1, 2]
        assert read[1].user_attrs == {"tag": None, "only-in-memory": True}
        assert [_comparable(t) for t in read[::2]] == [
            _without_results(t) for t in plain.get_all_trials(study)[::2]]
        assert rows.read() == read  # nothing new: the same trials
    finally:
        bulk.delete_study(study)


@pytest.mark.parametrize("reads", ["light", "optuna's"])
def test_a_trial_is_completed_only_within_the_count(reads, rdb_url):
    """Trials ahead: complete, or RUNNING with values (another host's near the count); the
    search loop's two stores, on light rows and on Optuna's reads (the journal's), agree."""
    bulk, plain = BulkRDBStorage(rdb_url), RDBStorage(rdb_url)
    study = _study(bulk)
    loaded = optuna.load_study(study_name=bulk.get_study_name_from_id(study), storage=bulk)
    light = SamplerRows(bulk, study, omit=schema.RESULT_ATTRS)
    rows = RDBTrialStore(loaded, light) if reads == "light" else TrialStore(loaded)
    pending = copy.copy(TEMPLATES[0])
    pending.state, pending.datetime_complete = TrialState.RUNNING, None
    try:
        for template in [pending, *TEMPLATES, pending, TEMPLATES[3]]:
            plain.create_new_trial(study, template_trial=template)
        mine = plain.create_new_trial(study, template_trial=pending)
        for template in [TEMPLATES[0], pending]:  # after it: not ahead
            plain.create_new_trial(study, template_trial=template)
        plain.set_trial_state_values(plain.create_new_trial(study), TrialState.WAITING)
        trials = plain.get_all_trials(study)
        number = plain.get_trial_number_from_id(mine)
        ahead, complete = ahead_of(trials, number)
        assert (ahead, complete) == (4, 3)  # 2 complete and 2 RUNNING with values before it
        assert rows.complete_within(mine, number, target=ahead) == (False, complete)
        assert plain.get_trial(mine).state == TrialState.RUNNING
        assert rows.complete_within(mine, number, target=ahead + 1) == (True, complete)
        stored = plain.get_trial(mine)
        assert stored.state == TrialState.COMPLETE and stored.values == pending.values
        assert stored.datetime_complete > datetime.datetime.now() - datetime.timedelta(minutes=1)
        if reads == "light":  # once only (the search then fails it as surplus: Optuna refuses)
            assert rows.complete_within(mine, number, target=99) == (False, complete + 1)
        else:
            with pytest.raises(optuna.exceptions.UpdateFinishedTrialError):
                rows.complete_within(mine, number, target=99)
    finally:
        bulk.delete_study(study)
