"""The journal file, guarded: a torn last record is cut off before anything is appended, a
failed append leaves the file as it was, and a record damaged mid-file is refused by name.

Optuna's `JournalFileBackend` skips a partial last line when it reads and appends after it when
it writes, which buries the fragment mid-file, after which no command can read the file at all.
A crash, a kill or a full disk during a write is what leaves such a fragment.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, BinaryIO

from optuna.storages.journal import JournalFileBackend, JournalFileOpenLock

from tuning.spec import ConfigError
from tuning.storages import _schema as schema
from tuning.storages._rdb_gate import journal_operation
from tuning.storages._runfile import RunFile

_TAIL_CHUNK = 1 << 16


class JournalWriteError(OSError):
    """An append failed (a full disk, a quota); the file was rolled back to its last record."""


class JournalDamaged(ConfigError):
    """A record in the middle of the journal is not valid: the file cannot be read as it is."""


def warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr, flush=True)


class GuardedJournalBackend(JournalFileBackend):
    """`JournalFileBackend` that repairs a torn tail under the write lock and rolls back failed
    appends."""

    def __init__(self, file_path: str, lock_obj: JournalFileOpenLock, *, writable: bool = True,
                 on_repair: Callable[[str], None] = warn, run_file: RunFile | None = None) -> None:
        self._writable, self._on_repair, self._run_file = writable, on_repair, run_file
        self._path, self._write_lock = file_path, lock_obj  # ours: Optuna's attrs are private
        super().__init__(file_path, lock_obj=lock_obj)
        if writable:
            with _locked(self._write_lock):
                self._repair_tail()
        else:  # a read-only storage: what is torn is ignored (Optuna's reader skips it), not cut
            end, dropped = good_end(Path(file_path))
            if dropped:
                on_repair(f"{file_path}: {describe_fragment(dropped)} at byte {end} is ignored "
                          f"(the file is read-only, so it is not cut off)")

    def append_logs(self, logs: list[dict[str, Any]]) -> None:
        if self._run_file is not None:  # a trial's per-run bytes go first, to the run file
            logs = [self._runs_moved(log) for log in logs]
        text = "".join(json.dumps(log, separators=(",", ":")) + "\n" for log in logs).encode()
        with _locked(self._write_lock):
            end = self._repair_tail(parse_last=False)  # a crash mid-append leaves no newline
            try:
                with open(self._path, "ab") as f:
                    f.write(text)
                    f.flush()
                    os.fsync(f.fileno())
            except OSError as exc:
                _truncate(self._path, end)  # a partial record must not stay behind
                error = JournalWriteError(f"cannot write the journal {self._path}: "
                                          f"{exc.strerror or exc}; nothing was half-written (free "
                                          f"space, then run the same command to continue)")
                error.errno = exc.errno
                raise error from None

    def _runs_moved(self, log: dict[str, Any]) -> dict[str, Any]:
        """`log` with the packed runs of a trial's result (in a new trial's `user_attrs`, or a
        `user_attr` written to a claimed one) moved to the run file."""
        assert self._run_file is not None
        for key in ("user_attrs", "user_attr"):
            attrs = log.get(key)
            if isinstance(attrs, dict):
                moved = schema.runs_moved(attrs, self._run_file.store)
                if moved is not attrs:
                    log = {**log, key: moved}
        return log

    def _repair_tail(self, *, parse_last: bool = True) -> int:
        """Cut a torn last record (the lock is held: no append is in progress); the file's end."""
        end, dropped = good_end(Path(self._path), parse_last=parse_last)
        if dropped:
            _truncate(self._path, end)
            self._on_repair(f"{self._path}: cut off {describe_fragment(dropped)} at byte "
                            f"{end} (left by a crash, a kill or a full disk during a write)")
        return end


@contextlib.contextmanager
def _locked(lock: JournalFileOpenLock) -> Iterator[None]:
    """The journal's write lock held (what Optuna's appends take)."""
    lock.acquire()
    try:
        yield
    finally:
        lock.release()


def good_end(path: Path, *, parse_last: bool = True) -> tuple[int, bytes]:
    """(offset after the last complete record, the bytes after it): a torn tail is a last line
    without its newline, or (with `parse_last`) a last line that is not valid JSON (a zero-filled
    block after a crash)."""
    with open(path, "rb") as f:
        size = f.seek(0, os.SEEK_END)
        if size == 0:
            return 0, b""
        end = _last_newline(f, size) + 1  # 0 when there is none
        if end < size:
            f.seek(end)
            return end, f.read()
        if end == 0 or not parse_last:
            return end, b""
        start = _last_newline(f, end - 1) + 1
        f.seek(start)
        last = f.read(end - start)
    try:
        json.loads(last)
    except ValueError:
        return start, last
    return end, b""


def _last_newline(f: BinaryIO, before: int) -> int:
    """Offset of the last b"\\n" before `before`, or -1."""
    pos = before
    while pos > 0:
        step = min(_TAIL_CHUNK, pos)
        pos -= step
        f.seek(pos)
        found = f.read(step).rfind(b"\n")
        if found >= 0:
            return pos + found
    return -1


def _truncate(path: str, end: int) -> None:
    with open(path, "r+b") as f:
        f.truncate(end)
        f.flush()
        os.fsync(f.fileno())


def describe_fragment(fragment: bytes) -> str:
    """'a torn record (1234 bytes, SET_TRIAL_STATE_VALUES of trial id 17)' — what was lost."""
    what = []
    if (m := re.search(rb'"op_code":\s*(\d+)', fragment)) is not None:
        if (name := journal_operation(int(m[1]))) is not None:
            what.append(name)
    if (m := re.search(rb'"trial_id":\s*(\d+)', fragment)) is not None:
        what.append(f"of trial id {int(m[1])}")
    detail = f", {' '.join(what)}" if what else ""
    return f"a torn record ({len(fragment)} bytes{detail})"


def locate_damage(path: Path) -> str:
    """Where the first invalid record of a journal is, for the refusal message."""
    lines = 0
    with open(path, "rb") as f:
        for number, line in enumerate(f, start=1):
            lines = number
            try:
                json.loads(line)
            except ValueError:
                return (f"{path}: record {number} is damaged (not valid JSON), with records after "
                        f"it; gw-tune refuses to read or append to it. Keep a copy; the "
                        f"{number - 1} records before it are intact (`head -n {number - 1}` gives "
                        f"them)")
    return f"{path}: cannot be read as an Optuna journal ({lines} lines)"


def looks_like_journal(path: Path) -> bool:
    """An existing file is a journal if empty or if its first line is a JSON journal record."""
    with open(path, "rb") as f:
        head = f.read(4096)
    if not head:
        return True
    first = head.split(b"\n", 1)[0]
    return re.match(rb'\{"op_code":\s*\d+', first) is not None
