"""Processes: a SIGKILLed study resumes exactly; 3 evaluators share PostgreSQL or the journal."""

from __future__ import annotations

import os
import signal
import time
from collections import Counter

import optuna
import pytest
from optuna.trial import TrialState

from tuning import load_study
from tuning.storages._schema import worker_of

from .conftest import gw_tune_subprocess, held, wait_for

SLOWER = {"envs": ["ES100M100", "ES200M20"], "draws": 2, "iterations": 300, "seed": 5}


def trials_of(url: str, name: str) -> list[optuna.trial.FrozenTrial]:
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(url)) \
        if not url.startswith("postgresql") else optuna.storages.RDBStorage(url)
    try:
        return optuna.load_study(study_name=name, storage=storage).get_trials()
    except KeyError:
        return []


def kill_mid_search(args, cwd, url, name, min_complete=3, timeout=120.0):
    """Start gw-tune and SIGKILL it once it has stored the study's `min_complete`-th complete
    trial and holds there (`tuning._hold`), still searching: its next trials are in flight, in
    its evaluators, not yet in the storage."""
    env, hold = held(f"complete-{min_complete}", cwd)
    proc = gw_tune_subprocess(*args, cwd=cwd, env=env)
    try:
        wait_for(hold.exists, proc, timeout, what=f"{min_complete} complete trials")
        assert sum(t.state == TrialState.COMPLETE for t in trials_of(url, name)) == min_complete
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()


def test_sigkill_then_resume(write_study, tmp_path):
    """kill -9 mid-search loses only the trials in flight: nothing is left RUNNING or failed,
    the stored trials stay as they were, and the same command completes exactly the count."""
    spec = load_study(str(write_study(suite=SLOWER)))
    url = str(tmp_path / "kill.journal")
    args = ["--study", spec.path, "--trials", 12, "--storage", url, "-q"]
    kill_mid_search(args, tmp_path, url, spec.name)
    before = {t.number: t.values
              for t in trials_of(url, spec.name) if t.state == TrialState.COMPLETE}
    assert 3 <= len(before) < 12
    assert all(t.state == TrialState.COMPLETE for t in trials_of(url, spec.name))

    proc = gw_tune_subprocess(*args, cwd=tmp_path)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    trials = trials_of(url, spec.name)
    states = Counter(t.state for t in trials)
    assert states == {TrialState.COMPLETE: 12}
    after = {t.number: t.values for t in trials}
    assert all(after[n] == v for n, v in before.items()), "a completed trial was lost or changed"


@pytest.mark.parametrize("where", ["postgresql", "journal-default"])
def test_three_workers(where, write_study, tmp_path, request):
    spec = load_study(str(write_study()))
    args = ["--study", spec.path, "--trials", 15, "--workers", 3, "-q"]
    if where == "postgresql":
        url = request.getfixturevalue("pg_url")
        args += ["--storage", url]
    else:
        url = str(tmp_path / "runs" / "gw-tune.journal")  # the embedded default, relative to cwd
    proc = gw_tune_subprocess(*args, cwd=tmp_path)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    trials = trials_of(url, spec.name)
    states = Counter(t.state for t in trials)
    assert states == {TrialState.COMPLETE: 15}  # exactly the count: one sampler asks for them
    baselines = Counter(t.user_attrs.get("baseline") for t in trials if "baseline" in t.user_attrs)
    assert baselines == {"paper-final": 1, "initial": 1}
    workers = {worker_of(t) for t in trials}
    assert len(workers) == 3, "every evaluator process ran trials"
    sessions = [v for k, v in optuna.load_study(study_name=spec.name, storage=url if where ==
                "postgresql" else optuna.storages.JournalStorage(
                    optuna.storages.journal.JournalFileBackend(url))).user_attrs.items()
                if k.startswith("session:")]
    assert len(sessions) == 1 and len(sessions[0]["worker_seeds"]) == 1  # one sampler
    assert len(sessions[0]["workers"]) == 1 + 3 and sessions[0]["ended"]
    wall, cpu = sessions[0]["overhead_ms_per_trial"], sessions[0]["overhead_cpu_ms_per_trial"]
    assert 0 < cpu < wall + 5  # the parent's CPU time in its overhead, not its evaluators'
    assert sessions[0]["overhead_ms_last_100"] == pytest.approx(wall)  # 15 trials: all of them


@pytest.mark.parametrize("workers", [1, 2])
def test_ctrl_c_then_resume(workers, write_study, tmp_path):
    """SIGINT to the process group (what Ctrl-C does): the running trials finish, exit 130 with
    one line, nothing left RUNNING or failed; the same command then completes the study."""
    spec = load_study(str(write_study(suite=SLOWER)))
    url = str(tmp_path / "int.journal")
    args = ["--study", spec.path, "--trials", 60, "--workers", workers, "--storage", url, "-q"]
    proc = gw_tune_subprocess(*args, cwd=tmp_path, start_new_session=True)
    deadline = time.monotonic() + 120
    while sum(t.state == TrialState.COMPLETE for t in trials_of(url, spec.name)) < 4:
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert err.strip().splitlines()[-1].startswith("Error: interrupted"), err
    assert "Traceback" not in err, err
    states = Counter(t.state for t in trials_of(url, spec.name))
    assert states[TrialState.RUNNING] == 0 and states[TrialState.FAIL] == 0
    assert states[TrialState.COMPLETE] < 60

    proc = gw_tune_subprocess(*args, cwd=tmp_path)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    states = Counter(t.state for t in trials_of(url, spec.name))
    assert states == {TrialState.COMPLETE: 60}


def test_trial_killed_before_it_named_its_worker_is_reaped(write_study, tmp_path):
    """An orphan RUNNING trial (no worker attr) is dead once no listed worker is alive."""
    from tuning import load, open_storage
    from tuning.storages._storage import reap_dead_trials, worker_id

    spec = load_study(str(write_study()))
    url = str(tmp_path / "orphan.journal")
    proc = gw_tune_subprocess("--study", spec.path, "--trials", 3, "--storage", url, "-q",
                              cwd=tmp_path)
    assert proc.wait(timeout=120) == 0
    study = load(open_storage(url), spec.name)
    orphan = study.ask()  # RUNNING, created by no gw-tune worker
    study.set_user_attr("session:test", {"workers": [worker_id()]})  # a live worker is listed
    assert reap_dead_trials(study) == []  # it might be that live worker's: kept
    study.set_user_attr("session:test", {"workers": []})
    assert reap_dead_trials(study) == [orphan.number]  # every listed worker is dead
    trial = study.trials[orphan.number]
    assert trial.state == TrialState.FAIL and "died" in trial.user_attrs["fail_reason"]


def test_journal_lock_of_a_killed_process_is_free_at_once(tmp_path):
    """flock(2): the kernel drops a SIGKILLed holder's lock (Optuna's lock files wait 30 s)."""
    import subprocess
    import sys
    import threading

    from tuning.storages._storage import FlockLock

    path = str(tmp_path / "j.journal.flock")
    holder = subprocess.Popen([sys.executable, "-c", f"""
from tuning.storages._storage import FlockLock
import time
FlockLock({path!r}).acquire()
print("locked", flush=True)
time.sleep(60)
"""], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "locked"
    blocked = threading.Thread(target=FlockLock(path).acquire, daemon=True)
    blocked.start()
    blocked.join(timeout=0.5)
    assert blocked.is_alive(), "the lock did not exclude a second holder"
    holder.kill()
    holder.wait()
    blocked.join(timeout=5)
    assert not blocked.is_alive(), "the killed holder's lock was not released"


def test_same_seed_and_workers_give_the_same_trials(write_study, tmp_path):
    """Two evaluators finish in any order; the sampler asks and tells in a fixed one."""
    spec = load_study(str(write_study()))
    urls = [str(tmp_path / f"{i}.journal") for i in range(2)]
    for url in urls:
        proc = gw_tune_subprocess("--study", spec.path, "--trials", 16, "--workers", 2,
                                  "--storage", url, "--no-confirm", "-q", cwd=tmp_path)
        assert proc.wait(timeout=300) == 0, proc.communicate()
    runs = [[(t.params, t.values) for t in trials_of(url, spec.name)] for url in urls]
    assert len(runs[0]) == 16 and runs[0] == runs[1]


def test_workers_default_to_every_core(write_study, tmp_path):
    from agent import usable_cores

    spec = load_study(str(write_study()))
    url = str(tmp_path / "auto.journal")
    proc = gw_tune_subprocess("--study", spec.path, "--trials", 4, "--storage", url,
                              "--no-confirm", "-q", cwd=tmp_path)
    assert proc.wait(timeout=300) == 0, proc.communicate()
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(url))
    (session,) = [v for k, v in optuna.load_study(study_name=spec.name, storage=storage)
                  .user_attrs.items() if k.startswith("session:")]
    assert session["worker_count"] == usable_cores()


def test_evaluators_yield_the_cores_to_the_sampler(write_study):
    """The evaluators run at a lower priority than the parent, which feeds them all."""
    from tuning.search._search import EVALUATOR_NICENESS, Evaluators

    spec = load_study(str(write_study()))
    pool = Evaluators(spec, 2)
    try:
        mine = os.getpriority(os.PRIO_PROCESS, 0)
        wanted = min(19, mine + EVALUATOR_NICENESS)
        deadline = time.monotonic() + 30
        while any(os.getpriority(os.PRIO_PROCESS, p.pid) != wanted for p in pool.procs):
            assert time.monotonic() < deadline, "the evaluators kept the parent's priority"
            time.sleep(0.05)
        assert os.getpriority(os.PRIO_PROCESS, 0) == mine
    finally:
        pool.close()
