"""`gw-tune compare`: two real studies, one in a journal file and one in PostgreSQL, side by side;
the table's numbers are the stored picks' and the held-out test's; the page renders in Chromium."""

from __future__ import annotations

import json
import uuid
from io import StringIO
from pathlib import Path

import optuna
import pandas as pd
import pytest
import yaml

from reports._validate import validate
from tests.conftest import missing, one_line_error
from tests.reports.test_browser import (  # noqa: F401 — fixtures
    browser,
    chromium,
    page_images,
    png_pixels_vary,
)
from tests.tuning.conftest import PG_URL, TINY, _connect
from tuning import load, open_storage, stored_holdout, stored_pick, stored_spec, trial_params

SUITE = {**TINY["suite"], "envs": ["ES20M5", "ES20M20", "ES100M5"]}
RACE = {"candidates": 3, "block": 2, "blocks": 2, "reference": "paper-final"}


def make_study(tmp: Path, main, url: str, sampler: dict, trials: int = 12) -> str:
    """A tiny study with its race run through the CLI; returns its (unique) name."""
    name = f"cmp-{sampler['name']}-{uuid.uuid4().hex[:8]}"
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump({**TINY, "name": name, "suite": SUITE, "sampler": sampler,
                                    "constraints": {"deaths": 1}, "confirm": RACE}))
    assert main(["--study", str(path), "--storage", url, "--trials", str(trials), "-q"]) == 0
    return name


@pytest.fixture(scope="module")
def two(tmp_path_factory):
    """An OAT study in a journal file and a TPE study in PostgreSQL (deleted afterwards)."""
    from gw_tune.cli import main

    tmp = tmp_path_factory.mktemp("compare")
    journal = str(tmp / "a.journal")
    oat = make_study(tmp, main, journal, {"name": "oat", "seed": 0})
    pg, problem = _connect(PG_URL)
    if pg is None:
        missing(f"a PostgreSQL server at {PG_URL} ({problem})", "see tests/tuning/conftest.py")
    tpe = make_study(tmp, main, PG_URL, {"name": "tpe", "seed": 1,
                                         "options": {"n_startup_trials": 4}})
    yield {"tmp": tmp, "journal": journal, "oat": oat, "tpe": tpe}
    try:
        optuna.delete_study(study_name=tpe, storage=pg)  # ours only: others share the database
    except KeyError:  # another test process's clean-up removed it meanwhile
        pass
    pg.remove_session()
    pg.engine.dispose()


def args_for(two) -> list[str]:
    return ["compare", "--study", two["oat"], "--storage", two["journal"],
            "--study", two["tpe"], "--storage", PG_URL]


def test_compare_across_a_journal_and_postgresql(two, cli):
    rc, out, err = cli(*args_for(two), "--format", "json", "--draws", 4)
    assert rc == 0, err
    rows = {r["study"]: r for r in json.loads(out)}
    assert set(rows) == {two["oat"], two["tpe"]}
    for name, url, sampler in ((two["oat"], two["journal"], "oat"), (two["tpe"], PG_URL, "tpe")):
        study = load(open_storage(url, create=False), name)
        spec, pick = stored_spec(study), stored_pick(study)
        row = rows[name]
        assert row["sampler"].startswith(sampler) and row["chosen by"] == "race"
        assert row["pick"] == pick.trial and row["confident"] == pick.confident
        assert row["complete"] == 12 and row["search MH"] == study.trials[pick.trial].values[0]
        check = validate(spec, trial_params(study.trials[pick.trial]), draws=4)
        diff = check.differences.set_index("metric")
        for metric in ("MH", "MWG"):
            assert row[f"{metric} diff"] == pytest.approx(diff.loc[metric, "difference"], abs=1e-12)
            low = diff.loc[metric, "ci95_low"]
            assert row[f"{metric} 95% low"] == pytest.approx(low, abs=1e-12)
        deaths = check.death_rates.set_index("set").loc["chosen"]
        assert row["held-out deaths"] == deaths["deaths"] and row["runs"] == 4 * 3


def test_compare_stores_each_held_out_test_and_reads_it_back(two, cli):
    rc, first, err = cli(*args_for(two), "--format", "json", "--draws", 5)
    assert rc == 0, err
    for name, url in ((two["oat"], two["journal"]), (two["tpe"], PG_URL)):
        study = load(open_storage(url, create=False), name)
        pick = stored_pick(study)
        assert stored_holdout(study, pick.trial, stored_spec(study).suite.seed, 5) is not None
    rc, second, err = cli(*args_for(two), "--format", "json", "--draws", 5)
    assert rc == 0, err
    assert err.count("stored in the study, read back") == 2
    assert json.loads(second) == json.loads(first)


def test_compare_writes_csv_png_and_a_page_that_renders(two, cli, browser):  # noqa: F811
    out_dir = two["tmp"] / "out"
    rc, out, err = cli(*args_for(two), "--out", out_dir, "--draws", 3, "-q")
    assert rc == 0, err
    assert Path(out.strip()) == (out_dir / "index.html").resolve()
    for name in ("compare.csv", "history.csv", "held_out_1.csv", "held_out_2.csv", "history.png",
                 "held_out.png", "index.html"):
        assert (out_dir / name).is_file(), name
    table = pd.read_csv(out_dir / "compare.csv")
    assert list(table["study"]) == [two["oat"], two["tpe"]]
    history = pd.read_csv(out_dir / "history.csv")
    assert set(history["study"]) == {two["oat"], two["tpe"]} and history["complete"].max() == 12
    browser.get((out_dir / "index.html").resolve().as_uri())
    images = page_images(browser)
    assert {src for src, _, _ in images} == {"history.png", "held_out.png"}
    assert all(complete and width > 0 for _, complete, width in images), images
    head = browser.execute_script(
        "return [...document.querySelectorAll('#t-compare thead th')].map(t => t.textContent)")
    assert head == ["study", two["oat"], two["tpe"]]  # a column per study
    rows = browser.execute_script("return document.querySelectorAll('#t-compare tbody tr').length")
    assert rows == len(table.columns) - 1
    width = browser.execute_script("return document.documentElement.scrollWidth")
    assert width <= 1366, "the page scrolls sideways at laptop width"
    assert png_pixels_vary(browser.get_screenshot_as_png())


def test_compare_csv_and_table_formats(two, cli):
    rc, out, _ = cli(*args_for(two), "--format", "csv", "--draws", 2, "-q")
    assert rc == 0 and list(pd.read_csv(StringIO(out))["study"]) == [two["oat"], two["tpe"]]
    rc, out, _ = cli(*args_for(two), "--format", "table", "--draws", 2, "-q")
    lines = out.splitlines()
    assert rc == 0 and two["oat"] in lines[0] and two["tpe"] in lines[0]
    assert any(line.startswith("MWG diff") for line in lines)


def test_same_name_in_two_storages_gets_distinct_labels(two, cli, tmp_path):
    copy = str(tmp_path / "copy.journal")
    optuna.copy_study(from_study_name=two["oat"], from_storage=open_storage(two["journal"]),
                      to_storage=open_storage(copy))
    rc, out, err = cli("compare", "--study", two["oat"], "--study", two["oat"], "--storage",
                       two["journal"], "--storage", copy, "--format", "json", "--draws", 2, "-q")
    assert rc == 0, err
    rows = json.loads(out)
    assert len({r["study"] for r in rows}) == 2 and rows[0]["MH diff"] == rows[1]["MH diff"]


@pytest.mark.parametrize("extra, code, words", [
    ([], 2, "give the studies to compare"),
    (["--study", "a", "--study", "b", "--storage", "x.journal", "--storage", "y.journal",
      "--storage", "z.journal"], 2, "one --storage for every study"),
    (["--study", "nope"], 1, "no study named `nope`"),
    (["--study", "nope", "--draws", 1], 2, "--draws must be >= 2"),
])
def test_compare_usage_errors(two, cli, extra, code, words):
    args = ["compare", *extra]
    if "--storage" not in extra and extra:
        args += ["--storage", two["journal"]]
    rc, _, err = cli(*args)
    assert rc == code and words in one_line_error(err)
