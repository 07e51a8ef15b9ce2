"""Tables in the paper's layout, computed from per-run rows (no drawing here)."""

from __future__ import annotations

import pandas as pd

from agent import METRICS

PAPER_COLUMNS: tuple[str, ...] = ("ENV", *METRICS, "deaths")


def paper_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Per-environment means over draws plus a MEAN row; `deaths` counts the runs that died.

    `runs` has the columns of `agent.run_suite`. Environments keep their order of appearance.
    """
    order = list(dict.fromkeys(runs["env"]))
    grouped = runs.groupby("env", sort=False)
    table = grouped[list(METRICS)].mean().reindex(order)
    table["deaths"] = grouped["died"].sum().reindex(order).astype(int)
    mean = runs[list(METRICS)].mean().to_frame("MEAN").T
    mean["deaths"] = int(runs["died"].sum())
    table = pd.concat([table, mean])
    table.index.name = "ENV"
    return table.reset_index()
