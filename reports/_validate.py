"""The held-out test: the chosen set against the paper's sets on draws no search or race has used.

One pre-stated test per objective: a two-sided paired t-test of chosen − paper-final over the
held-out draws (per-draw means over the environments) at 95 %, read as "better", "worse" or "no
detectable difference". "Better in every objective" is then an intersection–union claim: each test
at 5 % keeps the joint claim at 5 %, so no multiplicity correction is needed for it. Death rates
come with exact (Clopper–Pearson) 95 % intervals, and each difference with the smallest one these
draws would detect (80 % power): a "no detectable difference" then says how large a difference
could hide. The test is stored in the study (`held_out_test`), so the report, `show` and a second
`validate` read it back instead of running it again.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import optuna
import pandas as pd
from scipy import stats

from agent import METRICS, Params, prepare_environments, run_suite
from reports._data import PAPER_SETS, paper_set
from tuning import (
    HOLDOUT_FIRST_DRAW,
    ConfigError,
    StudySpec,
    check_options,
    paired,
    rate_interval,
    stored_holdout,
    trial_params,
    write_holdout,
)

COLUMNS = (*METRICS, "deaths")
DEFAULT_DRAWS = 200
"""A paired difference between two good sets varies by ~0.3–0.4 a draw: 200 draws detect about
0.06–0.08 (80 % power), the size of what tuning gains; 20 left the interval at ±0.15 to ±0.3."""
CONFIDENCE = 0.95
POWER = 0.80
CHUNK = 20
"""Draws built and run at a time: a draw's nine worlds take ~50 MB, so memory stays bounded."""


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
    trial: int | None = None
    """The study's trial that was tested (None for a parameter set from elsewhere)."""

    def headline(self) -> str:
        """The answer in one sentence: is the pick better than paper-final, and by how much."""
        return headline(self)

    def to_record(self) -> dict[str, Any]:
        """JSON-ready, for the study's user attrs (`from_record` reads it back)."""
        return {"seed": self.seed, "draws": [self.draws[0], len(self.draws)],
                "per_draw": self.per_draw.to_dict(orient="split", index=False),
                "differences": self.differences.to_dict(orient="records"),
                "death_rates": self.death_rates.to_dict(orient="records"),
                "sentence": self.sentence, "trial": self.trial, "headline": self.headline()}

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> Validation:
        first, count = record["draws"]
        split = record["per_draw"]
        return cls(record["seed"], tuple(range(first, first + count)),
                   pd.DataFrame(split["data"], columns=split["columns"]),
                   pd.DataFrame(record["differences"]), pd.DataFrame(record["death_rates"]),
                   record["sentence"], record.get("trial"))


def validate(spec: StudySpec, chosen: Params, *, draws: int = DEFAULT_DRAWS,
             seed: int | None = None, first_draw: int = HOLDOUT_FIRST_DRAW) -> Validation:
    """Run the chosen set and the paper's sets on `draws` held-out draws (numbered from
    `first_draw`, 200,000 by default, of the study's suite seed, or of `seed`) and test chosen
    against paper-final."""
    seed = spec.suite.seed if seed is None else seed
    sets = {"chosen": chosen, **{p: paper_set(spec, p) for p in PAPER_SETS}}
    per_draw, runs = run_sets(spec, sets, draws=draws, seed=seed, first_draw=first_draw)
    rates = [_rate_row(name, int(runs.loc[name, "deaths"]), int(runs.loc[name, "runs"]))
             for name in runs.index]
    differences = _paired(per_draw, spec)
    return Validation(seed, tuple(range(first_draw, first_draw + draws)), per_draw, differences,
                      pd.DataFrame(rates), _sentence(differences, spec, draws, rates))


def run_sets(spec: StudySpec, sets: dict[str, Params], *, draws: int, seed: int | None = None,
             first_draw: int = HOLDOUT_FIRST_DRAW) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Every set of `sets` on the same `draws` draws from `first_draw` (common random numbers),
    each draw's worlds built once for all of them: one row per (set, draw) with the means over
    the environments and the deaths, and per set its deaths and runs (indexed by set)."""
    seed = spec.suite.seed if seed is None else seed
    check_validation(spec, draws, seed)
    runs: dict[str, list[pd.DataFrame]] = {name: [] for name in sets}
    for start in range(first_draw, first_draw + draws, CHUNK):
        chunk = range(start, min(start + CHUNK, first_draw + draws))
        prepare_environments(spec.suite.envs, seed=seed, draws=chunk)
        for name, params in sets.items():
            runs[name].append(run_suite(params, iterations=spec.suite.iterations,
                                        draws=len(chunk), seed=seed, envs=spec.suite.envs,
                                        first_draw=chunk[0]))
    frames, totals = [], []
    for name, parts in runs.items():
        frame_runs = pd.concat(parts, ignore_index=True)
        grouped = frame_runs.groupby("draw")
        frame = grouped[list(METRICS)].mean()
        frame["deaths"] = grouped["died"].sum().astype(int)
        frames.append(frame.reset_index().assign(set=name))
        totals.append({"set": name, "deaths": int(frame_runs["died"].sum()),
                       "runs": len(frame_runs)})
    per_draw = pd.concat(frames, ignore_index=True)[["set", "draw", *COLUMNS]]
    return per_draw, pd.DataFrame(totals).set_index("set")


def held_out_test(study: optuna.Study, spec: StudySpec, trial: int, *,
                  draws: int = DEFAULT_DRAWS, seed: int | None = None,
                  log: Any = lambda _: None) -> Validation:
    """The held-out test of the study's trial `trial`: read back if the study holds it (same
    draws and seed), else run and stored. Deterministic, so reading equals re-running."""
    seed = spec.suite.seed if seed is None else seed
    record = stored_holdout(study, trial, seed, draws)
    if record is not None:
        log(f"held-out test of trial {trial} on {draws} draws: stored in the study, read back")
        return Validation.from_record(record)
    log(f"held-out test of trial {trial} on {draws} fresh draws (seed {seed}, draws "
        f"{HOLDOUT_FIRST_DRAW}–{HOLDOUT_FIRST_DRAW + draws - 1})")
    trials = study.get_trials(deepcopy=False)
    result = dataclasses.replace(validate(spec, trial_params(trials[trial]), draws=draws,
                                          seed=seed), trial=trial)
    write_holdout(study, trial, seed, draws, result.to_record())
    return result


def check_draws(draws: int) -> None:
    """A held-out test needs at least two draws (for its interval)."""
    if draws < 2:
        raise ConfigError(f"--draws must be >= 2 (a confidence interval needs two), got {draws}")


def check_validation(spec: StudySpec, draws: int, seed: int | None = None) -> None:
    """What `validate` refuses: too few draws, or more than the suite's limits allow."""
    check_draws(draws)
    check_options(spec.suite.envs, draws, spec.suite.seed if seed is None else seed,
                  at_once=CHUNK)


def _rate_row(name: str, deaths: int, runs: int) -> dict[str, Any]:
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
        sd = float((a[column] - b[column]).std())
        row = {"metric": column, "chosen": float(a[column].mean()),
               "paper-final": float(b[column].mean()), "difference": test.mean,
               "sd": sd, "ci95_low": test.low, "ci95_high": test.high, "p": test.p,
               "draws": test.n, "detectable": detectable(sd, test.n)}
        if column in directions:
            row["objective"] = directions[column]
            row["verdict"] = _verdict(test.low, test.high, directions[column])
        rows.append(row)
    return pd.DataFrame(rows)


def detectable(sd: float, n: int, confidence: float = CONFIDENCE, power: float = POWER) -> float:
    """The smallest true paired difference that a two-sided test at `confidence` over n draws
    finds with probability `power`, for a per-draw sd of the difference `sd`."""
    if n < 2 or not math.isfinite(sd):
        return math.inf
    df = n - 1
    return float((stats.t.ppf(1 - (1 - confidence) / 2, df) + stats.t.ppf(power, df))
                 * sd / math.sqrt(n))


def headline(v: Validation) -> str:
    """"The pick (trial T) is better than paper-final in MH by +x [lo, hi] and in MWG by −y
    [lo, hi] on N fresh draws, with d fewer deaths" — or, plainly, that it is not."""
    rows = v.differences.set_index("metric")
    objectives = [m for m in rows.index if isinstance(rows.loc[m].get("objective"), str)]
    who = f"The pick (trial {v.trial})" if v.trial is not None else "The chosen set"
    n = len(v.draws)
    rates = {row["set"]: row for row in v.death_rates.to_dict(orient="records")}
    mine, theirs = int(rates["chosen"]["deaths"]), int(rates["paper-final"]["deaths"])
    runs = int(rates["chosen"]["runs"])
    if all(rows.loc[m, "difference"] == 0 and rows.loc[m, "sd"] == 0 for m in objectives):
        return (f"{who} is paper-final's own parameter set (no candidate beat it): on {n} fresh "
                f"draws it is paper-final, {mine} deaths of {runs:,} runs.")
    parts = [f"{rows.loc[m, 'difference']:+.3f} [{rows.loc[m, 'ci95_low']:+.3f}, "
             f"{rows.loc[m, 'ci95_high']:+.3f}]" for m in objectives]
    if mine < theirs:
        deaths = f"{theirs - mine} fewer deaths ({mine} against {theirs} of {runs:,} runs)"
    elif mine > theirs:
        deaths = f"{mine - theirs} more deaths ({mine} against {theirs} of {runs:,} runs)"
    else:
        deaths = f"as many deaths ({mine} of {runs:,} runs each)"
    verdicts = [str(rows.loc[m, "verdict"]) for m in objectives]
    if all(verdict == "better" for verdict in verdicts):
        return (f"{who} is better than paper-final in "
                + " and in ".join(f"{m} by {part}" for m, part in zip(objectives, parts,
                                                                       strict=True))
                + f" on {n} fresh draws (95 % intervals), with {deaths}.")
    said = [f"{m} {part} ({verdict})"
            for m, part, verdict in zip(objectives, parts, verdicts, strict=True)]
    hidden = " and ".join(f"{rows.loc[m, 'detectable']:.3f} in {m}" for m in objectives)
    return (f"{who} is not shown better than paper-final in every objective on {n} fresh draws: "
            + "; ".join(said) + f" (95 % intervals; these draws detect differences of about "
            f"{hidden} at 80 % power), with {deaths}.")


def _verdict(low: float, high: float, direction: str) -> str:
    """better / worse / no detectable difference, from the interval of chosen − paper-final."""
    if low > 0 or high < 0:
        up = low > 0
        return "better" if up == (direction == "maximize") else "worse"
    return "no detectable difference"


def _sentence(differences: pd.DataFrame, spec: StudySpec, draws: int,
              rates: list[dict[str, Any]]) -> str:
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
        parts.append(f"{said}: {r.difference:+.3f}, 95 % CI {r.ci95_low:+.3f} to "
                     f"{r.ci95_high:+.3f}")
    deaths = {row["set"]: row for row in rates}
    c, p = deaths["chosen"], deaths["paper-final"]
    return (f"On {draws} held-out draws the chosen set has " + "; ".join(parts)
            + f" against paper-final; deaths {c['deaths']} of {c['runs']} runs "
              f"({100 * c['death rate']:.1f} %, 95 % CI {100 * c['rate 95% low']:.1f}–"
              f"{100 * c['rate 95% high']:.1f} %) against {p['deaths']} "
              f"({100 * p['death rate']:.1f} %, {100 * p['rate 95% low']:.1f}–"
              f"{100 * p['rate 95% high']:.1f} %).")
