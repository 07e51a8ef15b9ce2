"""Drawing an `Ablation`: its figure, its tables for print and page, and its directory.

`write_ablation` writes what `gw-tune ablate` leaves (CSV tables, a PNG figure, a static
index.html); `report_part` is the study report's "Ablation" section, computed and written in one
call.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from agent import VARIANT_SUMMARY, Params
from reports._ablation import COMPARED, FULL, Ablation, ablate
from reports._files import spreadsheet_safe, write_text, write_with
from reports._html import Section, page, table_html

WIDTH = 9.0  # inches, as reports/_plots.py
DPI = 110
VERDICT_COLOURS = {"worse": "#d62728", "better": "#2ca02c", "no detectable difference": "#7f7f7f"}
REPORT_DRAWS = 5
"""The study report's ablation: enough for the large effects; `gw-tune ablate` for the rest."""


def differences_figure(ablation: Ablation) -> Figure:
    """One panel per compared metric: each variant's difference to the full model with its
    (Bonferroni) interval, coloured by Holm's verdict."""
    fig = Figure(figsize=(WIDTH, 0.45 * len(ablation.variants) + 2.0), layout="constrained")
    axes = fig.subplots(1, len(COMPARED), sharey=True)
    y = np.arange(len(ablation.variants))[::-1]
    for ax, (metric, direction) in zip(axes, COMPARED.items(), strict=True):
        rows = ablation.differences[ablation.differences.metric == metric].set_index("variant")
        rows = rows.loc[list(ablation.variants)]
        colours = [VERDICT_COLOURS[v] for v in rows["verdict"]]
        ax.axvline(0.0, color="black", linewidth=0.8)
        ax.hlines(y, rows["low"], rows["high"], colors=colours, linewidth=2.2)
        ax.scatter(rows["difference"], y, c=colours, s=36, zorder=3)
        better = "higher" if direction == "maximize" else "lower"
        ax.set_title(f"{metric}: variant − full\n({better} is better)", fontsize=10)
        ax.grid(alpha=0.3, axis="x")
    axes[0].set_yticks(y, list(ablation.variants))
    handles = [Line2D([], [], color=colour, marker="o", linewidth=2.2, label=verdict)
               for verdict, colour in VERDICT_COLOURS.items()]
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8)
    fig.suptitle(f"{ablation.label}: paired over {len(ablation.draws)} draws; bars "
                 f"{100 * ablation.interval_level:.3g} % (Bonferroni), colour Holm's verdict",
                 fontsize=10)
    return fig


def display_table(ablation: Ablation) -> pd.DataFrame:
    """The summary as text cells: each model's means and deaths and, for a variant, each
    difference to the full model with its interval, marked where Holm finds it worse or better."""
    rows = []
    for _, r in ablation.summary.iterrows():
        row = {"variant": r["variant"], "MH": f"{r['MH']:.3f}", "MWG": f"{r['MWG']:.3f}",
               "deaths": f"{r['deaths']}/{r['runs']} ({100 * r['death rate']:.1f} %)"}
        for metric in COMPARED:
            row[f"{metric} − full"] = "" if r["variant"] == FULL else _difference_cell(r, metric)
        rows.append(row)
    return pd.DataFrame(rows)


def _difference_cell(row: pd.Series, metric: str) -> str:
    """"+0.052 [-0.182, +0.286]", with " worse" or " better" when Holm rejects; deaths in points."""
    scale, digits, unit = (100, 1, " pp") if metric == "death rate" else (1, 3, "")
    low, mid, high = (scale * row[f"{metric} {part}"] for part in ("low", "difference", "high"))
    verdict = row[f"{metric} verdict"]
    mark = "" if verdict.startswith("no ") else f" {verdict}"
    return f"{mid:+.{digits}f} [{low:+.{digits}f}, {high:+.{digits}f}]{unit}{mark}"


def differences_table(ablation: Ablation) -> pd.DataFrame:
    """Every comparison with its p-values, for the page."""
    frame = ablation.differences.copy()
    frame.insert(3, "variant value", frame.pop("value"))
    return frame.rename(columns={"low": f"{100 * ablation.interval_level:.3g}% low",
                                 "high": f"{100 * ablation.interval_level:.3g}% high"})


def environment_table(ablation: Ablation, metric: str) -> pd.DataFrame:
    """Rows the environments, columns the models: the full model's mean `metric` over the draws,
    and each variant's difference to it."""
    table = ablation.by_env.pivot(index="env", columns="variant",
                                  values=metric if metric == "deaths" else f"{metric} difference")
    table = table.reindex(index=list(ablation.envs), columns=[FULL, *ablation.variants])
    if metric != "deaths":
        full = ablation.by_env[ablation.by_env.variant == FULL].set_index("env")[metric]
        table[FULL] = full.reindex(ablation.envs)
    table.columns = [str(c) for c in table.columns]
    return table.reset_index().rename(columns={"env": "ENV"})


def setup_table(ablation: Ablation) -> pd.DataFrame:
    rows = [("set", ablation.label), ("draws", f"{ablation.draws[0]}–{ablation.draws[-1]} "
                                                f"({len(ablation.draws)})"),
            ("suite seed", str(ablation.seed)), ("environments", ", ".join(ablation.envs)),
            ("iterations T", str(ablation.iterations))]
    rows += [(name, f"{value:.4g}" if isinstance(value, float) else str(value))
             for name, value in ablation.params.to_dict().items() if name != "iterations"]
    return pd.DataFrame(rows, columns=["key", "value"])


def sections(ablation: Ablation, prefix: str = "") -> list[Section]:
    """The page's sections; file names (the figure) carry `prefix`."""
    variants = pd.DataFrame({"variant": [FULL, *ablation.variants],
                             "what it switches off": [VARIANT_SUMMARY[v] for v in
                                                      (FULL, *ablation.variants)]})
    env_note = ("Means over the draws, per environment: the full model's value and each variant's "
                "difference to it (descriptive: no test per environment).")
    return [
        _summary_section(Section(f"{prefix}summary", "Ablation"), ablation, prefix)
        .table(differences_table(ablation), f"t-{prefix}differences",
               caption="Every comparison, with its p-values"),
        Section(f"{prefix}variants", "The variants").table(variants, f"t-{prefix}variants",
                                                           key_value=True)
        .text("Exact rules: docs/model.md §10. Every variant changes only its own part of the "
              "step and draws the same random numbers, so it meets the same worlds and agents.",
              note=True),
        Section(f"{prefix}environments", "Per environment").text(env_note, note=True)
        .raw("".join(table_html(environment_table(ablation, metric), f"t-{prefix}env-{metric}",
                                caption=caption, digits=3)
                     for metric, caption in (("MH", "MH"), ("MWG", "MWG"),
                                             ("deaths", "Deaths (of the draws)")))),
        Section(f"{prefix}setup", "Setup").table(setup_table(ablation), f"t-{prefix}setup",
                                                 key_value=True),
    ]


def _summary_section(section: Section, ablation: Ablation, prefix: str) -> Section:
    """The outcome in words, the figure, the summary table and the method."""
    return (section.text(_sentence(ablation))
            .image(f"{prefix}differences.png", "Each variant's difference to the full model in MH, "
                                               "MWG and death rate, with its interval")
            .table(display_table(ablation), f"t-{prefix}summary",
                   caption="Variants against the full model (differences with their intervals)")
            .text(ablation.method(), note=True))


def _sentence(ablation: Ablation) -> str:
    """For each variant, the metrics in which Holm finds it worse or better; then those with no
    detectable difference in any."""
    said, none = [], []
    for variant in ablation.variants:
        rows = ablation.differences[ablation.differences.variant == variant]
        found = [f"{verdict} in {', '.join(rows.loc[rows.verdict == verdict, 'metric'])}"
                 for verdict in ("worse", "better") if (rows.verdict == verdict).any()]
        (said.append(f"without {variant} the agent is {' and '.join(found)}") if found
         else none.append(variant))
    text = "; ".join(said) if said else "no variant differs detectably from the full model"
    if none and said:
        text += (f"; without {', '.join(none)} there is no detectable difference in "
                 f"{', '.join(COMPARED)}")
    return (f"{ablation.label}, {len(ablation.draws)} draws × {len(ablation.envs)} environments "
            f"(family-wise 5 % per metric, Holm): {text}.")


def write_files(ablation: Ablation, out: Path, prefix: str = "") -> list[str]:
    """The CSV tables and the figure, named with `prefix`; the names written."""
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for name, frame in (("summary", ablation.summary), ("differences", ablation.differences),
                        ("by_env", ablation.by_env), ("per_draw", ablation.per_draw),
                        ("runs", ablation.runs)):
        write_with(out / f"{prefix}{name}.csv", functools.partial(_write_csv, frame))
        files.append(f"{prefix}{name}.csv")
    fig = differences_figure(ablation)
    write_with(out / f"{prefix}differences.png",
               lambda tmp: fig.savefig(tmp, dpi=DPI, format="png"))
    files.append(f"{prefix}differences.png")
    return files


def _write_csv(frame: pd.DataFrame, path: Path) -> None:
    spreadsheet_safe(frame).to_csv(path, index=False)


def write_ablation(ablation: Ablation, out: Path) -> list[str]:
    """`gw-tune ablate`'s directory: the files of `write_files` and index.html."""
    files = write_files(ablation, out)
    write_text(out / "index.html", page(f"gw-tune ablation: {ablation.label}",
                                        "What each part of the mind contributes: the full model "
                                        "against each variant with that part switched off.",
                                        sections(ablation)))
    return [*files, "index.html"]


@dataclasses.dataclass(frozen=True)
class ReportPart:
    section: Section
    files: list[str]


def report_part(params: Params, out: Path, *, label: str, seed: int, envs: tuple[str, ...],
                iterations: int, draws: int = REPORT_DRAWS,
                log: Callable[[str], None] = lambda _: None) -> ReportPart:
    """The study report's "Ablation" section for its chosen set, on `draws` held-out draws; its
    files (prefixed `ablation_`) are written into `out`."""
    log(f"ablation of the chosen set on {draws} held-out draws")
    ablation = ablate(params, draws=draws, seed=seed, envs=envs, iterations=iterations, label=label)
    prefix = "ablation_"
    files = write_files(ablation, out, prefix=prefix)
    section = (_summary_section(Section("ablation", "Ablation"), ablation, prefix)
               .table(environment_table(ablation, "MWG"), f"t-{prefix}env-MWG", digits=3,
                      caption="MWG per environment: the full model, and each variant's difference")
               .text(f"A small run ({draws} draws) to keep the report fast. gw-tune ablate --study "
                     f"NAME runs more (--draws), with the per-environment tables of MH and deaths "
                     f"and every comparison's p-values.", note=True))
    return ReportPart(section, files)
