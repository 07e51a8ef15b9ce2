"""Presentation: tables, plots and the HTML report, computed from stored studies.

Compute first (`_data`, `_curves`, `_validate`, `_hypervolume`, `_ablation`, `_compare`,
`_benchmark`), then draw (`_plots`, `_html`, `_ablation_page`); `_report` writes the directory,
`_export` the parameter file. Choosing the trial is tuning's (`tuning.choose`).
"""

from reports._ablation import Ablation, ablate, check_variants
from reports._ablation_page import display_table as ablation_table
from reports._ablation_page import write_ablation
from reports._benchmark import analyse as analyse_benchmark
from reports._benchmark import held_out as benchmark_held_out
from reports._benchmark import write_benchmark
from reports._compare import Entry as CompareEntry
from reports._compare import compare, write_comparison
from reports._compare import labels as comparison_labels
from reports._export import RefusedOutput, export_document, write_export
from reports._paper import published_table
from reports._report import Report, write_report
from reports._tables import PAPER_COLUMNS, paper_table
from reports._validate import DEFAULT_DRAWS, Validation, check_draws, held_out_test, validate

__all__ = ["DEFAULT_DRAWS", "PAPER_COLUMNS", "Ablation", "CompareEntry", "RefusedOutput", "Report",
           "Validation", "ablate", "ablation_table", "analyse_benchmark", "benchmark_held_out",
           "check_draws", "check_variants", "compare", "comparison_labels", "export_document",
           "held_out_test", "paper_table", "published_table", "validate", "write_ablation",
           "write_benchmark", "write_comparison", "write_export", "write_report"]
