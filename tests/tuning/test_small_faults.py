"""The small findings of issue 21's fault pass (N7-N10): a plain-Optuna study, a closed stdout, an
unwritable working folder, a FIFO in the environment cache."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import optuna
import pytest
import yaml

from tests.conftest import one_line_error

from .conftest import gw_tune_subprocess


@pytest.fixture
def plain_optuna_study(journal):
    """A study made by Optuna itself, with one complete trial, in a journal of its own."""
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(journal))
    study = optuna.create_study(study_name="plain", storage=storage)
    study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=1)
    return journal


def test_show_refuses_a_plain_optuna_study_like_the_other_commands(plain_optuna_study, cli):
    """N7: it failed with a TypeError from a format string."""
    for command in ("show", "report", "export"):
        extra = ["-o", "-"] if command == "export" else []
        code, out, err = cli(command, "--study", "plain", "--storage", plain_optuna_study, *extra)
        line = one_line_error(err)
        assert code == 1 and "not made by gw-tune" in line and "TypeError" not in line, err


def test_studies_lists_a_plain_optuna_study_without_a_nan(plain_optuna_study, cli):
    code, out, err = cli("studies", "--storage", plain_optuna_study)
    assert code == 0 and "NaN" not in out and "not gw-tune" in out, out
    code, out, err = cli("studies", "--storage", plain_optuna_study, "--format", "json")
    assert code == 0 and '"fingerprint": null' in out


@pytest.fixture
def stored_study(write_study, tmp_path, cli):
    path = write_study()
    url = tmp_path / "stored.journal"
    assert cli("--study", path, "--trials", 2, "--storage", url, "-q", "--no-confirm")[0] == 0
    return yaml.safe_load(path.read_text())["name"], url


@pytest.mark.parametrize("command", [["show"], ["show", "--format", "json"], ["export", "-o", "-"]])
def test_a_closed_stdout_is_a_quiet_exit(command, stored_study, tmp_path):
    """N8: `gw-tune show … | head -1`, with the reader gone before gw-tune writes (every time,
    not only when the output outgrows the pipe's buffer)."""
    name, url = stored_study
    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run([sys.executable, "-m", "gw_tune.cli", command[0], "--study", name,
                               "--storage", str(url), "-q", *command[1:]], stdout=write,
                              stderr=subprocess.PIPE, text=True, cwd=tmp_path, timeout=120)
    finally:
        os.close(write)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr


def test_a_broken_pipe_that_is_not_stdout_is_still_an_error(monkeypatch, cli):
    import gw_tune.cli

    def broken(_args):
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setitem(gw_tune.cli._COMMANDS, "studies", broken)
    code, _, err = cli("studies")
    assert code == 1 and "Broken pipe" in one_line_error(err)


@pytest.fixture
def unwritable_folder(tmp_path):
    """A folder this process may not write in: mode 555, or (for root, whom modes do not stop) a
    read-only tmpfs."""
    folder = tmp_path / "locked"
    folder.mkdir()
    folder.chmod(0o555)
    mounted = False
    if os.access(folder, os.W_OK):
        mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs",
                                  str(folder)], capture_output=True).returncode == 0
        if not mounted:
            pytest.skip("running as root and mount -t tmpfs -o ro is not permitted here")
    yield folder
    if mounted:
        subprocess.run(["umount", "-l", str(folder)], check=False)
    folder.chmod(0o755)


def test_an_unwritable_working_folder_says_runs_was_refused(write_study, unwritable_folder):
    """N9: it said `No such file or directory: 'runs/gw-tune.journal'`."""
    proc = gw_tune_subprocess("--study", write_study(), "--trials", 1, cwd=unwritable_folder)
    _, err = proc.communicate(timeout=120)
    line = one_line_error(err)
    assert proc.returncode == 1, err
    assert f"creating the folder {unwritable_folder / 'runs'} was refused" in line, line
    assert "--storage" in line and "No such file" not in line


def test_a_fifo_in_the_environment_cache_is_passed_over(tmp_path):
    """N10: a FIFO at a cache file's name blocked start-up (reading it waits for a writer): only
    regular files are opened; the environment is built, and its file written in the FIFO's
    place."""
    from agent._envstore import path_for

    cache = tmp_path / "envs"
    cache.mkdir()
    fifo = path_for(cache, "ES20M5", 11, 0)
    os.mkfifo(fifo)
    code = ("from agent import prepare_environments; "
            "prepare_environments(['ES20M5'], seed=11, draws=range(1)); print('ready')")
    try:
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              timeout=60, cwd=Path(__file__).resolve().parents[2],
                              env={**os.environ, "GW_TUNE_ENV_CACHE": str(cache)})
    except subprocess.TimeoutExpired:
        pytest.fail("start-up waited on the FIFO in the environment cache")
    assert proc.returncode == 0 and proc.stdout.strip() == "ready", proc.stderr
    assert fifo.is_file()
