"""Preference functions p_k: [-10, 10] → [0, 10], 0 the worst (docs/model.md §2)."""

from __future__ import annotations

import numpy as np


def abs_sin(x: np.ndarray) -> np.ndarray:
    """Likes extremes."""
    return np.abs(10 * np.sin(x / 10 * np.pi / 2))


def abs_cos(x: np.ndarray) -> np.ndarray:
    """Likes values near 0."""
    return np.abs(10 * np.cos(x / 10 * np.pi / 2))


def sin(x: np.ndarray) -> np.ndarray:
    """Likes high values."""
    return 5 + 5 * np.sin(x / 10 * np.pi / 2)


def neg_sin(x: np.ndarray) -> np.ndarray:
    """Likes low values: the mirror of `sin` [A24]."""
    return 5 - 5 * np.sin(x / 10 * np.pi / 2)


_BY_ID = (abs_sin, abs_cos, sin, neg_sin)
PREFERENCES: tuple[str, ...] = tuple(f.__name__ for f in _BY_ID)
"""Names by preference id (docs/model.md §1.4: 0 abs_sin, 1 abs_cos, 2 sin, 3 neg_sin)."""


def preference_values(grid: np.ndarray, pref_ids: np.ndarray) -> np.ndarray:
    """p_k(G[..., k]) for every magnitude k, same shape as `grid`."""
    out = np.empty_like(grid, dtype=np.float64)
    for k, pid in enumerate(pref_ids):
        out[..., k] = _BY_ID[int(pid)](grid[..., k])
    return out


def preference_layers(layers: np.ndarray, pref_ids: np.ndarray) -> np.ndarray:
    """p_k(layers[k]) for every magnitude k of a layer-major (m, N, N) grid: the numbers of
    `preference_values`, faster, since each layer is contiguous."""
    out = np.empty_like(layers, dtype=np.float64)
    for k, pid in enumerate(pref_ids):
        out[k] = _BY_ID[int(pid)](layers[k])
    return out
