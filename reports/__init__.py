"""Presentation: tables, plots and the HTML report, computed from stored studies.

Compute first (`_data`, `_curves`, `_validate`, `_hypervolume`, `_ablation`), then draw (`_plots`,
`_html`, `_ablation_page`); `_report` writes the directory, `_export` the parameter file.
"""

from reports._ablation import Ablation, ablate, check_variants
from reports._ablation_page import display_table as ablation_table
from reports._ablation_page import write_ablation

from reports._export import export_document
from reports._paper import published_table
from reports._selection import NoFeasibleTrial, choice_text, choose
from reports._tables import PAPER_COLUMNS, paper_table

__all__ = ["Ablation", "ablate", "ablation_table", "check_variants", "write_ablation",
           "PAPER_COLUMNS", "NoFeasibleTrial", "choice_text", "choose", "export_document", "paper_table",
           "published_table"]
