"""How runs stop (issue 21): SIGTERM in every phase means Ctrl-C (N2), a dead evaluator is one
line naming it (N3), a stopped one is warned of and killed after one SIGTERM (N4), a database
lost mid-run is one line saying so (N5). No test sleeps for a
moment: each waits for the state it needs (the storage, a file) and then acts."""

from __future__ import annotations

import os
import signal
import socket
import threading
from collections import Counter
from pathlib import Path

import pytest
import yaml
from optuna.trial import TrialState

from tests.conftest import one_line_error
from tuning import load_study
from tuning.storages._schema import ATTR_FAIL, ATTR_RESULT, ATTR_WORKER, SESSION_ENDED

from .conftest import TINY, gw_tune_subprocess, held
from .test_faults import (
    HELD,
    SLOW_START,
    assert_settled,
    complete_values,
    finish,
    sessions,
    two_workers_running,
    wait_for,
    workers_of,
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
    spec = load_study(str(write_study(suite=HELD)))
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
    wait_for(lambda: any(tmp_path.glob(".report.*.tmp/summary.csv")), proc,  # built aside
             what="the report's first file")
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


# ------------------------------------------------------------------- N4: a stopped evaluator

class Lines:
    """A process's stderr, read line by line as it comes (so a test can wait for a line)."""

    def __init__(self, proc) -> None:
        self.lines: list[str] = []
        self.reader = threading.Thread(target=lambda: self.lines.extend(proc.stderr), daemon=True)
        self.reader.start()

    def text(self) -> str:
        self.reader.join(timeout=60)
        return "".join(self.lines)


def pid_of(worker: str) -> int:
    return int(worker.split(":")[-2])


def holds_a_lock(pid: int) -> bool:
    """`pid` holds a flock (the run file's, for an evaluator: /proc/locks; waiters have `->`)."""
    return any(line.split()[1] == "FLOCK" and line.split()[4] == str(pid)
               for line in Path("/proc/locks").read_text().splitlines() if "->" not in line)


def stop_outside_the_run_file(pid: int, proc) -> None:
    """SIGSTOP `pid` at a moment it holds no run-file lock: stopped inside its append, it would
    hold up the healthy evaluator's next append too (both are then warned of and killed)."""
    while True:
        os.kill(pid, signal.SIGSTOP)
        wait_for(lambda: process_state(pid) == "T", proc, what="the evaluator to stop")
        if not holds_a_lock(pid):
            return
        os.kill(pid, signal.SIGCONT)


def process_state(pid: int) -> str:
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]


@pytest.mark.slow
def test_a_stopped_evaluator_is_warned_of_then_one_sigterm_ends_the_run(write_study, tmp_path):
    """SIGSTOP to one of two evaluators stalled the study silently (trials are told in order), and
    the first SIGTERM then waited forever: `timeout` and systemd lost the healthy evaluator's
    finished trials. Now a warning names it; one SIGTERM kills it after GW_TUNE_STOP_WAIT, fails
    its trial and stores every other one that finished; exit 130, one line; resume exact."""
    spec = load_study(str(write_study(suite={**TINY["suite"], "iterations": 400})))
    url = str(tmp_path / "stall.journal")
    args = ["--study", spec.path, "--trials", 40, "--workers", 2, "--storage", url, "-q",
            "--no-confirm"]
    # The healthy evaluator's trials take well under a second: it is never silent for 5 s.
    env = {**os.environ, "GW_TUNE_SILENCE_FLOOR": "2", "GW_TUNE_STOP_WAIT": "5"}
    proc = gw_tune_subprocess(*args, cwd=tmp_path, env=env)
    err = Lines(proc)
    wait_for(lambda: len(complete_values(url, spec.name)) >= 2 and len(sessions(url, spec.name))
             and len(next(iter(sessions(url, spec.name).values()))["workers"]) == 3,
             proc, what="two trials")
    stuck, healthy = workers_of(url, spec.name)
    stop_outside_the_run_file(stuck, proc)
    try:
        wait_for(lambda: any(f"warning: evaluator process {stuck} has sent nothing" in line
                             for line in err.lines), proc, what="the warning")
        stalled = complete_values(url, spec.name)
        proc.terminate()  # one SIGTERM, as `timeout` and systemd send it
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:  # it did not end: the evaluators die with it (PDEATHSIG)
            proc.kill()
    text = err.text()
    assert proc.returncode == 130, text
    line = one_line_error(text)
    assert line.startswith("Error: interrupted") and f"evaluator process {stuck} " in line, line
    assert "run the same command to continue" in line, line

    trials = trials_of(url, spec.name)
    assert not any(t.state == TrialState.RUNNING for t in trials)
    (failed,) = [t for t in trials if t.state == TrialState.FAIL]  # the one it ran; no other
    assert f"evaluator process {stuck} sent nothing" in failed.user_attrs[ATTR_FAIL]
    after = [t for t in trials if t.number > failed.number]
    assert after and all(t.state == TrialState.COMPLETE for t in after), after
    assert {pid_of(t.user_attrs[ATTR_RESULT][ATTR_WORKER]) for t in after} == {healthy}
    assert len(complete_values(url, spec.name)) > len(stalled)  # told once the stuck one went

    before = complete_values(url, spec.name)
    code, _, err_text = finish(args, tmp_path)
    assert code == 0, err_text
    assert_settled(url, spec.name, 40, before, workers=2)


def test_after_the_stop_a_stopped_evaluator_is_killed_and_its_trial_failed(write_study,
                                                                          monkeypatch):
    """The pool's part: the job it ran fails naming it, the one queued behind never ran, and
    the healthy evaluator's jobs are answered as usual."""
    import multiprocessing

    from tuning.search._search import Evaluators

    monkeypatch.setenv("GW_TUNE_STOP_WAIT", "0.5")
    stop = multiprocessing.get_context("fork").Event()
    pool = Evaluators(load_study(str(write_study(suite={**SLOW_START, "draws": 1}))), 2,
                      stop=stop)
    try:
        for job in range(3):  # 0 and 2 to the first evaluator, 1 to the second
            pool.submit(job, values())
        stuck = pool.procs[0]
        os.kill(stuck.pid, signal.SIGSTOP)
        assert pool.result(1).error is None
        stop.set()
        ran, never = pool.result(0), pool.result(2)
        assert ran.ran and f"evaluator process {stuck.pid} sent nothing" in ran.error
        assert not never.ran and stuck.exitcode == -signal.SIGKILL
        assert list(pool.killed.values()) == [ran.error] and pool.procs[1].is_alive()
    finally:
        pool.close()


@pytest.mark.parametrize("value", ["abc", "0", "-1", "inf"])
def test_a_wrong_stop_wait_is_refused_before_the_run(value, write_study, journal, cli,
                                                    monkeypatch):
    monkeypatch.setenv("GW_TUNE_STOP_WAIT", value)
    code, _, err = cli("--study", write_study(), "--trials", 1, "--storage", journal, "-q")
    assert code == 2, err
    assert one_line_error(err) == (f"Error: GW_TUNE_STOP_WAIT={value!r}: must be a positive "
                                   f"number of seconds")


@pytest.fixture
def evaluators(write_study):
    from tuning.search._search import Evaluators

    pool = Evaluators(load_study(str(write_study(suite=SLOW_START))), 2)
    yield pool
    pool.close()


def values() -> dict:
    """A point of TINY's search space, by Optuna's names (`tau_r` is searched as its gap: with
    `tau_r` the trial failed at once, and its answer could beat the kill in the test below)."""
    return {"tau_c": 3.0, "tau_r_gap": 1.0, "attentional_limit": 2, "lambda_h": 0.5}


def test_an_evaluator_killed_with_jobs_unread_is_evaluator_died(evaluators):
    """Jobs still unread in its pipe: the parent's read fails with ConnectionResetError."""
    from tuning.search._search import EvaluatorDied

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
    from tuning.search._search import EvaluatorDied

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
