"""What a run measures, by name (no model code: the study checker imports these cheaply)."""

from __future__ import annotations

METRICS: tuple[str, ...] = ("MH", "MWG", "FH", "HSD", "NI", "WGFP", "MTI")
"""The paper's metrics, in its table order."""
REGIMES: tuple[str, ...] = ("good", "risk", "critical")
