"""Fault injection on real storages (issue 11): interrupted starts, torn journals, full disks,
shared hostnames, killed parents, hostile inputs. Each test ends as docs/faults.md's "What survives
what" table says: resumable, nothing lost, one `Error:` line and the right exit code."""

from __future__ import annotations

import json
import multiprocessing
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections import Counter
from pathlib import Path

import optuna
import pytest
import yaml
from optuna.trial import TrialState

from tests.conftest import one_line_error
from tuning import load_study, signals_held
from tuning.search._processes import STOP_SIGNALS, ending_pool
from tuning.storages._schema import SESSION_ENDED

from .conftest import TINY, gw_tune_subprocess, held, wait_for
from .test_workers import kill_mid_search, trials_of

# Slow to build (8 large grids) and to run (T = 4000): a job still running when a test acts on
# its evaluator without a hold point (tests/tuning/test_stops.py's pool tests).
SLOW_START = {"envs": ["ES200M100"], "draws": 8, "iterations": 4000, "seed": 7}
HELD = {"envs": ["ES20M5", "ES100M20"], "draws": 2, "iterations": 300, "seed": 7}
"""For runs a test stops at a hold point (`tuning._hold`): the signal lands in the phase it is
meant for however fast the run, so small worlds and short trials do."""


def storage_of(url: str) -> optuna.storages.BaseStorage:
    if url.startswith("postgresql"):
        return optuna.storages.RDBStorage(url)
    return optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(url))


def study_attrs(url: str, name: str) -> dict:
    try:
        return optuna.load_study(study_name=name, storage=storage_of(url)).user_attrs
    except KeyError:
        return {}


def sessions(url: str, name: str) -> dict:
    return {k: v for k, v in study_attrs(url, name).items() if k.startswith("session:")}


def finish(args, cwd) -> tuple[int, str, str]:
    proc = gw_tune_subprocess(*args, cwd=cwd)
    out, err = proc.communicate(timeout=600)
    return proc.returncode, out, err


def assert_settled(url: str, name: str, complete: int, before: dict[int, list[float]],
                   workers: int = 1) -> None:
    """`complete` COMPLETE trials (up to workers − 1 more), nothing RUNNING or WAITING, no earlier
    result changed."""
    trials = trials_of(url, name)
    states = Counter(t.state for t in trials)
    assert complete <= states[TrialState.COMPLETE] <= complete + workers - 1, states
    assert states[TrialState.RUNNING] == 0 and states[TrialState.WAITING] == 0, states
    after = {t.number: t.values for t in trials if t.state == TrialState.COMPLETE}
    assert all(after.get(n) == v for n, v in before.items()), "a COMPLETE trial was lost or changed"


def complete_values(url: str, name: str) -> dict[int, list[float]]:
    return {t.number: t.values for t in trials_of(url, name) if t.state == TrialState.COMPLETE}


def journal_records(path: Path) -> list[dict]:
    """Every line of the journal, parsed: fails on a torn or damaged record."""
    data = path.read_bytes()
    assert data.endswith(b"\n"), "the journal ends mid-record"
    return [json.loads(line) for line in data.splitlines()]


def pid_gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"


# ------------------------------------------------------------------- 1: interrupted start

@pytest.mark.slow
@pytest.mark.parametrize("where", ["journal", "postgresql"])
def test_interrupted_start_then_kill_then_resume(where, write_study, tmp_path, request):
    """The issue's reproduction: Ctrl-C (SIGINT at its default) while the environments are built,
    kill -9 during a trial (which is lost: nothing RUNNING is left), then the same command
    completes. The run holds where each signal must land (`tuning._hold`): a SIGINT sent once
    the session was recorded raced the build (from a warm cache the short trials could end
    first)."""
    spec = load_study(str(write_study(suite=HELD)))
    url = (request.getfixturevalue("pg_url") if where == "postgresql"
           else str(tmp_path / "s.journal"))
    args = ["--study", spec.path, "--trials", 8, "--storage", url, "-q"]

    env, hold = held("build", tmp_path)
    proc = gw_tune_subprocess(*args, cwd=tmp_path, env=env)
    wait_for(hold.exists, proc, what="the environments' build")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and one_line_error(err).startswith("Error: interrupted")
    (first,) = sessions(url, spec.name).values()
    assert isinstance(first["workers"], list) and isinstance(first["worker_seeds"], list)
    assert first.get(SESSION_ENDED)  # or later sessions would take it for another host's

    kill_mid_search(args, tmp_path, url, spec.name, min_complete=1)
    before = complete_values(url, spec.name)
    running = [t for t in trials_of(url, spec.name) if t.state == TrialState.RUNNING]
    assert all("baseline" in t.user_attrs for t in running)  # only a claimed enqueued one

    code, out, err = finish(args, tmp_path)
    assert code == 0, err
    assert_settled(url, spec.name, 8, before)


def test_a_stop_right_after_the_first_session_record_still_ends_the_session(
        write_study, journal, monkeypatch):
    """The signal of the test above, landing between the session's first record (what that test
    waits for) and the environments' build: the record must still say the session ended."""
    import tuning.search._run

    def interrupted(*_args, **_kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(tuning.search._run, "session_seed", interrupted)  # after the record
    spec = load_study(str(write_study()))
    with pytest.raises(KeyboardInterrupt):
        tuning.search._run.run_study(spec, storage_url=journal, trials=2)
    (record,) = sessions(journal, spec.name).values()
    assert record.get(SESSION_ENDED)


def test_an_old_count_shaped_session_record_does_not_block_resuming(write_study, journal, tmp_path):
    """Storages poisoned by the old two-shape session record (an int under `workers`) resume."""
    from tuning import load, open_storage

    path = write_study()
    args = ["--study", path, "--trials", 2, "--storage", journal, "-q"]
    assert finish(args, tmp_path)[0] == 0
    study = load(open_storage(journal), yaml.safe_load(path.read_text())["name"])
    study.set_user_attr("session:old", {"workers": 2, "trials": 400})
    orphan = study.ask()  # RUNNING, of no live worker
    code, out, err = finish([*args[:3], 3, *args[4:]], tmp_path)
    assert code == 0, err
    assert study.trials[orphan.number].state == TrialState.FAIL
    assert_settled(journal, study.study_name, 3, {})


# ------------------------------------------------------------------- 2: torn and damaged journals

def test_torn_journal_tail_is_cut_with_one_warning_and_resumes(write_study, tmp_path, cli):
    url = tmp_path / "torn.journal"
    path = write_study()
    name = yaml.safe_load(path.read_text())["name"]
    # No race: the journal's last record is then trial 3, written whole in one record.
    args = ["--study", path, "--trials", 4, "--storage", url, "-q", "--no-confirm"]
    assert finish(args, tmp_path)[0] == 0  # a process of its own: it is dead when the run resumes
    size = url.stat().st_size
    last = len(url.read_bytes().splitlines(keepends=True)[-1])  # the session's `ended` mark
    os.truncate(url, size - last - 40)  # trial 3's record loses its end; the mark goes
    before = complete_values(str(url), name)  # Optuna skips the torn line: 3 complete
    assert len(before) == 3

    code, out, err = cli("studies", "--storage", url, "--format", "json")
    assert code == 0
    (warning,) = [line for line in err.splitlines() if line.startswith("warning:")]
    assert "cut off a torn record" in warning and "CREATE_TRIAL" in warning
    assert str(url) in warning
    journal_records(url)  # whole records only now
    code, out, err = finish([*args[:3], 6, *args[4:]], tmp_path)
    assert code == 0, err
    assert "warning" not in err  # cut once, for good
    assert_settled(str(url), name, 6, before)
    journal_records(url)


def test_journal_damaged_mid_file_is_refused_on_reads_and_runs(write_study, tmp_path, cli):
    """What the old gw-tune made of a torn tail (a fragment followed by more records)."""
    url = tmp_path / "damaged.journal"
    path = write_study()
    assert cli("--study", path, "--trials", 2, "--storage", url, "-q")[0] == 0
    lines = url.read_bytes().splitlines(keepends=True)
    lines[5] = lines[5][: len(lines[5]) // 2]  # a fragment glued to the next record
    url.write_bytes(b"".join(lines))
    damaged = url.read_bytes()
    for args in (["studies", "--storage", url], ["--study", path, "--trials", 3, "--storage", url]):
        code, out, err = cli(*args)
        line = one_line_error(err)
        assert code == 2 and str(url) in line and "record 6 is damaged" in line, err
    assert url.read_bytes() == damaged, "a refused journal must not be written to"


@pytest.fixture
def tiny_disk(tmp_path):
    """A 256 KiB tmpfs (root only), unmounted afterwards."""
    mount = tmp_path / "disk"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mount)],
                      capture_output=True).returncode != 0:
        pytest.skip("mount -t tmpfs is not permitted here (the truncation tests cover torn tails)")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], check=False)


@pytest.mark.slow
@pytest.mark.parametrize("workers", [1, 2])
def test_full_disk_is_one_line_and_the_journal_stays_whole(workers, write_study, tiny_disk,
                                                           tmp_path):
    path = write_study()
    name = yaml.safe_load(path.read_text())["name"]
    url = tiny_disk / "full.journal"
    args = ["--study", path, "--trials", 500, "--storage", url, "--workers", workers, "-q"]
    code, out, err = finish(args, tmp_path)
    line = one_line_error(err)
    assert code == 1 and "No space left on device" in line and str(url) in line, err
    assert "Should not reach" not in err
    journal_records(url)  # no partial record on the full disk
    before = complete_values(str(url), name)
    assert before

    subprocess.run(["mount", "-o", "remount,size=16m", str(tiny_disk)], check=True)  # space freed
    wanted = len(before) + 3
    code, out, err = finish([*args[:3], wanted, *args[4:]], tmp_path)
    assert code == 0, err
    assert_settled(str(url), name, wanted, before, workers)


# ------------------------------------------------------------------- 3: shared hostnames

def test_a_worker_in_another_pid_namespace_is_not_judged_dead(tmp_path):
    """Same hostname and kernel, another PID table (a container on the host's network)."""
    from tuning.storages._storage import _alive, worker_id

    if shutil.which("unshare") is None:
        pytest.skip("no unshare(1)")
    proc = subprocess.Popen(["unshare", "--pid", "--fork", "--mount-proc", sys.executable, "-c",
                             "from tuning.storages._storage import worker_id; import time; "
                             "print(worker_id(), flush=True); time.sleep(60)"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=Path(__file__).resolve().parents[2])
    try:
        line = proc.stdout.readline().strip()
        if not line:
            pytest.skip(f"unshare --pid is not permitted here: {proc.stderr.read()}")
        host, *_, pid, _ = line.split(":")
        assert host == socket.gethostname() and int(pid) <= 3  # pid 1 or 2 inside the namespace
        assert line.split(":")[1:3] != worker_id().split(":")[1:3]
        assert _alive(line), "a live worker of another PID namespace was judged dead"
        old_style = f"{host}:{pid}:{line.split(':')[-1]}"  # what the old id held
        assert not _alive(old_style)  # the old rule judged it dead (pid 1/2 here is another one)
    finally:
        proc.kill()
        proc.wait()


@pytest.mark.slow
def test_host_and_pid_namespace_share_one_postgresql_study(write_study, tmp_path, pg_url):
    """The issue's reproduction: gw-tune inside `unshare --pid` and on the host, one database.
    The host's run holds after its first trial with its next ones in flight (RUNNING in the
    database, their pids alive but invisible from inside) while the run inside does the rest."""
    if shutil.which("unshare") is None:
        pytest.skip("no unshare(1)")
    spec = load_study(str(write_study(suite=HELD)))
    args = [sys.executable, "-m", "gw_tune.cli", "--study", spec.path, "--trials", "16",
            "--storage", pg_url, "-q"]
    repo = Path(__file__).resolve().parents[2]
    env, hold = held("complete-1", tmp_path)
    first = gw_tune_subprocess(*args[3:], cwd=tmp_path, env=env)
    try:
        wait_for(hold.exists, first, what="the first trial")
        assert any(t.state == TrialState.RUNNING for t in trials_of(pg_url, spec.name))
        inside = subprocess.run(["unshare", "--pid", "--fork", "--mount-proc", *args],
                                cwd=tmp_path, capture_output=True, text=True, timeout=600,
                                env={**os.environ, "PYTHONPATH": str(repo)})
        assert inside.returncode == 0, inside.stderr
    finally:
        hold.unlink(missing_ok=True)
    _, err = first.communicate(timeout=600)
    assert first.returncode == 0, err
    trials = trials_of(pg_url, spec.name)
    died = [t.number for t in trials if "died" in str(t.user_attrs.get("fail_reason", ""))]
    assert died == [], "a live worker's trial was failed as dead"
    workers = len(next(iter(sessions(pg_url, spec.name).values()))["workers"]) - 1
    assert 16 <= sum(t.state == TrialState.COMPLETE for t in trials) <= 16 + workers
    assert not any(t.state == TrialState.RUNNING for t in trials)
    assert all("surplus" in t.user_attrs.get("fail_reason", "")  # the held run's, once 16 were in
               for t in trials if t.state == TrialState.FAIL)


# ------------------------------------------------------------------- 4: stopping the parent

def workers_of(url: str, name: str) -> list[int]:
    """The worker pids the (single) session lists, without the parent's own (listed first)."""
    (session,) = sessions(url, name).values()
    return [int(w.split(":")[-2]) for w in session["workers"][1:]]


def two_workers_running(write_study, tmp_path, trials: int):
    """gw-tune with 2 workers, holding (`tuning._hold`) once its 2nd trial is complete, the session
    listing its workers; (spec, url, args, proc, worker pids, the hold's file: delete it to let
    the run go on)."""
    spec = load_study(str(write_study(suite=HELD)))
    url = str(tmp_path / "parent.journal")
    args = ["--study", spec.path, "--trials", trials, "--workers", 2, "--storage", url, "-q"]
    env, hold = held("complete-2", tmp_path)
    proc = gw_tune_subprocess(*args, cwd=tmp_path, env=env)
    wait_for(hold.exists, proc, what="two trials")
    assert len(next(iter(sessions(url, spec.name).values()))["workers"]) == 3
    return spec, url, args, proc, workers_of(url, spec.name), hold


@pytest.mark.slow
def test_sigterm_to_the_parent_stops_like_ctrl_c(write_study, tmp_path):
    spec, url, args, proc, pids, hold = two_workers_running(write_study, tmp_path, 60)
    proc.terminate()  # SIGTERM to the parent only, as `timeout` and `kill PID` send it
    hold.unlink()  # the signal is pending before the run can see the file gone
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and one_line_error(err).startswith("Error: interrupted"), err
    assert len(pids) == 2 and all(pid_gone(p) for p in pids)
    states = Counter(t.state for t in trials_of(url, spec.name))
    assert states[TrialState.RUNNING] == 0 and states[TrialState.FAIL] == 0


def _handler_names() -> list[str]:
    return [getattr(signal.getsignal(s), "__qualname__", str(signal.getsignal(s)))
            for s in STOP_SIGNALS]


def _report_handlers(queue) -> None:
    queue.put(_handler_names())


def test_a_stop_signal_during_a_fork_is_held_then_delivered_not_lost():
    """Python drops a KeyboardInterrupt raised in an at-fork handler; gw-tune holds the stop
    signals while it forks (a Ctrl-C right after the session record used to be ignored)."""
    handled = []
    previous = signal.signal(signal.SIGTERM, lambda *_: handled.append("SIGTERM"))
    try:
        context = multiprocessing.get_context("fork")
        queue = context.SimpleQueue()
        before = _handler_names()
        with signals_held():
            os.kill(os.getpid(), signal.SIGTERM)
            child = context.Process(target=_report_handlers, args=(queue,))
            child.start()
            assert handled == []
        child.join(30)
        assert handled == ["SIGTERM"]
        assert _handler_names() == before
        assert queue.get() == before  # the child has the real handlers: Ctrl-C and `kill` work
    finally:
        signal.signal(signal.SIGTERM, previous)


def _late_runner_swallowing_sigterm(started, mapped) -> None:
    # What a runner forked inside `signals_held` does until it has put back the real handlers:
    # the stand-in keeps a SIGTERM for the parent and the runner goes on. The second runner to
    # start is late: it waits until the first has done every job and the pool is ending.
    signal.signal(signal.SIGTERM, lambda *_: None)
    with started.get_lock():
        started.value += 1
        late = started.value == 2
    if late:
        mapped.wait(60)


def test_a_finished_pool_ends_even_if_a_late_runner_swallowed_its_sigterm():
    """`with pool:` terminates the pool with SIGTERM, takes the jobs' queue (the runners' stop
    sentinels with it) and waits for every runner: a late one in that window hung the
    confirmation race forever (two hosts racing at once, about 1 run in 30)."""
    context = multiprocessing.get_context("fork")
    started, mapped = context.Value("i", 0), context.Event()
    pool = context.Pool(2, initializer=_late_runner_swallowing_sigterm,
                        initargs=(started, mapped))
    results: list[list[int]] = []

    def run() -> None:
        with ending_pool(pool):
            results.append(pool.map(abs, [-1, -2, -3], chunksize=1))
            mapped.set()  # the late runner goes on as the pool ends

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(60)
    alive = thread.is_alive()
    if alive:  # do not leave the runners behind
        for child in multiprocessing.active_children():
            child.kill()
    assert not alive, "the pool waited for a runner that had swallowed its SIGTERM"
    assert results == [[1, 2, 3]]


@pytest.mark.slow
def test_kill_9_of_the_parent_takes_the_workers_with_it(write_study, tmp_path):
    spec, url, args, proc, pids, _ = two_workers_running(write_study, tmp_path, 12)
    proc.kill()
    proc.communicate()
    deadline = time.monotonic() + 10
    while not all(pid_gone(p) for p in pids):
        assert time.monotonic() < deadline, "the workers outlived their killed parent"
        time.sleep(0.05)
    before = complete_values(url, spec.name)
    code, out, err = finish(args, tmp_path)
    assert code == 0, err
    assert_settled(url, spec.name, 12, before, workers=2)


def test_workers_are_capped(write_study, tmp_path, cli):
    url = tmp_path / "capped.journal"
    code, out, err = cli("--study", write_study(), "--workers", 1000, "--storage", url)
    line = one_line_error(err)
    assert code == 2 and "--workers 1000" in line and "per core" in line
    assert not url.exists(), "a refused run must store nothing"


# ------------------------------------------------------------------- 5: export -o

@pytest.fixture
def small_study(write_study, tmp_path, cli):
    path = write_study(constraints={})
    url = tmp_path / "small.journal"
    assert cli("--study", path, "--trials", 3, "--storage", url, "-q")[0] == 0
    return yaml.safe_load(path.read_text())["name"], url


def test_export_never_replaces_a_file_that_is_not_an_export(small_study, tmp_path, cli):
    name, url = small_study
    stored = url.read_bytes()
    code, _, err = cli("export", "--study", name, "--storage", url, "-o", url)
    assert code == 2 and "not a gw-tune export" in one_line_error(err)
    assert url.read_bytes() == stored
    target = tmp_path / "best.yaml"
    assert cli("export", "--study", name, "--storage", url, "-o", target)[0] == 0
    # an earlier export is replaced
    assert cli("export", "--study", name, "--storage", url, "-o", target)[0] == 0
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary left


def test_export_on_a_full_disk_keeps_the_old_file(small_study, tiny_disk, cli):
    name, url = small_study
    target = tiny_disk / "best.yaml"
    assert cli("export", "--study", name, "--storage", url, "-o", target)[0] == 0
    old = target.read_bytes()
    filler = tiny_disk / "filler"
    try:  # fill the disk to the last byte
        with open(filler, "wb") as f:
            while True:
                f.write(b"\0" * 4096)
                f.flush()
    except OSError:
        pass
    code, _, err = cli("export", "--study", name, "--storage", url, "-o", target)
    assert code == 1 and "No space left" in one_line_error(err)
    assert target.read_bytes() == old


# ------------------------------------------------------------------- 6 and 10: names

@pytest.mark.parametrize("name", ["../../../elsewhere/x", "/some/dir", "..", ".", "a/b", "x" * 101,
                                  "lone\udc80surrogate", "", " spaced", "new\nline"])
def test_study_names_are_checked_where_studies_are_made(name, write_study, tmp_path, cli):
    url = tmp_path / "names.journal"
    path = tmp_path / "named.yaml"
    path.write_text(yaml.safe_dump({**TINY, "name": name}, allow_unicode=False))
    code, out, err = cli("--study", path, "--storage", url)
    assert code == 2 and "name" in one_line_error(err), err
    assert not url.exists()


def test_study_names_are_checked_where_studies_are_read(small_study, tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _, url = small_study
    for command in ("report", "show", "export"):
        extra = ["-o", "x.yaml"] if command == "export" else []
        code, _, err = cli(command, "--study", "../../escape", "--storage", url, *extra)
        assert code == 2 and "is not allowed" in one_line_error(err)
    assert not (tmp_path.parent / "escape").exists()


def test_a_stored_bad_name_does_not_break_the_listing(journal, cli):
    storage = storage_of(journal)
    optuna.create_study(study_name="bad\udc80name", storage=storage)  # made by another tool
    code, out, err = cli("studies", "--storage", journal)
    assert code == 0 and "bad\\udc80name" in out, err


# ------------------------------------------------------------------- 7: the dashboard

def test_dashboard_is_read_only_and_checks_the_host(small_study):
    from tests.reports.test_commands import free_port

    name, url = small_study
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "gw_tune.cli", "dashboard", "--study", name,
                             "--storage", str(url), "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def status(method: str, host: str) -> int:
        request = urllib.request.Request(f"http://127.0.0.1:{port}/api/studies/0", method=method,
                                         headers={"Host": host})
        try:
            with urllib.request.urlopen(request, timeout=5) as r:
                return r.status
        except urllib.error.HTTPError as exc:
            return exc.code

    try:
        assert proc.stdout.readline().startswith(f"http://127.0.0.1:{port}/")
        assert status("DELETE", f"evil.example:{port}") == 403
        assert status("GET", f"evil.example:{port}") == 403
        assert status("DELETE", f"127.0.0.1:{port}") == 405
        assert status("POST", f"localhost:{port}") == 405
        assert status("GET", f"127.0.0.1:{port}") == 200
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert [s.study_name for s in storage_of(str(url)).get_all_studies()] == [name]


# ------------------------------------------------------------------- 8: hostile study files

def _tiny(**changes) -> dict:
    data = json.loads(json.dumps(TINY))
    for dotted, value in changes.items():
        node = data
        *path, last = dotted.split(".")
        for key in path:
            node = node[key]
        node[last] = value
    return data


ALIAS_BOMB = "name: bomb\nsampler:\n  name: tpe\n  options:\n" + \
    "    a0: &a0 [x, x, x, x, x, x, x, x, x]\n" + \
    "".join(f"    a{i}: &a{i} [*a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, "
            f"*a{i - 1}, *a{i - 1}, *a{i - 1}]\n" for i in range(1, 10))

HOSTILE: dict[str, object] = {  # id → YAML text, or a study mapping
    "alias bomb": ALIAS_BOMB,
    "one alias": "name: x\nsuite: &s {draws: 2}\nfixed: *s\n",
    "deep nesting": "name: x\ndescription: " + "[" * 5000 + "]" * 5000 + "\n",
    "2 MiB file": "name: x\ndescription: " + "y" * (2 << 20) + "\n",
    "not UTF-8": b"name: \xff\xfe\n",
    "python tag": "name: !!python/object/apply:os.system [echo hi]\n",
    "draws 1e8": _tiny(**{"suite.draws": 100_000_000}),
    "draws beyond memory": _tiny(**{"suite.envs": ["ES1000M1000", "ES999M1000"],
                                    "suite.draws": 10}),
    "huge grid": _tiny(**{"suite.envs": ["ES100000M5"]}),
    "duplicate envs": _tiny(**{"suite.envs": ["ES20M5"] * 3}),
    "iterations 1e12": "name: x\nsuite: {iterations: 1e12}\n",
    "iterations as int": _tiny(**{"suite.iterations": 10**12}),
    "capacity 1e20": _tiny(**{"search.attentional_limit.high": 10**20}),
    "rate 1e20": _tiny(**{"search.lambda_h.high": 1e20}),
    "fixed rate 1e20": _tiny(**{"fixed.eta": 1e20}),
    "fixed capacity": _tiny(**{"fixed.ltm_capacity": 10**9}),
    "n_startup_trials four": _tiny(**{"sampler.options.n_startup_trials": "four"}),
    "sampler option object": _tiny(**{"sampler.options.gamma": "lambda n: n"}),
    "sampler option seed": _tiny(**{"sampler.options.seed": 3}),
    "sampler seed 2**40": _tiny(**{"sampler.seed": 2**40}),
    "suite seed 2**64": _tiny(**{"suite.seed": 2**64}),
    "description 20k": _tiny(description="d" * 20_000),
    "baseline device": _tiny(baselines=["/dev/zero"]),
    "name traversal": _tiny(name="../../x"),
    "top-level list": "- 1\n- 2\n",
    "int step 0": _tiny(**{"search.attentional_limit.step": 0}),
}


@pytest.mark.parametrize("case", list(HOSTILE), ids=list(HOSTILE))
def test_hostile_study_files_are_config_errors(case, tmp_path, cli):
    content = HOSTILE[case]
    path = tmp_path / "hostile.yaml"
    if isinstance(content, dict):
        path.write_text(yaml.safe_dump(content))
    elif isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    url = tmp_path / "hostile.journal"
    code, out, err = cli("--study", path, "--trials", 3, "--storage", url)
    line = one_line_error(err)
    assert code == 2 and str(path) in line, err
    assert not url.exists(), "a refused study must store nothing"


@pytest.mark.parametrize("args, message", [
    (["simulate", "--draws", "100000000"], "--draws"),
    (["simulate", "--iterations", "1000000000000"], "iterations"),
    (["simulate", "--envs", "ES100000M100"], "ES1000M1000"),
    (["simulate", "--envs", "ES1000M1000", "--draws", "100"], "GiB"),
    (["validate", "--draws", "100000000"], "--draws"),
])
def test_hostile_command_sizes_are_usage_errors(args, message, small_study, cli):
    name, url = small_study
    extra = ["--study", name, "--storage", url] if args[0] == "validate" else []
    code, _, err = cli(*args, *extra)
    assert code == 2 and message in one_line_error(err)


def test_yaml_1_2_floats(write_study):
    path = write_study()
    path.write_text(path.read_text().replace("low: 0.01", "low: 1e-2"))
    assert load_study(str(path)).search[3].low == 0.01


# ------------------------------------------------------------------- 9: session seeds

def test_session_ranks_differ_for_sessions_started_together():
    from tuning.search._run import session_rank

    both = {"session:a": {}, "session:b": {}}
    assert session_rank(both, "session:a") != session_rank(both, "session:b")
    assert session_rank({"session:a": {}}, "session:a") != session_rank(both, "session:b")


@pytest.mark.slow
def test_two_hosts_started_at_once_draw_different_seeds(write_study, tmp_path, pg_url):
    spec = load_study(str(write_study(baselines=[], sampler={"name": "random", "seed": 4})))
    args = ["--study", spec.path, "--trials", 20, "--storage", pg_url, "-q"]
    first = finish(args[:3] + [1] + args[4:], tmp_path)  # create the study, one trial
    assert first[0] == 0, first[2]
    procs = [gw_tune_subprocess(*args[:-1], cwd=tmp_path) for _ in range(2)]  # not quiet
    news = []
    for p in procs:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
        news += [int(n) for n in re.findall(r"(\d+) new complete trials", err)]
    assert sum(news) == 19, news  # each counts its own trials, not the other host's
    seeds = [s["worker_seeds"][0] for s in sessions(pg_url, spec.name).values()]
    assert len(seeds) == 3 and len(set(seeds)) == 3
    trials = trials_of(pg_url, spec.name)
    params = [tuple(sorted(t.params.items())) for t in trials]
    assert len(params) == len(set(params)), "two sessions repeated each other's parameter sets"
    assert sum(t.state == TrialState.COMPLETE for t in trials) == 20  # exactly, not 20 + k
    failed = [t.user_attrs["fail_reason"] for t in trials if t.state == TrialState.FAIL]
    assert all(r.startswith("surplus") for r in failed)


# ------------------------------------------------------------------- 10: smaller ones

def test_plain_optuna_writes_to_a_gw_tune_journal_without_waiting_for_a_stale_lock(
        write_study, journal, cli):
    """gw-tune's flock file was `JOURNAL.lock`, the path of Optuna's own lock file: left behind
    after every run, it made each write of plain Optuna wait its 30 s grace period and then
    delete the file a running gw-tune may hold."""
    path = write_study()
    assert cli("--study", path, "--trials", 1, "--storage", journal, "-q", "--no-confirm")[0] == 0
    assert not Path(f"{journal}.lock").exists()
    study = optuna.load_study(study_name=yaml.safe_load(path.read_text())["name"],
                              storage=storage_of(journal))
    study.set_user_attr("note", "written by plain Optuna")
    assert not Path(f"{journal}.lock").exists()  # Optuna's lock, taken and released
    assert cli("--study", path, "--trials", 2, "--storage", journal, "-q", "--no-confirm")[0] == 0


@pytest.mark.parametrize("target", ["some.txt", "/dev/null"])
def test_storage_must_be_a_journal(target, write_study, tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("some.txt").write_text("my notes\n")
    code, _, err = cli("--study", write_study(), "--storage", target)
    assert code == 2 and target in one_line_error(err)
    assert Path("some.txt").read_text() == "my notes\n"
    assert not Path("/dev/null.flock").exists() and not Path("some.txt.flock").exists()


def test_output_files_are_readable_like_any_other(tmp_path):
    from reports._files import write_text

    write_text(tmp_path / "a.txt", "x")
    mask = os.umask(0)
    os.umask(mask)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o666 & ~mask


def test_spreadsheet_formulas_are_neutralised_in_csv(tmp_path):
    import pandas as pd

    from reports._files import spreadsheet_safe, write_with

    frame = pd.DataFrame({"item": ["description", "n"], "value": ["=HYPERLINK(\"x\")", "3"]})
    write_with(tmp_path / "s.csv", lambda tmp: spreadsheet_safe(frame).to_csv(tmp, index=False))
    assert "'=HYPERLINK" in (tmp_path / "s.csv").read_text()


def test_quiet_hides_library_warnings(write_study, journal, tmp_path):
    """paper-final's tau_c (3.0) lies outside this range: Optuna warns when it is enqueued."""
    path = write_study(search={**TINY["search"],
                               "tau_c": {"type": "float", "low": 3.2, "high": 4.0}})
    loud = finish(["--study", path, "--trials", 2, "--storage", journal], tmp_path)
    assert loud[0] == 0 and "warning:" in loud[2] and "Traceback" not in loud[2], loud[2]
    quiet = finish(["--study", path, "--trials", 3, "--storage", journal, "-q"], tmp_path)
    assert quiet[0] == 0 and quiet[2] == "", quiet[2]
