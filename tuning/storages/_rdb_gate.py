"""The storage speedups' gate: the one place gw-tune imports Optuna's private storage internals,
and where an RDB storage is built (`_rdb.BulkRDBStorage`, or Optuna's own `RDBStorage`:
`tuning._gate`).

`_rdb` takes Optuna's RDB models from here and is imported only once the gate is open;
they are loaded on first use (with SQLAlchemy: a journal needs neither), so an Optuna that moved
them still runs gw-tune, on the stock path.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Collection
from typing import TYPE_CHECKING, Any

import optuna

from tuning._gate import use_speedups

if TYPE_CHECKING:
    from optuna.storages._rdb import models as models
    from optuna.storages._rdb.storage import _create_scoped_session as _create_scoped_session

    from tuning.storages._rdb import SamplerRows

TESTED_OPTUNA = ("5.1.0",)
"""The Optuna versions the RDB equality tests (`tests/tuning/test_speedups.py`) passed on."""

_RDB_NAMES = {  # name here: (Optuna's private module, the name in it; None: the module)
    "models": ("optuna.storages._rdb.models", None),
    "_create_scoped_session": ("optuna.storages._rdb.storage", "_create_scoped_session"),
}


def __getattr__(name: str) -> Any:
    """Optuna's RDB internals, imported when `tuning.storages._rdb` asks for them."""
    if name not in _RDB_NAMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module, attr = _RDB_NAMES[name]
    loaded = importlib.import_module(module)
    return loaded if attr is None else getattr(loaded, attr)


def _importable() -> bool:
    """`tuning.storages._rdb` imports: Optuna still has every private name it uses."""
    try:
        import tuning.storages._rdb  # noqa: F401
    except (ImportError, AttributeError):
        return False
    return True


def speedups() -> bool:
    """Whether the RDB speedups run (a tested Optuna, not turned off)."""
    return use_speedups(TESTED_OPTUNA, _importable)


def rdb_storage(url: str, **kwargs: Any) -> optuna.storages.RDBStorage:
    """`optuna.storages.RDBStorage(url, **kwargs)`, or gw-tune's subclass that stores the same
    rows in one short transaction (`tuning.storages._rdb.BulkRDBStorage`) when the gate is open."""
    if speedups():
        from tuning.storages._rdb import BulkRDBStorage

        return BulkRDBStorage(url, **kwargs)
    return optuna.storages.RDBStorage(url, **kwargs)


def light_rows(storage: object, study_id: int, omit: Collection[str]) -> SamplerRows | None:
    """gw-tune's light reads of a study's trials on `storage` (without the user attrs in `omit`)
    if it is a `BulkRDBStorage`, else None (Optuna's reads)."""
    rdb = sys.modules.get("tuning.storages._rdb")  # never loaded: no BulkRDBStorage was built
    if rdb is None or not isinstance(storage, rdb.BulkRDBStorage):
        return None
    rows: SamplerRows = rdb.SamplerRows(storage, study_id, omit=omit)
    return rows


try:  # loaded by `import optuna.storages`: costs nothing
    from optuna.storages.journal._storage import JournalOperation
except ImportError:
    JournalOperation = None  # type: ignore[assignment,misc]


def journal_operation(code: int) -> str | None:
    """The name of the journal's operation `code` (for a message), None if unknown."""
    if JournalOperation is None:
        return None
    try:
        return JournalOperation(code).name
    except ValueError:
        return None
