"""The held-out test: the chosen set against the paper's sets on draws no search or race has used.

One pre-stated test per objective: a two-sided paired t-test of chosen − paper-final over the
held-out draws (per-draw means over the environments) at 95 %, read as "better", "worse" or "no
detectable difference". "Better in every objective" is then an intersection–union claim: each test
at 5 % keeps the joint claim at 5 %, so no multiplicity correction is needed for it. Death rates
come with exact (Clopper–Pearson) 95 % intervals.
"""

from __future__ import annotations

import dataclasses

import pandas as pd

from agent import METRICS, Params, prepare_environments, run_suite
from reports._data import PAPER_SETS, paper_set
from tuning import HOLDOUT_FIRST_DRAW, ConfigError, StudySpec, check_options, paired, rate_interval

COLUMNS = (*METRICS, "deaths")
DEFAULT_DRAWS = 20
"""Fewer leave the paired interval on MWG at ±0.15 to ±0.3 here: too wide to tell anything."""
CONFIDENCE = 0.95


@dataclasses.dataclass(frozen=True)
class Validation:
    seed: int
    draws: tuple[int, ...]
    per_draw: pd.DataFrame
    """One row per (set, draw): the means over the environments, and the deaths."""
    differences: pd.DataFrame
    """Paired differences chosen − paper-final over the draws: mean, sd, 95 % CI, p, verdict."""
    death_rates: pd.DataFrame
    """Per set: deaths, runs, the rate and its exact 95 % interval."""
    sentence: str
    """The outcome in one plain sentence."""


def validate(spec: StudySpec, chosen: Params, *, draws: int = DEFAULT_DRAWS,
             seed: int | None = None) -> Validation:
    """Run the chosen set and the paper's sets on `draws` held-out draws (numbered from 200,000
    of the study's suite seed, or of `seed`) and test chosen against paper-final."""
    seed = spec.suite.seed if seed is None else seed
    check_validation(spec, draws, seed)
    numbers = range(HOLDOUT_FIRST_DRAW, HOLDOUT_FIRST_DRAW + draws)
    prepare_environments(spec.suite.envs, seed=seed, draws=numbers)
    sets = {"chosen": chosen, **{p: paper_set(spec, p) for p in PAPER_SETS}}
    frames, rates = [], []
    for name, params in sets.items():
        runs = run_suite(params, iterations=spec.suite.iterations, draws=draws, seed=seed,
                         envs=spec.suite.envs, first_draw=numbers[0])
        grouped = runs.groupby("draw")
        frame = grouped[list(METRICS)].mean()
        frame["deaths"] = grouped["died"].sum().astype(int)
        frames.append(frame.reset_index().assign(set=name))
        rates.append(_rate_row(name, int(runs["died"].sum()), len(runs)))
    per_draw = pd.concat(frames, ignore_index=True)[["set", "draw", *COLUMNS]]
    differences = _paired(per_draw, spec)
    return Validation(seed, tuple(numbers), per_draw, differences, pd.DataFrame(rates),
                      _sentence(differences, spec, draws, rates))


def check_draws(draws: int) -> None:
    """A held-out test needs at least two draws (for its interval)."""
    if draws < 2:
        raise ConfigError(f"--draws must be >= 2 (a confidence interval needs two), got {draws}")


def check_validation(spec: StudySpec, draws: int, seed: int | None = None) -> None:
    """What `validate` refuses: too few draws, or more than the suite's limits allow."""
    check_draws(draws)
    check_options(spec.suite.envs, draws, spec.suite.seed if seed is None else seed)


def _rate_row(name: str, deaths: int, runs: int) -> dict[str, object]:
    low, high = rate_interval(deaths, runs, CONFIDENCE)
    return {"set": name, "deaths": deaths, "runs": runs, "death rate": deaths / runs,
            "rate 95% low": low, "rate 95% high": high}


def _paired(per_draw: pd.DataFrame, spec: StudySpec) -> pd.DataFrame:
    a = per_draw[per_draw.set == "chosen"].set_index("draw")
    b = per_draw[per_draw.set == "paper-final"].set_index("draw")
    directions = {o.metric: o.direction for o in spec.objectives}
    rows = []
    for column in COLUMNS:
        if column == "MTI":  # a speed figure: it depends on run order and load, not on the set
            continue
        test = paired(a[column], b[column], CONFIDENCE)
        row = {"metric": column, "chosen": float(a[column].mean()),
               "paper-final": float(b[column].mean()), "difference": test.mean,
               "sd": float((a[column] - b[column]).std()), "ci95_low": test.low, "ci95_high": test.high,
               "p": test.p, "draws": test.n}
        if column in directions:
            row["objective"] = directions[column]
            row["verdict"] = _verdict(test.low, test.high, directions[column])
        rows.append(row)
    return pd.DataFrame(rows)


def _verdict(low: float, high: float, direction: str) -> str:
    """better / worse / no detectable difference, from the interval of chosen − paper-final."""
    if low > 0 or high < 0:
        up = low > 0
        return "better" if up == (direction == "maximize") else "worse"
    return "no detectable difference"


def _sentence(differences: pd.DataFrame, spec: StudySpec, draws: int,
              rates: list[dict[str, object]]) -> str:
    parts = []
    for o in spec.objectives:
        row = differences[differences.metric == o.metric]
        if row.empty:
            continue
        r = row.iloc[0]
        verdict = str(r.verdict)
        what = f"{'higher' if r.difference > 0 else 'lower'} {o.metric}"
        said = (f"{what} ({verdict})" if verdict != "no detectable difference"
                else f"no detectable difference in {o.metric}")
        parts.append(f"{said}: {r.difference:+.3f}, 95 % CI {r.ci95_low:+.3f} to {r.ci95_high:+.3f}")
    deaths = {row["set"]: row for row in rates}
    c, p = deaths["chosen"], deaths["paper-final"]
    return (f"On {draws} held-out draws the chosen set has " + "; ".join(parts)
            + f" against paper-final; deaths {c['deaths']} of {c['runs']} runs "
              f"({100 * c['death rate']:.1f} %, 95 % CI {100 * c['rate 95% low']:.1f}–"
              f"{100 * c['rate 95% high']:.1f} %) against {p['deaths']} "
              f"({100 * p['death rate']:.1f} %, {100 * p['rate 95% low']:.1f}–"
              f"{100 * p['rate 95% high']:.1f} %).")
