"""Held-out validation: the chosen set and the paper's sets on fresh draws the study never used."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
from scipy import stats

from agent import METRICS, Params, run_suite
from agent._environment import prepare_environments
from reports._data import PAPER_SETS, paper_set
from tuning._spec import StudySpec

COLUMNS = (*METRICS, "deaths")


@dataclasses.dataclass(frozen=True)
class Validation:
    seed: int
    draws: tuple[int, ...]
    per_draw: pd.DataFrame
    """One row per (set, draw): the means over the environments, and the deaths."""
    differences: pd.DataFrame
    """Paired differences chosen − paper-final over the draws: mean, sd, 95 % CI."""


def fresh_draws(spec: StudySpec, draws: int, seed: int | None) -> tuple[int, int]:
    """(seed, first draw) of `draws` draws disjoint from the study's (same seed: the draws after)."""
    if seed is None or seed == spec.suite.seed:
        return spec.suite.seed, spec.suite.draws
    return seed, 0


def validate(spec: StudySpec, chosen: Params, *, draws: int = 5, seed: int | None = None) -> Validation:
    if draws < 2:
        raise ValueError(f"`draws` must be >= 2 for a confidence interval, got {draws}")
    seed, first = fresh_draws(spec, draws, seed)
    prepare_environments(spec.suite.envs, seed=seed, draws=range(first, first + draws))
    sets = {"chosen": chosen, **{p: paper_set(spec, p) for p in PAPER_SETS}}
    frames = []
    for name, params in sets.items():
        runs = run_suite(params, iterations=spec.suite.iterations, draws=draws, seed=seed,
                         envs=spec.suite.envs, first_draw=first)
        grouped = runs.groupby("draw")
        frame = grouped[list(METRICS)].mean()
        frame["deaths"] = grouped["died"].sum().astype(int)
        frames.append(frame.reset_index().assign(set=name))
    per_draw = pd.concat(frames, ignore_index=True)[["set", "draw", *COLUMNS]]
    return Validation(seed, tuple(range(first, first + draws)), per_draw, _paired(per_draw))


def _paired(per_draw: pd.DataFrame) -> pd.DataFrame:
    a = per_draw[per_draw.set == "chosen"].set_index("draw")
    b = per_draw[per_draw.set == "paper-final"].set_index("draw")
    rows = []
    for column in COLUMNS:
        if column == "MTI":  # a speed figure: it depends on run order and load, not on the set
            continue
        diff = (a[column] - b[column]).to_numpy(dtype=float)
        n = len(diff)
        mean, sd = float(diff.mean()), float(diff.std(ddof=1))
        half = float(stats.t.ppf(0.975, n - 1) * sd / np.sqrt(n))
        rows.append({"metric": column, "chosen": float(a[column].mean()),
                     "paper-final": float(b[column].mean()), "difference": mean, "sd": sd,
                     "ci95_low": mean - half, "ci95_high": mean + half, "draws": n})
    return pd.DataFrame(rows)
