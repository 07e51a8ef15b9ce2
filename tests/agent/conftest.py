"""Shared fixtures for the agent tests: hand-built worlds whose every step can be checked by
hand."""

from __future__ import annotations

import numpy as np
import pytest

from agent import Environment, Params


def _environment(satisfaction: np.ndarray, name: str = "hand") -> Environment:
    """An Environment around a given satisfaction array p_k(G[r, c, k]).

    The grid is all zeros: `simulate` reads only the satisfaction (and the grid's shape), so a
    hand-built world states what the agent feels directly. The arrays are C-contiguous float64 and
    read-only, as `make_environment` leaves them (the kernel is compiled for that signature).
    """
    satisfaction = np.ascontiguousarray(satisfaction, dtype=np.float64)
    if satisfaction.ndim != 3 or not ((0 <= satisfaction) & (satisfaction <= 10)).all():
        raise ValueError("satisfaction must be (N, N, m) with values in [0, 10]")
    grid = np.zeros_like(satisfaction)
    pref_ids = np.zeros(satisfaction.shape[2], dtype=np.int64)
    for array in (grid, pref_ids, satisfaction):
        array.setflags(write=False)
    return Environment(name=name, grid=grid, pref_ids=pref_ids, satisfaction=satisfaction,
                       seed=0, draw=0, env_seed=0, agent_seed=0)


def _layers(side: int, *constants: float) -> np.ndarray:
    """Satisfaction of a side × side world whose magnitude k feels `constants[k]` in every cell."""
    satisfaction = np.empty((side, side, len(constants)))
    satisfaction[:, :] = constants
    return satisfaction


@pytest.fixture
def hand_env():
    """hand_env(satisfaction) → Environment; see `_environment`."""
    return _environment


@pytest.fixture
def layers():
    """layers(side, c0, c1, …) → an (side, side, m) satisfaction array, layer k constant c_k."""
    return _layers


@pytest.fixture
def initial() -> Params:
    return Params.preset("initial")


@pytest.fixture
def endless(initial) -> Params:
    """The initial set in a world where the agent cannot die (τd = 0, h clipped at 0) and does not
    tire.

    h starts at 10, so every regime is visited as a negative reward drains it.
    """
    return initial.replace(h0=10.0, fatigue=0.0, tau_d=0.0, tau_c=1.0, tau_r=2.0)
