"""gw-tune: tune and track the global-workspace agent (the command is `gw_tune.cli:main`)."""

from importlib import metadata

__version__ = metadata.version("gw-tune")

__all__ = ["__version__"]
