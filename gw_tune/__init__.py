"""gw-tune: tune and track the global-workspace agent."""

from importlib import metadata

__version__ = metadata.version("gw-tune")
