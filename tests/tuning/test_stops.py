"""How runs stop (issue 21): SIGTERM in every phase means Ctrl-C (N2), a dead evaluator is one
line naming it (N3), a database lost mid-run is one line saying so (N5). No test sleeps for a
moment: each waits for the state it needs (the storage, a file) and then acts."""

from __future__ import annotations

import os
import signal
import socket
import threading
from collections import Counter

import pytest
import yaml
from optuna.trial import TrialState

from tests.conftest import one_line_error
from tuning import load_study
from tuning._schema import SESSION_ENDED

from .conftest import gw_tune_subprocess, held
from .test_faults import (
    SLOW_START,
    assert_settled,
    complete_values,
    finish,
    sessions,
    two_workers_running,
    wait_for,
)
from .test_workers import trials_of

SLOW_RACE = {"suite": {"envs": ["ES200M100"], "draws": 2, "iterations": 4000, "seed": 7},
             "confirm": {"candidates": 2, "block": 4, "blocks": 3}}
"""Blocks of a few seconds: a signal sent once the race has begun lands inside it."""


def interrupted(proc) -> str:
    """The one line of a run stopped by a signal, after it exited 130."""
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    line = one_line_error(err)
    assert line.startswith("Error: interrupted"), err
    return line


# ------------------------------------------------------------------- N2: SIGTERM is Ctrl-C

@pytest.mark.slow
def test_sigterm_while_the_environments_are_built(write_study, tmp_path):
    """It killed the run with 143 and no message, and left the run's record without its end."""
    spec = load_study(str(write_study(suite=SLOW_START)))
    url = str(tmp_path / "s.journal")
    env, hold = held("build", tmp_path)
    proc = gw_tune_subprocess("--study", spec.path, "--trials", 8, "--storage", url, "-q",
                              cwd=tmp_path, env=env)
    wait_for(hold.exists, proc, what="the environments' build")
    proc.terminate()
    interrupted(proc)
    (record,) = sessions(url, spec.name).values()
    assert record.get(SESSION_ENDED)
    assert not any(t.state == TrialState.RUNNING for t in trials_of(url, spec.name))


@pytest.fixture
def searched(write_study, tmp_path):
    """A study whose search is done and whose race takes a while; (path, name, url)."""
    path = write_study(**SLOW_RACE)
    url = str(tmp_path / "race.journal")
    code, _, err = finish(["--study", path, "--trials", 3, "--storage", url, "-q",
                           "--no-confirm"], tmp_path)
    assert code == 0, err
    return path, yaml.safe_load(path.read_text())["name"], url


@pytest.mark.slow
@pytest.mark.parametrize("command", ["run", "confirm"])
def test_sigterm_during_the_confirmation_race(command, searched, tmp_path):
    path, name, url = searched
    args = (["--study", path, "--trials", 3] if command == "run"
            else ["confirm", "--study", name])
    env, hold = held("block-1", tmp_path)  # the race holds once it has stored block 1
    proc = gw_tune_subprocess(*args, "--storage", url, "-q", cwd=tmp_path, env=env)
    wait_for(hold.exists, proc, what="the race's first block")
    proc.terminate()
    assert "confirmation" in interrupted(proc)
    code, out, err = finish(["confirm", "--study", name, "--storage", url, "-q"], tmp_path)
    assert code == 0 and out.startswith("pick: trial"), err  # the race resumes


@pytest.mark.slow
def test_sigterm_during_the_report(searched, tmp_path):
    _, name, url = searched
    out = tmp_path / "report"
    proc = gw_tune_subprocess("report", "--study", name, "--storage", url, "--out", out, "-q",
                              cwd=tmp_path)
    wait_for(lambda: (out / "summary.csv").exists(), proc, what="the report's first file")
    proc.terminate()
    interrupted(proc)


# ------------------------------------------------------------------- N3: a dead evaluator

@pytest.mark.slow
def test_a_killed_evaluator_is_one_line_naming_it(write_study, tmp_path):
    """What the out-of-memory killer does: SIGKILL to one evaluator. It ended with a bare
    `Connection reset by peer`, or with two lines whose counts disagreed."""
    spec, url, args, proc, pids, hold = two_workers_running(write_study, tmp_path, 12)
    os.kill(pids[0], signal.SIGKILL)
    hold.unlink()
    _, err = proc.communicate(timeout=120)
    line = one_line_error(err)
    assert proc.returncode == 1, err
    assert f"evaluator process {pids[0]} was killed by SIGKILL" in line, line
    assert "run the same command to continue" in line and len(err.splitlines()) == 1, err
    before = complete_values(url, spec.name)
    assert Counter(t.state for t in trials_of(url, spec.name))[TrialState.RUNNING] == 0
    code, _, err = finish(args, tmp_path)
    assert code == 0, err
    assert_settled(url, spec.name, 12, before, workers=2)


@pytest.fixture
def evaluators(write_study):
    from tuning._search import Evaluators

    pool = Evaluators(load_study(str(write_study(suite=SLOW_START))), 2)
    yield pool
    pool.close()


def values() -> dict:
    return {"tau_c": 3.0, "tau_r": 1.0, "attentional_limit": 2, "lambda_h": 0.5}


def test_an_evaluator_killed_with_jobs_unread_is_evaluator_died(evaluators):
    """Jobs still unread in its pipe: the parent's read fails with ConnectionResetError."""
    from tuning._search import EvaluatorDied

    victim = evaluators.procs[0]
    # Stopped, it reads nothing more: its two jobs stay unread (running, it could finish job 0
    # before the kill: the runs take milliseconds from a warm environment cache).
    os.kill(victim.pid, signal.SIGSTOP)
    for job in range(4):  # two each
        evaluators.submit(job, values())
    os.kill(victim.pid, signal.SIGKILL)
    with pytest.raises(EvaluatorDied) as died:
        evaluators.result(0)
    assert died.value.pid == victim.pid and died.value.exitcode == -signal.SIGKILL
    assert f"evaluator process {victim.pid} was killed by SIGKILL" in str(died.value)


def test_a_job_for_a_dead_evaluator_is_evaluator_died(evaluators):
    """Its pipe is closed: the send fails with BrokenPipeError."""
    from tuning._search import EvaluatorDied

    for proc in evaluators.procs:
        os.kill(proc.pid, signal.SIGKILL)
        proc.join()
    with pytest.raises(EvaluatorDied, match="killed by SIGKILL"):
        evaluators.submit(0, values())


# ------------------------------------------------------------------- N5: the database lost

class Relay:
    """A TCP relay to PostgreSQL that can be cut: for the run behind it, the database goes away
    (and comes back, at the same address, with a new relay); the shared server is untouched."""

    def __init__(self, target: tuple[str, int], port: int = 0) -> None:
        self.target = target
        self.server = socket.create_server(("127.0.0.1", port))
        self.port = self.server.getsockname()[1]
        self.sockets: list[socket.socket] = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self.server.accept()
                upstream = socket.create_connection(self.target)
            except OSError:
                return
            self.sockets += [client, upstream]
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    @staticmethod
    def _pump(source: socket.socket, sink: socket.socket) -> None:
        try:
            while data := source.recv(1 << 16):
                sink.sendall(data)
        except OSError:
            pass

    def cut(self) -> None:
        for sock in [self.server, *self.sockets]:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()


@pytest.mark.slow
def test_the_database_lost_mid_run_is_one_line_and_resumes(write_study, tmp_path, pg_url):
    from sqlalchemy.engine import make_url

    direct = make_url(pg_url)
    relay = Relay((direct.host or "127.0.0.1", direct.port or 5432))
    url = direct.set(host="127.0.0.1", port=relay.port).render_as_string(hide_password=False)
    spec = load_study(str(write_study()))
    args = ["--study", spec.path, "--trials", 60, "--storage", url, "-q", "--no-confirm"]
    proc = gw_tune_subprocess(*args, cwd=tmp_path)
    try:
        wait_for(lambda: len(complete_values(pg_url, spec.name)) >= 3, proc, what="3 trials")
    finally:
        relay.cut()
    _, err = proc.communicate(timeout=120)
    line = one_line_error(err)
    assert proc.returncode == 1, err
    assert f"lost the connection to the database {url}" in line, line
    assert "run the same command to continue" in line and "invalid data" not in line, line

    before = complete_values(pg_url, spec.name)
    back = Relay(relay.target, relay.port)  # the database is back, at the same address
    try:
        code, _, err = finish(args, tmp_path)
    finally:
        back.cut()
    assert code == 0, err
    assert_settled(pg_url, spec.name, 60, before)
