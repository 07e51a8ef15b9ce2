"""Whether gw-tune's speedups of Optuna run, or Optuna's own classes (the stock path).

The TPE and RDB speedups (`samplers._tpe_gate`, `storages._rdb_gate`) reach into Optuna's
private modules, which any release may move or change. Each gate lists the Optuna versions its
equality tests passed on; on any other version, or with `GW_TUNE_STOCK_OPTUNA=1`, gw-tune builds
Optuna's own `TPESampler` and `RDBStorage` instead (the same trials, slower on long studies) and
says so in one `warning:` line (a `StockOptunaWarning`). `GW_TUNE_STOCK_OPTUNA=0` uses the
speedups on an untested version anyway (and silences the line).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable

import optuna

STOCK_VARIABLE = "GW_TUNE_STOCK_OPTUNA"
_warned = False


def optuna_version() -> str:
    """The installed Optuna's version, as it reports it (the one place the gates read it)."""
    return str(optuna.__version__)


def use_speedups(tested: tuple[str, ...], importable: Callable[[], bool]) -> bool:
    """True to build gw-tune's speedups: the installed Optuna is one of `tested` (or the user
    forced them with `GW_TUNE_STOCK_OPTUNA=0`) and their modules import (`importable`, asked
    last: Optuna's private names may have moved). Otherwise False, after one `warning:` line per
    process saying why."""
    choice = os.environ.get(STOCK_VARIABLE, "").strip()
    version = optuna_version()
    if choice == "1":
        reason = f"{STOCK_VARIABLE}=1 is set (unset it to use them)"
    elif version not in tested and choice != "0":
        reason = (f"Optuna {version} is not a version they were tested on "
                  f"({', '.join(tested)}; {STOCK_VARIABLE}=0 uses them anyway)")
    elif not importable():
        reason = f"Optuna {version} has moved the internals they use"
    else:
        return True
    _warn_once(f"gw-tune's Optuna speedups are off: {reason}; using Optuna {version}'s own "
               f"TPESampler and RDBStorage (the same trials, slower on long studies; "
               f"docs/tuning.md, \"The Optuna version gate\")")
    return False


class StockOptunaWarning(UserWarning):
    """gw-tune runs on Optuna's own classes (one `warning:` line on the command line; -q hides
    it like the libraries' warnings)."""


def _warn_once(message: str) -> None:
    global _warned
    if not _warned:
        _warned = True
        warnings.warn(message, StockOptunaWarning, stacklevel=3)
