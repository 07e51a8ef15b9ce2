"""Run one agent in one environment and compute its metrics (docs/model.md §5)."""

from __future__ import annotations

import dataclasses
import functools
import threading
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from agent._environment import Environment
from agent._errors import ConfigError
from agent._kernel import run_kernel, warm_up
from agent._metrics import METRICS
from agent._params import Params
from agent._reference import run_reference
from agent._variants import variant_flags


@dataclasses.dataclass(frozen=True)
class Series:
    """Per-iteration record of a run, length NI (index t−1 is iteration t)."""

    happiness: np.ndarray
    wg: np.ndarray
    position: np.ndarray
    """(NI, 2) row, column after the move."""
    chosen: np.ndarray
    """(NI, 2) direction d, magnitude k of the executed tuple."""
    regime: np.ndarray
    """Start-of-step regime: 0 good, 1 risk, 2 critical (names in `REGIMES`)."""


@dataclasses.dataclass(frozen=True)
class Result:
    """Metrics of one run: FH, MH, HSD, NI, WGFP, MWG, MTI and whether the agent died."""

    FH: float
    MH: float
    HSD: float
    NI: int
    WGFP: float
    MWG: float
    MTI: float
    """Mean wall-clock milliseconds per iteration (whole run / NI; a speed figure)."""
    died: bool
    series: Series | None = None
    """The per-iteration record, for a run made with `record=True`."""

    @property
    def recorded(self) -> Series:
        """`series`, of a run made with `record=True` (ValueError for any other)."""
        if self.series is None:
            raise ValueError("the run was not recorded: simulate(..., record=True) records it")
        return self.series

    def metrics(self) -> dict[str, float | int | bool]:
        return {**{k: getattr(self, k) for k in METRICS}, "died": self.died}


_THREAD = threading.local()


def _generator(seed: int) -> np.random.Generator:
    """`np.random.default_rng(seed)`'s stream on one Generator this thread reuses: numba unboxes
    a Generator it has seen in ~13 µs and a new one in ~50 µs (NumPy builds the bit generator's
    ctypes interface anew), about 5 ms of a trial's 180 runs. Valid until this thread's next call.
    """
    rng = getattr(_THREAD, "rng", None)
    if rng is None:
        rng = _THREAD.rng = np.random.Generator(np.random.PCG64())
    rng.bit_generator.state = _seeded_state(seed)
    return rng


@functools.lru_cache(maxsize=1 << 14)
def _seeded_state(seed: int) -> Mapping[str, Any]:
    """PCG64(seed)'s initial state (9 µs to derive, 1 µs to set): every trial of a study runs
    the same seeds (common random numbers). Read only: the state setter copies it."""
    return np.random.PCG64(seed).state


def simulate(env: Environment, params: Params, *, seed: int, iterations: int | None = None,
             record: bool = False, reference: bool = False, variant: str = "full") -> Result:
    """Run one agent with its own generator seeded `seed`; T = `iterations` or params.iterations.

    `reference=True` runs the plain-Python definition instead of the compiled kernel (slow);
    `variant` names the model (`agent.VARIANTS`: "full", or an ablation of docs/model.md §10).
    """
    T = params.iterations if iterations is None else iterations
    if isinstance(T, bool) or not isinstance(T, (int, np.integer)) or T < 1:
        raise ConfigError(f"`iterations` must be an integer >= 1, got {T!r}")
    flags = variant_flags(variant)
    rng = np.random.default_rng(seed) if reference else _generator(seed)
    if not reference:
        warm_up()
    loop = run_reference if reference else run_kernel
    start = time.perf_counter()
    trace = loop(env.satisfaction, env.start, params, rng, int(T), flags)
    elapsed = time.perf_counter() - start
    h, wg = trace.happiness, trace.wg
    ni = len(h)
    series = None
    if record:  # assembled only when asked for: the tuner never needs it
        series = Series(h, wg, np.stack([trace.row, trace.col], 1),
                        np.stack(np.divmod(trace.executed, env.magnitudes), 1), trace.regime)
    return Result(FH=float(h[-1]), MH=float(h.mean()), HSD=float(h.std()), NI=ni,
                  WGFP=float(wg[-1]), MWG=float(wg.mean()), MTI=1000.0 * elapsed / ni,
                  died=bool(ni < T or h[-1] < params.tau_d), series=series)

