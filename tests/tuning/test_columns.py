"""Per-run columns packed on storage, and every older format still read: gw-tune 0.2's JSON
columns (a journal that gw-tune at 268a9c4 wrote, in tests/tuning/data) and the separate attrs of
gw-tune before 0.2 (written here with that writer's code)."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import optuna
import pandas as pd
import pytest
from optuna.trial import TrialState

from tuning import load, load_race, open_storage, runs_frame, stored_spec, trial_params
from tuning.storages._columns import CODEC, is_packed, pack, unpack
from tuning.storages._schema import ATTR_RESULT, ATTR_RUNS, race_blocks, result_attrs

DATA = Path(__file__).parent / "data"
OLD_JOURNAL = DATA / "v0.2-json-columns.journal"
"""5 trials and a one-block race of a tiny study, stored by gw-tune 0.2 (runs as JSON lists)."""


def _same_values(a: dict, b: dict) -> bool:
    """Equal columns, value types included; NaN equals NaN and -0.0 only -0.0."""
    if list(a) != list(b):
        return False
    for name in a:
        if len(a[name]) != len(b[name]):
            return False
        for x, y in zip(a[name], b[name], strict=True):
            if type(x) is not type(y):
                return False
            if isinstance(x, float):
                if not (math.isnan(x) and math.isnan(y)) and \
                        (x != y or math.copysign(1, x) != math.copysign(1, y)):
                    return False
            elif x != y:
                return False
    return True


@pytest.mark.parametrize("table", [
    {"draw": [0, 0, 1], "env": ["ES20M5", "ES20M20", "ES20M5"], "MH": [4.74, -0.0, math.nan],
     "NI": [2, 3, 2**62], "died": [False, True, False]},
    {"x": [1.5, 2, None], "y": [math.inf, -math.inf, 1e-310], "z": [2**64, 1, 2]},  # as JSON
    {"env": [f"E{i}" for i in range(300)], "v": [i / 7 for i in range(300)]},  # u2 indices
    {"empty": []},
    {},
])
def test_pack_gives_back_the_same_values_and_types(table):
    packed = pack(table)
    assert is_packed(packed) and packed["codec"] == CODEC
    assert json.loads(json.dumps(packed)) == packed  # plain JSON, as a user attr must be
    assert _same_values(unpack(json.loads(json.dumps(packed))), table)
    assert pack(packed) is packed


def test_unpack_passes_json_columns_through_and_refuses_unequal_columns():
    columns = {"MH": [1.0, 2.0]}
    assert unpack(columns) is columns
    with pytest.raises(ValueError, match="unequal lengths"):
        pack({"a": [1, 2], "b": [1]})


def test_a_packed_trial_is_smaller_than_its_json_columns():
    rows = 180
    table = {"draw": [i // 9 for i in range(rows)], "env": [f"E{i % 9}" for i in range(rows)],
             **{m: [math.sin(i * (k + 1)) * 5 for i in range(rows)]
                for k, m in enumerate(("MH", "MWG", "FH", "HSD", "WGFP", "MTI"))},
             "NI": [2] * rows, "died": [i % 17 == 0 for i in range(rows)]}
    assert len(json.dumps(pack(table))) < 0.45 * len(json.dumps(table))


def _raw_records(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


@pytest.fixture
def old_journal(tmp_path) -> str:
    copy = tmp_path / OLD_JOURNAL.name
    shutil.copy(OLD_JOURNAL, copy)
    return str(copy)


def test_a_study_stored_with_json_columns_reads_the_same(old_journal):
    study = load(open_storage(old_journal, create=False), "old-format")
    complete = study.get_trials(states=(TrialState.COMPLETE,))
    assert len(complete) == 5
    # the columns as the old writer put them in the file: in a new trial's record, or in the
    # attr written to a claimed (enqueued baseline) one
    results = [r.get("user_attrs", r.get("user_attr", {})).get("result")
               for r in _raw_records(Path(old_journal))]
    written = {tuple(r["runs"]["MH"]): r["runs"] for r in results if r and "runs" in r}
    for trial in complete:
        stored = trial.user_attrs[ATTR_RESULT][ATTR_RUNS]
        assert not is_packed(stored)
        frame = runs_frame(trial)
        pd.testing.assert_frame_equal(frame, pd.DataFrame(written[tuple(stored["MH"])]))
        assert len(frame) == 4 and list(frame.columns)[:2] == ["draw", "env"]
        # the same columns packed read back identically
        repacked = result_attrs(trial_params(trial), stored, {}, 0.0, "w")
        assert is_packed(repacked[ATTR_RESULT][ATTR_RUNS])
        twin = optuna.trial.create_trial(values=trial.values, user_attrs=repacked)
        pd.testing.assert_frame_equal(runs_frame(twin), frame)


def test_an_old_race_replays_from_its_json_blocks(old_journal):
    study = load(open_storage(old_journal, create=False), "old-format")
    race_id = next(k.split(":")[1] for r in _raw_records(Path(old_journal))
                   for k in r.get("user_attr", {}) if k.endswith(":meta"))
    block = next(r["user_attr"][f"race:{race_id}:block:1"] for r in _raw_records(Path(old_journal))
                 if f"race:{race_id}:block:1" in r.get("user_attr", {}))
    assert race_blocks(study, race_id) == [block]
    race = load_race(study, stored_spec(study), race_id, 2)
    assert race is not None and race.blocks_run == 1
    assert {e.trial for e in race.entries if not e.per_draw.empty} \
        >= {int(t) for t in block["runs"]}


def test_a_new_race_block_is_stored_packed_and_read_as_columns():
    study = optuna.create_study(directions=["maximize", "minimize"])
    runs = {"draw": [100000, 100001], "env": ["ES20M5", "ES20M5"], "MH": [1.25, math.nan],
            "died": [False, True]}
    from tuning.storages._schema import write_race_block

    write_race_block(study, "r1", 1, {"draws": [100000, 100001], "runs": {"3": runs}})
    assert is_packed(study.user_attrs["race:r1:block:1"]["runs"]["3"])
    [block] = race_blocks(study, "r1")
    assert block["draws"] == [100000, 100001] and _same_values(block["runs"]["3"], runs)


def test_a_trial_stored_before_0_2_reads_from_its_separate_attrs():
    """gw-tune before 0.2 wrote each part of the result as a user attr of its own."""
    runs = {"draw": [0, 0], "env": ["ES20M5", "ES20M20"], "MH": [4.5, 5.25],
            "died": [False, False]}
    study = optuna.create_study(directions=["maximize", "minimize"])
    trial = study.ask()
    for key, value in {"worker": "host:1:2", "agent_params": {"tau_c": 3.0}, "runs": runs,
                       "aggregates": {"MH": 4.875, "deaths": 0.0}, "wall_time": 0.5}.items():
        trial.set_user_attr(key, value)  # the pre-0.2 writer
    study.tell(trial, [4.875, 1.0])
    [frozen] = study.get_trials()
    pd.testing.assert_frame_equal(runs_frame(frozen), pd.DataFrame(runs))


# ----------------------------------------------------------------------------- a journal's run file

@pytest.fixture(params=[1, 2], ids=["in-process", "evaluators"])
def journal_study(write_study, tmp_path, request):
    """A tiny study run on a journal, by this process or by two forked evaluators (which write
    the run file themselves): (its spec, the journal's path)."""
    from tuning import load_study, run_study

    spec = load_study(str(write_study()))
    journal = tmp_path / "s.journal"
    run_study(spec, storage_url=str(journal), trials=4, workers=request.param)
    return spec, journal


def test_a_journal_keeps_the_runs_in_its_run_file(journal_study):
    from agent import run_suite
    from tuning.storages._runfile import MAGIC, in_file

    spec, journal = journal_study
    records = _raw_records(journal)
    results = [r.get("user_attrs", r.get("user_attr", {})).get("result") for r in records]
    stored = [r["runs"] for r in results if r and "runs" in r]
    assert len(stored) >= 4 and all(in_file(runs) and "data" not in runs for runs in stored)
    assert max(len(json.dumps(r)) for r in records) < 4000  # no per-run bytes in the journal
    assert (journal.parent / "s.journal.runs").read_bytes().startswith(MAGIC)
    study = load(open_storage(str(journal), create=False), spec.name)
    for trial in study.get_trials(states=(TrialState.COMPLETE,)):  # baselines (claimed) too
        assert in_file(trial.user_attrs[ATTR_RESULT][ATTR_RUNS])
        direct = run_suite(spec.params_from(trial.params), iterations=spec.suite.iterations,
                           draws=spec.suite.draws, seed=spec.suite.seed, envs=spec.suite.envs)
        pd.testing.assert_frame_equal(runs_frame(trial).drop(columns="MTI"),
                                      direct.drop(columns="MTI"))


def test_bytes_a_crash_left_in_the_run_file_are_skipped(journal_study):
    from tuning import run_study

    spec, journal = journal_study
    runs = journal.parent / "s.journal.runs"
    with open(runs, "ab") as f:
        f.write(b"\x00torn")  # a write a kill cut short: no journal record points at it
    run_study(spec, storage_url=str(journal), trials=6, workers=1)
    study = load(open_storage(str(journal), create=False), spec.name)
    frames = [runs_frame(t) for t in study.get_trials(states=(TrialState.COMPLETE,))]
    assert len(frames) == 6 and all(len(f) == spec.runs_per_trial for f in frames)


def test_a_missing_or_damaged_run_file_is_named(journal_study, tmp_path, monkeypatch):
    from tuning.storages import _runfile

    spec, journal = journal_study
    study = load(open_storage(str(journal), create=False), spec.name)
    # the trial whose bytes the file ends with (two evaluators append in either order)
    trial = max(study.get_trials(states=(TrialState.COMPLETE,)),
                key=lambda t: t.user_attrs[ATTR_RESULT][ATTR_RUNS]["at"])
    runs = journal.parent / "s.journal.runs"
    data = bytearray(runs.read_bytes())
    data[-3] ^= 0xFF
    runs.write_bytes(bytes(data))
    with pytest.raises(_runfile.RunFileError, match="damaged"):
        runs_frame(trial)
    monkeypatch.setattr(_runfile, "_OPEN", {})  # a process that opened only a copy of the journal
    monkeypatch.setattr(_runfile, "_KNOWN", set())
    shutil.copy(journal, tmp_path / "copy.journal")
    copied = load(open_storage(str(tmp_path / "copy.journal"), create=False), spec.name)
    with pytest.raises(_runfile.RunFileError, match="copy a journal together with its .runs"):
        runs_frame(copied.get_trials(states=(TrialState.COMPLETE,))[-1])


def test_a_run_file_another_process_made_is_found(journal_study, monkeypatch):
    """The tuner benchmark opens its journal, then a pool of processes runs the studies (and
    makes the run file), then it reads their trials."""
    from tuning.storages import _runfile

    spec, journal = journal_study
    monkeypatch.setattr(_runfile, "_OPEN", {})
    monkeypatch.setattr(_runfile, "_KNOWN", {journal.parent / "s.journal.runs"})
    study = load(open_storage(str(journal), create=False), spec.name)
    monkeypatch.setattr(_runfile, "_OPEN", {})  # as if the file was made after the journal opened
    frames = [runs_frame(t) for t in study.get_trials(states=(TrialState.COMPLETE,))]
    assert all(len(f) == spec.runs_per_trial for f in frames)
