"""Studies in a real MLflow tracking server (tests/tracking/conftest.py): a small study logs its
parent run and a child run per trial with the right params, metrics and tags, read back with
`MlflowClient`; the race and the pick are there; `gw-tune track` adds nothing the second time;
MLflow's UI lists the trials; a server killed in the middle of a study loses no trial, and
`track` logs what it missed. No password of a tracking URI is printed or stored.

The last test ends the session's server: keep it last.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import optuna
import pytest
import yaml
from optuna.trial import TrialState

from gw_tune.cli import main
from tests.tuning.conftest import TINY, gw_tune_subprocess

ROOT = Path(__file__).resolve().parents[2]
SECRET = "s3cr3t-pw"
CONFIRM = {"candidates": 3, "block": 2, "blocks": 2, "finalists": 2}


def run_cli(*args: object) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


def with_password(uri: str) -> str:
    return uri.replace("http://", f"http://gw:{SECRET}@")


def client(uri: str):
    from mlflow.tracking import MlflowClient

    return MlflowClient(tracking_uri=uri)


def runs_of(uri: str, name: str) -> tuple[str, list, list]:
    """(experiment id, the parent runs, the trial runs) of study `name`."""
    mlflow = client(uri)
    experiment = mlflow.get_experiment_by_name(name)
    assert experiment is not None, f"no experiment {name}"
    runs = mlflow.search_runs([experiment.experiment_id], max_results=1000)
    kind = lambda r: r.data.tags.get("gw_tune.kind")  # noqa: E731
    return (experiment.experiment_id, [r for r in runs if kind(r) == "study"],
            [r for r in runs if kind(r) == "trial"])


@pytest.fixture(scope="module")
def logged(booting_server, tmp_path_factory):
    """A TINY study of 6 trials with its race and pick, tracked through its file's
    `tracking.mlflow` (a URI with a password): (name, journal, stdout + stderr). While the
    server starts, the same study untracked builds the environments and loads the kernel."""
    folder = tmp_path_factory.mktemp("tracked")
    warm = folder / "warm.yaml"
    warm.write_text(yaml.safe_dump({**TINY, "name": "warm", "confirm": CONFIRM}))
    assert run_cli("--study", warm, "--trials", 3, "--workers", 1, "--storage",
                   folder / "warm.journal", "--track", "off")[0] == 0
    mlflow_server = request_server(booting_server)
    name = f"tracked-{uuid.uuid4().hex[:6]}"
    study_file = folder / f"{name}.yaml"
    study_file.write_text(yaml.safe_dump({**TINY, "name": name, "confirm": CONFIRM,
                                          "tracking": {"mlflow": with_password(mlflow_server.uri)}},
                                         sort_keys=False))
    journal = folder / "s.journal"
    code, out, err = run_cli("--study", study_file, "--trials", 6, "--workers", 1, "--storage",
                             journal)
    assert code == 0, err
    return name, journal, out + err


def request_server(server):
    from tests.tracking.conftest import healthy

    deadline = time.monotonic() + 180
    while not healthy(server.uri):
        assert server.process.poll() is None and time.monotonic() < deadline, "no mlflow server"
        time.sleep(0.5)
    return server


def stored(journal: Path, name: str) -> optuna.Study:
    from tuning import load, open_storage

    return load(open_storage(str(journal), create=False), name)


def test_a_study_is_one_experiment_with_a_parent_run_and_a_child_run_per_trial(logged,
                                                                                mlflow_server):
    name, journal, _ = logged
    study = stored(journal, name)
    _, parents, children = runs_of(mlflow_server.uri, name)
    assert len(parents) == 1
    parent = parents[0]
    fingerprint = study.user_attrs["fingerprint"]
    assert parent.data.params["fingerprint"] == fingerprint
    assert parent.data.params["sampler"] == "tpe"
    assert parent.data.params["suite.envs"] == "ES20M5,ES20M20"
    assert parent.data.params["objectives"] == "MH maximize, MWG minimize"
    assert json.loads(parent.data.params["constraints"]) == {"deaths": 0.0}
    assert parent.data.tags["mlflow.note.content"] == TINY["description"]
    assert parent.data.tags["gw_tune.version"] and "gw_tune.git_commit" in parent.data.tags
    trials = study.get_trials(states=(TrialState.COMPLETE,))
    assert len(trials) == 6 and len(children) == 6
    by_number = {int(r.data.tags["gw_tune.trial"]): r for r in children}
    assert sorted(by_number) == [t.number for t in trials]
    for trial in trials:
        run = by_number[trial.number]
        assert run.data.tags["mlflow.parentRunId"] == parent.info.run_id
        assert run.data.tags["gw_tune.fingerprint"] == fingerprint
        assert run.data.tags["state"] == "COMPLETE" and run.info.status == "FINISHED"
        mh, mwg = trial.values
        assert run.data.metrics["MH"] == pytest.approx(mh)
        assert run.data.metrics["MWG"] == pytest.approx(mwg)
        assert run.data.metrics["deaths"] == trial.user_attrs["result"]["aggregates"]["deaths"]
        assert "death_rate" in run.data.metrics
        feasible = all(v <= 0 for v in trial.constraints.values())
        assert run.data.tags["feasible"] == str(feasible).lower()
        assert run.data.metrics["feasible"] == float(feasible)
        assert {"MH/ES20M5", "MH/ES20M20", "MWG/ES20M5", "deaths/ES20M20"} <= set(
            run.data.metrics)
        assert float(run.data.params["tau_c"]) == pytest.approx(
            trial.user_attrs["result"]["agent_params"]["tau_c"])
        assert set(run.data.params) == set(TINY["search"])
    assert by_number[0].data.tags["baseline"] == "paper-final"


def test_the_race_and_the_pick_are_logged(logged, mlflow_server):
    name, journal, _ = logged
    study = stored(journal, name)
    pick = study.user_attrs["pick"]
    _, (parent,), children = runs_of(mlflow_server.uri, name)
    picked = [r for r in children if r.data.tags.get("gw_tune.pick") == "true"]
    assert [int(r.data.tags["gw_tune.trial"]) for r in picked] == [pick["trial"]]
    raced = [r for r in children if "race.status" in r.data.tags]
    assert len(raced) >= 3
    for run in raced:
        assert {"confirmed/MH", "confirmed/MWG", "confirmed/deaths"} <= set(run.data.metrics)
        status = run.data.tags["race.status"]
        assert status == "in at the end" or status.startswith("dropped after block")
    assert parent.data.tags["pick.trial"] == str(pick["trial"])
    assert parent.data.tags["race.id"] == pick["race"]
    assert "holdout.headline" in parent.data.tags
    mlflow = client(mlflow_server.uri)
    files = {a.path for folder in ("pick", "confirmation")
             for a in mlflow.list_artifacts(parent.info.run_id, folder)}
    assert files == {f"pick/trial-{pick['trial']}.yaml", f"pick/holdout-trial-{pick['trial']}.json",
                     "confirmation/race.csv"}
    exported = yaml.safe_load(Path(mlflow.download_artifacts(
        parent.info.run_id, f"pick/trial-{pick['trial']}.yaml")).read_text())
    assert exported["provenance"]["trial"] == pick["trial"]
    assert exported["tau_c"] == study.trials[pick["trial"]].user_attrs["result"]["agent_params"][
        "tau_c"]


def test_track_twice_adds_nothing(logged, mlflow_server):
    name, journal, _ = logged
    before = runs_of(mlflow_server.uri, name)
    for _ in range(2):
        code, out, err = run_cli("track", "--study", name, "--storage", journal, "--to",
                                 mlflow_server.uri)
        assert code == 0, err
        assert "0 trial runs added, 0 completed, 6 already there" in out
    after = runs_of(mlflow_server.uri, name)
    assert [len(x) for x in after[1:]] == [len(x) for x in before[1:]] == [1, 6]


def test_report_attaches_its_folder_to_the_study_run(logged, mlflow_server, tmp_path):
    name, journal, _ = logged
    out = tmp_path / "report"
    code, stdout, err = run_cli("report", "--study", name, "--storage", journal, "--out", out,
                                "--track", mlflow_server.uri)
    assert code == 0, err
    _, (parent,), _ = runs_of(mlflow_server.uri, name)
    assert "report attached to the study's MLflow run " in err and parent.info.run_id in err
    attached = {a.path for a in client(mlflow_server.uri).list_artifacts(parent.info.run_id,
                                                                         "report")}
    assert {"report/index.html", "report/summary.csv"} <= attached
    assert len(attached) == len(list(out.iterdir()))


def test_no_password_is_printed_or_stored(logged, mlflow_server):
    name, journal, output = logged
    assert "gw:***@127.0.0.1" in output and SECRET not in output
    assert SECRET not in journal.read_text()
    _, parents, children = runs_of(mlflow_server.uri, name)
    for run in parents + children:
        assert SECRET not in json.dumps([run.data.tags, run.data.params])


def test_without_the_extra_the_error_names_it(tmp_path, write_study):
    """mlflow blocked (`sys.modules["mlflow"] = None`: Python then finds no such module): one
    line, exit 2, before anything runs."""
    script = ("import sys\nsys.modules['mlflow'] = None  # as if it were not installed\n"
              "from gw_tune.cli import main\nsys.exit(main(sys.argv[1:]))")
    done = subprocess.run([sys.executable, "-c", script, "--study", write_study(), "--trials", "2",
                           "--track", "http://127.0.0.1:9", "--storage", tmp_path / "s.journal"],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 2, done.stderr
    assert "Error:" in done.stderr and "pip install -e '.[mlflow]'" in done.stderr
    assert not (tmp_path / "s.journal").exists()


def test_mlflow_ui_lists_the_trials(logged, mlflow_server, chromium, tmp_path):
    """The experiment's runs page in headless Chromium, the study's run expanded: every trial's
    run is in the table. GW_TUNE_SCREENSHOT=FILE keeps a screenshot (docs/mlflow.png)."""
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.by import By

    name, _, _ = logged
    experiment, _, children = runs_of(mlflow_server.uri, name)
    binary, driver_path = chromium
    options = Options()
    options.binary_location = binary
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                 f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1500,900"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(driver_path), options=options)
    try:
        driver.get(f"{mlflow_server.uri}/#/experiments/{experiment}/runs")
        body = lambda: driver.find_element(By.TAG_NAME, "body").text  # noqa: E731
        wait_for(lambda: name in body() and "matching runs" in body())
        expand = driver.find_elements(By.CSS_SELECTOR, "[row-id] button")
        assert expand, "no expander on the study's run"
        expand[0].click()
        names = [r.info.run_name for r in children]
        wait_for(lambda: all(n in body() for n in names))
        if os.environ.get("GW_TUNE_SCREENSHOT"):
            driver.save_screenshot(os.environ["GW_TUNE_SCREENSHOT"])
    finally:
        driver.quit()


def wait_for(condition, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "the page never showed it"
        time.sleep(0.3)


def test_a_server_killed_mid_study_loses_no_trial_and_track_catches_up(mlflow_server,
                                                                       write_study, tmp_path):
    """Runs last: it ends the session's server. The study still completes its count, one
    warning says tracking fell behind, and `track` (on the server's own backend store) logs the
    trials the server missed."""
    trials = 40
    study_file = write_study(suite={**TINY["suite"], "iterations": 15000})
    name = yaml.safe_load(study_file.read_text())["name"]
    journal = tmp_path / "s.journal"
    proc = gw_tune_subprocess("--study", study_file, "--trials", trials, "--workers", 1,
                              "--no-confirm", "--storage", journal, "--track", mlflow_server.uri,
                              cwd=tmp_path)
    deadline = time.monotonic() + 90
    while True:  # wait until the background logger has sent some trials, then kill the server
        assert proc.poll() is None, "the study ended before the server could be killed"
        assert time.monotonic() < deadline
        with contextlib.suppress(Exception):
            if len(runs_of(mlflow_server.uri, name)[2]) >= 2:
                break
        time.sleep(0.3)
    mlflow_server.kill()
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert f"{trials} complete" in out
    warnings = [line for line in err.splitlines() if "tracking fell behind" in line]
    assert len(warnings) == 1 and warnings[0].startswith("warning: "), err
    study = stored(journal, name)
    assert len(study.get_trials(states=(TrialState.COMPLETE,))) == trials
    backend = f"sqlite:///{mlflow_server.db}"
    logged_before = len(runs_of(backend, name)[2])
    assert logged_before < trials
    code, out, err = run_cli("track", "--study", name, "--storage", journal, "--to", backend)
    assert code == 0, err
    assert len(runs_of(backend, name)[2]) == trials
    code, out, err = run_cli("track", "--study", name, "--storage", journal, "--to", backend)
    assert code == 0 and f"0 trial runs added, 0 completed, {trials} already there" in out
