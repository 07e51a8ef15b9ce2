"""A database password in a storage URL (issue 21, N1) appears in nothing gw-tune stores, writes
or prints: the study's records, the report, stdout, stderr and every error line. On the real
PostgreSQL test database, which accepts any password from 127.0.0.1 (trust)."""

from __future__ import annotations

import json
from pathlib import Path

import optuna
import pytest
import yaml
from sqlalchemy.engine import make_url

from tests.conftest import one_line_error

from .conftest import gw_tune_subprocess

SECRET = "S3CRETPW"


def with_password(url: str, **changes: object) -> str:
    return make_url(url).set(password=SECRET, **changes).render_as_string(hide_password=False)


@pytest.mark.parametrize("url, shown", [
    ("postgresql+psycopg2://postgres:S3CRETPW@127.0.0.1:5432/test",
     "postgresql+psycopg2://postgres:***@127.0.0.1:5432/test"),
    ("postgresql://u:S3CRETPW@h/db?sslmode=require", "postgresql://u:***@h/db?sslmode=require"),
    ("postgresql://u:S3C%40RETPW@h/db", "postgresql://u:***@h/db"),
    ("postgresql://u:S3C@RETPW@h/db", "postgresql://u:***@h/db"),  # an unencoded @
    ("mysql://u:S3CRETPW@h:not-a-port/db", "mysql://u:***@h:not-a-port/db"),  # unparseable
    ("postgresql://u@h/db", "postgresql://u@h/db"),
    ("sqlite:///runs/x.db", "sqlite:///runs/x.db"),
    ("runs/gw-tune.journal", "runs/gw-tune.journal"),
])
def test_hide_password(url, shown):
    from tuning import hide_password

    assert hide_password(url) == shown


def test_a_password_in_the_query_is_hidden_too():
    from tuning import hide_password

    assert SECRET not in hide_password(f"postgresql://u@h/db?password={SECRET}&sslmode=require")


def test_texts_and_command_lines():
    from tuning import hide_passwords
    from tuning.search._provenance import provenance
    from tuning.spec._secrets import hidden_argv

    url = f"postgresql+psycopg2://postgres:{SECRET}@127.0.0.1:5432/test"
    assert hide_passwords(f"--storage '{url}': cannot connect") == \
        "--storage 'postgresql+psycopg2://postgres:***@127.0.0.1:5432/test': cannot connect"
    argv = ["gw-tune", "--storage", url, f"--storage={url}", "--study", "x"]
    assert SECRET not in " ".join(hidden_argv(argv)) and hidden_argv(argv)[-2:] == ["--study", "x"]
    spaced = "postgresql://u:a b'c@h/db"  # one argument: the shell quoted it
    assert hidden_argv([spaced]) == ["postgresql://u:***@h/db"]
    assert SECRET not in str(provenance(["gw-tune", "--storage", url])["command"])


def run(*args, cwd: Path) -> tuple[int, str, str]:
    proc = gw_tune_subprocess(*args, cwd=cwd)
    out, err = proc.communicate(timeout=600)
    return proc.returncode, out, err


def stored_text(url: str, name: str) -> str:
    """Everything the study holds that gw-tune wrote: its attrs and every trial's."""
    storage = optuna.storages.RDBStorage(url)
    study = optuna.load_study(study_name=name, storage=storage)
    trials = [(t.user_attrs, t.system_attrs) for t in study.get_trials(deepcopy=False)]
    system = storage.get_study_system_attrs(study._study_id)
    return json.dumps([study.user_attrs, system, trials], default=str)


def files_text(folder: Path) -> str:
    return "".join(p.read_bytes().decode("utf-8", "replace") for p in folder.rglob("*")
                   if p.is_file())


@pytest.mark.slow
def test_no_command_stores_writes_or_prints_the_password(write_study, tmp_path, pg_url):
    url = with_password(pg_url)
    path = write_study(confirm={"candidates": 2, "block": 2, "blocks": 1})
    name = yaml.safe_load(path.read_text())["name"]
    printed = []
    commands = [
        ["--study", path, "--trials", 3, "--storage", url],
        [f"--storage={url}", "--study", path, "--trials", 4, "--no-confirm"],
        ["confirm", "--study", name, "--storage", url, "--blocks", 2],
        ["studies", "--storage", url], ["studies", "--storage", url, "--format", "json"],
        ["show", "--study", name, "--storage", url],
        ["show", "--study", name, "--storage", url, "--format", "yaml"],
        ["report", "--study", name, "--storage", url, "--out", tmp_path / "report"],
        ["validate", "--study", name, "--storage", url, "--draws", 2, "--format", "json"],
        ["export", "--study", name, "--storage", url, "-o", "-"],
        ["export", "--study", name, "--storage", url, "-o", tmp_path / "best.yaml"],
        ["compare", "--study", name, "--study", name, "--storage", url, "--draws", 2,
         "--out", tmp_path / "compare"],
        ["compare", "--study", name, "--storage", url, "--draws", 2, "--format", "csv"],
    ]
    for args in commands:
        code, out, err = run(*args, cwd=tmp_path)
        assert code == 0, (args, err)
        printed.append(out + err)
    assert "postgres:***@127.0.0.1" in printed[0]  # where it is stored, still said
    assert SECRET not in "".join(printed)
    assert SECRET not in stored_text(pg_url, name)
    assert "--storage postgresql+psycopg2://postgres:***@" in stored_text(pg_url, name)
    assert SECRET not in files_text(tmp_path / "report") + files_text(tmp_path / "compare")
    assert SECRET not in (tmp_path / "best.yaml").read_text()


@pytest.mark.parametrize("change", [{"database": "no_such_db_gw_tune"}, {"port": 1}],
                         ids=["wrong database", "wrong port"])
@pytest.mark.parametrize("command", ["run", "studies", "show"])
def test_connection_errors_hide_the_password(change, command, write_study, pg_url, cli):
    url = with_password(pg_url, **change)
    args = {"run": ["--study", write_study(), "--trials", 1],
            "studies": ["studies"], "show": ["show", "--study", "x"]}[command]
    code, out, err = cli(*args, "--storage", url)
    line = one_line_error(err)
    assert code == 2 and "cannot connect" in line and ":***@" in line, err
    assert SECRET not in out + err


def test_an_unsupported_url_hides_the_password(cli):
    code, _, err = cli("studies", "--storage", f"redis://u:{SECRET}@h/0")
    assert code == 2 and SECRET not in err and "redis://u:***@h/0" in one_line_error(err)


def test_a_password_an_earlier_gw_tune_stored_is_not_shown(write_study, journal, cli):
    """Studies made before the fix hold the password in their commands: reads hide it."""
    path = write_study()
    name = yaml.safe_load(path.read_text())["name"]
    assert cli("--study", path, "--trials", 1, "--storage", journal, "-q", "--no-confirm")[0] == 0
    study = optuna.load_study(study_name=name, storage=optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(journal)))
    leaked = f"gw-tune --storage postgresql://u:{SECRET}@h/db --study {name}"
    study.set_user_attr("provenance", {**study.user_attrs["provenance"], "command": leaked})
    for key in [k for k in study.user_attrs if k.startswith("session:")]:
        study.set_user_attr(key, {**study.user_attrs[key], "command": leaked})
    code, out, err = cli("show", "--study", name, "--storage", journal, "--format", "json")
    assert code == 0 and SECRET not in out and "postgresql://u:***@h/db" in out
