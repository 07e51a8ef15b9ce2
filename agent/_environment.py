"""Grids of magnitudes and the nine-environment suite (docs/model.md §1–2), built bit for bit."""

from __future__ import annotations

import dataclasses
import numbers
import os
import re
import threading
from collections import OrderedDict
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from scipy.ndimage import gaussian_filter

from agent._params import ALPHA, SIGMA
from agent._preferences import preference_values
from agent._text import did_you_mean

SUITE: tuple[str, ...] = tuple(f"ES{n}M{m}" for n in (20, 100, 200) for m in (5, 20, 100))
"""The paper's nine environments, in its order."""

_NAME = re.compile(r"ES(\d+)M(\d+)")


@dataclasses.dataclass(frozen=True, eq=False)
class Environment:
    """One grid world. Arrays are read-only: environments are cached and shared."""

    name: str
    grid: np.ndarray
    """G, float64 of shape (N, N, m), each layer min-max scaled to exactly [-10, 10]."""
    pref_ids: np.ndarray
    """Preference id of each magnitude: 0 abs_sin, 1 abs_cos, 2 sin, 3 neg_sin."""
    satisfaction: np.ndarray
    """p_k(G[r, c, k]) for every cell, precomputed once (float64, C-contiguous, (N, N, m))."""
    seed: int
    draw: int
    env_seed: int
    agent_seed: int
    """The agent seed docs/model.md §1 pairs with this (seed, draw, N, m)."""

    @property
    def side(self) -> int:
        return self.grid.shape[0]

    @property
    def magnitudes(self) -> int:
        return self.grid.shape[2]

    @property
    def start(self) -> tuple[int, int]:
        """The start cell (N//2, N//2) [A18]."""
        return self.side // 2, self.side // 2


def parse_name(name: str) -> tuple[int, int]:
    """(N, m) of a name like "ES100M5"; unknown names get an error with a suggestion."""
    match = _NAME.fullmatch(name) if isinstance(name, str) else None
    if match is None or (int(match[1]) < 2 or int(match[2]) < 1):
        raise ValueError(f"unknown environment {name!r}{did_you_mean(str(name), SUITE)}; "
                         f"names are ES<side>M<magnitudes> (side >= 2), e.g. {', '.join(SUITE)}")
    return int(match[1]), int(match[2])


def derive_seeds(seed: int, draw: int, side: int, magnitudes: int) -> tuple[int, int]:
    """(environment seed, agent seed) for suite seed s, draw j and environment (N, m) (§1.1)."""
    children = np.random.SeedSequence([seed, draw, side, magnitudes]).spawn(2)
    env_seed, agent_seed = (int(c.generate_state(1, np.uint32)[0]) for c in children)
    return env_seed, agent_seed


def build_grid(env_seed: int, side: int, magnitudes: int) -> tuple[np.ndarray, np.ndarray]:
    """The grid and preference ids of docs/model.md §1.2–1.4, RNG calls in the contract's order."""
    rng = np.random.default_rng(env_seed)
    raw = rng.standard_normal((side, side, magnitudes))
    # Each layer filtered on its own: sigma 0 on the magnitude axis skips it, and gives the same
    # numbers as a 2-D filter per layer, faster (tests/agent/test_environment.py checks that).
    smooth = gaussian_filter(raw, sigma=(SIGMA, SIGMA, 0), mode="reflect")
    lo, hi = smooth.min(axis=(0, 1)), smooth.max(axis=(0, 1))
    grid = -ALPHA + 2 * ALPHA * (smooth - lo) / (hi - lo)  # §1.3's formula, left to right
    # It gives exactly -ALPHA at the minimum, but 2α·d/d can round to α ± 1 ulp at the maximum:
    # pin the maximum so that each layer reaches exactly ±ALPHA [D1].
    grid[smooth == hi] = ALPHA
    pref_ids = rng.integers(0, 4, size=magnitudes)
    return grid, pref_ids


def make_environment(name: str, *, seed: int, draw: int = 0) -> Environment:
    """The environment `name` ("ES100M5", …) of draw `draw` of the suite seeded `seed`.

    Cached: the same arguments return the same (read-only) object within a process.
    """
    parse_name(name)
    for label, value in (("seed", seed), ("draw", draw)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 0:
            raise ValueError(f"`{label}` must be a non-negative integer, got {value!r}")
    key = (name, int(seed), int(draw))
    with _LOCK:
        if key in _CACHE:
            _CACHE.move_to_end(key)
            return _CACHE[key]
    env = build_environment(*key)
    with _LOCK:
        env = _CACHE.setdefault(key, env)
        while len(_CACHE) > CACHE_SIZE:
            _CACHE.popitem(last=False)  # the least recently used
    return env


def build_environment(name: str, seed: int, draw: int) -> Environment:
    """Build (uncached) the environment of docs/model.md §1 for (seed, draw, N, m)."""
    side, magnitudes = parse_name(name)
    env_seed, agent_seed = derive_seeds(seed, draw, side, magnitudes)
    grid, pref_ids = build_grid(env_seed, side, magnitudes)
    satisfaction = np.ascontiguousarray(preference_values(grid, pref_ids))
    for array in (grid, pref_ids, satisfaction):
        array.setflags(write=False)
    return Environment(name=name, grid=grid, pref_ids=pref_ids, satisfaction=satisfaction,
                       seed=seed, draw=draw, env_seed=env_seed, agent_seed=agent_seed)


CACHE_SIZE = 256
"""Environments kept per process: about 28 draws of the suite (~100 MB each)."""
_CACHE: OrderedDict[tuple[str, int, int], Environment] = OrderedDict()
_LOCK = threading.Lock()


def clear_cache() -> None:
    with _LOCK:
        _CACHE.clear()


def prepare_environments(names: Sequence[str], *, seed: int, draws: Iterable[int]) -> None:
    """Build (into the cache) the environments of `names` × `draws` not built yet, on all cores.

    NumPy's generator, SciPy's filter and the sines release the GIL, so threads suffice; each
    environment depends only on its own seeds, so the order of building changes nothing.
    """
    with _LOCK:
        jobs = [(n, d) for d in draws for n in names if (n, seed, d) not in _CACHE]
    if len(jobs) < 2:
        return
    with ThreadPoolExecutor(max_workers=min(len(jobs), os.cpu_count() or 1)) as pool:
        list(pool.map(lambda job: make_environment(job[0], seed=seed, draw=job[1]), jobs))
