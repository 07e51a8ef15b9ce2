"""The report directory: each table's columns and values, the figures, selection, validation."""

from __future__ import annotations

import struct

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
import scipy.stats

from agent import METRICS, Params
from reports import DEFAULT_DRAWS, paper_table, published_table
from reports._curves import alive_average
from reports._hypervolume import hypervolume_2d, hypervolume_history
from tuning import (
    CONFIRM_FIRST_DRAW,
    HOLDOUT_FIRST_DRAW,
    choose,
    evaluate,
    feasible,
    runs_frame,
    stored_pick,
    stored_spec,
)
from tuning.spec._spec import SelectionSpec

FIGURES = ["pareto.png", "history.png", "importances.png", "curves.png", "path.png",
           "confirmation.png"]


def read(made, name: str) -> pd.DataFrame:
    return pd.read_csv(made.report / name)


def test_trials_table(made):
    study, table = made.study(), read(made, "trials.csv")
    assert list(table["number"]) == [t.number for t in study.trials]
    assert list(table["state"]) == [t.state.name for t in study.trials]
    for column in ("MH", "MWG", "constraint:deaths", "feasible", "duration_s", "param:tau_c",
                   "param:tau_r_gap", "param:attentional_limit", "param:lambda_h"):
        assert column in table.columns
    for t, row in zip(study.trials, table.itertuples(), strict=True):
        assert row.MH == pytest.approx(t.values[0], rel=1e-12)
        assert row.feasible == feasible(t)


def test_trials_table_of_every_state():
    """Failed, waiting and baseline trials keep their reason, state and name; times in seconds."""
    import optuna
    from optuna.trial import TrialState

    from reports._data import trials_table
    from tuning.storages import _schema as schema

    study = optuna.create_study(directions=["maximize", "minimize"])
    study.set_metric_names(["MH", "MWG"])
    study.enqueue_trial({"x": 0.5}, user_attrs=schema.baseline_attrs("paper-final"))
    done = study.ask({"x": optuna.distributions.FloatDistribution(0, 1)})
    done.set_constraint("deaths", -1.0)
    study.tell(done, [9.0, 1.5])
    failed = study.ask({"x": optuna.distributions.FloatDistribution(0, 1)})
    for key, value in schema.failure_attrs("ValueError: no", 0.25, "here").items():
        failed.set_user_attr(key, value)
    study.tell(failed, state=TrialState.FAIL)
    study.enqueue_trial({"x": 0.1})
    table = trials_table(study).set_index("number")
    assert list(table["state"]) == ["COMPLETE", "FAIL", "WAITING"]
    assert list(table.columns[:3]) == ["state", "param:x", "MH"]
    assert table.loc[0, "MWG"] == 1.5 and table.loc[0, "constraint:deaths"] == -1.0
    assert table.loc[0, "baseline"] == "paper-final" and bool(table.loc[0, "feasible"])
    assert table.loc[1, "fail_reason"] == "ValueError: no" and table.loc[1, "objective_s"] == 0.25
    assert not table.loc[1, "feasible"] and pd.isna(table.loc[2, "MH"])
    assert table.loc[0, "duration_s"] >= 0 and pd.isna(table.loc[2, "duration_s"])


def test_pareto_table_is_best_trials_with_the_chosen_marked(made):
    study, table = made.study(), read(made, "pareto.csv")
    assert sorted(table["number"]) == sorted(t.number for t in study.best_trials)
    assert list(table["MH"]) == sorted(table["MH"], reverse=True)  # sorted, best MH first
    chosen = choose(study, stored_spec(study).selection)
    # The race's pick need not lie on the search's front (its values there are the noisy ones).
    on_front = chosen.number in {t.number for t in study.best_trials}
    assert table.loc[table["chosen"], "number"].tolist() == ([chosen.number] if on_front else [])


def test_per_environment_tables(made):
    study = made.study()
    chosen = choose(study, stored_spec(study).selection)
    table = read(made, "by_env_chosen.csv")
    expected = paper_table(runs_frame(chosen))
    assert list(table.columns) == ["ENV", *METRICS, "deaths"]
    pd.testing.assert_frame_equal(table, expected, check_dtype=False)
    baseline = next(t for t in study.trials if t.user_attrs.get("baseline") == "paper-final")
    pd.testing.assert_frame_equal(read(made, "by_env_paper-final.csv"),
                                  paper_table(runs_frame(baseline)), check_dtype=False)
    spec = stored_spec(study)
    initial = evaluate(spec, Params.preset("initial").replace(iterations=spec.suite.iterations))[0]
    pd.testing.assert_frame_equal(read(made, "by_env_initial.csv").drop(columns="MTI"),
                                  paper_table(initial).drop(columns="MTI"),  # MTI is a timing
                                  check_dtype=False)  # the paper's whole set, not the baseline
    published = read(made, "by_env_published_initial.csv")
    pd.testing.assert_frame_equal(published, published_table("initial"), check_dtype=False)
    assert published.iloc[-1]["ENV"] == "MEAN"
    assert published.iloc[-1]["MH"] == pytest.approx(7.4239, abs=1e-3)
    assert published.loc[published.ENV == "ES100M5", "deaths"].item() == 1


def test_summary_table(made):
    summary = dict(read(made, "summary.csv").itertuples(index=False))
    study = made.study()
    assert summary["fingerprint"] == study.user_attrs["fingerprint"]
    assert "complete 10" in summary["trials"] and "tpe" in summary["sampler"]
    assert summary["gw-tune"].startswith("0.") and "optuna" in summary["packages"]


@pytest.mark.parametrize("name", FIGURES)
def test_figures_are_real_pngs(made, name):
    data = (made.report / name).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", data[16:24])
    assert width >= 600 and height >= 250 and len(data) > 15_000
    assert plt.get_fignums() == []  # nothing left open


def test_curves_average_the_living(made):
    curves = read(made, "curves_chosen.csv")
    spec = stored_spec(made.study())
    assert len(curves) == spec.suite.iterations
    assert curves["alive"].iloc[0] == len(spec.suite.envs) * spec.suite.draws
    assert curves["alive"].is_monotonic_decreasing
    assert (curves.h_q25 <= curves.h_q75).all()


def test_alive_average_by_hand():
    runs = [(np.array([5.0, 6.0, 7.0]), np.array([1.0, 2.0, 3.0])),
            (np.array([3.0]), np.array([5.0]))]
    frame = alive_average(runs, 3)
    assert list(frame["alive"]) == [2, 1, 1]
    assert list(frame["h_mean"]) == [4.0, 6.0, 7.0]  # the dead agent stops counting
    assert list(frame["wg_mean"]) == [3.0, 2.0, 3.0]


def test_selection_rules_and_override(made):
    study = made.study()
    front = study.best_trials
    best_mh = max(t.values[0] for t in front)
    rule = SelectionSpec("mh-margin", margin=0.05)
    assert choose(study, rule).number == stored_pick(study).trial  # the race's pick comes first
    picked = choose(study, rule, confirmed=False)
    near = [t for t in front if t.values[0] >= best_mh - 0.05]
    assert picked.values[1] == min(t.values[1] for t in near)
    exact = choose(study, SelectionSpec("mh-margin", margin=0.0), confirmed=False)
    assert exact.values[0] == best_mh
    assert choose(study, SelectionSpec("knee"), confirmed=False) in front
    assert choose(study, rule, trial=3).number == 3
    with pytest.raises(LookupError, match="no trial 99"):
        choose(study, rule, trial=99)


def test_validation_uses_held_out_draws(made):
    per_draw = read(made, "validation_per_draw.csv")
    assert set(per_draw["set"]) == {"chosen", "initial", "paper-final"}
    # 200 by default, numbered from 200000: after the search's and the race's (from 100000).
    assert sorted(set(per_draw["draw"])) == list(range(HOLDOUT_FIRST_DRAW,
                                                       HOLDOUT_FIRST_DRAW + DEFAULT_DRAWS))
    confirmation = read(made, "confirmation.csv")
    assert (confirmation["draws"] <= HOLDOUT_FIRST_DRAW - CONFIRM_FIRST_DRAW).all()
    diff = read(made, "validation_differences.csv").set_index("metric")
    a = per_draw[per_draw.set == "chosen"].set_index("draw")["MH"]
    b = per_draw[per_draw.set == "paper-final"].set_index("draw")["MH"]
    assert diff.loc["MH", "difference"] == pytest.approx((a - b).mean())
    assert diff.loc["MH", "ci95_low"] <= diff.loc["MH", "difference"] <= diff.loc["MH", "ci95_high"]
    test = scipy.stats.ttest_rel(a, b)  # the pre-stated test, two-sided
    assert diff.loc["MH", "p"] == pytest.approx(test.pvalue, rel=1e-9)
    ci = test.confidence_interval()
    interval = (diff.loc["MH", "ci95_low"], diff.loc["MH", "ci95_high"])
    assert interval == pytest.approx((ci.low, ci.high))
    expected = ("no detectable difference" if ci.low <= 0 <= ci.high
                else "better" if ci.low > 0 else "worse")
    assert diff.loc["MH", "verdict"] == expected
    rates = read(made, "validation_death_rates.csv").set_index("set")
    chosen_deaths = per_draw[per_draw.set == "chosen"]["deaths"].sum()
    assert rates.loc["chosen", "deaths"] == chosen_deaths
    chosen_rate = rates.loc["chosen"]
    assert chosen_rate["rate 95% low"] <= chosen_rate["death rate"] <= chosen_rate["rate 95% high"]
    page = (made.report / "index.html").read_text()
    assert f"On {DEFAULT_DRAWS} held-out draws the chosen set has" in page


def test_hypervolume_2d_by_hand():
    assert hypervolume_2d([(1, 3), (2, 2), (3, 1)], (4, 4)) == pytest.approx(3 + 2 + 1)
    assert hypervolume_2d([(1, 1)], (2, 3)) == pytest.approx(2)
    assert hypervolume_2d([(1, 1), (1.5, 1.5)], (2, 2)) == pytest.approx(1)  # dominated: adds 0
    assert hypervolume_2d([(5, 5)], (4, 4)) == 0.0


def test_hypervolume_history_never_falls(made):
    numbers, volumes = hypervolume_history(made.study())
    assert len(numbers) == 10 and np.all(np.diff(volumes) >= 0) and volumes[-1] > 0


def test_page_lists_every_table_and_image(made):
    text = (made.report / "index.html").read_text()
    for table_id in ("t-summary", "t-pareto", "t-env-chosen", "t-env-initial", "t-env-paper-final",
                     "t-env-published-initial", "t-validation-differences", "t-validation-deaths",
                     "t-confirmation", "t-trials"):
        assert f'id="{table_id}"' in text
    for name in FIGURES:
        assert f'src="{name}"' in text
    assert "http" not in text.replace('content="width=device-width', "")  # no network use


def test_figure_data(made):
    """What the Pareto and history figures draw, computed from the study (the drawing only gets
    these frames)."""
    from reports._data import history_data, pareto_points
    from tuning import baseline_trials

    study = made.study()
    chosen = choose(study, stored_spec(study).selection)
    points = pareto_points(study, chosen, baseline_trials(study)).set_index("number")
    complete = [t for t in study.trials if t.state.name == "COMPLETE"]
    assert list(points.index) == [t.number for t in complete]
    assert set(points.index[points["front"]]) == {t.number for t in study.best_trials}
    assert list(points.index[points["chosen"]]) == [chosen.number]
    assert points["baseline"].dropna().to_dict() == {0: "paper-final", 1: "initial"}
    assert list(points["MWG"]) == [t.values[1] for t in complete]

    history = history_data(study)
    ok = history.trials[history.trials["feasible"]]
    feasible_mh = [t.values[0] for t in complete if feasible(t)]
    assert list(ok["best MH"]) == list(np.maximum.accumulate(feasible_mh))
    assert list(ok["best MWG"]) == list(np.minimum.accumulate(ok["MWG"]))
    assert history.trials.loc[~history.trials["feasible"], "best MH"].isna().all()
    assert (list(history.hypervolume["number"]), list(history.hypervolume["hypervolume"])) == \
        hypervolume_history(study)


def test_table_rows_are_marked_by_their_data():
    """The highlighted rows are those whose `mark` column is true, whatever the cells hold."""
    from html.parser import HTMLParser

    from reports._html import table_html

    class Rows(HTMLParser):
        def __init__(self):
            super().__init__()
            self.rows: list[tuple[str | None, list[str]]] = []
            self.in_cell = False

        def handle_starttag(self, tag, attrs):
            if tag == "tr":
                self.rows.append((dict(attrs).get("class"), []))
            elif tag == "td":
                self.rows[-1][1].append("")
                self.in_cell = True

        def handle_endtag(self, tag):
            self.in_cell = self.in_cell and tag != "td"

        def handle_data(self, data):
            if self.in_cell:
                self.rows[-1][1][-1] += data

    frame = pd.DataFrame({"name": ["<tr>x</tr>", "b", "c"], "chosen": [False, True, None],
                          "value": [1.5, None, 2.0]})
    parser = Rows()
    parser.feed(table_html(frame, "t-x", mark="chosen", digits=2))
    header, *rows = parser.rows
    assert [cls for cls, _ in rows] == [None, "chosen", None]
    assert [cells for _, cells in rows] == [["<tr>x</tr>", "False", "1.50"], ["b", "True", ""],
                                            ["c", "", "2.00"]]
    unmarked = Rows()
    unmarked.feed(table_html(frame, "t-y"))
    assert [cls for cls, _ in unmarked.rows] == [None] * 4


def test_single_objective_rule_and_its_words():
    """One objective: the best feasible value, whatever `selection.rule` says; words to match."""
    import optuna

    from reports._data import summary_table
    from tests.tuning.conftest import TINY
    from tuning import parse_study
    from tuning.pick._selection import choice_text, rule_text

    spec = parse_study({**TINY, "objectives": [{"metric": "MWG", "direction": "minimize"}],
                        "selection": {"rule": "knee"}}, source="single.yaml")
    study = optuna.create_study(direction="minimize")
    for value, constraint in ((2.0, 0.0), (1.0, 3.0), (3.0, -1.0), (2.0, -2.0)):
        trial = study.ask()
        trial.set_constraint("deaths", constraint)
        study.tell(trial, value)
    assert choose(study, spec.selection, confirmed=False).number == 0  # 1.0 is infeasible
    words = "the feasible trial with the lowest MWG (a single objective)"
    assert rule_text(spec) == words
    unconfirmed = f"not confirmed (no confirmation race has run): {words}"
    assert choice_text(study, spec, None) == unconfirmed
    assert dict(summary_table(study, spec).itertuples(index=False))["selection"] == words
    two = parse_study(TINY, source="two.yaml")
    assert rule_text(two) == ("among feasible trials whose MH is within 0.05 of the highest "
                              "feasible MH, the lowest MWG (rule mh-margin)")
