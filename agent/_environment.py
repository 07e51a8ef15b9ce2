"""Grids of magnitudes and the nine-environment suite (docs/model.md §1–2), built bit for bit."""

from __future__ import annotations

import dataclasses
import numbers
import os
import re
import threading
import warnings
from collections import OrderedDict
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from agent import _envstore
from agent._errors import ConfigError
from agent._params import ALPHA, SIGMA
from agent._preferences import preference_layers
from agent._text import did_you_mean

SUITE: tuple[str, ...] = tuple(f"ES{n}M{m}" for n in (20, 100, 200) for m in (5, 20, 100))
"""The paper's nine environments, in its order."""

_NAME = re.compile(r"ES(\d+)M(\d+)")


class _Grid:
    """The `grid` field. The agent reads only p_k(G), so the caches keep only that (half the
    memory and disk): an environment made without its grid rebuilds G from `env_seed` (the same
    numbers, docs/model.md §1) the first time it is asked for."""

    def __get__(self, env: Environment | None, owner: type | None = None) -> np.ndarray | None:
        if env is None:
            return None  # the field's default: rebuild on demand
        grid = env.__dict__.get("grid")
        if grid is None:
            grid = build_grid(env.env_seed, env.side, env.magnitudes)[0]
            grid.setflags(write=False)
            env.__dict__["grid"] = grid
        return grid

    def __set__(self, env: Environment, grid: np.ndarray | None) -> None:
        env.__dict__["grid"] = grid


@dataclasses.dataclass(frozen=True, eq=False, kw_only=True, repr=False)
class Environment:
    """One grid world. Arrays are read-only: environments are cached and shared."""

    name: str
    grid: np.ndarray = _Grid()  # type: ignore[assignment]
    """G, float64 of shape (N, N, m), each layer min-max scaled to exactly [-10, 10] (built from
    `env_seed` on first use if not given)."""
    pref_ids: np.ndarray
    """Preference id of each magnitude: 0 abs_sin, 1 abs_cos, 2 sin, 3 neg_sin."""
    satisfaction: np.ndarray
    """p_k(G[r, c, k]) for every cell, precomputed once (float64, C-contiguous, (N, N, m))."""
    seed: int
    draw: int
    env_seed: int
    agent_seed: int
    """The agent seed docs/model.md §1 pairs with this (seed, draw, N, m)."""

    def __repr__(self) -> str:
        return f"Environment({self.name!r}, seed={self.seed}, draw={self.draw})"

    @property
    def side(self) -> int:
        return self.satisfaction.shape[0]

    @property
    def magnitudes(self) -> int:
        return self.satisfaction.shape[2]

    @property
    def start(self) -> tuple[int, int]:
        """The start cell (N//2, N//2) [A18]."""
        return self.side // 2, self.side // 2


def parse_name(name: str) -> tuple[int, int]:
    """(N, m) of a name like "ES100M5"; unknown names get an error with a suggestion."""
    match = _NAME.fullmatch(name) if isinstance(name, str) else None
    if match is None or (int(match[1]) < 2 or int(match[2]) < 1):
        raise ConfigError(f"unknown environment {name!r}{did_you_mean(str(name), SUITE)}; "
                         f"names are ES<side>M<magnitudes> (side >= 2), e.g. {', '.join(SUITE)}")
    return int(match[1]), int(match[2])


def derive_seeds(seed: int, draw: int, side: int, magnitudes: int) -> tuple[int, int]:
    """(environment seed, agent seed) for suite seed s, draw j and environment (N, m) (§1.1)."""
    children = np.random.SeedSequence([seed, draw, side, magnitudes]).spawn(2)
    env_seed, agent_seed = (int(c.generate_state(1, np.uint32)[0]) for c in children)
    return env_seed, agent_seed


def build_grid(env_seed: int, side: int, magnitudes: int) -> tuple[np.ndarray, np.ndarray]:
    """The grid (N, N, m) and preference ids of docs/model.md §1.2–1.4."""
    layers, pref_ids = build_layers(env_seed, side, magnitudes)
    return np.ascontiguousarray(layers.transpose(1, 2, 0)), pref_ids


def build_layers(env_seed: int, side: int, magnitudes: int) -> tuple[np.ndarray, np.ndarray]:
    """G layer by layer, (m, N, N), and the preference ids; RNG calls in the contract's order.

    Layer-major, each layer is contiguous: the filter, the scaling and the sines run faster on
    it and compute the same numbers (tests/agent/test_environment.py holds them to the contract).
    """
    from scipy.ndimage import gaussian_filter  # here: naming an environment needs no SciPy

    rng = np.random.default_rng(env_seed)
    raw = rng.standard_normal((side, side, magnitudes))
    # Each layer filtered on its own: sigma 0 on the magnitude axis skips it, and gives the same
    # numbers as a 2-D filter per layer, faster.
    smooth = gaussian_filter(np.ascontiguousarray(raw.transpose(2, 0, 1)),
                             sigma=(0, SIGMA, SIGMA), mode="reflect")
    lo, hi = smooth.min(axis=(1, 2), keepdims=True), smooth.max(axis=(1, 2), keepdims=True)
    top = smooth == hi
    # §1.3's formula -α + 2α·(x − min)/(max − min), left to right, in place. It gives exactly
    # -α at the minimum, but 2α·d/d can round to α ± 1 ulp at the maximum: pin the maximum so
    # that each layer reaches exactly ±α [D1].
    layers = np.subtract(smooth, lo, out=smooth)
    np.multiply(2 * ALPHA, layers, out=layers)
    np.divide(layers, hi - lo, out=layers)
    np.add(-ALPHA, layers, out=layers)
    layers[top] = ALPHA
    pref_ids = rng.integers(0, 4, size=magnitudes)
    return layers, pref_ids


def make_environment(name: str, *, seed: int, draw: int = 0) -> Environment:
    """The environment `name` ("ES100M5", …) of draw `draw` of the suite seeded `seed`.

    Cached: the same arguments return the same (read-only) object within a process, and the
    on-disk cache (`agent._envstore`) serves it to later processes.
    """
    parse_name(name)
    for label, value in (("seed", seed), ("draw", draw)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 0:
            raise ConfigError(f"`{label}` must be a non-negative integer, got {value!r}")
    key = (name, int(seed), int(draw))
    with _LOCK:
        if key in _CACHE:
            _CACHE.move_to_end(key)
            return _CACHE[key]
    return _remember({key: _load_or_build(key, _envstore.cache_dir())})[key]


def build_environment(name: str, seed: int, draw: int, *, with_grid: bool = True) -> Environment:
    """Build (uncached) the environment of docs/model.md §1 for (seed, draw, N, m).

    with_grid=False leaves G out (it is rebuilt if asked for): what the caches keep.
    """
    side, magnitudes = parse_name(name)
    env_seed, agent_seed = derive_seeds(seed, draw, side, magnitudes)
    layers, pref_ids = build_layers(env_seed, side, magnitudes)
    satisfaction = np.ascontiguousarray(preference_layers(layers, pref_ids).transpose(1, 2, 0))
    grid = np.ascontiguousarray(layers.transpose(1, 2, 0)) if with_grid else None
    for array in (grid, pref_ids, satisfaction):
        if array is not None:
            array.setflags(write=False)
    return Environment(name=name, grid=grid,  # type: ignore[arg-type]  # None: built on first use
                       pref_ids=pref_ids, satisfaction=satisfaction,
                       seed=seed, draw=draw, env_seed=env_seed, agent_seed=agent_seed)


CACHE_SIZE = 256
"""Environments kept per process: about 28 draws of the suite (~50 MB of p_k(G) each)."""
_CACHE: OrderedDict[tuple[str, int, int], Environment] = OrderedDict()
_LOCK = threading.Lock()


def clear_cache() -> None:
    """Forget the environments of this process (the on-disk cache stays)."""
    with _LOCK:
        _CACHE.clear()


def prepare_environments(names: Sequence[str], *, seed: int, draws: Iterable[int]) -> None:
    """Load or build (into the cache) the environments of `names` × `draws` not in memory yet.

    On one thread per core, largest first: NumPy's generator and sines, SciPy's filter, file
    writes and CRC-32 release the GIL (on 2 idle cores, 2 threads build 1.8× as fast as one).
    Each environment depends only on its own seeds, so the order of building changes nothing.
    """
    with _LOCK:
        jobs = list(dict.fromkeys((n, seed, d) for d in draws for n in names
                                  if (n, seed, d) not in _CACHE))
    if not jobs:
        return
    directory = _envstore.cache_dir()
    limit = _envstore.size_limit()  # a bad setting fails before anything is built
    if directory is not None:
        _envstore.remove_stale_temporaries(directory)
    largest_first = sorted(jobs, key=_cells, reverse=True)
    envs = dict(zip(largest_first, _map_threads(lambda key: _load_or_build(key, directory),
                                                largest_first), strict=True))
    if directory is not None:
        _envstore.evict(directory, limit)  # this batch was used last: older files go first
    _remember({key: envs[key] for key in jobs})


Key = tuple[str, int, int]
"""(name, seed, draw) of one environment."""


def _remember(envs: dict[Key, Environment]) -> dict[Key, Environment]:
    """Put `envs` in the LRU cache; the cached object wins if another thread was first."""
    with _LOCK:
        kept = {key: _CACHE.setdefault(key, env) for key, env in envs.items()}
        for key in kept:
            _CACHE.move_to_end(key)
        while len(_CACHE) > CACHE_SIZE:
            _CACHE.popitem(last=False)  # the least recently used
    return kept


def _load_or_build(key: Key, directory: Path | None) -> Environment:
    """From the on-disk cache if it holds a valid file, else built (and stored, then mapped from
    the file, so that its pages are the ones every process shares)."""
    if directory is None:
        return build_environment(*key, with_grid=False)
    if (env := _load(key, directory)) is not None:
        return env
    env = build_environment(*key, with_grid=False)
    try:
        crc32 = _envstore.save(env, directory)
    except OSError as exc:
        _warn_unstored(directory, exc)
        return env
    return _load(key, directory, crc32) or env


def _load(key: Key, directory: Path, crc32: int | None = None) -> Environment | None:
    """The environment from the on-disk cache, or None (missing, foreign or corrupted).

    With `crc32` (of a file this process just wrote) the header must carry it, and the data is
    not read again."""
    name, seed, draw = key
    side, magnitudes = parse_name(name)
    expected = _envstore.meta(name, seed, draw, side, magnitudes,
                              *derive_seeds(seed, draw, side, magnitudes))
    arrays = _envstore.load(directory, expected, verify=crc32 is None, crc32=crc32)
    if arrays is None:
        return None
    satisfaction, pref_ids = arrays
    return Environment(name=name, pref_ids=pref_ids, satisfaction=satisfaction, seed=seed,
                       draw=draw, env_seed=expected["env_seed"], agent_seed=expected["agent_seed"])


def _warn_unstored(directory: Path, error: OSError) -> None:
    reason = error.strerror or str(error)
    if reason not in _UNSTORED:
        _UNSTORED.add(reason)
        warnings.warn(f"environment cache {directory}: not written ({reason}); environments are "
                      f"built in memory (set GW_TUNE_ENV_CACHE to a writable directory, or to off)",
                      RuntimeWarning, stacklevel=2)


def _cells(key: Key) -> int:
    side, magnitudes = parse_name(key[0])
    return side * side * magnitudes


_UNSTORED: set[str] = set()


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity), at least 1."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _map_threads(func: Callable[[Key], Any], jobs: list[Key]) -> list[Any]:
    if len(jobs) < 2 or usable_cores() < 2:
        return [func(key) for key in jobs]
    with ThreadPoolExecutor(max_workers=min(len(jobs), usable_cores())) as pool:
        return list(pool.map(func, jobs))
