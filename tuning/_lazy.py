"""PEP 562 exports: a package's public names imported from their modules when first used, so
importing a package costs only what its caller touches (`gw-tune --help`, `studies` and `show`
load neither the model nor SciPy, pandas or SQLAlchemy)."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(package: str, table: Mapping[str, tuple[str, ...]],
                 namespace: dict[str, Any]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """`__getattr__` and `__dir__` for `package`, whose `table` maps each module (relative to
    it) to the names it exports; a name equal to its module's without the `_` is the module
    itself (`storages.schema`). A name, once imported, is kept in `namespace`."""
    module_of = {name: module for module, names in table.items() for name in names}

    def __getattr__(name: str) -> Any:
        module = module_of.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        loaded = importlib.import_module(f"{package}.{module}")
        value = loaded if name == module.lstrip("_") else getattr(loaded, name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted({*namespace, *module_of})

    return __getattr__, __dir__
