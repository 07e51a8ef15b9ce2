"""`gw-tune compare --benchmark`: a tiny benchmark on the smoke suite, run for real into a journal
file; its picks are the stored races', its numbers the held-out test's, a second run computes
nothing, the same seeds give the same picks, and the page renders in Chromium."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import optuna
import pandas as pd
import pytest
import yaml
from scipy import stats

from gw_tune.cli import main
from reports._validate import validate
from tests.conftest import one_line_error
from tests.reports.test_browser import (  # noqa: F401 — fixtures
    browser,
    chromium,
    page_images,
    png_pixels_vary,
)
from tuning import load, load_benchmark, load_study, open_storage, stored_spec, trial_params
from tuning.spec._benchmark import KEYS
from tuning.spec._spec import shipped_studies
from tuning.storages._schema import benchmark_key as attr_key

BENCH = {"name": "tb", "study": "smoke", "samplers": ["oat", "random", "tpe"], "seeds": 2,
         "checkpoints": [5, 9], "holdout_draws": 3, "options": {"tpe": {"n_startup_trials": 3}},
         "confirm": {"candidates": 2, "blocks": 2}}


@dataclasses.dataclass
class Ran:
    tmp: Path
    file: Path
    url: str
    out: Path


def run(tmp: Path, url: str, out: Path, file: Path, *extra: str) -> int:
    return main(["compare", "--benchmark", str(file), "--storage", url, "--out", str(out), "-q",
                 *extra])


@pytest.fixture(scope="module")
def ran(tmp_path_factory) -> Ran:
    tmp = tmp_path_factory.mktemp("bench")
    file = tmp / "bench.yaml"
    file.write_text(yaml.safe_dump(BENCH))
    url, out = str(tmp / "b.journal"), tmp / "out"
    assert run(tmp, url, out, file) == 0
    return Ran(tmp, file, url, out)


def study_names() -> list[str]:
    return ["tb-oat", "tb-random-s0", "tb-random-s1", "tb-tpe-s0", "tb-tpe-s1"]


def test_every_study_every_checkpoint_and_the_files(ran):
    for name in ("benchmark.csv", "picks.csv", "budget.png", "gap.png", "index.html"):
        assert (ran.out / name).is_file(), name
    storage = open_storage(ran.url, create=False)
    assert sorted(s.study_name for s in storage.get_all_studies()) == sorted(study_names())
    for name in study_names():  # one worker, so exactly the last checkpoint's trials
        study = load(storage, name)
        assert len(study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))) == 9
        assert {attr_key(5), attr_key(9)} <= set(study.user_attrs)
    picks = pd.read_csv(ran.out / "picks.csv")
    assert len(picks) == len(study_names()) * 2
    table = pd.read_csv(ran.out / "benchmark.csv")
    assert sorted(zip(table.sampler, table.checkpoint, strict=True)) == sorted(
        (s, c) for s in ("oat", "random", "tpe") for c in (5, 9))


def test_picks_are_the_races_and_the_numbers_the_held_out_tests(ran):
    bench = load_benchmark(str(ran.file))
    picks = pd.read_csv(ran.out / "picks.csv")
    storage = open_storage(ran.url, create=False)
    cap = (2 + 1) * 2 * 2 * 3  # (candidates + baselines) x block x blocks x environments
    assert bench.race_cap == cap
    for _, row in picks.iterrows():
        study = load(storage, row["study"])
        record = study.user_attrs[attr_key(row["checkpoint"])]
        assert record["complete"] == row["checkpoint"]
        assert record["pick"]["trial"] == row["trial"] < row["checkpoint"]
        # the race of the trials so far (an earlier checkpoint's, when its entrants are the same)
        meta = study.user_attrs[f"race:{record['pick']['race']}:meta"]
        assert meta["complete_at_start"] == record["pick"]["trials"] <= row["checkpoint"]
        assert row["search runs"] == row["checkpoint"] * 3 and 0 < row["race runs"] <= cap
        assert row["budget runs"] == row["checkpoint"] * 3 + cap
        check = validate(stored_spec(study), trial_params(study.trials[row["trial"]]), draws=3)
        diff = check.differences.set_index("metric")
        for metric in ("MH", "MWG"):
            assert row[f"{metric} diff"] == pytest.approx(diff.loc[metric, "difference"], abs=1e-12)
            assert row[f"search {metric}"] == pytest.approx(
                study.trials[row["trial"]].values[0 if metric == "MH" else 1], abs=1e-12)


def test_sampler_table_tests_each_sampler_against_oat_over_seeds(ran):
    table = pd.read_csv(ran.out / "benchmark.csv")
    picks = pd.read_csv(ran.out / "picks.csv")
    for checkpoint in (5, 9):
        at = picks[picks.checkpoint == checkpoint]
        oat = at.loc[at.sampler == "oat", "MWG diff"].item()
        for sampler in ("random", "tpe"):
            mine = at[at.sampler == sampler].sort_values("seed")["MWG diff"].to_numpy()
            row = table[(table.sampler == sampler) & (table.checkpoint == checkpoint)].iloc[0]
            assert row["MWG diff (mean)"] == pytest.approx(mine.mean(), abs=1e-12)
            if np.ptp(mine - oat) > 0:
                expected = stats.ttest_1samp(mine - oat, 0.0).pvalue
                assert row["MWG vs oat p"] == pytest.approx(expected, rel=1e-9)
            assert row["MWG vs oat (Holm 5 %)"] in ("better", "worse", "no detectable difference")
            shares = at[at.sampler == sampler]
            assert row["beats paper-final share"] == shares["beats paper-final"].mean()


def test_second_run_computes_nothing(ran):
    storage = open_storage(ran.url, create=False)

    def state():
        out = {}
        for name in study_names():
            study = load(storage, name)
            out[name] = (len(study.trials), sorted(study.user_attrs))
        return out

    before, table = state(), (ran.out / "benchmark.csv").read_text()
    assert run(ran.tmp, ran.url, ran.out, ran.file) == 0
    assert state() == before  # no trial, no race block, no session added
    assert (ran.out / "benchmark.csv").read_text() == table


def test_same_seeds_same_picks(ran, tmp_path):
    url, out = str(tmp_path / "again.journal"), tmp_path / "again"
    assert run(tmp_path, url, out, ran.file) == 0
    columns = ["study", "checkpoint", "trial", "race runs", "search MH", "held-out MWG"]
    again = pd.read_csv(out / "picks.csv")[columns]
    assert again.equals(pd.read_csv(ran.out / "picks.csv")[columns])


def test_format_prints_the_table(ran, cli):
    rc, out, _ = cli("compare", "--benchmark", ran.file, "--storage", ran.url, "--format", "csv",
                     "-q")
    assert rc == 0 and out.splitlines()[0].startswith("sampler,checkpoint,budget runs")


def test_benchmark_page_renders_in_chromium(ran, browser):  # noqa: F811
    browser.get((ran.out / "index.html").resolve().as_uri())
    images = page_images(browser)
    assert {src for src, _, _ in images} == {"budget.png", "gap.png"}
    assert all(complete and width > 0 for _, complete, width in images), images
    head = browser.execute_script(
        "return [...document.querySelectorAll('#t-benchmark thead th')].map(t => t.textContent)")
    assert head == ["sampler", "oat", "random", "tpe"]
    assert browser.execute_script("return document.documentElement.scrollWidth") <= 1366
    assert png_pixels_vary(browser.get_screenshot_as_png())


@pytest.mark.parametrize("change, words", [
    ({"sampler": ["oat"]}, "unknown key `sampler` (did you mean `samplers`?)"),
    ({"samplers": ["oat", "tpee"]}, "`samplers`: unknown sampler 'tpee' (did you mean `tpe`?)"),
    ({"checkpoints": [9, 5]}, "`checkpoints`: must be increasing integers"),
    ({"checkpoints": [1, 5]}, "`checkpoints`: must be increasing integers"),
    ({"seeds": 0}, "`seeds`: must be an integer from 1"),
    ({"study": "nope"}, "`study`: unknown study 'nope'"),
    ({"confirm": {"blocks": 0}}, "`confirm.blocks`: must be an integer >= 1"),
    ({"options": {"tpe": {"n_startup": 3}}}, "`sampler.options.n_startup`"),
])
def test_bad_benchmark_file_is_one_line_exit_2(tmp_path, cli, change, words):
    file = tmp_path / "bad.yaml"
    file.write_text(yaml.safe_dump({**BENCH, **change}))
    rc, _, err = cli("compare", "--benchmark", file, "--storage", tmp_path / "x.journal")
    assert rc == 2 and words in one_line_error(err) and str(file) in err


def test_benchmark_and_study_together_is_a_usage_error(tmp_path, cli):
    rc, _, err = cli("compare", "--benchmark", "studies/benchmark.yaml", "--study", "final")
    assert rc == 2 and "not both" in one_line_error(err)


def test_the_shipped_benchmark():
    bench = load_benchmark("studies/benchmark.yaml")
    assert bench.problem.fingerprint == load_study("final").fingerprint  # the main study's problem
    assert set(bench.samplers) | set(bench.skipped) == {"oat", "random", "tpe", "nsga2", "gp"}
    assert bench.seeds == 5 and bench.checkpoints == (25, 50, 100) and bench.holdout_draws == 200
    assert bench.race_cap == (12 + 2) * 10 * 5 * 9
    assert [bench.budget(c) for c in bench.checkpoints] == [c * 180 + 6300 for c in (25, 50, 100)]
    assert "benchmark" not in shipped_studies()  # beside the studies, not one of them


def test_docs_cover_every_benchmark_key():
    text = (Path(__file__).resolve().parents[2] / "docs" / "benchmark.md").read_text()
    for key in KEYS:
        assert f"| `{key}` |" in text, key
