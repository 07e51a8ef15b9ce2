"""Presentation: tables, plots and the HTML report, computed from stored studies."""

from reports._tables import PAPER_COLUMNS, paper_table

__all__ = ["PAPER_COLUMNS", "paper_table"]
