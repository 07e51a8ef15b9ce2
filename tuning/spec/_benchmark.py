"""Benchmark files (`gw-tune compare --benchmark FILE.yaml`): tuners compared at equal budget on
the problem of one study file, checked by the study files' own checker (`_spec._Checker`), so a
bad key or value is the same one-line error naming the file, the key and the rule.

Each (sampler, seed) is its own study, made from the problem's study file with that sampler and
seed; the budget is counted in simulator runs (docs/benchmark.md).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from agent import did_you_mean, load_yaml_file
from tuning.spec._spec import (
    SAMPLERS,
    ConfigError,
    StudySpec,
    _Checker,
    load_study,
    parse_study,
    resolve_study_path,
)

KEYS = ("name", "description", "study", "samplers", "seeds", "checkpoints", "holdout_draws",
        "options", "confirm")
SEEDLESS = ("oat",)
"""Samplers whose result does not depend on the seed on a space with a float parameter (oat's
seed matters only once it has converged): one study stands for every seed."""
MAX_SEEDS = 100
MAX_CHECKPOINT = 100_000


@dataclasses.dataclass(frozen=True)
class BenchmarkSpec:
    name: str
    description: str
    problem: StudySpec
    samplers: tuple[str, ...]
    seeds: int
    checkpoints: tuple[int, ...]
    holdout_draws: int
    options: dict[str, dict[str, Any]]
    path: str
    study: str = ""
    """The `study` key as written (a shipped name or a path)."""
    skipped: tuple[str, ...] = ()
    """Samplers left out because they cannot run here (gp without PyTorch)."""

    def studies(self) -> list[tuple[str, int, StudySpec]]:
        """(sampler, seed, spec) of every study, in a fixed order."""
        out = []
        for sampler in self.samplers:
            for seed in range(1 if self.seedless(sampler) else self.seeds):
                out.append((sampler, seed, self.study_spec(sampler, seed)))
        return out

    def study_spec(self, sampler: str, seed: int) -> StudySpec:
        name = f"{self.name}-{sampler}" + ("" if self.seedless(sampler) else f"-s{seed}")
        data = self.problem.to_dict()
        data.update(name=name, sampler={"name": sampler, "seed": seed,
                                        "options": self.options.get(sampler, {})})
        return parse_study(data, source=f"{self.path} ({sampler}, seed {seed})")

    def seedless(self, sampler: str) -> bool:
        return sampler in SEEDLESS and any(p.type == "float" for p in self.problem.search)

    @property
    def race_cap(self) -> int:
        """The most runs a race can make: every entrant on every block."""
        c = self.problem.confirm
        entrants = c.candidates + len(self.problem.baselines)
        return entrants * c.block * c.blocks * len(self.problem.suite.envs)

    def budget(self, checkpoint: int) -> int:
        return checkpoint * self.problem.runs_per_trial + self.race_cap


def load_benchmark(path: str) -> BenchmarkSpec:
    """Parse and check a benchmark file; errors name the file, the key and the rule."""
    source = Path(path)
    if not source.is_file():
        raise ConfigError(f"{path}: no such benchmark file")
    try:
        data = load_yaml_file(source)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    return parse_benchmark(data, path)


def parse_benchmark(data: Any, path: str) -> BenchmarkSpec:
    """A benchmark from its file's YAML tree (`path` names it in errors)."""
    c = _Checker(path)
    top = c.mapping(data, "", allowed=KEYS)
    name = top.get("name")
    if not isinstance(name, str) or not name:
        raise c.fail("name", f"must be a non-empty string, got {name!r}")
    problem = _problem(c, top)
    samplers = top.get("samplers", ["oat", "random", "tpe", "nsga2", "gp"])
    if not isinstance(samplers, list) or not samplers or len(set(samplers)) != len(samplers):
        raise c.fail("samplers", f"must be a non-empty list of distinct samplers, got {samplers!r}")
    for s in samplers:
        if s not in SAMPLERS:
            raise c.fail("samplers", f"unknown sampler {s!r}{did_you_mean(str(s), SAMPLERS)}; "
                         f"choose from {', '.join(SAMPLERS)}")
    checkpoints = _checkpoints(c, top, problem)
    options = top.get("options", {}) or {}
    if not isinstance(options, dict) or not all(k in samplers and isinstance(v, dict)
                                                for k, v in options.items()):
        raise c.fail("options", f"must map samplers of `samplers` to their options, got "
                     f"{options!r}")
    bench = BenchmarkSpec(name=name, description=str(top.get("description", "")), problem=problem,
                          samplers=tuple(samplers), checkpoints=checkpoints,
                          seeds=_integer(c, top, "seeds", 5, 1, MAX_SEEDS),
                          holdout_draws=_integer(c, top, "holdout_draws", 200, 2, 1000),
                          options={k: dict(v) for k, v in options.items()}, path=path,
                          study=str(top["study"]))
    for sampler in bench.samplers:  # every study file must parse (names, sampler options)
        bench.study_spec(sampler, 0)
    return _without_unavailable(bench)


def _problem(c: _Checker, top: dict[str, Any]) -> StudySpec:
    """The problem's study file, with the benchmark's `confirm` overrides."""
    study = top.get("study")
    if not isinstance(study, str):
        raise c.fail("study", f"must name a study file (e.g. final), got {study!r}")
    try:
        spec = load_study(str(resolve_study_path(study)))
    except ConfigError as exc:
        raise c.fail("study", str(exc)) from None
    overrides = top.get("confirm", {}) or {}
    if not isinstance(overrides, dict):
        raise c.fail("confirm", f"must be a mapping of `confirm` keys, got {overrides!r}")
    definition = spec.to_dict()
    definition["confirm"] = {**definition["confirm"], **overrides}
    return parse_study(definition,
                       source=f"{c.source} (study {study} with its `confirm` overrides)")


def _checkpoints(c: _Checker, top: dict[str, Any], problem: StudySpec) -> tuple[int, ...]:
    checkpoints = top.get("checkpoints", [25, 50, 100, 200])
    if (not isinstance(checkpoints, list) or not checkpoints
            or not all(isinstance(n, int) and not isinstance(n, bool) for n in checkpoints)
            or checkpoints != sorted(set(checkpoints)) or not 2 <= checkpoints[0]
            or checkpoints[-1] > MAX_CHECKPOINT):
        raise c.fail("checkpoints", f"must be increasing integers from 2 to {MAX_CHECKPOINT} "
                     f"(complete trials), got {checkpoints!r}")
    if checkpoints[0] <= len(problem.baselines):
        raise c.fail("checkpoints", f"the first must exceed the {len(problem.baselines)} "
                     f"baseline trials, got {checkpoints[0]}")
    return tuple(checkpoints)


def _integer(c: _Checker, top: dict[str, Any], key: str, default: int, low: int,
             high: int) -> int:
    value = top.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise c.fail(key, f"must be an integer from {low} to {high}, got {value!r}")
    return value


def _without_unavailable(bench: BenchmarkSpec) -> BenchmarkSpec:
    """gp needs PyTorch: without it the benchmark runs the other samplers and says so."""
    if "gp" not in bench.samplers:
        return bench
    try:
        import torch  # noqa: F401
    except ImportError:
        return dataclasses.replace(bench, samplers=tuple(s for s in bench.samplers if s != "gp"),
                                   skipped=("gp",))
    return bench
