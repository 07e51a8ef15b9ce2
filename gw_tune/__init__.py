"""gw-tune: tune and track the global-workspace agent."""

__version__ = "0.1.0"
