"""Presentation: tables, plots and the HTML report, computed from stored studies.

Compute first (`_data`, `_curves`, `_validate`, `_hypervolume`), then draw (`_plots`, `_html`);
`_report` writes the directory, `_export` the parameter file, `_selection` chooses the trial.
"""

from reports._export import RefusedOutput, export_document, write_export
from reports._paper import published_table
from reports._report import Report, write_report
from reports._selection import NoFeasibleTrial, choice_text, choose
from reports._tables import PAPER_COLUMNS, paper_table
from reports._validate import DEFAULT_DRAWS, Validation, validate

__all__ = ["DEFAULT_DRAWS", "PAPER_COLUMNS", "NoFeasibleTrial", "RefusedOutput", "Report",
           "Validation", "choice_text", "choose", "export_document", "paper_table",
           "published_table", "validate", "write_export", "write_report"]
