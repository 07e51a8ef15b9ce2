"""Ablation experiments (`reports/_ablation.py`, `gw-tune ablate`): real runs on tiny suites.

The comparison is recomputed here from the public `run_suite` with SciPy, so the tables are held to
the runs they summarise, not to stored numbers.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from agent import ABLATIONS, Params, run_suite
from reports import ablate
from reports._ablation_page import REPORT_DRAWS
from tests.conftest import one_line_error
from tuning import HOLDOUT_FIRST_DRAW, choose, holm, holm_adjusted, stored_spec, trial_params

ENVS = ("ES20M5", "ES20M20")
PARAMS = Params.preset("paper-final").replace(iterations=60)
TINY_ARGS = ("--envs", ",".join(ENVS), "--iterations", 60, "--draws", 3, "-q")


@pytest.fixture(scope="module")
def small():
    return ablate(PARAMS, draws=4, seed=3, envs=ENVS, label="tiny")


def per_draw_means(runs: pd.DataFrame) -> pd.DataFrame:
    grouped = runs.groupby("draw")
    frame = grouped[["MH", "MWG"]].mean()
    frame["death rate"] = grouped["died"].mean()
    return frame


def test_every_model_runs_the_suites_runs(small):
    """Held-out draws by default; each model's rows are exactly run_suite's for that variant."""
    assert small.draws == tuple(range(HOLDOUT_FIRST_DRAW, HOLDOUT_FIRST_DRAW + 4))
    assert small.variants == ABLATIONS
    columns = ["draw", "env", "MH", "MWG", "FH", "HSD", "NI", "WGFP", "died"]
    for model in ("full", *ABLATIONS):
        mine = small.runs[small.runs.variant == model].reset_index(drop=True)
        direct = run_suite(PARAMS, iterations=60, draws=4, seed=3, envs=ENVS,
                           first_draw=HOLDOUT_FIRST_DRAW, variant=model)
        pd.testing.assert_frame_equal(mine[columns], direct[columns], check_dtype=False)


def test_differences_are_paired_t_tests_with_holm_and_bonferroni(small):
    full = per_draw_means(small.runs[small.runs.variant == "full"])
    k = len(ABLATIONS)
    for metric in ("MH", "MWG", "death rate"):
        rows = small.differences[small.differences.metric == metric].set_index("variant")
        raw = []
        for variant in ABLATIONS:
            ours = per_draw_means(small.runs[small.runs.variant == variant])
            row = rows.loc[variant]
            assert row["difference"] == pytest.approx((ours[metric] - full[metric]).mean())
            if np.ptp(ours[metric] - full[metric]) == 0:  # no spread: no t-test to compare with
                raw.append(row["p"])
                continue
            test = stats.ttest_rel(ours[metric], full[metric])
            assert row["p"] == pytest.approx(test.pvalue)
            ci = test.confidence_interval(confidence_level=1 - 0.05 / k)
            assert (row["low"], row["high"]) == pytest.approx((ci.low, ci.high))
            raw.append(test.pvalue)
        assert list(rows.loc[list(ABLATIONS), "p (Holm)"]) == pytest.approx(holm_adjusted(raw))
        rejected = holm(raw, 0.05)
        for variant, reject in zip(ABLATIONS, rejected, strict=True):
            verdict = rows.loc[variant, "verdict"]
            assert (verdict != "no detectable difference") == reject, (metric, variant)
            if reject:  # the direction: MH higher is better, MWG and deaths lower
                worse = (rows.loc[variant, "difference"] < 0) == (metric == "MH")
                assert verdict == ("worse" if worse else "better")


def test_summary_and_environment_tables_count_the_runs(small):
    summary = small.summary.set_index("variant")
    assert list(summary.index) == ["full", *ABLATIONS]
    for model, mine in small.runs.groupby("variant", observed=True):
        assert summary.loc[model, "deaths"] == mine["died"].sum()
        assert summary.loc[model, "runs"] == len(mine) == 4 * len(ENVS)
        assert summary.loc[model, "MWG"] == pytest.approx(mine["MWG"].mean())
    assert summary.loc["full", ["MH difference", "MH low"]].isna().all()
    by_env = small.by_env.set_index(["variant", "env"])
    for env in ENVS:
        full = small.runs[(small.runs.variant == "full") & (small.runs.env == env)]
        walk = small.runs[(small.runs.variant == "random-walk") & (small.runs.env == env)]
        assert by_env.loc[("random-walk", env), "MWG difference"] == pytest.approx(
            walk["MWG"].mean() - full["MWG"].mean())


@pytest.mark.parametrize("p", [[0.03, 0.01, 0.5, 0.015], [0.001, 0.2, 0.0125, 0.04, 0.049],
                               [0.2], [], [0.01, 0.01, 0.01]])
def test_holm_adjusted_p_values_reject_exactly_where_holm_does(p):
    for alpha in (0.01, 0.05, 0.1):
        assert [q <= alpha for q in holm_adjusted(p)] == holm(p, alpha)


def test_bad_variant_lists_are_value_errors():
    for variants, message in ((["no-stn"], "did you mean `no-stm`"), (["full"], "`full` is what"),
                              (["no-stm", "no-stm"], "each variant once"), ([], "at least one")):
        with pytest.raises(ValueError, match=message):
            ablate(PARAMS, draws=2, envs=ENVS, variants=variants)
    with pytest.raises(ValueError, match="draws"):
        ablate(PARAMS, draws=1, envs=ENVS)


# ---------------------------------------------------------------- the command -----------------

def test_ablate_writes_its_directory(cli, tmp_path):
    out = tmp_path / "abl"
    code, stdout, _ = cli("ablate", "--params", "paper-final", *TINY_ARGS, "--out", out,
                          "--variants", "no-memory,random-walk")
    assert code == 0 and stdout.strip() == str((out / "index.html").resolve())
    for name in ("summary.csv", "differences.csv", "by_env.csv", "per_draw.csv", "runs.csv",
                 "differences.png", "index.html"):
        assert (out / name).stat().st_size > 0, name
    assert (out / "differences.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = pd.read_csv(out / "summary.csv")
    assert list(summary["variant"]) == ["full", "no-memory", "random-walk"]
    direct = run_suite(PARAMS, iterations=60, draws=3, envs=ENVS, first_draw=HOLDOUT_FIRST_DRAW)
    assert summary.loc[0, "MH"] == pytest.approx(direct["MH"].mean())
    page = (out / "index.html").read_text()
    for text in ("Holm", "Bonferroni", "random-walk", "§10.8", 'src="differences.png"'):
        assert text in page


def test_ablate_prints_the_summary_in_each_format(cli, tmp_path):
    code, out, _ = cli("ablate", "--params", "paper-final", *TINY_ARGS, "--format", "json",
                       "--variants", "random-walk")
    data = json.loads(out)
    assert code == 0 and data["draws"] == [HOLDOUT_FIRST_DRAW + i for i in range(3)]
    assert [row["variant"] for row in data["summary"]] == ["full", "random-walk"]
    assert {row["metric"] for row in data["differences"]} == {"MH", "MWG", "death rate"}
    assert "Holm" in data["method"]
    code, out, _ = cli("ablate", "--params", "paper-final", *TINY_ARGS, "--format", "table",
                       "--seed", 5, "--first-draw", 7)
    assert code == 0 and all(name in out for name in ABLATIONS) and "draws (7–9, seed 5)" in out
    written = tmp_path / "both"
    code, out, _ = cli("ablate", "--params", "paper-final", *TINY_ARGS, "--format", "csv",
                       "--out", written)
    assert code == 0 and (written / "index.html").exists()  # --out with --format: both
    assert out == pd.read_csv(written / "summary.csv").to_csv(index=False)
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize(("args", "message"), [
    (("--params", "paper-final", "--variants", "no-feelin"), "did you mean `no-feeling`"),
    (("--params", "paper-final", "--variants", "full"), "`full` is what"),
    (("--params", "paper-final", "--draws", 1), "--draws must be >= 2"),
    (("--params", "paper-finl"), "did you mean `paper-final`"),
    (("--params", "paper-final", "--study", "x"), "not allowed with argument"),
    ((), "one of the arguments --params --study is required"),
    (("--params", "paper-final", "--trial", 3), "--trial needs --study"),
    (("--params", "paper-final", "--envs", "ES20M"), "unknown environment"),
    (("--params", "paper-final", "--first-draw", -1), "--first-draw must be >= 0"),
])
def test_ablate_usage_errors_are_one_line_exit_2(cli, tmp_path, args, message):
    code, out, err = cli("ablate", *args, "--out", tmp_path / "x")
    assert code == 2 and out == "" and message in one_line_error(err)
    assert not (tmp_path / "x").exists()


def test_ablate_a_studys_pick(made, cli, tmp_path):
    """--study: the pick (`tuning.choose`), in the study's environments, T and suite seed."""
    code, out, _ = cli("ablate", "--study", made.name, "--storage", made.url, "--draws", 2,
                       "--format", "json", "-q", "--variants", "no-feeling")
    assert code == 0
    data = json.loads(out)
    study = made.study()
    spec = stored_spec(study)
    chosen = choose(study, spec.selection)
    assert data["set"] == f"study {made.name}, pick (trial {chosen.number})"
    suite = spec.suite
    assert (data["envs"], data["seed"], data["iterations"]) == (list(suite.envs), suite.seed,
                                                               suite.iterations)
    direct = run_suite(trial_params(chosen), iterations=spec.suite.iterations, draws=2,
                       seed=spec.suite.seed, envs=spec.suite.envs, first_draw=HOLDOUT_FIRST_DRAW)
    assert data["summary"][0]["MWG"] == pytest.approx(direct["MWG"].mean())
    code, out, _ = cli("ablate", "--study", made.name, "--storage", made.url, "--draws", 2,
                       "--trial", 1, "--format", "json", "-q", "--variants", "no-feeling")
    assert code == 0 and json.loads(out)["set"] == f"study {made.name}, trial (trial 1)"
    code, _, err = cli("ablate", "--study", "rap", "--storage", made.url)
    assert code == 1 and "no study named `rap`" in one_line_error(err)


def test_the_report_has_an_ablation_section(made):
    study = made.study()
    spec = stored_spec(study)
    chosen = choose(study, spec.selection)
    summary = pd.read_csv(made.report / "ablation_summary.csv")
    assert list(summary["variant"]) == ["full", *ABLATIONS]
    direct = run_suite(trial_params(chosen), iterations=spec.suite.iterations, draws=REPORT_DRAWS,
                       seed=spec.suite.seed, envs=spec.suite.envs, first_draw=HOLDOUT_FIRST_DRAW)
    assert summary.loc[0, "MH"] == pytest.approx(direct["MH"].mean())
    page = (made.report / "index.html").read_text()
    assert '<section id="ablation">' in page and 'src="ablation_differences.png"' in page
    assert page.index('id="validation"') < page.index('id="ablation"')
    assert f"A small run ({REPORT_DRAWS} draws)" in page


@pytest.mark.slow
def test_random_walk_is_significantly_worse_in_mwg_on_paper_final(cli):
    """The issue's bar, as the README runs it: paper-final, 10 held-out draws, all variants."""
    code, out, _ = cli("ablate", "--params", "paper-final", "--draws", 10, "--format", "json",
                       "-q")
    assert code == 0
    rows = {(r["variant"], r["metric"]): r for r in json.loads(out)["differences"]}
    walk = rows[("random-walk", "MWG")]
    assert walk["verdict"] == "worse" and walk["p (Holm)"] < 0.05 and walk["low"] > 0
