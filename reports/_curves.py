"""Happiness and weighted goodness over iterations, averaged over the agents alive at each step."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from agent import Params, suite_runs
from tuning import StudySpec


def record_series(spec: StudySpec, params: Params) -> list[tuple[np.ndarray, np.ndarray]]:
    """(happiness, WG) series of every run of the study's suite (same seeds as its trials)."""
    return [(r.series.happiness, r.series.wg)
            for _, _, r in suite_runs(params, iterations=spec.suite.iterations,
                                      draws=spec.suite.draws, seed=spec.suite.seed,
                                      envs=spec.suite.envs, record=True)]


def alive_average(runs: list[tuple[np.ndarray, np.ndarray]], iterations: int) -> pd.DataFrame:
    """Per iteration t: agents alive, mean and 25th/75th percentiles of h and WG over them [A21]."""
    h = np.full((len(runs), iterations), np.nan)
    wg = np.full_like(h, np.nan)
    for n, (hs, ws) in enumerate(runs):
        h[n, :len(hs)], wg[n, :len(ws)] = hs, ws
    alive = (~np.isnan(h)).sum(axis=0)
    frame = {"t": np.arange(1, iterations + 1), "alive": alive}
    with warnings.catch_warnings():  # steps where every agent is dead stay NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        for label, data in (("h", h), ("wg", wg)):
            frame[f"{label}_mean"] = np.nanmean(data, axis=0)
            frame[f"{label}_q25"], frame[f"{label}_q75"] = np.nanpercentile(data, [25, 75], axis=0)
    return pd.DataFrame(frame)
