"""The bounds a study must keep (docs/studies.md, "Limits"): names, sizes, memory, sampler options.

Checked when a study file is parsed, so a study past them is a configuration error (exit 2)
before anything is stored, rather than a storage full of failed trials or a killed machine.
"""

from __future__ import annotations

import inspect
import os
import re
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from agent import ConfigError, parse_name

NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,99}")
"""A study name: letters, digits and `._+-`, starting with a letter or digit, at most 100 long.
It names a directory (`runs/<name>/report`), so no `/`, no `..`, nothing invisible."""
MAX_DRAWS = 1_000
MAX_ENVS = 100
MAX_SIDE = 1_000
MAX_MAGNITUDES = 1_000
MAX_SEED = 2**32 - 1
MAX_DESCRIPTION = 10_000
MEMORY_SHARE = 0.8
"""A suite whose environments would need more than this share of the memory available is refused."""

Fail = Callable[[str, str], Exception]
"""(key, rule) → the error to raise: a study file's names the file (`_spec`), an option's the
option (`option_error`)."""


def option_error(key: str, rule: str) -> ConfigError:
    """The error for a command's option `key` (e.g. `--draws`)."""
    return ConfigError(f"{key}: {rule}")


def check_name(name: str, *, where: str = "study") -> str:
    """`name` if it is a valid study name, else ValueError naming the rule."""
    if not isinstance(name, str) or NAME.fullmatch(name) is None:
        shown = name.encode("utf-8", "backslashreplace").decode() if isinstance(name, str) else name
        raise ValueError(f"{where} name {shown!r} is not allowed: use 1-100 letters, digits and "
                         f"`._+-`, starting with a letter or digit")
    return name


def check_options(envs: Iterable[str], draws: int, seed: int, at_once: int | None = None) -> None:
    """A command's `--envs`, `--draws` and `--seed` within the limits a study file must keep;
    `at_once`: the draws it holds in memory at a time (default: all)."""
    check_suite(envs, draws, seed, option_error, prefix="--", at_once=at_once)


def check_suite(envs: Iterable[str], draws: int, seed: int, fail: Fail,
                prefix: str = "suite.", at_once: int | None = None) -> None:
    """Names, draws, environment sizes and seed within their limits, and memory for the
    environments (of `at_once` draws, for a caller that builds and runs them in chunks)."""
    envs = list(envs)
    if not envs or len(envs) > MAX_ENVS or len(set(envs)) != len(envs):
        raise fail(f"{prefix}envs", f"must list 1 to {MAX_ENVS} environments, each once")
    sizes = []
    for env in envs:
        try:
            sizes.append(parse_name(env))
        except ValueError as exc:
            raise fail(f"{prefix}envs", str(exc)) from None
    for env, (side, magnitudes) in zip(envs, sizes, strict=True):
        if side > MAX_SIDE or magnitudes > MAX_MAGNITUDES:
            raise fail(f"{prefix}envs", f"{env}: at most ES{MAX_SIDE}M{MAX_MAGNITUDES} "
                       f"(side <= {MAX_SIDE}, magnitudes <= {MAX_MAGNITUDES})")
    if not 1 <= draws <= MAX_DRAWS:
        raise fail(f"{prefix}draws", f"must be between 1 and {MAX_DRAWS}, got {draws}")
    if not 0 <= seed <= MAX_SEED:
        raise fail(f"{prefix}seed", f"must be between 0 and {MAX_SEED}, got {seed}")
    need, have = suite_bytes(envs, min(draws, at_once or draws)), available_memory()
    if have is not None and need > MEMORY_SHARE * have:
        raise fail(f"{prefix}draws", f"{draws} draws of {len(envs)} environments need about "
                   f"{need / 2**30:.1f} GiB for the environments; this machine has "
                   f"{have / 2**30:.1f} GiB available: use fewer draws or smaller environments")


def suite_bytes(envs: list[str], draws: int) -> int:
    """Peak memory of building the suite's environments: each holds its grid and its satisfaction
    (N²·m doubles each), and `prepare_environments` holds every one of them until all are built
    (its cache then keeps at most CACHE_SIZE); each builder thread holds three more arrays."""
    sizes = [side * side * m * 8 for side, m in map(parse_name, envs)]
    if not sizes:
        return 0
    return 2 * sum(sizes) * draws + 3 * max(sizes) * (os.cpu_count() or 1)


def available_memory() -> int | None:
    """MemAvailable of /proc/meminfo in bytes (None where there is no such file)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def check_sampler_options(sampler: str, options: dict[str, Any], fail: Fail) -> None:
    """Each option must be an argument of the sampler and of its default's type (an int where the
    default is an int, …): a wrong type would otherwise fail every trial, not the file."""
    import optuna

    cls = {"tpe": optuna.samplers.TPESampler, "nsga2": optuna.samplers.NSGAIISampler,
           "random": optuna.samplers.RandomSampler, "gp": optuna.samplers.GPSampler}.get(sampler)
    if cls is None:
        return
    params = inspect.signature(cls).parameters
    for key, value in options.items():
        where = f"sampler.options.{key}"
        if key == "seed":
            raise fail(where, "set the seed with `sampler.seed`")
        if key not in params:
            raise fail(where, f"not an argument of {cls.__name__}")
        default = params[key].default
        if isinstance(default, bool):
            ok = isinstance(value, bool)
        elif isinstance(default, int):
            ok = isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= 10**9
        elif isinstance(default, float):
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        elif isinstance(default, str):
            ok = isinstance(value, str)
        elif default is None:  # optional numbers (probabilities, …); objects are not for YAML
            ok = isinstance(value, (int, float)) and not key.endswith("_func")
        else:  # a callable or an object: not expressible in YAML
            ok = False
        if not ok:
            kind = type(default).__name__ if default is not None else "a number"
            counted = isinstance(default, int) and not isinstance(default, bool)
            raise fail(where, f"must be {kind} (as its default {default!r}), got {value!r}"
                       + (" (0 to 1e9)" if counted else ""))
