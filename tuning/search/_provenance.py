"""Where a study's numbers came from: versions, commit, host, command."""

from __future__ import annotations

import platform
import socket
import subprocess
import sys
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

from tuning.spec import hidden_argv

PACKAGES = ("numpy", "scipy", "pandas", "numba", "optuna", "matplotlib", "pyyaml", "sqlalchemy")


def git_commit() -> str | None:
    """The commit of the gw-tune checkout, if it is one (suffix `+dirty` for local changes)."""
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                                text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain",
                                "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+dirty" if dirty else "")


def provenance(command: list[str] | None = None, **extra: object) -> dict[str, object]:
    """Versions, commit, host, date and the command line (default: this process's), its storage
    URL's password hidden."""
    versions: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "gw_tune": metadata.version("gw-tune"),
        "git_commit": git_commit(),
        "python": platform.python_version(),
        "packages": versions,
        "host": socket.gethostname(),
        "platform": platform.platform(),
        "command": " ".join(hidden_argv(command if command is not None
                                        else ["gw-tune", *sys.argv[1:]])),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        **extra,
    }
