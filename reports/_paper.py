"""The paper's own published numbers (a copy of its tables ships as package data)."""

from __future__ import annotations

from importlib import resources

import pandas as pd

from agent import METRICS
from reports._tables import paper_table

PUBLISHED = {"initial": ("initial_param_eval", 100),
             "paper-final": ("results_final_parameters", 500)}
"""Preset → (table in paper_tables.csv, its T)."""


def paper_tables() -> pd.DataFrame:
    with resources.files("reports").joinpath("data/paper_tables.csv").open() as handle:
        return pd.read_csv(handle)


def published_table(preset: str) -> pd.DataFrame:
    """The paper's per-environment table for a preset, in the paper's layout, with a MEAN row.

    A row counts as a death when NI < T. The final-set table has no MEAN row in the paper: like the
    initial one it is recomputed from the rows (the paper's MEAN rows carry slips: docs/model.md
    [A27]).
    """
    name, T = PUBLISHED[preset]
    rows = paper_tables().query("table == @name and row_key != 'MEAN'")
    runs = rows.rename(columns={"row_key": "env"})[["env", *METRICS]]
    return paper_table(runs.assign(died=runs["NI"] < T))
