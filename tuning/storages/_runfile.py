"""A journal's run file: its trials' packed per-run columns, beside it (`<journal>.runs`).

The journal keeps each trial's column header (names and kinds, `_columns`) and where its
bytes are in the run file; the run file holds the compressed bytes, one trial after another:

    b"gw-tune runs 1\\n", the file's id (16 bytes), then each trial's bytes, appended

so that replaying the journal (every command that opens a study does) reads about 3 KB a trial
instead of 13, and the per-run data is read only for the trials a report or a race uses. A
trial's bytes are appended and synced to disk before the journal record that points at them, so
a record never points at bytes a crash lost; bytes a crash left without a record are never read.
A run file is found by its id: every journal opened in a process registers its run file.
"""

from __future__ import annotations

import base64
import fcntl
import os
import uuid
import zlib
from pathlib import Path
from typing import Any

from tuning.storages import _columns as columns

MAGIC = b"gw-tune runs 1\n"
_HEADER = len(MAGIC) + 16
_OPEN: dict[str, Path] = {}
"""The run files opened in this process, by id (a forked process inherits them)."""
_KNOWN: set[Path] = set()
"""Every run file path a journal opened here has (some made since by other processes)."""


class RunFileError(LookupError):
    """A trial's per-run data cannot be read: its run file is missing or damaged."""


def path_for(journal: Path) -> Path:
    return journal.with_name(journal.name + ".runs")


class RunFile:
    """The run file of one journal; created with its first trial."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.id: str | None = None
        _KNOWN.add(path)
        if path.is_file() and path.stat().st_size >= _HEADER:
            self._register(_read_header(path))

    def _register(self, header: bytes) -> None:
        if not header.startswith(MAGIC):
            raise RunFileError(f"{self.path}: not a gw-tune run file")
        self.id = header[len(MAGIC):].hex()
        _OPEN[self.id] = self.path

    def ensure(self) -> None:
        """Create the file if it does not exist yet (its id then known to processes forked
        after)."""
        if self.id is None:
            self._append(b"")

    def store(self, packed: dict[str, Any]) -> dict[str, Any]:
        """Append a packed table's bytes (synced); the header that points at them, which the
        journal keeps. Safe from several processes at once."""
        raw = base64.b64decode(packed["data"])
        end = self._append(raw)
        header = {k: v for k, v in packed.items() if k != "data"}
        return {**header, "file": self.id, "at": end, "size": len(raw),
                "crc": zlib.crc32(raw)}

    def _append(self, raw: bytes) -> int:
        """Append `raw` under the file's lock, creating it first if need be; where it starts."""
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_APPEND, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)  # released by the kernel if this process dies
            end = os.fstat(fd).st_size
            try:
                if end < _HEADER:  # new (or torn while it was made): one id, written once
                    os.ftruncate(fd, 0)
                    os.write(fd, MAGIC + uuid.uuid4().bytes)
                    end = _HEADER
                self._register(os.pread(fd, _HEADER, 0))  # a file made again has a new id
                if raw:
                    os.write(fd, raw)
                    os.fdatasync(fd)
            except OSError as exc:
                os.ftruncate(fd, end)  # no partial table stays behind
                from tuning.storages._journal import JournalWriteError

                error = JournalWriteError(f"cannot write the run file {self.path}: "
                                          f"{exc.strerror or exc}; nothing was half-written "
                                          f"(free space, then run the same command to continue)")
                error.errno = exc.errno
                raise error from None
        finally:
            os.close(fd)  # and the lock with it
        return end


def _read_header(path: Path) -> bytes:
    with open(path, "rb") as f:
        return f.read(_HEADER)


def _find(file_id: str) -> Path | None:
    """The run file of id `file_id`: one opened here, or one another process made since beside a
    journal opened here (a study run by a pool of processes)."""
    if file_id not in _OPEN:
        for path in _KNOWN - set(_OPEN.values()):
            try:
                header = _read_header(path)
            except OSError:
                continue
            if header.startswith(MAGIC) and len(header) == _HEADER:
                _OPEN[header[len(MAGIC):].hex()] = path
    return _OPEN.get(file_id)


def in_file(value: Any) -> bool:
    return columns.is_packed(value) and "data" not in value and "file" in value


def unpack(value: Any) -> Any:
    """The columns of a stored table: packed in the attr, in a run file, or JSON lists."""
    if not in_file(value):
        return columns.unpack(value)
    path = _find(value["file"])
    if path is None:
        raise RunFileError(f"this trial's per-run data is in the run file `<journal>.runs` "
                           f"(id {value['file']}) that was beside its journal, and no journal "
                           f"opened here has it: copy a journal together with its .runs file")
    try:
        with open(path, "rb") as f:
            f.seek(value["at"])
            raw = f.read(value["size"])
    except OSError as exc:
        raise RunFileError(f"cannot read the run file {path}: {exc.strerror or exc}") from None
    if len(raw) != value["size"] or zlib.crc32(raw) != value["crc"]:
        raise RunFileError(f"{path}: the per-run data at byte {value['at']} is damaged "
                           f"(its checksum does not match)")
    return columns.decode(value, raw)
