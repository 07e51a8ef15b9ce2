"""Presentation: tables, plots and the HTML report, computed from stored studies.

Compute first (`_data`, `_curves`, `_validate`, `_hypervolume`), then draw (`_plots`, `_html`);
`_report` writes the directory, `_export` the parameter file.
"""

from reports._export import export_document
from reports._paper import published_table
from reports._selection import NoFeasibleTrial, choice_text, choose
from reports._tables import PAPER_COLUMNS, paper_table

__all__ = ["PAPER_COLUMNS", "NoFeasibleTrial", "choice_text", "choose", "export_document", "paper_table",
           "published_table"]
