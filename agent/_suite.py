"""The nine-environment suite: every (draw, environment) run, with common random numbers."""

from __future__ import annotations

import numbers
from collections.abc import Iterator, Sequence

import pandas as pd

from agent._environment import SUITE, make_environment, prepare_environments
from agent._errors import ConfigError
from agent._params import Params
from agent._simulate import METRICS, Result, simulate
from agent._variants import variant_flags

SUITE_COLUMNS: tuple[str, ...] = ("draw", "env", *METRICS[:-1], "MTI", "died")


def suite_runs(params: Params, *, iterations: int, draws: int, seed: int = 0,
               envs: Sequence[str] = SUITE, first_draw: int = 0, record: bool = False,
               variant: str = "full") -> Iterator[tuple[int, str, Result]]:
    """(draw, environment name, result) of every run, draws first_draw … first_draw + draws − 1.

    Environments and agent seeds depend only on (seed, draw, environment), never on `params` or
    `variant`, so every call with the same seeds sees the same grids and agents (common random
    numbers).
    """
    variant_flags(variant)  # an unknown name fails before any environment is built
    if isinstance(draws, bool) or not isinstance(draws, numbers.Integral) or draws < 1:
        raise ConfigError(f"`draws` must be an integer >= 1, got {draws!r}")
    for draw in range(first_draw, first_draw + draws):
        prepare_environments(envs, seed=seed, draws=[draw])  # a draw at a time: fits any cache
        for name in envs:
            env = make_environment(name, seed=seed, draw=draw)
            yield draw, name, simulate(env, params, seed=env.agent_seed, iterations=iterations,
                                       record=record, variant=variant)


def run_suite(params: Params, *, iterations: int, draws: int, seed: int = 0,
              envs: Sequence[str] = SUITE, first_draw: int = 0,
              variant: str = "full") -> pd.DataFrame:
    """One row per (draw, environment): draw, env, MH, MWG, FH, HSD, NI, WGFP, MTI, died.

    The runs of `suite_runs`, with its common random numbers; `variant` as in `simulate`.
    """
    rows = [{"draw": draw, "env": name, **result.metrics()}
            for draw, name, result in suite_runs(params, iterations=iterations, draws=draws,
                                                 seed=seed, envs=envs, first_draw=first_draw,
                                                 variant=variant)]
    return pd.DataFrame(rows, columns=list(SUITE_COLUMNS))
