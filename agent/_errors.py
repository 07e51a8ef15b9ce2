"""The one error type for bad input, shared by every package."""

from __future__ import annotations


class ConfigError(ValueError):
    """Input that breaks a rule: a parameter, a study or parameter file, a name, a size, an option.

    The message names where (the file or the option), the key and the rule, on one line; the
    `gw-tune` command prints it as `Error: …` and exits 2.
    """
