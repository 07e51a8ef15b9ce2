"""Reading the YAML files users write (study files, parameter files) without letting one of them
exhaust the machine: a size limit, no aliases, a nesting limit, and YAML 1.2's floats (`1e-3`)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from agent._errors import ConfigError

MAX_YAML_BYTES = 1 << 20
"""A study or parameter file larger than 1 MiB is refused before it is parsed."""
MAX_YAML_DEPTH = 50
"""Nesting deeper than this is refused (the composer recurses once per level)."""


class _Loader(yaml.SafeLoader):
    """SafeLoader without aliases (a few KB of nested aliases expand to gigabytes), with a depth
    limit, and reading `1e-3` as the number YAML 1.2 makes it (YAML 1.1 makes it a string)."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.YAMLError(f"line {event.start_mark.line + 1}: YAML aliases (*{event.anchor}) "
                                 f"are not accepted; write the value out")
        self._depth = getattr(self, "_depth", 0) + 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                mark = self.peek_event().start_mark
                raise yaml.YAMLError(f"line {mark.line + 1}: nested more than {MAX_YAML_DEPTH} "
                                     f"levels deep")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"), list("-+0123456789"))


def load_yaml_file(path: Path) -> Any:
    """The YAML document in `path`; ConfigError (naming the file and the rule) for anything else."""
    try:
        size = path.stat().st_size
        if not path.is_file():  # a device or a pipe could be read forever
            raise ConfigError(f"{path}: not a regular file")
        if size > MAX_YAML_BYTES:
            raise ConfigError(f"{path}: {size} bytes; a study or parameter file may hold at most "
                             f"{MAX_YAML_BYTES} bytes")
        raw = path.read_bytes()[:MAX_YAML_BYTES + 1]
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    return load_yaml_text(text, source=str(path))


def load_yaml_text(text: str, *, source: str) -> Any:
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 — a SafeLoader subclass
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: not valid YAML ({' '.join(str(exc).split())})") from None
    except RecursionError:
        raise ConfigError(f"{source}: nested too deeply") from None
