"""The on-disk environment cache: one file per (seed, draw, N, m), memory-mapped and verified.

A resumed or repeated study, its confirmation draws and a report's validation draws map the files
built before instead of building again, and every process on the host shares their pages. A file
is written under a temporary name and renamed, so concurrent builders of one environment never
leave a half-written one; a file whose header, size or CRC-32 does not match is ignored (and
rebuilt by the caller). The cache lives in the platform's user cache folder (`~/.cache/gw-tune/envs`
on Linux); `GW_TUNE_ENV_CACHE` moves it (a directory) or turns it off (`off`). It is kept within
`GW_TUNE_ENV_CACHE_SIZE` (default 4 GiB) by deleting the least recently used files: a file's
modification time is set each time it is loaded, so the search's draws, used by every trial, stay
and the one-shot draws of a held-out test go first.

A file keeps what the agent reads: p_k(G) (float64, C order, (N, N, m)) and the preference ids
(int64), after a 4 KiB header (`MAGIC`, then JSON: format, build, the key, both seeds and the
CRC-32 of the data). G itself is rebuilt from its seed if asked for (`agent._environment._Grid`).
"""

from __future__ import annotations

import errno
import functools
import json
import mmap
import os
import platform
import shutil
import stat
import sys
import tempfile
import time
import zlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import platformdirs

from agent._errors import ConfigError

if TYPE_CHECKING:
    from agent._environment import Environment

FORMAT_VERSION = 1
ENV_VAR = "GW_TUNE_ENV_CACHE"
SIZE_VAR = "GW_TUNE_ENV_CACHE_SIZE"
DEFAULT_SIZE = 4 << 30
"""A main command's search draws take ~1 GiB, its race's ~5 GiB, a 200-draw test's ~10 GiB."""
UNITS = {"": 1, "b": 1, "k": 10**3, "kb": 10**3, "m": 10**6, "mb": 10**6, "g": 10**9,
         "gb": 10**9, "kib": 1 << 10, "mib": 1 << 20, "gib": 1 << 30, "tib": 1 << 40,
         "t": 10**12, "tb": 10**12}
OFF = ("off", "0", "no", "false", "none")
MAGIC = b"gw-tune environment\n"
HEADER_SIZE = 4096
DISK_RESERVE = 1 << 30
"""Free space a write must leave: the cache never takes the disk the study's storage writes to."""
STALE_SECONDS = 3600
"""Temporary files older than this were left by a killed builder (a write takes well under 1 s)."""


def default_dir() -> Path:
    """The platform's user cache folder for gw-tune's environments."""
    return platformdirs.user_cache_path("gw-tune") / "envs"


def size_limit() -> int:
    """The cache's cap in bytes: `GW_TUNE_ENV_CACHE_SIZE` (e.g. 4GiB, 500MB, 0 for no files
    kept beyond the current batch), default `DEFAULT_SIZE`."""
    value = os.environ.get(SIZE_VAR, "").strip().lower().replace(" ", "")
    if not value:
        return DEFAULT_SIZE
    number = value.rstrip("abcdefghijklmnopqrstuvwxyz")
    unit = value[len(number):]
    try:
        size = float(number)
    except ValueError:
        size = -1.0
    if unit not in UNITS or not 0 <= size < 2**63 / UNITS[unit]:
        raise ConfigError(f"{SIZE_VAR}: must be a size such as 4GiB, 500MB or 1000000000 "
                          f"(bytes), got {os.environ[SIZE_VAR]!r}")
    return int(size * UNITS[unit])


def evict(directory: Path, limit: int) -> int:
    """Delete the least recently used cache files until the cache holds at most `limit` bytes;
    returns the bytes deleted. Files another process maps stay readable by it (Linux unlinks)."""
    try:
        entries = []
        for path in directory.glob("s*-d*-*.env"):
            try:
                info = path.stat()
            except FileNotFoundError:
                continue  # evicted by another process meanwhile
            entries.append((info.st_mtime_ns, info.st_size, path))
    except OSError:
        return 0
    total = sum(size for _, size, _ in entries)
    freed = 0
    for _, size, path in sorted(entries, key=lambda e: (e[0], e[2].name)):
        if total - freed <= limit:
            break
        try:
            path.unlink()
        except FileNotFoundError:
            pass
        except OSError:
            return freed  # not ours to delete (read-only): leave the rest as it is
        freed += size
    return freed


def touch(path: Path | str) -> None:
    """Mark a file as used now (eviction deletes the least recently used first), to the
    nanosecond: the kernel's own file times tick only every few milliseconds, too coarse to order
    a batch loaded just after another was built."""
    now = time.time_ns()
    try:
        os.utime(path, ns=(now, now))
    except OSError:
        pass  # a read-only cache: eviction cannot delete there either


def cache_dir() -> Path | None:
    """The cache directory (default: `default_dir()`), or None if off."""
    value = os.environ.get(ENV_VAR)
    if value is None:
        return default_dir()
    if not value.strip() or value.strip().lower() in OFF:
        return None
    return Path(value)


def file_size(side: int, magnitudes: int) -> int:
    """Bytes of one environment's file: 8·N²·m + 8·m + the 4 KiB header."""
    return HEADER_SIZE + 8 * side * side * magnitudes + 8 * magnitudes


@functools.cache
def build_id() -> str:
    """What the cached numbers depend on beyond the key: NumPy (its sine dispatches on the CPU's
    SIMD features) and SciPy versions, the machine and its byte order. Another build rebuilds."""
    try:
        from numpy._core._multiarray_umath import (  # type: ignore[import-not-found]
            __cpu_features__ as features,
        )
    except ImportError:  # a NumPy that moved it: the version alone still separates builds
        features = {}
    import scipy  # here: opening the cache's module needs no SciPy

    simd = zlib.crc32(",".join(sorted(k for k, on in features.items() if on)).encode())
    return (f"numpy {np.__version__}, scipy {scipy.__version__}, {platform.machine()} "
            f"{sys.byteorder}, simd {simd:08x}")


def meta(name: str, seed: int, draw: int, side: int, magnitudes: int, env_seed: int,
         agent_seed: int) -> dict[str, Any]:
    """The header a file for this key must carry (besides its CRC-32)."""
    return {"format": FORMAT_VERSION, "build": build_id(), "name": name, "seed": seed,
            "draw": draw, "side": side, "magnitudes": magnitudes, "env_seed": env_seed,
            "agent_seed": agent_seed}


def path_for(directory: Path, name: str, seed: int, draw: int) -> Path:
    return directory / f"s{seed}-d{draw}-{name}.env"


def save(env: Environment, directory: Path) -> int:
    """Write `env` to the cache and return the CRC-32 of its data.

    Raises OSError (disk full or within `DISK_RESERVE` of it, read-only, no permission), leaving
    no file behind; the environment stays usable in memory.
    """
    arrays = (env.satisfaction, np.ascontiguousarray(env.pref_ids, dtype=np.int64))
    crc = 0
    for array in arrays:
        crc = zlib.crc32(array.data.cast("B"), crc)
    header = meta(env.name, env.seed, env.draw, env.side, env.magnitudes, env.env_seed,
                  env.agent_seed) | {"crc32": crc}
    directory.mkdir(parents=True, exist_ok=True)
    free, size = shutil.disk_usage(directory).free, file_size(env.side, env.magnitudes)
    if free < size + DISK_RESERVE:
        raise OSError(errno.ENOSPC, f"{free / 2**30:.1f} GiB free on its disk, and the cache "
                                    f"leaves {DISK_RESERVE / 2**30:.0f} GiB to the rest")
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".env", dir=directory)
    try:
        with os.fdopen(fd, "wb") as out:
            out.write(_header_bytes(header))
            for array in arrays:
                out.write(array.data.cast("B"))
        touch(tmp)
        os.replace(tmp, path_for(directory, env.name, env.seed, env.draw))
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return crc


def load(directory: Path, expected: dict[str, Any], *, verify: bool = True,
         crc32: int | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """(satisfaction, pref_ids) from the file for `expected`, read-only and memory-mapped;
    None if it is missing, foreign (another key, format or build), truncated or corrupted.

    verify=False skips the CRC-32 pass over the data (for a file this session just wrote, whose
    header must then carry `crc32`).
    """
    side, magnitudes = expected["side"], expected["magnitudes"]
    size = file_size(side, magnitudes)
    path = path_for(directory, expected["name"], expected["seed"], expected["draw"])
    try:
        with _open_regular(path) as file:
            header = _parse_header(file.read(HEADER_SIZE))
            if (header is None or {k: header.get(k) for k in expected} != expected
                    or (crc32 is not None and header.get("crc32") != crc32)
                    or os.fstat(file.fileno()).st_size != size):
                return None
            data = _map(file, size)
    except OSError:
        return None
    if verify and zlib.crc32(memoryview(data)[HEADER_SIZE:]) != header.get("crc32"):
        return None
    touch(path)
    cells = side * side * magnitudes
    satisfaction = np.frombuffer(data, np.float64, cells, HEADER_SIZE)
    pref_ids = np.frombuffer(data, np.int64, magnitudes, HEADER_SIZE + 8 * cells)
    return satisfaction.reshape(side, side, magnitudes), pref_ids


def _open_regular(path: Path) -> Any:
    """`path` opened for reading if it is a regular file (following symlinks); OSError if not.
    Opened without blocking, so a FIFO or a device at its name is refused, never waited on."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OSError(errno.EINVAL, "not a regular file", str(path))
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def remove_stale_temporaries(directory: Path) -> None:
    """Delete the temporary files of builders killed mid-write (they are never read)."""
    cutoff = time.time() - STALE_SECONDS
    try:
        for tmp in directory.glob(".tmp-*.env"):
            if tmp.stat().st_mtime < cutoff:
                tmp.unlink(missing_ok=True)
    except OSError:
        pass  # another process removed it first, or the directory is not ours to clean


def _header_bytes(header: dict[str, Any]) -> bytes:
    text = MAGIC + json.dumps(header, sort_keys=True).encode()
    if len(text) >= HEADER_SIZE:
        raise ValueError(f"environment header too long ({len(text)} bytes)")
    return text + b" " * (HEADER_SIZE - len(text) - 1) + b"\n"


def _parse_header(raw: bytes) -> dict[str, Any] | None:
    if len(raw) != HEADER_SIZE or not raw.startswith(MAGIC):
        return None
    try:
        header = json.loads(raw[len(MAGIC):])
    except ValueError:  # also UnicodeDecodeError
        return None
    return header if isinstance(header, dict) else None


def _map(file: Any, size: int) -> mmap.mmap | bytes:
    """The file's bytes, memory-mapped (pages shared by every process) or, if the process may map
    no more (out of file descriptors or address space), read into memory."""
    # Python < 3.13 keeps a duplicate descriptor open per mapping (up to CACHE_SIZE of them).
    untracked = {"trackfd": False} if sys.version_info >= (3, 13) else {}
    try:
        return mmap.mmap(file.fileno(), size, access=mmap.ACCESS_READ, **untracked)
    except OSError:
        file.seek(0)
        return file.read(size)
