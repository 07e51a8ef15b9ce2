"""Study files (YAML) parsed into typed, validated dataclasses (docs/studies.md: every key)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path
from typing import Any

import studies
from agent import (
    MAX_ITERATIONS,
    METRICS,
    SUITE,
    ConfigError,
    Params,
    did_you_mean,
    load_yaml_file,
    parse_name,
)
from tuning.spec._limits import (
    MAX_DESCRIPTION,
    MAX_DRAWS,
    MAX_SEED,
    check_name,
    check_sampler_options,
    check_suite,
)

AGGREGATES: tuple[str, ...] = (*METRICS, "deaths", "death_rate")
"""What objectives and constraints can refer to: a metric's mean over all runs, the number of runs
that died, or that number's share of the runs."""
DEATH_AGGREGATES: tuple[str, ...] = ("deaths", "death_rate")
"""Constraints on these are judged as a death rate with a confidence bound (docs/studies.md)."""
SAMPLERS: tuple[str, ...] = ("tpe", "nsga2", "gp", "random", "oat")
SELECTION_RULES: tuple[str, ...] = ("mh-margin", "knee")
TUNABLE: tuple[str, ...] = tuple(n for n in Params.field_names() if n != "iterations")

KEYS: dict[str, tuple[str, ...]] = {
    "": ("name", "description", "suite", "fixed", "search", "objectives", "constraints",
         "sampler", "baselines", "selection", "confirm", "aim", "tracking"),
    "suite": ("envs", "draws", "iterations", "seed"),
    "search.*": ("type", "low", "high", "log", "step", "choices", "above", "max"),
    "objectives[]": ("metric", "direction"),
    "sampler": ("name", "seed", "options", "until"),
    "sampler.options": ("order", "points", "tolerance"),  # `oat`'s; others take Optuna's
    "selection": ("rule", "margin"),
    "confirm": ("candidates", "block", "blocks", "finalists", "confidence", "reference"),
    "aim": ("beat",),
    "tracking": ("mlflow",),
}
"""Every key a study file may hold, by section (docs/studies.md documents each: a test checks)."""


CONFIRM_FIRST_DRAW = 100_000
HOLDOUT_FIRST_DRAW = 200_000
"""Draw numbers by role, so the three never overlap: the search uses 0 … draws − 1, the
confirmation race 100,000 onwards, the held-out test (`validate`, the report) 200,000 onwards."""
MAX_CONFIRM_DRAWS = HOLDOUT_FIRST_DRAW - CONFIRM_FIRST_DRAW
MAX_CANDIDATES = 200
MAX_OAT_POINTS = 1_000


@dataclasses.dataclass(frozen=True)
class SuiteSpec:
    envs: tuple[str, ...] = SUITE
    draws: int = 3
    iterations: int = 500
    seed: int = 0


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One searched parameter; with `above`, Optuna samples the gap `<name>_gap` over `above`."""

    name: str
    type: str
    low: float | None = None
    high: float | None = None
    log: bool = False
    step: float | None = None
    choices: tuple[Any, ...] | None = None
    above: str | None = None
    max: float | None = None
    """Upper cap of the resulting value (after adding the gap)."""

    @property
    def optuna_name(self) -> str:
        return f"{self.name}_gap" if self.above else self.name


@dataclasses.dataclass(frozen=True)
class ObjectiveSpec:
    metric: str
    direction: str


@dataclasses.dataclass(frozen=True)
class SamplerSpec:
    name: str = "tpe"
    seed: int = 0
    options: dict[str, Any] = dataclasses.field(default_factory=dict)
    until: int | None = None
    """gp only: the trials numbered below this are GP's, the later ones multivariate TPE's
    (`tuning.samplers._handover`); None: GP throughout."""


@dataclasses.dataclass(frozen=True)
class SelectionSpec:
    """How one trial is chosen from the feasible Pareto set (see docs/studies.md)."""

    rule: str = "mh-margin"
    margin: float = 0.05


@dataclasses.dataclass(frozen=True)
class ConfirmSpec:
    """The confirmation race after the search (tuning/pick/_confirm.py; docs/studies.md)."""

    candidates: int = 12
    """Search trials that enter the race (the baselines come on top)."""
    block: int = 5
    """Fresh draws per block: every candidate runs on each, then the losers are dropped."""
    blocks: int = 6
    """The budget: at most this many blocks."""
    finalists: int = 3
    """Successive halving's floor: after block b at most max(finalists, ⌈K / 2^(b−1)⌉) of the K
    entrants stay in; the finalists then run on until decided or the budget is spent."""
    confidence: float = 0.95
    """Of the tests that drop a candidate and of the death-rate bounds."""
    reference: str | None = None
    """The baseline the pick must beat (its score is measured against it); None: no reference."""


@dataclasses.dataclass(frozen=True)
class StudySpec:
    name: str
    description: str
    suite: SuiteSpec
    fixed: Params
    search: tuple[ParamSpec, ...]
    objectives: tuple[ObjectiveSpec, ...]
    constraints: dict[str, float]
    sampler: SamplerSpec
    baselines: tuple[str, ...]
    selection: SelectionSpec
    confirm: ConfirmSpec = ConfirmSpec()
    aim: str | None = None
    """A baseline the search aims to beat: a trial no better than it on the search draws in some
    objective counts as infeasible there (`aim_constraints`), so the sampler concentrates on the
    region that dominates it. None: the search covers the whole front."""
    tracking: str | None = dataclasses.field(default=None, compare=False)
    """`tracking.mlflow`: the MLflow tracking URI the main job logs to (None: no tracking unless
    `--track` or MLFLOW_TRACKING_URI says so). Where the study is logged, not what it is: not part
    of the fingerprint, and stored with any password masked (`mask_uri`)."""
    path: str = ""

    def meaning(self) -> dict[str, Any]:
        """What the fingerprint covers: what a trial's values depend on and how they are judged.

        Plain JSON types (lists, not tuples), so it compares equal to its stored copy.
        """
        return json.loads(json.dumps({
            "suite": dataclasses.asdict(self.suite),
            "fixed": self.fixed.to_dict(),
            "search": [dataclasses.asdict(p) for p in sorted(self.search, key=lambda p: p.name)],
            "objectives": [dataclasses.asdict(o) for o in self.objectives],
            "constraints": dict(sorted(self.constraints.items())),
            **({"aim": self.aim} if self.aim else {}),  # absent before it existed: same prints
        }))

    @property
    def fingerprint(self) -> str:
        text = json.dumps(self.meaning(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def to_dict(self) -> dict[str, Any]:
        """The study as a YAML-ready mapping that `parse_study` reads back to an equal spec."""
        search = {}
        for p in self.search:
            entry = {k: v for k, v in dataclasses.asdict(p).items()
                     if k != "name" and v is not None and not (k == "log" and v is False)}
            if "choices" in entry:
                entry["choices"] = list(entry["choices"])
            search[p.name] = entry
        return json.loads(json.dumps({
            "name": self.name, "description": self.description,
            "suite": {**dataclasses.asdict(self.suite), "envs": list(self.suite.envs)},
            "fixed": self.fixed.to_dict(), "search": search,
            "objectives": [dataclasses.asdict(o) for o in self.objectives],
            "constraints": self.constraints,
            "sampler": {k: v for k, v in dataclasses.asdict(self.sampler).items()
                        if v is not None},
            "baselines": list(self.baselines), "selection": dataclasses.asdict(self.selection),
            "confirm": dataclasses.asdict(self.confirm),
            **({"aim": {"beat": self.aim}} if self.aim else {}),
            **({"tracking": {"mlflow": mask_uri(self.tracking)}} if self.tracking else {})}))

    def aim_constraints(self) -> dict[str, tuple[str, float]]:
        """The search's constraints that `aim` adds: name → (objective metric, sign), where the
        stored value sign · (reference − trial) is ≤ 0 when the trial is at least as good."""
        if not self.aim:
            return {}
        return {f"{o.metric}_vs_{self.aim}": (o.metric, 1.0 if o.direction == "maximize" else -1.0)
                for o in self.objectives}

    @property
    def runs_per_trial(self) -> int:
        return self.suite.draws * len(self.suite.envs)

    def rate_limit(self, name: str) -> float:
        """A death constraint's limit as a rate (`deaths: L` means L of a trial's runs)."""
        limit = self.constraints[name]
        return limit if name == "death_rate" else limit / self.runs_per_trial

    def params_from(self, values: dict[str, Any]) -> Params:
        """The agent's Params for Optuna values keyed by `ParamSpec.optuna_name`."""
        changes: dict[str, Any] = {}
        for p in self.search:  # in file order, so `above` refers to an already-set value
            value = values[p.optuna_name]
            if p.above:
                base = changes.get(p.above, getattr(self.fixed, p.above))
                value = base + value
                if p.max is not None:
                    value = min(value, p.max)
            changes[p.name] = value
        return self.fixed.replace(**changes)

    def optuna_values(self, params: Params) -> dict[str, Any]:
        """Inverse of `params_from` for the searched parameters (used to enqueue baselines)."""
        out = {}
        for p in self.search:
            value = getattr(params, p.name)
            out[p.optuna_name] = value - getattr(params, p.above) if p.above else value
        return out


def resolve_study_path(study: str) -> Path:
    """A path to a YAML file, or the name of a shipped study (`final` → studies/final.yaml)."""
    try:
        return studies.find(study)
    except studies.UnknownStudy as exc:
        raise ConfigError(str(exc)) from None


BENCHMARK_FILES = studies.BENCHMARK_FILES
"""Shipped beside the studies but not a study (`gw-tune compare --benchmark`)."""


def shipped_studies() -> list[str]:
    return studies.shipped()


def load_study(study: str) -> StudySpec:
    """Parse and validate a study file (by name or path)."""
    path = resolve_study_path(study)
    try:
        data = load_yaml_file(path)  # size, alias and depth limits
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    return parse_study(data, source=str(path))


def parse_study(data: Any, *, source: str) -> StudySpec:
    c = _Checker(source)
    top = c.mapping(data, "")
    name = c.string(top, "name", required=True)
    suite = _parse_suite(c, top.get("suite", {}))
    fixed = _parse_fixed(c, top.get("fixed", {}), suite.iterations)
    search = _parse_search(c, top.get("search", {}))
    objectives = _parse_objectives(c, top.get("objectives"))
    constraints = _parse_constraints(c, top.get("constraints", {}))
    baselines = _parse_baselines(c, top.get("baselines", []))
    spec = StudySpec(
        name=name, description=c.string(top, "description", default=""), suite=suite, fixed=fixed,
        search=search, objectives=objectives, constraints=constraints,
        sampler=_parse_sampler(c, top.get("sampler", {}), search),
        baselines=baselines,
        selection=_parse_selection(c, top.get("selection", {}), objectives),
        confirm=_parse_confirm(c, top.get("confirm", {}), baselines),
        aim=_parse_aim(c, top.get("aim", {}), baselines),
        tracking=_parse_tracking(c, top.get("tracking", {})), path=source)
    _check_corners(c, spec)
    _check_limits(c, spec)
    return spec


def _check_limits(c: _Checker, spec: StudySpec) -> None:
    """Name, sizes and sampler options within docs/studies.md's limits (tuning/spec/_limits.py)."""
    try:
        check_name(spec.name)
    except ValueError as exc:
        raise c.fail("name", str(exc)) from None
    if len(spec.description) > MAX_DESCRIPTION:
        raise c.fail("description", f"must be at most {MAX_DESCRIPTION} characters")
    check_suite(spec.suite.envs, spec.suite.draws, spec.suite.seed, c.fail)
    check_sampler_options(spec.sampler.name, spec.sampler.options, c.fail)


class _Checker:
    """Typed access to a YAML tree with one-line errors naming file and key."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, rule: str) -> ConfigError:
        return ConfigError(f"{self.source}: `{key}`: {rule}" if key else f"{self.source}: {rule}")

    def mapping(self, value: Any, section: str, *, keys: str | None = None,
                allowed: tuple[str, ...] | None = None) -> dict[str, Any]:
        """`value` as a mapping of the keys `allowed` (default: the study file's `KEYS` of
        `section`, or of `keys`); an unknown key is refused with a suggestion."""
        if value is None:
            value = {}
        if not isinstance(value, dict):
            raise self.fail(section, f"must be a mapping, got {type(value).__name__}")
        if allowed is None:
            allowed = KEYS[section if keys is None else keys]
        for key in value:
            if key not in allowed:
                full = f"{section}.{key}" if section else str(key)
                prefix = f"{section}." if section else ""
                hint = did_you_mean(str(key), allowed).replace("`", f"`{prefix}", 1)
                raise ConfigError(f"{self.source}: unknown key `{full}`{hint}")
        return value

    def named_mapping(self, value: Any, key: str, what: str) -> dict[str, Any]:
        """A mapping whose keys the caller checks (parameter or metric names); None is empty."""
        if value is None:
            return {}
        if not isinstance(value, dict):
            raise self.fail(key, f"must be a mapping of {what}, got {type(value).__name__}")
        return value

    def string(self, m: dict, key: str, *, required: bool = False, default: str = "") -> str:
        if key not in m:
            if required:
                raise self.fail(key, "is required")
            return default
        if not isinstance(m[key], str) or (required and not m[key].strip()):
            raise self.fail(key, f"must be a non-empty string, got {m[key]!r}")
        return m[key]

    def integer(self, m: dict, key: str, default: int, *, section: str, minimum: int,
                maximum: int | None = None) -> int:
        value = m.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise self.fail(f"{section}.{key}", f"must be an integer >= {minimum}, got {value!r}")
        if maximum is not None and value > maximum:
            raise self.fail(f"{section}.{key}", f"must be at most {maximum} (a documented limit), "
                            f"got {value!r}")
        return value

    def number(self, value: Any, key: str) -> float:
        if (isinstance(value, bool) or not isinstance(value, (int, float))
                or not math.isfinite(value)):
            raise self.fail(key, f"must be a finite number, got {value!r}")
        return value


def _parse_suite(c: _Checker, data: Any) -> SuiteSpec:
    m = c.mapping(data, "suite")
    envs = m.get("envs", "all")
    if envs == "all":
        envs = SUITE
    if not isinstance(envs, list | tuple) or not envs:
        raise c.fail("suite.envs", f"must be `all` or a non-empty list of names, got {envs!r}")
    for env in envs:
        try:
            parse_name(env)
        except ValueError as exc:
            raise c.fail("suite.envs", str(exc)) from None
    defaults = SuiteSpec()
    return SuiteSpec(envs=tuple(envs),
                     draws=c.integer(m, "draws", defaults.draws, section="suite", minimum=1,
                                     maximum=MAX_DRAWS),
                     iterations=c.integer(m, "iterations", defaults.iterations, section="suite",
                                          minimum=1, maximum=MAX_ITERATIONS),
                     seed=c.integer(m, "seed", defaults.seed, section="suite", minimum=0,
                                    maximum=MAX_SEED))


def _parse_fixed(c: _Checker, data: Any, iterations: int) -> Params:
    data = c.named_mapping(data, "fixed", "parameter names to values")
    values = dict(data)
    # An exported parameter file carries `iterations`; it must agree with the suite's T.
    if "iterations" in values and values.pop("iterations") != iterations:
        raise c.fail("fixed.iterations", f"is {data['iterations']!r} but `suite.iterations` is "
                     f"{iterations}: drop it (the suite sets T) or make the two agree")
    try:
        params = Params.from_mapping({"base": "paper-final", **values}, source="fixed")
    except ValueError as exc:
        raise c.fail("fixed", str(exc).removeprefix("fixed: ")) from None
    return params.replace(iterations=iterations)


def _parse_search(c: _Checker, data: Any) -> tuple[ParamSpec, ...]:
    data = c.named_mapping(data, "search", "parameter names to ranges")
    out: list[ParamSpec] = []
    for name, entry in data.items():
        key = f"search.{name}"
        if name == "iterations":
            raise c.fail(key, "is set by `suite.iterations`, not searched")
        if name not in TUNABLE:
            raise c.fail(key, f"unknown parameter{did_you_mean(str(name), TUNABLE)}")
        m = c.mapping(entry, key, keys="search.*")
        kind = m.get("type")
        if kind not in ("float", "int", "categorical"):
            raise c.fail(f"{key}.type", f"must be float, int or categorical, got {kind!r}")
        out.append(_param_spec(c, key, name, kind, m, [p.name for p in out], list(data)))
    return tuple(out)


def _param_spec(c: _Checker, key: str, name: str, kind: str, m: dict, earlier: list[str],
                searched: list[str]) -> ParamSpec:
    int_field = name in Params.INTEGER_FIELDS
    if kind == "categorical":
        for extra in ("low", "high", "log", "step", "above", "max"):
            if extra in m:
                raise c.fail(f"{key}.{extra}", "does not apply to a categorical parameter")
        choices = m.get("choices")
        if not isinstance(choices, list) or not choices:
            raise c.fail(f"{key}.choices", f"must be a non-empty list, got {choices!r}")
        for choice in choices:
            ok = (isinstance(choice, int) if int_field else isinstance(choice, (int, float))
                  and math.isfinite(choice))
            if isinstance(choice, bool) or not ok:
                kinds = "integers" if int_field else "numbers"
                raise c.fail(f"{key}.choices", f"`{name}` takes {kinds}, got {choice!r}")
        return ParamSpec(name=name, type=kind, choices=tuple(choices))
    if "choices" in m:
        raise c.fail(f"{key}.choices", f"applies only to categorical parameters, not {kind}")
    if kind == "float" and int_field:
        raise c.fail(f"{key}.type", f"`{name}` is an integer parameter: use int or categorical")
    if kind == "int" and not int_field:
        raise c.fail(f"{key}.type", f"`{name}` is a real parameter: use float")
    for bound in ("low", "high"):
        if bound not in m:
            raise c.fail(f"{key}.{bound}", "is required")
        c.number(m[bound], f"{key}.{bound}")
        if kind == "int" and not isinstance(m[bound], int):
            raise c.fail(f"{key}.{bound}", f"must be an integer for an int parameter, "
                         f"got {m[bound]!r}")
    low, high = m["low"], m["high"]
    if low >= high:
        raise c.fail(key, f"`low < high` must hold, but got (low={low}, high={high})")
    log = m.get("log", False)
    if not isinstance(log, bool):
        raise c.fail(f"{key}.log", f"must be true or false, got {log!r}")
    if log and low <= 0:
        raise c.fail(f"{key}.low", f"a log range needs low > 0, but got low={low}")
    step = m.get("step")
    if step is not None:
        c.number(step, f"{key}.step")
        if step <= 0 or log:
            raise c.fail(f"{key}.step", "must be > 0 and cannot be combined with `log`")
        if kind == "int" and not isinstance(step, int):
            raise c.fail(f"{key}.step", f"must be an integer for an int parameter, got {step!r}")
    above = m.get("above")
    if above is not None:
        if above not in TUNABLE:
            raise c.fail(f"{key}.above", f"unknown parameter {above!r}"
                         f"{did_you_mean(str(above), TUNABLE)}")
        if above in searched and above not in earlier:
            raise c.fail(f"{key}.above", f"`{above}` is searched: declare it before `{name}`")
        if low <= 0:
            raise c.fail(f"{key}.low", f"a gap above `{above}` needs low > 0, but got low={low}")
    cap = m.get("max")
    if cap is not None:
        c.number(cap, f"{key}.max")
        if above is None:
            raise c.fail(f"{key}.max", "applies only with `above` (otherwise use `high`)")
    return ParamSpec(name=name, type=kind, low=low, high=high, log=log, step=step, above=above,
                     max=cap)


def _parse_objectives(c: _Checker, data: Any) -> tuple[ObjectiveSpec, ...]:
    if data is None:
        data = [{"metric": "MH", "direction": "maximize"},
                {"metric": "MWG", "direction": "minimize"}]
    if not isinstance(data, list) or not data:
        raise c.fail("objectives", "must be a non-empty list of {metric, direction}")
    out = []
    for n, entry in enumerate(data):
        key = f"objectives[{n}]"
        m = c.mapping(entry, key, keys="objectives[]")
        metric, direction = m.get("metric"), m.get("direction")
        if metric not in AGGREGATES:
            raise c.fail(f"{key}.metric", f"unknown metric {metric!r}"
                         f"{did_you_mean(str(metric), AGGREGATES)}; choose from "
                         f"{', '.join(AGGREGATES)}")
        if direction not in ("maximize", "minimize"):
            raise c.fail(f"{key}.direction", f"must be maximize or minimize, got {direction!r}")
        out.append(ObjectiveSpec(metric, direction))
    if len({o.metric for o in out}) != len(out):
        raise c.fail("objectives", "lists a metric twice")
    return tuple(out)


def _parse_constraints(c: _Checker, data: Any) -> dict[str, float]:
    data = c.named_mapping(data, "constraints", "metrics to maxima")
    out = {}
    for metric, limit in data.items():
        if metric not in AGGREGATES:
            raise c.fail(f"constraints.{metric}", f"unknown metric"
                         f"{did_you_mean(str(metric), AGGREGATES)}; "
                         f"choose from {', '.join(AGGREGATES)}")
        out[metric] = float(c.number(limit, f"constraints.{metric}"))
        if metric == "death_rate" and not 0 <= out[metric] <= 1:
            raise c.fail("constraints.death_rate", f"is a share of the runs: it must lie in "
                         f"[0, 1], got {limit!r}")
    return out


def _parse_sampler(c: _Checker, data: Any, search: tuple[ParamSpec, ...]) -> SamplerSpec:
    m = c.mapping(data, "sampler")
    name = m.get("name", "tpe")
    if name not in SAMPLERS:
        raise c.fail("sampler.name", f"unknown sampler {name!r}"
                     f"{did_you_mean(str(name), SAMPLERS)}; choose from {', '.join(SAMPLERS)}")
    options = m.get("options", {}) or {}
    if not isinstance(options, dict):
        raise c.fail("sampler.options", f"must be a mapping of sampler arguments, got {options!r}")
    if name == "oat":
        _check_oat_options(c, c.mapping(options, "sampler.options"), search)
    until = None
    if m.get("until") is not None:
        if name != "gp":
            raise c.fail("sampler.until", f"hands GP's study over to TPE: only for `name: gp`, "
                         f"not {name}")
        until = c.integer(m, "until", 0, section="sampler", minimum=1, maximum=10**9)
    return SamplerSpec(name=name, seed=c.integer(m, "seed", 0, section="sampler", minimum=0,
                                                 maximum=MAX_SEED),
                       options=dict(options), until=until)


def _check_oat_options(c: _Checker, options: dict[str, Any],
                       search: tuple[ParamSpec, ...]) -> None:
    """`order` names every searched parameter once (Optuna names), `points` >= 2, `tolerance`
    >= 0."""
    c.integer(options, "points", 5, section="sampler.options", minimum=2, maximum=MAX_OAT_POINTS)
    tolerance = c.number(options.get("tolerance", 0.0), "sampler.options.tolerance")
    if tolerance < 0:
        raise c.fail("sampler.options.tolerance", f"must be >= 0, got {tolerance!r}")
    if "order" not in options:
        return
    order, names = options["order"], [p.optuna_name for p in search]
    if not isinstance(order, list) or not all(isinstance(n, str) for n in order):
        raise c.fail("sampler.options.order", f"must be a list of searched parameter names, got "
                     f"{order!r}")
    for n in order:
        if n not in names:
            hint = f" (did you mean `{n}_gap`?)" if f"{n}_gap" in names else did_you_mean(n, names)
            raise c.fail("sampler.options.order", f"{n!r} is not a searched parameter{hint}; the "
                         f"searched ones (Optuna names, a gap as NAME_gap): {', '.join(names)}")
    repeated = sorted({n for n in order if order.count(n) > 1})
    missing = [n for n in names if n not in order]
    if repeated or missing:
        what = (f"names {', '.join(repeated)} twice" if repeated
                else f"leaves out {', '.join(missing)}")
        raise c.fail("sampler.options.order", f"must name every searched parameter once, but it "
                     f"{what}")


def _parse_baselines(c: _Checker, data: Any) -> tuple[str, ...]:
    if data is None:
        data = []
    if not isinstance(data, list) or not all(isinstance(b, str) for b in data):
        raise c.fail("baselines", f"must be a list of preset names or parameter files, "
                     f"got {data!r}")
    for n, name in enumerate(data):
        if name not in Params.PRESETS and not Path(name).is_file():
            raise c.fail(f"baselines[{n}]", f"unknown preset or missing file {name!r}"
                         f"{did_you_mean(name, Params.PRESETS)}")
    return tuple(data)


def _parse_selection(c: _Checker, data: Any,
                     objectives: tuple[ObjectiveSpec, ...]) -> SelectionSpec:
    m = c.mapping(data, "selection")
    rule = m.get("rule", "mh-margin")
    if rule not in SELECTION_RULES:
        raise c.fail("selection.rule", f"unknown rule {rule!r}"
                     f"{did_you_mean(str(rule), SELECTION_RULES)}; "
                     f"choose from {', '.join(SELECTION_RULES)}")
    margin = float(c.number(m.get("margin", 0.05), "selection.margin"))
    if margin < 0:
        raise c.fail("selection.margin", f"must be >= 0, got {margin}")
    return SelectionSpec(rule=rule, margin=margin)


def _parse_confirm(c: _Checker, data: Any, baselines: tuple[str, ...]) -> ConfirmSpec:
    m = c.mapping(data, "confirm")
    defaults = ConfirmSpec()
    candidates = c.integer(m, "candidates", defaults.candidates, section="confirm", minimum=1)
    block = c.integer(m, "block", defaults.block, section="confirm", minimum=2)
    blocks = c.integer(m, "blocks", defaults.blocks, section="confirm", minimum=1)
    finalists = c.integer(m, "finalists", defaults.finalists, section="confirm", minimum=1)
    for key, value, cap in (("candidates", candidates, MAX_CANDIDATES),
                            ("finalists", finalists, MAX_CANDIDATES),
                            ("block", block * blocks, MAX_CONFIRM_DRAWS)):
        if value > cap:
            what = ("`confirm.block × confirm.blocks`" if key == "block"
                    else f"`confirm.{key}`")
            raise c.fail(f"confirm.{key}", f"{what} must be <= {cap}, got {value}")
    confidence = m.get("confidence", defaults.confidence)
    c.number(confidence, "confirm.confidence")
    if not 0.5 < confidence < 1:
        raise c.fail("confirm.confidence", f"must lie strictly between 0.5 and 1, "
                     f"got {confidence!r}")
    reference = m.get("reference", baselines[0] if baselines else None)
    if reference is not None and reference not in baselines:
        shown = ", ".join(baselines) or "none"
        raise c.fail("confirm.reference", f"must be one of the study's baselines ({shown}) or "
                     f"null, got {reference!r}{did_you_mean(str(reference), baselines)}")
    return ConfirmSpec(candidates=candidates, block=block, blocks=blocks, finalists=finalists,
                       confidence=float(confidence), reference=reference)


def _parse_aim(c: _Checker, data: Any, baselines: tuple[str, ...]) -> str | None:
    m = c.mapping(data, "aim")
    beat = m.get("beat")
    if beat is not None and beat not in baselines:
        shown = ", ".join(baselines) or "none"
        raise c.fail("aim.beat", f"must be one of the study's baselines ({shown}), got "
                     f"{beat!r}{did_you_mean(str(beat), baselines)}")
    return beat


def _parse_tracking(c: _Checker, data: Any) -> str | None:
    m = c.mapping(data, "tracking")
    uri = m.get("mlflow")
    if uri is not None and (not isinstance(uri, str) or not uri.strip()):
        raise c.fail("tracking.mlflow", f"must be an MLflow tracking URI such as "
                     f"http://127.0.0.1:5000, got {mask_uri(str(uri))!r}")
    return uri.strip() if uri else None


def mask_uri(uri: str) -> str:
    """`uri` with its password shown as `***`: tracking URIs go through the same masking as
    storage URLs (`tuning.spec._secrets.hide_password`)."""
    from tuning.spec._secrets import hide_password

    return hide_password(uri)


def _check_corners(c: _Checker, spec: StudySpec) -> None:
    """Every suggestion must give valid Params: try the all-low and all-high corners."""
    for corner in ("low", "high"):
        values = {}
        for p in spec.search:
            if p.choices is not None:  # categorical
                values[p.optuna_name] = p.choices[0 if corner == "low" else -1]
            else:
                values[p.optuna_name] = getattr(p, corner)
        try:
            spec.params_from(values)
        except (ValueError, TypeError) as exc:
            raise c.fail("search", f"at the {corner} end of every range the parameters are "
                         f"invalid: {exc}") from None
