"""The report's figures. Each function takes computed data (`_data`, `_curves`, the race's table)
and returns a matplotlib Figure; nothing here reads a study.

Figures are built with the object API (no pyplot), so nothing is left open in a global registry.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from agent import Environment
from reports._data import History

WIDTH = 9.0  # inches: legible at page width at 110 dpi
SET_COLOURS = {"chosen": "#d62728", "initial": "#7f7f7f", "paper-final": "#1f77b4"}


def _arrow(direction: str) -> str:
    return "higher is better" if direction == "maximize" else "lower is better"


def pareto_figure(points: pd.DataFrame, objectives: list[tuple[str, str]], title: str,
                  chosen_label: str = "chosen") -> Figure:
    """Second objective (x) against the first (y): feasible, infeasible, the front, the baselines
    and the chosen trial (`points` as `_data.pareto_points` computes them)."""
    fig = Figure(figsize=(WIDTH, 5.5), layout="constrained")
    ax = fig.add_subplot()
    if len(objectives) < 2:
        ax.text(0.5, 0.5, "single-objective study: no Pareto front", ha="center", transform=ax.transAxes)
        return fig
    (y, y_direction), (x, x_direction) = objectives[:2]
    for ok, style in ((False, dict(marker="x", color="#bbbbbb", label="infeasible")),
                      (True, dict(marker="o", color="#6baed6", label="feasible", alpha=0.7))):
        pts = points[points["feasible"] == ok]
        ax.scatter(pts[x], pts[y], s=22, linewidths=1, **style)
    front = points[points["front"]].sort_values(x, kind="stable")
    if not front.empty:
        ax.plot(front[x], front[y], "-", color="#08519c", marker="o", markersize=5,
                label="feasible Pareto front")
    for _, row in points[points["baseline"].notna()].iterrows():
        ax.scatter(row[x], row[y], marker="s", s=90, edgecolor="black",
                   color=SET_COLOURS.get(row["baseline"], "#ff7f0e"), zorder=5,
                   label=f"baseline {row['baseline']} (trial {row['number']}"
                         f"{'' if row['feasible'] else ', infeasible'})")
    for _, row in points[points["chosen"]].iterrows():
        ax.scatter(row[x], row[y], marker="*", s=320, color=SET_COLOURS["chosen"],
                   edgecolor="black", zorder=6, label=f"{chosen_label} (trial {row['number']})")
    ax.set_xlabel(f"{x} ({_arrow(x_direction)})")
    ax.set_ylabel(f"{y} ({_arrow(y_direction)})")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=9)
    return fig


def history_figure(history: History, objectives: list[tuple[str, str]]) -> Figure:
    """Each objective over trials (best feasible so far as a line), and the hypervolume."""
    trials, volume = history.trials, history.hypervolume
    rows = len(objectives) + (0 if volume.empty else 1)
    fig = Figure(figsize=(WIDTH, 2.6 * rows), layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    ok, bad = trials[trials["feasible"]], trials[~trials["feasible"]]
    for ax, (name, direction) in zip(axes, objectives):
        ax.scatter(bad["number"], bad[name], s=10, color="#cccccc", label="infeasible")
        ax.scatter(ok["number"], ok[name], s=12, color="#3182bd", label="feasible")
        ax.step(ok["number"], ok[f"best {name}"], where="post", color="#d62728",
                label="best feasible")
        ax.set_ylabel(name)
        ax.set_title(f"{name} per trial ({_arrow(direction)})", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    if not volume.empty:
        axes[-1].plot(volume["number"], volume["hypervolume"], color="#31a354")
        axes[-1].set_ylabel("hypervolume")
        axes[-1].set_title("Hypervolume of the feasible front", fontsize=10)
        axes[-1].grid(alpha=0.3)
    axes[-1].set_xlabel("trial number")
    return fig


def importance_figure(importances: pd.DataFrame) -> Figure:
    fig = Figure(figsize=(WIDTH, 0.35 * max(len(importances), 4) + 1.5), layout="constrained")
    ax = fig.add_subplot()
    order = importances.sum(axis=1).sort_values().index
    importances.loc[order].plot.barh(ax=ax, width=0.8)
    ax.set_xlabel("importance (share of the objective's variation)")
    ax.set_title("Parameter importances per objective")
    ax.grid(alpha=0.3, axis="x")
    return fig


def curves_figure(curves: dict[str, pd.DataFrame]) -> Figure:
    """Happiness and WG over iterations per parameter set: mean of the living, 25–75 % band."""
    fig = Figure(figsize=(WIDTH, 7.0), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True, height_ratios=[3, 3, 1.4])
    for name, frame in curves.items():
        colour = SET_COLOURS.get(name, None)
        for ax, key in zip(axes[:2], ("h", "wg")):
            ax.plot(frame["t"], frame[f"{key}_mean"], color=colour, label=name)
            ax.fill_between(frame["t"], frame[f"{key}_q25"], frame[f"{key}_q75"], color=colour,
                            alpha=0.15)
        axes[2].plot(frame["t"], frame["alive"] / frame["alive"].iloc[0], color=colour, label=name)
    axes[0].set_ylabel("happiness")
    axes[0].set_title("Happiness over iterations (mean of the agents alive; band: 25–75 %)")
    axes[1].set_ylabel("weighted goodness")
    axes[1].set_title("Weighted goodness over iterations (lower is better)")
    axes[2].set_ylabel("alive")
    axes[2].set_xlabel("iteration")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    return fig


def path_figure(env: Environment, positions: np.ndarray, title: str) -> Figure:
    """The first magnitude of `env` as a heat map with the agent's path drawn on it."""
    fig = Figure(figsize=(7.0, 6.0), layout="constrained")
    ax = fig.add_subplot()
    image = ax.imshow(env.grid[:, :, 0], cmap="viridis", vmin=-10, vmax=10, origin="upper")
    fig.colorbar(image, ax=ax, label="magnitude 0 (value in [-10, 10])")
    path = np.vstack([np.array(env.start)[None, :], positions])
    ax.plot(path[:, 1], path[:, 0], "-", color="white", linewidth=1.2, alpha=0.9)
    ax.scatter(*env.start[::-1], marker="o", s=80, color="white", edgecolor="black", label="start",
               zorder=5)
    ax.scatter(path[-1, 1], path[-1, 0], marker="X", s=100, color="#d62728", edgecolor="black",
               label="end", zorder=5)
    ax.set_xlabel("column")
    ax.set_ylabel("row")
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    return fig


def confirmation_figure(table: pd.DataFrame, names: list[str]) -> Figure:
    """Each race candidate moved from its search values (hollow) to its confirmed means (filled):
    the winner's curse made visible. Needs two objectives; x the second, y the first."""
    fig = Figure(figsize=(WIDTH, 5.5), layout="constrained")
    ax = fig.add_subplot()
    if len(names) < 2 or table.empty:
        ax.text(0.5, 0.5, "needs two objectives", ha="center", transform=ax.transAxes)
        return fig
    y, x = names[0], names[1]
    for _, row in table.iterrows():
        colour = (SET_COLOURS["chosen"] if row["pick"] else
                  SET_COLOURS.get(str(row["origin"]).removeprefix("baseline "), "#6baed6"))
        start = (row[f"search {x}"], row[f"search {y}"])
        end = (row[f"confirmed {x}"], row[f"confirmed {y}"])
        ax.annotate("", xy=end, xytext=start,
                    arrowprops=dict(arrowstyle="->", color=colour, alpha=0.7, linewidth=1.2))
        ax.scatter(*start, s=30, facecolor="none", edgecolor=colour)
        ax.scatter(*end, s=60 if row["pick"] else 30, color=colour,
                   marker="*" if row["pick"] else ("s" if "baseline" in str(row["origin"]) else "o"),
                   edgecolor="black" if row["pick"] else None, zorder=5)
        if row["pick"] or "baseline" in str(row["origin"]):
            ax.annotate(f"trial {row['trial']}" + (" (pick)" if row["pick"] else
                                                     f" ({row['origin']})"),
                        end, textcoords="offset points", xytext=(6, -10), fontsize=8)
    ax.set_xlabel(f"{x}: search draws (hollow) → confirmation draws (filled)")
    ax.set_ylabel(y)
    ax.set_title("From search to confirmation: how far each candidate's values moved")
    ax.grid(alpha=0.3)
    return fig


def _study_colours(names: list[str]) -> dict[str, str]:
    palette = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2",
               "#17becf", "#7f7f7f", "#bcbd22"]
    return {name: palette[i % len(palette)] for i, name in enumerate(names)}


def comparison_history_figure(history: pd.DataFrame, directions: dict[str, str]) -> Figure:
    """Per objective, every study's best feasible value so far against its complete trials."""
    metrics = list(directions)
    fig = Figure(figsize=(WIDTH, 3.0 * len(metrics)), layout="constrained")
    axes = fig.subplots(len(metrics), 1, sharex=True, squeeze=False)[:, 0]
    colours = _study_colours(list(dict.fromkeys(history["study"])))
    for ax, metric in zip(axes, metrics):
        for name, frame in history[history.metric == metric].groupby("study", sort=False):
            ax.step(frame["complete"], frame["best"], where="post", color=colours[name], label=name)
        arrow = "higher is better" if directions[metric] == "maximize" else "lower is better"
        ax.set_ylabel(metric)
        ax.set_title(f"Best feasible {metric} so far, on each study's search draws ({arrow})",
                     fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axes[-1].set_xlabel("complete trials")
    return fig


def comparison_differences_figure(table: pd.DataFrame, metrics: list[str]) -> Figure:
    """Per objective, each study's held-out difference to paper-final with its 95 % interval."""
    fig = Figure(figsize=(WIDTH, 1.2 + 0.45 * len(table) * len(metrics)), layout="constrained")
    axes = fig.subplots(1, len(metrics), squeeze=False)[0]
    colours = _study_colours(list(table["study"]))
    y = np.arange(len(table))[::-1]
    for ax, metric in zip(axes, metrics):
        diff = table[f"{metric} diff"].to_numpy(dtype=float)
        low = diff - table[f"{metric} 95% low"].to_numpy(dtype=float)
        high = table[f"{metric} 95% high"].to_numpy(dtype=float) - diff
        for i, name in enumerate(table["study"]):
            ax.errorbar(diff[i], y[i], xerr=[[low[i]], [high[i]]], fmt="o", capsize=4,
                        color=colours[name])
        ax.axvline(0.0, color="#555555", linewidth=1, linestyle="--")
        ax.set_yticks(y, list(table["study"]))
        ax.set_xlabel(f"held-out {metric}: chosen − paper-final")
        ax.grid(alpha=0.3, axis="x")
    fig.suptitle("Held-out differences against paper-final (95 % paired t intervals)")
    return fig


def benchmark_budget_figure(picks: pd.DataFrame, directions: dict[str, str],
                            paper_final: dict[str, float]) -> Figure:
    """Per objective: each sampler's held-out value of its pick against budget (median over
    seeds, interquartile band), paper-final as a dashed line."""
    metrics = list(directions)
    fig = Figure(figsize=(WIDTH, 3.2 * len(metrics)), layout="constrained")
    axes = fig.subplots(len(metrics), 1, sharex=True, squeeze=False)[:, 0]
    colours = _study_colours(list(dict.fromkeys(picks["sampler"])))
    budgets = sorted(set(zip(picks["budget runs"], picks["checkpoint"])))
    for ax, metric in zip(axes, metrics):
        column = f"held-out {metric}"
        for sampler, frame in picks.groupby("sampler", sort=False):
            stats = frame.groupby("budget runs")[column].quantile([0.25, 0.5, 0.75]).unstack()
            ax.plot(stats.index, stats[0.5], marker="o", color=colours[sampler], label=sampler)
            ax.fill_between(stats.index, stats[0.25], stats[0.75], color=colours[sampler],
                            alpha=0.15)
        if metric in paper_final:
            ax.axhline(paper_final[metric], color="#333333", linestyle="--", linewidth=1,
                       label="paper-final")
        arrow = "higher is better" if directions[metric] == "maximize" else "lower is better"
        ax.set_ylabel(f"held-out {metric}")
        ax.set_title(f"Held-out {metric} of each sampler's confirmed pick ({arrow})", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axes[-1].set_xticks([b for b, _ in budgets], [f"{c} trials\n{b:,} runs" for b, c in budgets])
    axes[-1].set_xlabel("budget: search trials, and simulator runs including the race's cap")
    return fig


def benchmark_gap_figure(picks: pd.DataFrame, directions: dict[str, str]) -> Figure:
    """Per objective and sampler: search value minus held-out value of every pick (its optimism)."""
    metrics = list(directions)
    fig = Figure(figsize=(WIDTH, 3.0 * len(metrics)), layout="constrained")
    axes = fig.subplots(len(metrics), 1, squeeze=False)[:, 0]
    samplers = list(dict.fromkeys(picks["sampler"]))
    colours = _study_colours(samplers)
    for ax, metric in zip(axes, metrics):
        for x, sampler in enumerate(samplers):
            gaps = picks.loc[picks.sampler == sampler, f"{metric} gap"].to_numpy(dtype=float)
            jitter = np.linspace(-0.15, 0.15, len(gaps)) if len(gaps) > 1 else np.zeros(1)
            ax.scatter(x + jitter, gaps, s=18, color=colours[sampler], alpha=0.7)
            if len(gaps):
                ax.hlines(np.median(gaps), x - 0.3, x + 0.3, color="black", linewidth=2)
        ax.axhline(0.0, color="#555555", linewidth=1, linestyle="--")
        ax.set_xticks(range(len(samplers)), samplers)
        better = "higher" if directions[metric] == "maximize" else "lower"
        ax.set_ylabel(f"{metric}: search − held-out")
        ax.set_title(f"{metric} on the search draws minus on the held-out draws (every pick; "
                     f"{better} is better, so {'> 0' if better == 'higher' else '< 0'} is optimism)",
                     fontsize=10)
        ax.grid(alpha=0.3, axis="y")
    return fig
