"""The agent's parameters (docs/model.md §6): one frozen dataclass, validated in one place."""

from __future__ import annotations

import dataclasses
import math
import numbers
from pathlib import Path
from typing import Any, ClassVar

import yaml

from agent._errors import ConfigError
from agent._text import did_you_mean
from agent._yaml import load_yaml_file

# World constants of docs/model.md §6: fixed, never tuned.
ALPHA = 10.0  # magnitudes lie in [-ALPHA, ALPHA]
SIGMA = 3.0  # Gaussian smoothing of the grid
KAPPA = 10.0  # happiness gain divisor: dh = f / KAPPA
REWARD_CENTRE = 5.0  # signed evaluation f = p - REWARD_CENTRE
H_MAX = 10.0  # happiness is clipped to [0, H_MAX]
ATTENTION_FLOOR = 1e-6
MODULE_FLOOR = 1e-3
RATE_SD = 0.001  # standard deviation of the learning-rate draw N(lambda, RATE_SD)


@dataclasses.dataclass(frozen=True)
class Params:
    """Every tunable parameter of the global-workspace agent (docs/model.md §6)."""

    iterations: int = 100
    """T, the number of iterations of a run."""
    h0: float = 5.0
    """Initial degree of happiness h(0)."""
    fatigue: float = 0.1
    """c, the constant subtracted from happiness at every iteration."""
    tau_d: float = 2.0
    """τd, death threshold: the agent dies when h < τd."""
    tau_c: float = 3.0
    """τc, critical near-death threshold (the paper's τ+ε): critical regime when h ≤ τc."""
    tau_r: float = 4.0
    """τr, risk threshold: good regime when h ≥ τr, risk regime between τc and τr."""
    attentional_limit: int = 2
    """A, the number of tuples the attention sends to the global workspace."""
    stm_capacity: int = 3
    """Short-term memory capacity (beliefs)."""
    beta_s: float = 2.0
    """β_s, short-term memory threshold on |f|."""
    ltm_capacity: int = 2
    """Long-term memory capacity (beliefs)."""
    beta_l: float = 4.0
    """β_l, long-term memory threshold on |f|."""
    lambda_l: float = 0.05
    """λl, attention learning rate for |f| ≤ β_s."""
    lambda_m: float = 0.1
    """λm, attention learning rate for β_s < |f| ≤ β_l."""
    lambda_h: float = 0.2
    """λh, attention learning rate for |f| > β_l."""
    eta: float = 0.05
    """η, step of the global-workspace module-weight learning."""

    PRESETS: ClassVar[tuple[str, ...]] = ("initial", "paper-final", "paper-final-literal")
    INTEGER_FIELDS: ClassVar[tuple[str, ...]] = ("iterations", "attentional_limit", "stm_capacity",
                                                 "ltm_capacity")

    def __post_init__(self) -> None:
        _validate(self)

    @classmethod
    def preset(cls, name: str) -> Params:
        """The paper's sets: "initial", "paper-final" or "paper-final-literal" (λm 1.5, λh 2)."""
        if name not in _PRESET_VALUES:
            raise ConfigError(f"unknown preset {name!r}{did_you_mean(name, cls.PRESETS)}; "
                             f"choose one of {', '.join(cls.PRESETS)}")
        return cls(**_PRESET_VALUES[name])

    @classmethod
    def load(cls, source: str | Path) -> Params:
        """A preset by name, or the parameter file at `source` (a path, or a name ending .yaml)."""
        if str(source) in cls.PRESETS:
            return cls.preset(str(source))
        if str(source).endswith((".yaml", ".yml")) or Path(source).exists():
            return cls.from_yaml(source)
        return cls.preset(str(source))  # raises, with a suggestion

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_mapping(cls, data: Any, *, source: str = "parameters") -> Params:
        """Build from a mapping of field names; `base: PRESET` fills the fields not given.

        A `provenance` mapping (written by `gw-tune export`) is accepted and ignored.
        """
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: expected a mapping of parameter names to values, "
                             f"got {type(data).__name__}")
        values = dict(data)
        values.pop("provenance", None)
        base = values.pop("base", None)
        names = cls.field_names()
        for key in values:
            if key not in names:
                raise ConfigError(f"{source}: unknown parameter `{key}`"
                                 f"{did_you_mean(str(key), names + ('base', 'provenance'))}")
        if base is not None:
            if not isinstance(base, str):
                raise ConfigError(f"{source}: `base` must be a preset name, got {base!r}")
            return dataclasses.replace(cls.preset(base), **values)
        missing = [n for n in names if n not in values]
        if missing:
            raise ConfigError(f"{source}: missing parameter(s) {', '.join(missing)} "
                             f"(give them, or `base: paper-final` to start from a preset)")
        return cls(**values)

    @classmethod
    def from_yaml(cls, path: str | Path) -> Params:
        """Read a YAML file written by `to_yaml`, `gw-tune export` or by hand."""
        path = Path(path)
        data = load_yaml_file(path)
        try:
            return cls.from_mapping(data, source=str(path))
        except ValueError as exc:
            msg = str(exc)
            raise ConfigError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None

    def to_dict(self) -> dict[str, int | float]:
        return dataclasses.asdict(self)

    def to_yaml(self) -> str:
        """The parameters as YAML text that `from_yaml` reads back unchanged."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    def replace(self, **changes: Any) -> Params:
        """A copy with some fields changed (validated like any new instance)."""
        names = self.field_names()
        for key in changes:
            if key not in names:
                raise ConfigError(f"unknown parameter `{key}`{did_you_mean(key, names)}")
        return dataclasses.replace(self, **changes)


_PRESET_VALUES: dict[str, dict[str, int | float]] = {
    "initial": dict(iterations=100, h0=5.0, fatigue=0.1, tau_d=2.0, tau_c=3.0, tau_r=4.0,
                    attentional_limit=2, stm_capacity=3, beta_s=2.0, ltm_capacity=2, beta_l=4.0,
                    lambda_l=0.05, lambda_m=0.1, lambda_h=0.2, eta=0.05),
    "paper-final": dict(iterations=500, h0=5.0, fatigue=0.05, tau_d=2.0, tau_c=3.5, tau_r=4.5,
                        attentional_limit=2, stm_capacity=5, beta_s=1.5, ltm_capacity=6,
                        beta_l=4.0, lambda_l=0.05, lambda_m=0.15, lambda_h=0.2, eta=0.05),
}
# The printed learning rates 1.5 and 2 (docs/model.md [A25]), kept for comparison.
_PRESET_VALUES["paper-final-literal"] = {**_PRESET_VALUES["paper-final"],
                                         "lambda_m": 1.5, "lambda_h": 2.0}


MAX_ITERATIONS = 100_000
MAX_CAPACITY = 1_000
MAX_RATE = 1e6
LIMITS: dict[str, float] = {
    "iterations": MAX_ITERATIONS, "attentional_limit": MAX_CAPACITY,
    "stm_capacity": MAX_CAPACITY, "ltm_capacity": MAX_CAPACITY,
    **{name: MAX_RATE for name in ("fatigue", "beta_s", "beta_l", "lambda_l", "lambda_m",
                                   "lambda_h", "eta")}}
"""Upper limits (docs/studies.md): beyond them a run's arrays or its time are unbounded, and no
value of the model needs them (docs/model.md §8: the ranges end at 10 and 4.99)."""


def _validate(p: Params) -> None:
    """Raise ConfigError naming the field, the rule and the value for the first broken rule."""
    for f in dataclasses.fields(p):
        value = getattr(p, f.name)
        if isinstance(value, bool):
            raise ConfigError(f"`{f.name}` must be a number, got {value!r}")
        if f.name in Params.INTEGER_FIELDS:
            if not isinstance(value, numbers.Integral):
                raise ConfigError(f"`{f.name}` must be an integer, got {value!r}")
            object.__setattr__(p, f.name, int(value))  # numpy integers become plain ints
        else:
            if not isinstance(value, numbers.Real):
                raise ConfigError(f"`{f.name}` must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ConfigError(f"`{f.name}` must be finite, got {value!r}")
            object.__setattr__(p, f.name, float(value))
    for name, limit in LIMITS.items():
        if abs(getattr(p, name)) > limit:
            raise ConfigError(f"`{name}` must be at most {limit:g} (a documented limit), "
                             f"got {getattr(p, name)!r}")
    rules = [
        ("iterations", p.iterations >= 1, "iterations >= 1"),
        ("attentional_limit", p.attentional_limit >= 1, "attentional_limit >= 1"),
        ("stm_capacity", p.stm_capacity >= 1, "stm_capacity >= 1"),
        ("ltm_capacity", p.ltm_capacity >= 1, "ltm_capacity >= 1"),
        ("h0", 0.0 <= p.h0 <= H_MAX, f"0 <= h0 <= {H_MAX:g}"),
        ("tau_d", 0.0 <= p.tau_d, "tau_d >= 0"),
        ("tau_c", p.tau_d < p.tau_c, "tau_d < tau_c"),
        ("tau_r", p.tau_c < p.tau_r, "tau_c < tau_r"),
        ("tau_r", p.tau_r <= H_MAX, f"tau_r <= {H_MAX:g}"),
        ("beta_s", p.beta_s >= 0.0, "beta_s >= 0"),
        ("beta_l", p.beta_s < p.beta_l, "beta_s < beta_l"),
    ]
    rules += [(name, getattr(p, name) >= 0.0, f"{name} >= 0")
              for name in ("fatigue", "lambda_l", "lambda_m", "lambda_h", "eta")]
    for name, ok, rule in rules:
        if not ok:
            shown = ", ".join(f"{n}={getattr(p, n)!r}" for n in _fields_in(rule))
            raise ConfigError(f"`{name}`: `{rule}` must hold, but got {shown}")


def _fields_in(rule: str) -> list[str]:
    return [n for n in Params.field_names() if n in rule.replace("<", " ").replace(">", " ").split()]
