"""Forked helper processes: which signals the parent alone handles, forking without losing
them, dying with the parent, and a map over forked processes (the race's blocks, the
benchmark's searches)."""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

Job = TypeVar("Job")
Result = TypeVar("Result")

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""Ctrl-C, and what `kill`, `timeout` and systemd send: both stop a study the same way."""
_PR_SET_PDEATHSIG = 1


def die_with_parent(parent: int) -> None:
    """PR_SET_PDEATHSIG: the kernel SIGKILLs this process when its parent ends (Linux)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)


_replaced: dict[signal.Signals, Any] | None = None  # the handlers `signals_held` stands in for


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """Hold Ctrl-C and SIGTERM while processes are forked, then deliver them. One that arrives
    during fork(2) is raised inside an at-fork handler (logging's lock release), where Python
    prints it and drops it: the run went on as if never interrupted. (Blocking the signals would
    not do: another thread may take one, and the main thread still runs its handler in the
    at-fork hook.) Main thread only, where Python runs signal handlers."""
    global _replaced
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    arrived: list[int] = []
    previous: dict[signal.Signals, Any] = {
        sig: signal.signal(sig, lambda signum, _frame: arrived.append(signum))
        for sig in STOP_SIGNALS}
    _replaced = previous
    try:
        yield
    finally:
        _restore(previous)
        _replaced = None
        for sig in dict.fromkeys(arrived):
            signal.raise_signal(sig)  # to the handler it was meant for


@contextlib.contextmanager
def ending_pool(pool: Any) -> Iterator[Any]:
    """A `multiprocessing` pool, closed and joined when the block ends (each runner ends on its
    sentinel), terminated if the block raises. Not `with pool:`, which terminates: a runner
    forked last inside `signals_held` may not have put back the real handlers yet, and its
    stand-in swallows the SIGTERM (the pool then waits for it forever)."""
    try:
        yield pool
    except BaseException:
        pool.terminate()
        raise
    pool.close()
    pool.join()


def forked_map(func: Callable[[Job], Result], jobs: Sequence[Job], *, cores: int,
               done: Callable[[Result], None] = lambda _: None) -> list[Result]:
    """`func` over `jobs` in up to `cores` forked processes, which share what this process built
    (environments, the compiled kernel) copy-on-write; the results in the jobs' order, so the
    caller stays deterministic, and each one to `done` as it arrives. The children ignore Ctrl-C
    (this process stops the pool) and die with it. With one core or one job: here, in order."""
    if cores < 2 or len(jobs) < 2:
        results = []
        for job in jobs:
            results.append(func(job))
            done(results[-1])
        return results
    context = multiprocessing.get_context("fork")
    with signals_held():
        pool = context.Pool(min(cores, len(jobs)), initializer=_forked_child,
                            initargs=(os.getpid(),))
    arrived: dict[int, Result] = {}
    with ending_pool(pool):
        for i, result in pool.imap_unordered(_numbered, [(func, i, job)
                                                         for i, job in enumerate(jobs)]):
            arrived[i] = result
            done(result)
    return [arrived[i] for i in range(len(jobs))]


def _numbered(task: tuple[Callable[[Any], Any], int, Any]) -> tuple[int, Any]:
    func, i, job = task
    return i, func(job)


def _forked_child(parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the pool on Ctrl-C
    die_with_parent(parent)


def _restore(handlers: dict[signal.Signals, Any]) -> None:
    for sig, handler in handlers.items():
        signal.signal(sig, signal.SIG_DFL if handler is None else handler)


def _restore_in_child() -> None:
    if _replaced is not None:  # forked inside `signals_held`: the child gets the real handlers
        _restore(_replaced)


PARENT_ONLY = "gw_tune_parent_only"
"""The attribute (true) of a SIGTERM handler that is its process's alone: a forked child dies
of SIGTERM at once instead (`Pool.terminate`, a stop of the whole group), even mid-computation,
where a Python handler would wait for the computation to return."""


def _terminate_in_child() -> None:
    if getattr(signal.getsignal(signal.SIGTERM), PARENT_ONLY, False):
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


os.register_at_fork(after_in_child=_restore_in_child)
os.register_at_fork(after_in_child=_terminate_in_child)  # after the handlers are put back
