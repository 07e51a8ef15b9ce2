"""Writing output files: each replaces its target only once complete (a temporary file in the same
directory, then a rename), so a full disk or a kill leaves the old file, never a truncated one."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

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
