"""Where studies live: an embedded journal file by default, or any Optuna RDB URL."""

from __future__ import annotations

import errno
import fcntl
import os
import socket
import sys
import time
import weakref
from pathlib import Path

import optuna
from optuna.storages import BaseStorage, JournalStorage, RetryHeartbeatStaleTrialCallback
from optuna.storages.journal import JournalFileOpenLock
from optuna.trial import TrialState

from tuning.spec import ConfigError, hide_password, hide_passwords
from tuning.storages import _schema as schema
from tuning.storages._journal import (
    GuardedJournalBackend,
    JournalDamaged,
    locate_damage,
    looks_like_journal,
)
from tuning.storages._rdb_gate import rdb_storage
from tuning.storages._runfile import RunFile
from tuning.storages._runfile import path_for as runs_path

DEFAULT_STORAGE = "runs/gw-tune.journal"
"""Embedded default: an Optuna journal file (no server; file-locked for several processes)."""
HEARTBEAT_INTERVAL = 5  # seconds, RDB storages only
GRACE_PERIOD = 20
MAX_RETRIES = 3
_RDB_PREFIXES = ("sqlite:", "postgresql", "mysql", "oracle", "mssql")


def is_rdb(url: str) -> bool:
    return url.startswith(_RDB_PREFIXES)


def open_storage(url: str | None, *, create: bool = True) -> optuna.storages.BaseStorage:
    """A storage for `url`: an RDB URL (heartbeat and retry on), else a journal file path.

    With create=False (commands that only read) a journal or SQLite file must already exist.
    """
    url = _checked(url)
    if url.startswith("sqlite:///"):
        file: Path | None = Path(url.removeprefix("sqlite:///"))
    else:
        file = None if is_rdb(url) else Path(url)
    if file is not None and not create and not file.is_file():
        raise LookupError(f"no storage at {file} (give --storage, or run a study first)")
    if file is not None:
        check_storage_file(file, journal=not is_rdb(url))
    if file is None or is_rdb(url):
        return _rdb(url)
    return _journal(file)


def check_storage_file(file: Path, *, journal: bool) -> None:
    """A storage path must be a regular file (or not exist yet) holding a journal or an SQLite
    database."""
    if file.is_dir():
        raise ConfigError(f"--storage {str(file)!r}: is a directory; give a journal file path")
    if file.exists() and not file.is_file():
        raise ConfigError(f"--storage {str(file)!r}: not a regular file (a device, pipe or socket)")
    if not file.exists() or file.stat().st_size == 0:
        return
    if journal and not looks_like_journal(file):
        raise ConfigError(f"--storage {str(file)!r}: this file is not an Optuna journal; "
                          f"refusing to append to it (give a new or a journal file path)")
    if not journal and file.open("rb").read(16) != b"SQLite format 3\x00":
        raise ConfigError(f"--storage {str(file)!r}: this file is not an SQLite database")


_RUN_FILES: weakref.WeakKeyDictionary[BaseStorage, RunFile] = weakref.WeakKeyDictionary()


def run_file(storage: BaseStorage) -> RunFile | None:
    """The run file of a journal `open_storage` opened (None for any other storage): where its
    trials' per-run bytes go (the evaluators write them there themselves)."""
    return _RUN_FILES.get(storage)


def _journal(file: Path) -> JournalStorage:
    """The guarded journal: a torn tail is cut (one warning line), a record damaged mid-file
    refused."""
    if not file.exists():
        _make_folder(file)
    writable = os.access(file, os.W_OK) and os.access(file.parent, os.W_OK) if file.exists() \
        else True
    try:
        runs = RunFile(runs_path(file))
        backend = GuardedJournalBackend(str(file), FlockLock(lock_path(file)), writable=writable,
                                        run_file=runs)
        storage = JournalStorage(backend)
        _RUN_FILES[storage] = runs
        return storage
    except (ValueError, UnicodeDecodeError):  # Optuna's replay met a damaged record
        raise JournalDamaged(locate_damage(file)) from None


def _make_folder(file: Path) -> None:
    """The folder of a journal about to be created (runs/ by default), or why it cannot be."""
    folder = file.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
        refused = None if os.access(folder, os.W_OK) else os.strerror(errno.EACCES)
    except OSError as exc:
        refused = exc.strerror or str(exc)
    if refused is not None:
        what = "creating the folder" if not folder.is_dir() else "writing in the folder"
        raise RuntimeError(f"cannot create the journal {file}: {what} {folder.resolve()} was "
                           f"refused ({refused}); run gw-tune in a folder you may write to, or "
                           f"give --storage (a journal file path elsewhere or a database URL)")


def lock_path(journal: Path) -> str:
    """The journal's flock file: not `JOURNAL.lock`, the file Optuna's own journal locks create
    and remove. Left behind (as flock files are), it made every write of plain Optuna to the
    journal wait out its 30 s grace period and then delete the file under a running gw-tune."""
    return f"{journal}.flock"


class FlockLock(JournalFileOpenLock):  # Optuna's public lock type; none of its workings
    """The journal's write lock as flock(2) on a side file: the kernel releases it when its holder
    dies, so a SIGKILLed worker never blocks the others. (Optuna's own lock files are left behind
    by a killed process and block every writer for their 30 s grace period.) Local disks only: on
    NFS use an RDB storage."""

    def __init__(self, path: str) -> None:
        self._path = path
        self._fd: int | None = None

    def acquire(self) -> bool:
        fd = os.open(self._path, os.O_RDWR | os.O_CREAT, 0o644)
        fcntl.flock(fd, fcntl.LOCK_EX)
        self._fd = fd
        return True

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


def _rdb(url: str) -> optuna.storages.RDBStorage:
    """RDBStorage with heartbeats (gw-tune's or Optuna's: `tuning.storages._rdb_gate`); retries the
    first-time schema creation that races between hosts."""
    import sqlalchemy.exc  # here: a journal needs neither SQLAlchemy nor the RDB layer

    kwargs = {"pool_pre_ping": True} if not url.startswith("sqlite") else None
    for attempt in range(5):
        try:
            return rdb_storage(_with_driver(url), engine_kwargs=kwargs,
                               heartbeat_interval=HEARTBEAT_INTERVAL, grace_period=GRACE_PERIOD,
                               heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(
                                   max_retry=MAX_RETRIES))
        except ImportError as exc:  # the URL's database driver (Optuna wraps its ImportError)
            raise ConfigError(f"--storage {hide_password(url)!r}: "
                              f"{_missing_driver(url, exc)}") from None
        except sqlalchemy.exc.OperationalError as exc:  # no server, wrong database or password
            raise ConfigError(f"--storage {hide_password(url)!r}: cannot connect "
                              f"({_reason(exc.orig)})") from None
        except sqlalchemy.exc.ArgumentError as exc:  # an unknown dialect or driver, a bad URL
            raise ConfigError(f"--storage {hide_password(url)!r}: not a database URL "
                              f"SQLAlchemy can use ({_reason(exc)})") from None
        except sqlalchemy.exc.SQLAlchemyError:  # concurrent CREATE TABLE: the next try sees them
            if attempt == 4:
                raise
            time.sleep(0.5 * (attempt + 1))
    raise AssertionError("unreachable")


def connection_lost(exc: BaseException) -> str | None:
    """The driver's reason when `exc`, or what it arose from, is a database connection that broke
    or could not be made again (the server stopped, went away, refuses): Optuna reports it as
    `StorageInternalError` ("invalid data in the commit"), gw-tune's own reads as SQLAlchemy's
    error. None for anything else (and at once when SQLAlchemy was never loaded: no RDB)."""
    sqlalchemy = sys.modules.get("sqlalchemy")
    if sqlalchemy is None:
        return None
    import sqlalchemy.exc  # loaded with sqlalchemy; named for the checks below

    seen: set[int] = set()
    current: BaseException | None = exc
    while current is not None and id(current) not in seen:
        seen.add(id(current))
        if isinstance(current, sqlalchemy.exc.DBAPIError) and (
                current.connection_invalidated
                or isinstance(current, (sqlalchemy.exc.OperationalError,
                                        sqlalchemy.exc.InterfaceError))):
            return _reason(current.orig)
        current = current.__cause__ if current.__cause__ is not None else (
            None if current.__suppress_context__ else current.__context__)
    return None


def _reason(exc: BaseException | None) -> str:
    """A driver's error on one line, shortened, any URL in it without its password."""
    return hide_passwords(" ".join(str(exc).split())[:200])


def _with_driver(url: str) -> str:
    """`url` with gw-tune's PostgreSQL driver named: SQLAlchemy 2.1 made psycopg 3 the driver of a
    bare `postgresql://`, where the `postgres` extra installs psycopg2 (so a bare URL failed
    with psycopg2 installed, told to install it)."""
    bare = "postgresql://"
    return "postgresql+psycopg2://" + url[len(bare):] if url.startswith(bare) else url


def _missing_driver(url: str, exc: ImportError) -> str:
    """What to install for an RDB URL whose database driver failed to import."""
    if url.startswith(("postgresql://", "postgresql+psycopg2://")):
        return "needs the `postgres` extra (psycopg2): pip install -e '.[postgres]'"
    cause = exc.__cause__ if isinstance(exc.__cause__, ImportError) else exc
    return f"its database driver is not installed ({hide_passwords(str(cause))})"


def _checked(url: str | None) -> str:
    """`url`, or the default; a URL scheme that is neither an RDB nor a file is a config error."""
    url = url or DEFAULT_STORAGE
    if "://" in url and not is_rdb(url):
        raise ConfigError(f"--storage {hide_password(url)!r}: not a supported URL; give an "
                          f"Optuna RDB URL (postgresql+psycopg2://user@host/db, "
                          f"sqlite:///file.db) or a journal file path")
    return url


def describe(url: str | None) -> str:
    """Where the study lives, for humans (checks the URL like `open_storage`); a URL's password is
    shown as `***`."""
    url = _checked(url)
    if is_rdb(url):
        return hide_password(url)
    return f"journal file {Path(url).resolve()}"


# ----------------------------------------------------------------------------- worker liveness

def worker_id(pid: int | None = None) -> str:
    """host:machine:pid-namespace:pid:start-time of this process or of `pid`.

    The hostname alone is shared by cloned VMs and by containers on the host's network; the boot
    id (one per running kernel) and the PID namespace tell which process table `pid` belongs to,
    and the start time guards against reused pids.
    """
    pid = os.getpid() if pid is None else pid
    return f"{socket.gethostname()}:{_process_table()}:{pid}:{_start_time(pid)}"


def _process_table() -> str:
    """boot-id:pid-namespace-inode: equal for two processes exactly when they share a PID table."""
    try:
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
        namespace = os.stat("/proc/self/ns/pid").st_ino
    except OSError:
        return "?:?"
    return f"{boot}:{namespace}"


def _start_time(pid: int) -> str:
    """Field 22 of /proc/PID/stat; "zombie" for a process that has exited but is not yet reaped
    (in a container whose init reaps nothing, a killed worker stays one for good)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return "zombie" if fields[0] == "Z" else fields[19]
    except (OSError, IndexError):
        return "?"


def _alive(worker: str) -> bool:
    """False only when the worker's process is surely gone: same host, same PID table, no such
    process (or another one under its pid). Workers elsewhere count as alive (the RDB heartbeat
    judges them)."""
    parts = worker.rsplit(":", 4)
    if len(parts) == 5:
        host, boot, namespace, pid_text, started = parts
        if f"{boot}:{namespace}" != _process_table() or "?" in (boot, namespace):
            return True
    elif len(parts) == 3:  # written by gw-tune before the PID table was recorded
        host, pid_text, started = parts
    else:
        return True
    if host != socket.gethostname() or not pid_text.isdigit():
        return True
    return pid_alive(int(pid_text), started)


def pid_alive(pid: int, started: str = "?") -> bool:
    """Process `pid` of this host is alive (another user's counts: it exists) and, unless
    `started` is "?", is the one that started then (not a reused pid)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return started == "?" or _start_time(pid) == started


def reap_dead_trials(study: optuna.Study, *, orphan_age: float = 120.0) -> list[int]:
    """Fail RUNNING trials whose worker process on this host is gone, and enqueue them again.

    The journal storage has no heartbeat, so this is its equivalent; on RDB storages it acts at
    once where the heartbeat would wait for its grace period. A trial killed before it recorded its
    worker (a window of a millisecond) is dead when no worker any session listed is alive (workers
    on other hosts count as alive), or once it is `orphan_age` seconds old.
    """
    reaped = []
    now = time.time()
    running = study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
    listed = schema.listed_workers(study.user_attrs) if running else []
    any_worker_alive = any(_alive(w) for w in listed)
    for trial in running:
        worker = schema.worker_of(trial)
        if worker is not None:
            dead = not _alive(worker)
        else:
            started = trial.datetime_start.timestamp() if trial.datetime_start else now
            dead = not any_worker_alive or now - started > orphan_age
        if not dead:
            continue
        try:
            schema.record_dead_worker(study, trial,
                                      f"worker {worker or '?'} died while running the trial")
            study.tell(trial.number, state=TrialState.FAIL)
        except (RuntimeError, ValueError):
            continue  # finished meanwhile
        if schema.retries(trial) < MAX_RETRIES:
            study.enqueue_trial(trial.params, user_attrs=schema.retry_attrs(trial))
        reaped.append(trial.number)
    return reaped
