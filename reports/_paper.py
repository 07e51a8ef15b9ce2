"""The paper's own published numbers (a copy of its tables ships as package data)."""

from __future__ import annotations

from importlib import resources

import pandas as pd

from agent import METRICS

PUBLISHED = {"initial": ("initial_param_eval", 100), "paper-final": ("results_final_parameters", 500)}
"""Preset → (table in paper_tables.csv, its T)."""


def paper_tables() -> pd.DataFrame:
    with resources.files("reports").joinpath("data/paper_tables.csv").open() as handle:
        return pd.read_csv(handle)


def published_table(preset: str) -> pd.DataFrame:
    """The paper's per-environment table for a preset, in the paper's layout, with a MEAN row.

    `deaths` counts rows with NI < T. The final-set table has no MEAN row in the paper: it is
    recomputed from the rows (the paper's own MEAN rows carry arithmetic slips, MODEL.md [A27]).
    """
    name, T = PUBLISHED[preset]
    rows = paper_tables().query("table == @name and row_key != 'MEAN'")
    table = rows.rename(columns={"row_key": "ENV"})[["ENV", *METRICS]].reset_index(drop=True)
    table["deaths"] = (table["NI"] < T).astype(int)
    mean = table[list(METRICS)].mean().to_dict() | {"ENV": "MEAN", "deaths": int(table["deaths"].sum())}
    return pd.concat([table, pd.DataFrame([mean])], ignore_index=True)
