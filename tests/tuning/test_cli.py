"""The tuning commands: exit codes, one-line errors, the fingerprint refusal, listings."""

from __future__ import annotations

import json
import sys

import pytest
import yaml

from tests.conftest import one_line_error


def test_changed_study_file_is_refused(write_study, journal, cli):
    path = write_study()
    r = cli("--study", path, "--trials", 3, "--storage", journal)
    assert r[0] == 0, r[2]
    data = yaml.safe_load(path.read_text())
    data["suite"]["draws"] = 3
    path.write_text(yaml.safe_dump(data))
    code, out, err = cli("--study", path, "--trials", 5, "--storage", journal)
    assert code == 2
    line = one_line_error(err)
    assert "different study file" in line and "changed: suite" in line and str(path) in line
    code, out, _ = cli("studies", "--storage", journal, "--format", "json")
    assert json.loads(out)[0]["complete"] == 3  # nothing was added or lost


def test_description_change_is_not_a_new_study(write_study, journal, cli):
    path = write_study()
    r = cli("--study", path, "--trials", 2, "--storage", journal)
    assert r[0] == 0, r
    data = yaml.safe_load(path.read_text())
    data["description"] = "new words"
    path.write_text(yaml.safe_dump(data))
    r = cli("--study", path, "--trials", 3, "--storage", journal)
    assert r[0] == 0, r[2]


@pytest.mark.parametrize("args, code, message", [
    (["--study", "finl"], 2, "unknown study 'finl' (did you mean `final`?)"),
    (["--study", "smoke", "--trials", "0"], 2, "--trials and --workers must be >= 1"),
    (["--study", "smoke", "--workers", "0"], 2, "--trials and --workers must be >= 1"),
    (["--study", "smoke", "--workers", "many"], 2, "--workers 'many': give a count or `auto`"),
    (["--study", "smoke", "--trials", "x"], 2, "argument --trials: invalid int value: 'x'"),
    (["--study", "smoke", "--storage", "redis://localhost"], 2, "not a supported URL"),
    (["--study", "smoke", "--storage", "mysql+nosuchdriver://x/y"], 2,
     "not a database URL SQLAlchemy can use"),
    (["frobnicate"], 2, "invalid choice: 'frobnicate'"),
    ([], 2, "give a study"),
    (["simulate", "--params", "paper-finall"], 2,
     "unknown preset 'paper-finall' (did you mean `paper-final`?)"),
    (["simulate", "--envs", "ES20M5,ES2OM5"], 2, "unknown environment 'ES2OM5'"),
    (["simulate", "--params", "missing.yaml"], 2, "missing.yaml: cannot read"),
])
def test_usage_errors(args, code, message, cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, out, err = cli(*args)
    assert rc == code
    assert message in one_line_error(err)


def test_gp_without_torch_is_a_config_error(write_study, journal, cli, monkeypatch):
    import reports  # noqa: F401 — SciPy first: its import probes `sys.modules["torch"]` itself

    monkeypatch.setitem(sys.modules, "torch", None)  # as if PyTorch were not installed
    path = write_study(sampler={"name": "gp", "seed": 0})
    rc, _, err = cli("--study", path, "--storage", journal)
    assert rc == 2 and "gp needs PyTorch" in one_line_error(err)


def test_gp_sampler_runs_with_constraints(write_study, journal, cli):
    pytest.importorskip("torch", reason="the gp extra (PyTorch) is not installed")
    path = write_study(sampler={"name": "gp", "seed": 0, "options": {"n_startup_trials": 2}})
    rc, out, err = cli("--study", path, "--trials", 4, "--storage", journal, "-q")
    assert rc == 0 and "4 complete, 0 failed" in out, err


def test_bad_sampler_option(write_study, journal, cli):
    path = write_study(sampler={"name": "tpe", "options": {"n_startup": 3}})
    rc, _, err = cli("--study", path, "--storage", journal)
    assert rc == 2 and "sampler.options" in one_line_error(err) and "n_startup" in err


def test_show_unknown_study_is_a_runtime_error(write_study, journal, cli):
    cli("--study", write_study(name="alpha"), "--trials", 1, "--storage", journal)
    rc, _, err = cli("show", "--study", "alpa", "--storage", journal)
    assert rc == 1
    assert "no study named `alpa` in this storage (did you mean `alpha`?)" in one_line_error(err)


def test_debug_shows_traceback(cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(Exception, match="unknown study"):
        cli("--study", "finl", "--debug")


@pytest.mark.parametrize("fmt", ["table", "json", "yaml"])
def test_studies_and_show_formats(fmt, write_study, journal, cli):
    path = write_study(name="listed")
    assert cli("--study", path, "--trials", 3, "--storage", journal, "-q")[0] == 0
    rc, out, _ = cli("studies", "--storage", journal, "--format", fmt)
    assert rc == 0
    if fmt == "table":
        assert "listed" in out and "feasible" in out
    else:
        rows = json.loads(out) if fmt == "json" else yaml.safe_load(out)
        assert rows[0]["study"] == "listed" and rows[0]["complete"] == 3
        assert set(rows[0]) >= {"complete", "failed", "running", "feasible", "fingerprint"}
    rc, out, _ = cli("show", "--study", "listed", "--storage", journal, "--format", fmt)
    assert rc == 0
    if fmt == "table":
        assert "fingerprint" in out and "feasible Pareto set" in out
    else:
        info = json.loads(out) if fmt == "json" else yaml.safe_load(out)
        assert info["counts"]["complete"] == 3
        assert info["provenance"]["packages"]["optuna"]
        assert info["provenance"]["command"].startswith("gw-tune")
        (session,) = info["sessions"].values()
        assert len(session["worker_seeds"]) == 1
        numbers = [row["trial"] for row in info["pareto"]]
        assert numbers == sorted(numbers)


def test_quiet_silences_progress(write_study, journal, cli):
    rc, out, err = cli("--study", write_study(), "--trials", 2, "--storage", journal, "-q")
    assert rc == 0 and err == "" and "2 complete" in out


def test_progress_on_stderr(write_study, journal, cli):
    rc, out, err = cli("--study", write_study(), "--trials", 3, "--storage", journal)
    assert rc == 0 and "3/3 complete" in err and "trials/s" in err and "ETA" in err
    assert "journal file" in err and "Error" not in err


def test_failed_trials_are_one_line_each(write_study, journal, cli):
    """Suggestions the agent refuses fail their trial with one line each; the study goes on."""
    search = {"tau_c": {"type": "float", "low": 2.5, "high": 4.0},
              "beta_l": {"type": "categorical", "choices": [1.0, 4.0]},
              "beta_s": {"type": "categorical", "choices": [0.5, 1.5]}}
    path = write_study(search=search, baselines=[], sampler={"name": "random", "seed": 1})
    rc, out, err = cli("--study", path, "--trials", 4, "--storage", journal)
    assert rc == 0 and "4 complete" in out
    failures = [line for line in err.splitlines()
                if " failed: " in line and line.startswith("trial ")]
    assert failures and all("beta_s < beta_l" in line for line in failures)
    assert "Traceback" not in err


def test_reading_commands_do_not_create_a_storage(cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    missing = tmp_path / "typo.journal"
    for args in (["studies", "--storage", missing], ["show", "--study", "x", "--storage", missing],
                 ["studies"], ["report", "--study", "x", "--storage", f"sqlite:///{tmp_path}/no.db"]):
        rc, _, err = cli(*args)
        assert rc == 1 and "no storage at" in one_line_error(err)
    assert list(tmp_path.iterdir()) == []


def test_unreachable_database_is_a_config_error(write_study, cli):
    rc, _, err = cli("--study", write_study(), "--storage",
                     "postgresql+psycopg2://nobody@127.0.0.1:5432/no_such_database")
    assert rc == 2 and "cannot connect" in one_line_error(err)


def test_study_created_but_never_described_is_completed(write_study, journal, cli):
    """A creator killed between create_study and its attrs leaves a bare study: finish it."""
    import optuna

    path = write_study()
    name = yaml.safe_load(path.read_text())["name"]
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(journal))
    optuna.create_study(study_name=name, storage=storage, directions=["maximize", "minimize"])
    rc, out, err = cli("--study", path, "--trials", 3, "--storage", journal, "-q")
    assert rc == 0 and "3 complete" in out, err


def test_bad_storage_url_is_the_only_line(cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, out, err = cli("--study", "smoke", "--storage", "redis://localhost")
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("url", ["postgresql+psycopg2://nobody@127.0.0.1:5432/test",
                                 "postgresql://nobody@127.0.0.1:5432/test"])
def test_postgresql_without_its_extra_says_which_to_install(write_study, cli, monkeypatch, url):
    monkeypatch.setitem(sys.modules, "psycopg2", None)  # `import psycopg2` fails
    path = write_study()
    for args in (["--study", path, "--storage", url], ["studies", "--storage", url]):
        code, out, err = cli(*args)
        assert code == 2 and out == ""
        assert "needs the `postgres` extra" in one_line_error(err) and "'.[postgres]'" in err


def test_a_bare_postgresql_url_uses_the_installed_driver(pg_url, cli):
    """SQLAlchemy 2.1 maps `postgresql://` to psycopg 3, which the `postgres` extra does not
    install: the bare URL failed, saying to install the psycopg2 already there."""
    bare = "postgresql://" + pg_url.split("://", 1)[1]
    code, _, err = cli("studies", "--storage", bare)
    assert code == 0, err


def test_another_missing_database_driver_is_named(cli, monkeypatch):
    monkeypatch.setitem(sys.modules, "pymysql", None)
    code, _, err = cli("studies", "--storage", "mysql+pymysql://nobody@127.0.0.1/test")
    assert code == 2 and "driver is not installed" in one_line_error(err) and "pymysql" in err


def test_run_is_also_a_subcommand(write_study, journal, cli):
    path = write_study(name="sub")
    code, out, err = cli("run", "--study", path, "--trials", 2, "--storage", journal, "-q")
    assert code == 0 and "`sub`: 2 complete" in out, err
    code, out, _ = cli("--trials", 3, "run", "--study", path, "--storage", journal, "-q")
    assert code == 0 and "`sub`: 3 complete" in out  # the top-level option holds under `run`
    code, out, _ = cli("--study", path, "--trials", 4, "--storage", journal, "-q", "--no-confirm")
    assert code == 0 and "`sub`: 4 complete" in out and "pick:" not in out


def test_a_study_that_searches_nothing_runs_one_trial(write_study, journal, cli):
    path = write_study(search={}, baselines=[])
    code, out, err = cli("--study", path, "--trials", 5, "--storage", journal, "--no-confirm")
    assert code == 0 and "1 complete, 0 failed" in out, err
    assert "searches nothing: one trial is all it needs" in err and "1/1 complete" in err


def test_the_library_refuses_what_the_command_would(write_study, journal, tmp_path):
    """Validation lives in the libraries and raises ConfigError; the CLI only maps it to exit 2."""
    from agent import ConfigError, Params
    from tuning import load_study, run_study

    spec = load_study(str(write_study()))
    for trials, workers in ((0, 1), (1, 0), (1, 10_000)):
        with pytest.raises(ConfigError, match="--workers"):
            run_study(spec, storage_url=journal, trials=trials, workers=workers)
    with pytest.raises(ConfigError, match="unknown preset 'paper-finall'"):
        Params.load("paper-finall")
    assert not (tmp_path / "studies.journal").exists()  # refused before anything is stored


@pytest.mark.parametrize("command", [["simulate", "--envs", "ES20M5"], ["studies"]])
def test_json_and_yaml_print_the_same_data(command, write_study, journal, cli):
    assert cli("--study", write_study(), "--trials", 1, "--storage", journal, "-q")[0] == 0
    extra = ["--storage", journal] if command[0] == "studies" else []
    outputs = {fmt: cli(*command, *extra, "--format", fmt, "-q")[1]
               for fmt in ("json", "yaml", "csv")}
    def timeless(rows):  # MTI is a timing, different on every run
        return [{k: v for k, v in row.items() if k != "MTI"} for row in rows]

    rows = json.loads(outputs["json"])
    assert rows and timeless(yaml.safe_load(outputs["yaml"])) == timeless(rows)
    assert outputs["csv"].splitlines()[0].split(",") == list(rows[0])


def test_help_tells_the_two_meanings_of_study_apart(capsys):
    from gw_tune.cli import build_parser

    with pytest.raises(SystemExit):
        build_parser().parse_args(["--help"])
    top = " ".join(capsys.readouterr().out.split())
    assert "--study NAME|FILE.yaml" in top and "a path to a YAML file" in top
    assert "stored under" in top
    with pytest.raises(SystemExit):
        build_parser().parse_args(["report", "--help"])
    sub = " ".join(capsys.readouterr().out.split())
    assert "--study NAME" in sub and "a stored study's name" in sub and "(not a file)" in sub


def test_handover_asks_the_first_sampler_below_until_and_the_second_after():
    import optuna

    from tuning.samplers._handover import Handover

    def params(sampler, n):
        study = optuna.create_study(sampler=sampler)
        study.optimize(lambda t: t.suggest_float("x", 0, 1) + t.suggest_int("k", 1, 9), n)
        return [t.params for t in study.trials]

    first, then = params(optuna.samplers.RandomSampler(seed=1), 8), \
        params(optuna.samplers.RandomSampler(seed=2), 8)
    both = params(Handover(optuna.samplers.RandomSampler(seed=1),
                           optuna.samplers.RandomSampler(seed=2), until=5), 8)
    assert both[:5] == first[:5]
    assert both[5:] == then[:3]  # the second sampler's own sequence, from its first draw


def test_gp_until_hands_the_study_over_to_tpe(write_study, journal, cli):
    pytest.importorskip("torch", reason="the gp extra (PyTorch) is not installed")
    import optuna

    from tuning import build_sampler, load_study
    from tuning.samplers._handover import Handover
    from tuning.samplers._tpe import TPESampler
    from tuning.samplers._tpe_gate import speedups

    path = write_study(sampler={"name": "gp", "seed": 0, "until": 5,
                                "options": {"n_startup_trials": 2}})
    sampler = build_sampler(load_study(str(path)).sampler, 0)
    assert isinstance(sampler, Handover) and sampler.until == 5
    assert isinstance(sampler.first, optuna.samplers.GPSampler)
    assert type(sampler.then) is (TPESampler if speedups() else optuna.samplers.TPESampler)
    rc, out, err = cli("--study", path, "--trials", 8, "--storage", journal, "-q",
                       "--no-confirm")
    assert rc == 0 and "8 complete, 0 failed" in out, err


@pytest.mark.parametrize("sampler, message", [
    ({"name": "tpe", "until": 50}, "`sampler.until`: hands GP's study over to TPE: only for "
                                   "`name: gp`, not tpe"),
    ({"name": "gp", "until": 0}, "`sampler.until`: must be an integer >= 1, got 0"),
])
def test_bad_until_is_a_config_error(write_study, journal, cli, sampler, message):
    rc, _, err = cli("--study", write_study(sampler=sampler), "--storage", journal)
    assert rc == 2 and message in one_line_error(err)
