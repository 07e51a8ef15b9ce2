"""`forked_map`, the race's and the benchmark's map over forked processes: results in the jobs'
order whatever order they finish in, each seen as it arrives, in children that ignore Ctrl-C."""

from __future__ import annotations

import os
import signal
import time

from tuning.search._processes import forked_map


def _job(delay: float) -> tuple[float, int, bool]:
    time.sleep(delay)  # the first job finishes last: order must come from the jobs, not arrival
    return delay, os.getpid(), signal.getsignal(signal.SIGINT) is signal.SIG_IGN


def test_results_come_in_the_jobs_order_from_forked_children():
    seen: list[float] = []
    jobs = [0.3, 0.0, 0.1]
    results = forked_map(_job, jobs, cores=2, done=lambda r: seen.append(r[0]))
    assert [r[0] for r in results] == jobs
    assert sorted(seen) == sorted(jobs)
    assert all(pid != os.getpid() and ignores for _, pid, ignores in results)


def test_one_core_runs_here_in_order():
    seen: list[float] = []
    results = forked_map(_job, [0.0, 0.0], cores=1, done=lambda r: seen.append(r[0]))
    assert [pid for _, pid, _ in results] == [os.getpid()] * 2 and seen == [0.0, 0.0]
