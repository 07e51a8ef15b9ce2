"""Writing output files: each replaces its target only once complete (a temporary file in the same
directory, then a rename), so a full disk or a kill leaves the old file, never a truncated one; a
folder of them (a report) likewise, built in a temporary folder beside it and swapped in."""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from tuning import ConfigError, pid_alive

FORMULA_START = ("=", "+", "-", "@", "\t", "\r")
"""Cells starting with these are formulas to a spreadsheet (CSV injection)."""


@contextlib.contextmanager
def replacing(path: Path) -> Iterator[Path]:
    """A temporary path beside `path`; on success it is fsynced and renamed over `path`."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs are ordinary files
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def _umask() -> int:
    """The process's umask, read without setting it (os.umask would, for a moment, for every
    thread): Linux's /proc/self/status, else the common 022."""
    with contextlib.suppress(OSError, ValueError, IndexError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    return 0o022


@contextlib.contextmanager
def replacing_folder(path: Path, ours: Callable[[Path], bool]) -> Iterator[Path]:
    """A new temporary folder beside `path`, filled by the block; once it is complete it takes
    `path`'s place in one step (the old folder is kept until then, and deleted after). A folder
    at `path` must be empty or `ours` (a folder this code wrote): any other is refused
    (`FolderNotOurs`), so nobody's files are deleted. Temporary folders left by killed runs
    (whose process is gone) are deleted first."""
    path = path.absolute()
    if path.exists() and not (path.is_dir() and (not any(path.iterdir()) or ours(path))):
        raise FolderNotOurs(f"{path}: the folder exists and is not one gw-tune wrote; refusing "
                            f"to replace it (remove it or choose another folder)")
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale(path)
    work = _temp_folder(path)
    try:
        os.chmod(work, 0o777 & ~_umask())  # mkdtemp makes 0700; outputs are ordinary folders
        yield work
        _sync_folder(work)
        _swap(work, path)  # `work` now holds the old folder, or is gone: deleted below
    finally:
        shutil.rmtree(work, ignore_errors=True)


class FolderNotOurs(ConfigError):
    """The output folder exists and holds something other than what would replace it."""


def _temp_prefix(path: Path) -> str:
    return f".{path.name}."


def _temp_folder(path: Path) -> Path:
    """A new empty folder beside `path`, named so `_remove_stale` knows its process."""
    return Path(tempfile.mkdtemp(prefix=f"{_temp_prefix(path)}{os.getpid()}.", suffix=".tmp",
                                 dir=path.parent))


def _remove_stale(path: Path) -> None:
    """Delete the temporary folders beside `path` whose process has ended (a kill -9)."""
    prefix = _temp_prefix(path)
    for entry in path.parent.glob(f"{prefix}*.tmp"):
        pid = entry.name[len(prefix):].split(".", 1)[0]
        if entry.is_dir() and not entry.is_symlink() and pid.isdigit() and not pid_alive(int(pid)):
            shutil.rmtree(entry, ignore_errors=True)


def _sync_folder(folder: Path) -> None:
    """fsync the folder's entries (its files were synced as written: `replacing`)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _swap(new: Path, path: Path) -> None:
    """Put folder `new` at `path`; the old folder at `path`, if any, is then at `new`. Atomic when
    there is no old folder or it is empty (rename(2)), or with Linux's renameat2 exchange; else
    two renames, with `path` missing between them."""
    try:
        os.rename(new, path)  # onto nothing, or onto an empty folder
        return
    except OSError as exc:
        if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
            raise
    if _exchange(new, path):
        return
    aside = _temp_folder(path)
    os.replace(path, aside)  # an empty folder replaced by the old one
    os.rename(new, path)
    os.rename(aside, new)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step (renameat2 RENAME_EXCHANGE); False where unsupported."""
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
        return False
    raise OSError(code, os.strerror(code), str(b))


def write_text(path: Path, text: str) -> None:
    with replacing(path) as tmp:
        tmp.write_text(text)


def write_with(path: Path, write: Callable[[Path], object]) -> None:
    """`write(tmp)` (e.g. a DataFrame's to_csv or a Figure's savefig), then the rename."""
    with replacing(path) as tmp:
        write(tmp)


def spreadsheet_safe(frame: pd.DataFrame) -> pd.DataFrame:
    """Text cells that a spreadsheet would run as a formula get a leading apostrophe."""
    def cell(value: object) -> object:
        return f"'{value}" if isinstance(value, str) and value.startswith(FORMULA_START) else value

    out = frame.copy()
    for column in out.columns:
        if out[column].dtype == object or pd.api.types.is_string_dtype(out[column]):
            out[column] = out[column].map(cell)
    return out


class OutputDir:
    """A directory of CSV tables, PNG figures and one page, each written as above; `files` lists
    what was written, in order."""

    def __init__(self, path: Path, dpi: int = 110) -> None:
        self.path, self.dpi = path, dpi
        self.files: list[str] = []
        path.mkdir(parents=True, exist_ok=True)

    def csv(self, frame: pd.DataFrame, name: str) -> None:
        write_with(self.path / name, lambda tmp: spreadsheet_safe(frame).to_csv(tmp, index=False))
        self.files.append(name)

    def png(self, fig: Figure, name: str) -> None:
        write_with(self.path / name, lambda tmp: fig.savefig(tmp, dpi=self.dpi, format="png"))
        self.files.append(name)

    def text(self, text: str, name: str) -> None:
        write_text(self.path / name, text)
        self.files.append(name)
