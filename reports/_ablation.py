"""Ablation experiments: how much worse the agent does without each part (docs/model.md §10).

Every variant runs on the same draws, environments and agent seeds as the full model (common random
numbers), so each (draw, environment) run of a variant has a twin in the full model. Per draw, MH,
MWG and the death rate are averaged over the environments; the difference variant − full is paired
over the draws (a two-sided t test and interval, the draw being the independent unit).

Multiplicity: for each metric the compared variants form one family. Its p-values are adjusted by
Holm's step-down procedure (family-wise error at most 5 % per metric), and the verdict ("worse",
"better", "no detectable difference") is Holm's. Its intervals are Bonferroni intervals, each at
1 − 0.05/k for k variants, so that the k intervals of a metric hold together with at least 95 %. An
interval that excludes 0 is always a Holm rejection; Holm, being the more powerful, can also reject
where the interval just reaches 0.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd

from agent import ABLATIONS, SUITE, Params, suite_runs, variant_flags
from tuning import (HOLDOUT_FIRST_DRAW, ConfigError, check_options, holm_adjusted, paired,
                    rate_interval)

COMPARED: dict[str, str] = {"MH": "maximize", "MWG": "minimize", "death rate": "minimize"}
"""The metrics compared, each with the direction that is better."""
LEVEL = 0.95
"""Family-wise: each metric's Holm family and its set of Bonferroni intervals."""
FULL = "full"


@dataclasses.dataclass(frozen=True)
class Ablation:
    """The full model and its variants on the same runs, and their paired comparison."""

    label: str
    """What ran, in words (a preset, a file, a study's pick)."""
    params: Params
    seed: int
    draws: tuple[int, ...]
    envs: tuple[str, ...]
    iterations: int
    variants: tuple[str, ...]
    """The variants compared with the full model, in the order given."""
    runs: pd.DataFrame
    """One row per (variant, draw, environment): the metrics of `agent.run_suite`."""
    per_draw: pd.DataFrame
    """One row per (variant, draw): MH, MWG and death rate over the environments, and deaths."""
    summary: pd.DataFrame
    """One row per model, the full one first: its means, deaths, and per compared metric the
    difference to the full model, its interval, the Holm-adjusted p-value and the verdict."""
    differences: pd.DataFrame
    """The same comparisons, one row per (variant, metric), with the unadjusted p-value too."""
    by_env: pd.DataFrame
    """One row per (model, environment): means over the draws, deaths, differences to full."""

    @property
    def interval_level(self) -> float:
        """The level of each single interval (Bonferroni over the variants)."""
        return 1 - (1 - LEVEL) / len(self.variants)

    def method(self) -> str:
        """The comparison and its multiplicity correction, in words."""
        k = len(self.variants)
        return (f"Every model ran on the same {len(self.draws)} draws ({self.draws[0]}–"
                f"{self.draws[-1]}, seed {self.seed}) of {len(self.envs)} environments at "
                f"T = {self.iterations}, with the same worlds and agent seeds (common random "
                f"numbers). Per draw, MH, MWG and the death rate are means over the environments; "
                f"each difference variant − full is a paired two-sided t-test over the draws. "
                f"Multiplicity: for each metric the {k} variant{'s' if k > 1 else ''} form one "
                f"family; p-values are Holm-adjusted (family-wise error ≤ 5 % per metric) and the "
                f"verdict is Holm's at 5 %; the intervals are Bonferroni intervals at "
                f"{100 * self.interval_level:.3g} % each, so a metric's {k} intervals hold "
                f"together with ≥ 95 %. Death rates per model come with exact 95 % intervals.")


def ablate(params: Params, *, draws: int, seed: int = 0, first_draw: int = HOLDOUT_FIRST_DRAW,
           variants: Sequence[str] = ABLATIONS, envs: Sequence[str] = SUITE,
           iterations: int | None = None, label: str = "",
           log: Callable[[str], None] = lambda _: None) -> Ablation:
    """Run the full model and `variants` on draws first_draw … first_draw + draws − 1 and compare.

    The draws default to the held-out ones (numbered from 200000), which neither a search nor a
    confirmation race uses.
    """
    variants = check_variants(variants)
    if draws < 2:
        raise ConfigError(f"--draws must be >= 2 (a paired interval needs two), got {draws}")
    if first_draw < 0:
        raise ConfigError(f"--first-draw must be >= 0, got {first_draw}")
    check_options(envs, draws, seed)
    T = params.iterations if iterations is None else iterations
    models = (FULL, *variants)
    frames = []
    for draw in range(first_draw, first_draw + draws):
        log(f"draw {draw}: {len(models)} models on {len(envs)} environments")
        for model in models:  # a draw at a time: its environments are built once for all models
            rows = [{"variant": model, "draw": d, "env": name, **result.metrics()}
                    for d, name, result in suite_runs(params, iterations=T, draws=1, seed=seed,
                                                      envs=envs, first_draw=draw, variant=model)]
            frames.append(pd.DataFrame(rows))
    runs = pd.concat(frames, ignore_index=True)
    runs["variant"] = pd.Categorical(runs["variant"], categories=models, ordered=True)
    per_draw = _per_draw(runs)
    differences = _differences(per_draw, variants)
    numbers = tuple(range(first_draw, first_draw + draws))
    return Ablation(label or "parameters", params, seed, numbers, tuple(envs), int(T), variants,
                    runs, per_draw, _summary(runs, differences, models), differences,
                    _by_env(runs))


def check_variants(names: Sequence[str]) -> tuple[str, ...]:
    """The variants to compare, checked: known names (with a suggestion), each once, not `full`."""
    if not names:
        raise ConfigError("--variants: give at least one variant to compare with the full model")
    for name in names:
        if name == FULL:
            raise ConfigError("--variants: `full` is what every variant is compared with; list "
                              f"only variants that switch something off: {', '.join(ABLATIONS)}")
        try:
            variant_flags(name)
        except ConfigError as exc:
            raise ConfigError(f"--variants: {exc}") from None
    if len(set(names)) != len(names):
        raise ConfigError(f"--variants: each variant once, please: got {', '.join(names)}")
    return tuple(names)


def _per_draw(runs: pd.DataFrame) -> pd.DataFrame:
    grouped = runs.groupby(["variant", "draw"], observed=True)
    frame = grouped[["MH", "MWG"]].mean()
    frame["death rate"] = grouped["died"].mean()
    frame["deaths"] = grouped["died"].sum().astype(int)
    return frame.reset_index()


def _differences(per_draw: pd.DataFrame, variants: tuple[str, ...]) -> pd.DataFrame:
    full = per_draw[per_draw.variant == FULL].set_index("draw")
    level = 1 - (1 - LEVEL) / len(variants)
    rows = []
    for metric, direction in COMPARED.items():
        family = []
        for variant in variants:
            ours = per_draw[per_draw.variant == variant].set_index("draw").loc[full.index]
            test = paired(ours[metric], full[metric], level)
            family.append({"variant": variant, "metric": metric, "full": float(full[metric].mean()),
                           "value": float(ours[metric].mean()), "difference": test.mean,
                           "low": test.low, "high": test.high, "p": test.p, "draws": test.n})
        for row, adjusted in zip(family, holm_adjusted([r["p"] for r in family]), strict=True):
            row["p (Holm)"] = adjusted
            row["verdict"] = verdict(row["difference"], adjusted, direction)
        rows += family
    return pd.DataFrame(rows)


def verdict(difference: float, adjusted_p: float, direction: str) -> str:
    """worse / better than the full model, or no detectable difference, at family-wise 5 %."""
    if adjusted_p > 1 - LEVEL or difference == 0:
        return "no detectable difference"
    return "better" if (difference > 0) == (direction == "maximize") else "worse"


def _summary(runs: pd.DataFrame, differences: pd.DataFrame,
             models: tuple[str, ...]) -> pd.DataFrame:
    rows = []
    for model in models:
        mine = runs[runs.variant == model]
        deaths, n = int(mine["died"].sum()), len(mine)
        low, high = rate_interval(deaths, n)
        row: dict[str, object] = {"variant": model, "MH": float(mine["MH"].mean()),
                                  "MWG": float(mine["MWG"].mean()), "deaths": deaths, "runs": n,
                                  "death rate": deaths / n, "rate 95% low": low,
                                  "rate 95% high": high}
        for metric in COMPARED:  # the full model has no comparison: blanks
            match = differences[(differences.variant == model) & (differences.metric == metric)]
            test = match.iloc[0] if len(match) else pd.Series(dtype=object)
            for key in ("difference", "low", "high", "p (Holm)"):
                row[f"{metric} {key}"] = test.get(key, np.nan)
            row[f"{metric} verdict"] = test.get("verdict", "")
        rows.append(row)
    return pd.DataFrame(rows)


def _by_env(runs: pd.DataFrame) -> pd.DataFrame:
    grouped = runs.groupby(["variant", "env"], observed=True, sort=False)
    table = grouped[["MH", "MWG"]].mean()
    table["deaths"] = grouped["died"].sum().astype(int)
    table["runs"] = grouped["died"].size()
    table = table.reset_index()
    full = table[table.variant == FULL].set_index("env").loc[table["env"]]
    for metric in ("MH", "MWG"):
        table[f"{metric} difference"] = table[metric].to_numpy() - full[metric].to_numpy()
    order = {name: n for n, name in enumerate(dict.fromkeys(runs["env"]))}
    return (table.assign(_env=table["env"].map(order)).sort_values(["variant", "_env"])
            .drop(columns="_env").reset_index(drop=True))
