"""docs/performance.md from the benchmarks' --json output: one current table per benchmark.

    python benchmarks/perf_tables.py record NAME [--runs N] [-- ARGS...]  # run one, keep its JSON
    python benchmarks/perf_tables.py                    # write docs/performance.md
    python benchmarks/perf_tables.py --check            # exit 1 if it is stale

`record` runs `python benchmarks/NAME.py --json ARGS` (--runs times; the table shows min / median
/ max over the runs where a benchmark reports one run) and writes benchmarks/results/NAME.json:
the output with the machine, the date, the commit and the command. Rendering reads every
results file and writes the page: for each benchmark a header line (machine, date, commit,
command) and its table. A results file marked `carried_over` holds figures copied from the README
before the docs were split, not produced by `record`; the page says so until it is re-recorded.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
RESULTS = HERE / "results"
PAGE = REPO / "docs" / "performance.md"
PG = "postgresql+psycopg2://postgres@127.0.0.1:5432/test"


# ----------------------------------------------------------------------------- recording

def machine() -> str:
    """One line: the CPU model, usable cores, OS and Python."""
    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (f"{model}, {cores} usable cores, {platform.system()} {platform.machine()}, "
            f"Python {platform.python_version()}")


def commit() -> str | None:
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, check=True,
                              capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=REPO, capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return head + ("+changes" if dirty else "")


def record(name: str, runs: int, extra: list[str]) -> Path:
    script = HERE / f"{name}.py"
    if not script.exists():
        raise SystemExit(f"no benchmark {script}")
    command = [sys.executable, str(script), "--json", *extra]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None  # others' work moves it
    measured = commit()  # the code as it was when the runs started
    outputs = []
    for i in range(runs):
        print(f"{name}: run {i + 1} of {runs}", file=sys.stderr, flush=True)
        done = subprocess.run(command, cwd=REPO, check=True, stdout=subprocess.PIPE, text=True)
        outputs.append(json.loads(done.stdout))
    shown = " ".join(["python", f"benchmarks/{name}.py", "--json", *extra])
    data = {"benchmark": name, "command": shown, "runs": outputs, "machine": machine(),
            "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d"), "commit": measured,
            "load_before": load}
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(data, indent=2) + "\n")
    return path


# ----------------------------------------------------------------------------- rendering

Rows = list[list[str]]


def table(header: list[str], rows: Rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in rows])


def spread(values: list[float | None], fmt: str = "{:.2f}", unit: str = "") -> str:
    """min / median / max of values (one value alone, two as a range); "—" when there is none."""
    xs = [v for v in values if v is not None and v == v]  # drop None and NaN
    if not xs:
        return "—"
    if len(xs) == 1:
        return fmt.format(xs[0]) + unit
    if len(xs) == 2:
        return "–".join(fmt.format(x) for x in sorted(xs)) + unit
    return " / ".join(fmt.format(x) for x in (min(xs), statistics.median(xs), max(xs))) + unit


def dig(data: Any, *keys: str) -> Any:
    for key in keys:
        if not isinstance(data, dict) or key not in data:
            return None
        data = data[key]
    return data


def agent_speed(runs: list[dict]) -> str:
    rows = [("agent-steps/s, m = 5", "steps_per_s_m5", "{:,.0f}", "≥ 1,000,000"),
            ("agent-steps/s, m = 100", "steps_per_s_m100", "{:,.0f}", "≥ 500,000"),
            ("per-step cost, m = 100 ÷ m = 5", "cost_ratio_m100_m5", "{:.2f}", "≤ 3"),
            ("one suite pass (9 environments × 1 draw × 500 steps)", "suite_pass_ms", "{:.1f}",
             "≤ 30 ms"),
            ("building the nine environments of one draw", "build_nine_s", "{:.2f}", "≤ 2 s"),
            ("reference step loop (plain Python), m = 5, steps/s", "reference_steps_per_s_m5",
             "{:,.0f}", "—")]
    units = {"suite_pass_ms": " ms", "build_nine_s": " s"}
    out = [[label, spread([dig(r, "figures", key) for r in runs], fmt, units.get(key, "")),
            target] for label, key, fmt, target in rows]
    for mode, label in (("cold", "empty cache"), ("warm", "warm cache"), ("off", "cache off")):
        walls = [dig(r, "prepare_180", mode, k) for r in runs
                 for k in ("min_wall_s", "median_wall_s", "max_wall_s")]
        out.append([f"preparing the final study's 180 environments, {label} (fresh processes)",
                    spread(walls, unit=" s"), "≤ 3 s"])
    return table(["figure", "measured (min / median / max)", "target"], out)


def tuning_speed(runs: list[dict]) -> str:
    labels = [("first", "first run (empty numba and environment caches), `--workers auto`",
               "search + race ≤ 300 s"),
              ("warm", "warm, `--workers auto`, journal", ""),
              ("journal-2", "warm, `--workers 2`, journal", ""),
              ("postgresql-2", "warm, `--workers 2`, PostgreSQL", "≤ 1.3× the journal"),
              ("floor", "floor: the same sets one after another ÷ cores, + preparation", ""),
              ("parallel-floor", "parallel floor: the same sets on every core at once", "")]
    rows = []
    for key, label, target in labels:
        def figure(name: str, key: str = key) -> list[float | None]:
            return [dig(r, "figures", key, name, q) for r in runs for q in ("min", "median", "max")]
        if all(v is None for v in figure("wall_s")):
            continue
        rows.append([label, spread(figure("wall_s"), "{:.1f}", " s"),
                     spread(figure("ratio_to_floor")), spread(figure("ratio_to_parallel_floor")),
                     spread([dig(r, "figures", key, "prepare_s", "median") for r in runs],
                            "{:.1f}", " s"),
                     spread([dig(r, "figures", key, "overhead_ms", "median") for r in runs],
                            "{:.1f}", " ms"), target])
    ratio = [dig(r, "figures", "postgresql_over_journal", "wall", q) for r in runs
             for q in ("min", "median", "max")]
    text = table(["run", "wall", "÷ floor", "÷ parallel floor", "ready", "sampler + storage "
                  "per trial", "target"], rows)
    return text + (f"\n\nPostgreSQL ÷ journal wall time (`--workers 2`, same repeat): "
                   f"{spread(ratio)} (target ≤ 1.3)." if any(v is not None for v in ratio) else "")


def trial_overhead(runs: list[dict]) -> str:
    rows = []
    targets = {"journal": "≤ 15 ms, ≤ 1.5×", "postgresql": "≤ 30 ms, ≤ 1.5×"}
    for storage in ("journal", "postgresql"):
        got = [r[storage] for r in runs if storage in r]
        if not got:
            continue

        def col(key: str, fmt: str = "{:.1f}", unit: str = " ms", got: list = got) -> str:
            return spread([g.get(key) for g in got], fmt, unit)

        rows.append([storage, col("total_first_100_ms"), col("total_around_100_ms"),
                     f"**{col('total_last_100_ms')}**",
                     f"{col('total_last_over_first', '{:.2f}', '')} "
                     f"({col('total_last_over_around', '{:.2f}', '')})",
                     f"{col('sampler_first_100_ms')} → {col('sampler_last_100_ms')}",
                     f"{col('storage_first_100_ms')} → {col('storage_last_100_ms')}",
                     targets[storage]])
    return table(["storage", "trials 1–100", "trials 51–150", "trials 901–1000",
                  "last ÷ 1–100 (÷ 51–150)", "sampler, 1–100 → last", "storage, 1–100 → last",
                  "target at trial 1,000"], rows)


def tpe_ask(runs: list[dict]) -> str:
    sizes = list(runs[0]["trials"])
    rows = []
    for n in sizes:
        def cell(who: str, n: str = n) -> str:
            return (spread([dig(r, "trials", n, who, "min_ms") for r in runs], unit=" ms") + " / "
                    + spread([dig(r, "trials", n, who, "median_ms") for r in runs], unit=" ms"))
        theirs = statistics.median(dig(r, "trials", n, "optuna", "median_ms") for r in runs)
        ours = statistics.median(dig(r, "trials", n, "ours", "median_ms") for r in runs)
        rows.append([f"{int(n):,}", cell("optuna"), cell("ours"), f"{theirs / ours:.2f}×"])
    return table(["stored trials", "Optuna's `TPESampler` (min / median)",
                  "gw-tune's (min / median)", "Optuna ÷ ours (medians)"], rows)


def rdb_write(runs: list[dict]) -> str:
    rows = []
    for writer, label in (("two statements", "gw-tune's two statements (PostgreSQL)"),
                          ("ORM", "the eight-statement ORM write (SQLite, MySQL)")):
        got = [r[writer] for r in runs if writer in r]
        rows.append([label, spread([g["wall_ms_median"] for g in got], unit=" ms"),
                     spread([g["cpu_ms_median"] for g in got], unit=" ms"),
                     spread([g["lock_ms_median"] for g in got], unit=" ms")])
    return table(["writer", "write, median", "CPU, median", "study lock held, median"], rows)


def pick_holdout(runs: list[dict]) -> str:
    def cell(value: list) -> str:
        mean, low, high, verdict = value
        mark = {"better": " ✓", "worse": " ✗"}.get(verdict, "")
        text = f"{mean:+.3f} [{low:+.3f}, {high:+.3f}]{mark}"
        return f"**{text}**" if mark else text

    rows = []
    for r in runs[-1]:
        trials = str(r.get("trials", 200))
        rows.append([str(r["seed"]), trials, f"**race's pick**, trial {r['pick']}",
                     cell(r["race_MH"]), cell(r["race_MWG"]),
                     f"{r['race_deaths']} / {r['paper_final_deaths']}",
                     f"{r['search_s']:.1f} s", f"{r['confirm_s']:.1f} s"])
        rows.append([str(r["seed"]), trials, f"search rule (unconfirmed), trial "
                     f"{r['unconfirmed']}", cell(r["rule_MH"]), cell(r["rule_MWG"]),
                     f"{r['rule_deaths']} / {r['paper_final_deaths']}", "", ""])
    return table(["seed", "trials", "pick", "MH − paper-final", "MWG − paper-final",
                  "deaths pick / paper-final", "search", "race"], rows)


def hosts(runs: list[dict]) -> str:
    rows = []
    targets = ("exactly 200 complete", "exactly 1,000 complete; ≤ 30 ms in the last 100")
    for label, index in (("near-free, 1,000 trials", 1), ("final study, 200 trials", 0)):
        rounds = [r[index] for r in runs if len(r) > index]
        rows.append([label, ", ".join(sorted({str(dict(x["states"])) for x in rounds})),
                     spread([v for x in rounds for v in x["overhead_ms_per_trial"]], "{:.1f}",
                            " ms"),
                     spread([v for x in rounds for v in x["overhead_ms_last_100"]], "{:.1f}",
                            " ms"),
                     spread([v for x in rounds for v in x["overhead_cpu_ms_per_trial"]], "{:.1f}",
                            " ms"), targets[index]])
    return table(["round", "trial states", "wall, mean", "wall, last 100 trials", "CPU, mean",
                  "target"], rows)


def objective_noise(runs: list[dict]) -> str:
    r = runs[-1]
    rows = [[metric, f"{r['mean'][metric]:.4f}", f"{r['sd_between_blocks'][metric]:.4f}"]
            for metric in r["mean"]]
    return (f"{r['params']} in the {r['study']} study, {r['blocks']} blocks of "
            f"{r['draws_per_block']} draws:\n\n"
            + table(["metric", "mean", "sd between blocks"], rows))


def cli_latency(runs: list[dict]) -> str:
    labels = {"help": "`gw-tune --help`", "config_error": "`gw-tune --study nosuch` (exit 2)",
              "studies": "`gw-tune studies`", "show": "`gw-tune show --study …`"}
    rows = []
    for key, label in labels.items():
        walls = [dig(r, "figures", key, q) for r in runs for q in ("min_s", "median_s", "max_s")]
        rows.append([label, spread(walls, unit=" s"), f"≤ {runs[0]['targets'][key]} s"])
    mb, runs_mb = runs[0].get("journal_mb"), runs[0].get("run_file_mb")
    size = f", {mb:.1f} MB" if mb else ""
    if runs_mb:
        size += f" (its run file of per-run metrics, read by neither, {runs_mb:.1f} MB)"
    return (f"`studies` and `show` read a journal of {runs[0]['trials']:,} complete trials{size}."
            "\n\n" + table(["command", "wall (min / median / max)", "target"], rows))


def tracking_overhead(runs: list[dict]) -> str:
    def col(run: str, key: str, fmt: str = "{:.2f}", unit: str = " ms") -> str:
        return spread([dig(r, run, key) for r in runs], fmt, unit)

    rows = [["untracked", col("untracked", "overhead_ms_mean"),
             col("untracked", "overhead_ms_median"), "", "", ""],
            ["tracked (background logger process)", col("tracked", "overhead_ms_mean"),
             col("tracked", "overhead_ms_median"), col("tracked", "call_ms_mean", "{:.3f}"),
             f"**{spread([r.get('added_ms_per_trial') for r in runs], '{:+.2f}', ' ms')}**",
             "≤ 10 ms"]]
    logged = [(dig(r, "tracked", "logged_when_search_ended"), dig(r, "tracked", "trials"),
               dig(r, "tracked", "logged_after_sync"), dig(r, "tracked", "final_sync_s"))
              for r in runs]
    notes = "; ".join(f"{a} of {n} trial runs in MLflow when the search ended, {b} after the "
                      f"final sync ({s:.1f} s)" for a, n, b, s in logged)
    return (table(["run", "overhead per trial, mean", "median", "tracking call, mean",
                   "added per trial", "target"], rows) + f"\n\n{notes}.")


BENCHMARKS: dict[str, tuple[str, str, str, Callable[[list[dict]], str]]] = {
    # name: (title, what it measures, the command that records it, renderer)
    "agent_speed": (
        "Agent speed",
        "The compiled agent (numba kernel) after warm-up, and the environment build. The kernel is "
        "`agent/_reference.py` compiled step for step and held to identical outputs by a test.",
        "python benchmarks/perf_tables.py record agent_speed", agent_speed),
    "tuning_speed": (
        "The main command's speed",
        "`gw-tune --study final --trials 200 --no-confirm` (the search; the race comes on top) run "
        "as a shell runs it, start-up included, 2 repeats, against the floor measured in the same "
        "repeat (the run's 200 parameter sets evaluated again one after another in one process, "
        "divided by the cores, plus the environments' preparation). \"Ready\" is the environments' "
        "preparation and the kernel's loading; the per-trial figure is the sampler and storage "
        "time the run's session record holds. The study's GP sampler is the time (its asks, about "
        "half a second a trial, against a few milliseconds for TPE): the target is issue 20's, "
        "search and race together within 5 minutes (the race took 21–22 s more: Picks on fresh "
        "draws, below); the floors are what the objective alone costs.",
        f"python benchmarks/perf_tables.py record tuning_speed -- --repeat 2 --pg {PG}",
        tuning_speed),
    "trial_overhead": (
        "Sampler and storage time per trial as a study grows",
        "The final study with `iterations: 2` (a near-free objective) and multivariate TPE "
        "throughout (the study's GP asks are tuning_speed's), 1,000 trials in one "
        "process: means over trials 1–100, 51–150 and the last 100. What grows is the TPE "
        "sampler (its Parzen estimator has one component per trial, by TPE's design); the "
        "storage's part is flat.",
        f"python benchmarks/perf_tables.py record trial_overhead --runs 3 -- --pg {PG}",
        trial_overhead),
    "tpe_ask": (
        "One TPE ask",
        "One `sample_relative` of Optuna's `TPESampler` and of gw-tune's subclass (the same "
        "samples, checked), interleaved, 80 calls each, on the first n trials of a 1,000-trial "
        "study.",
        "python benchmarks/perf_tables.py record tpe_ask", tpe_ask),
    "rdb_write": (
        "One trial's PostgreSQL write",
        "A final-study trial written by one process, gw-tune's two-statement write interleaved "
        "with the ORM one, and how long each holds the study's row lock (what bounds the hosts "
        "one database serves: [several-machines.md](several-machines.md)).",
        f"python benchmarks/perf_tables.py record rdb_write --runs 2 -- --pg {PG}", rdb_write),
    "hosts": (
        "Two hosts on one database",
        "Two `gw-tune … --workers 2 --no-confirm` commands started together on one PostgreSQL "
        "study, on one 2-core machine, environment cache warm: the trial states (exactly the "
        "count complete is the target; FAIL trials are the surplus ones two sessions finishing "
        "at once store) and each session's sampler and storage time per trial. Both rounds ask "
        "GP for the first 200 trials (the final study's sampler; seconds an ask with two hosts "
        "on two cores), so the per-trial means are GP's; the near-free round's last 100 trials "
        "(TPE's, the study's trials ~800–1,000) are the sampler and storage overhead that "
        "bounds the hosts one database serves.",
        f"python benchmarks/perf_tables.py record hosts -- --pg {PG}", hosts),
    "pick_holdout": (
        "Picks on fresh draws",
        "For each sampler seed, the main job in a fresh storage (seed 0's study then resumed to "
        "1,000 trials), then the race's pick and the search's own pick against paper-final on "
        "200 fresh draws (1,800 runs, draws from 300000: no command uses them), paired over "
        "draws, 95 % t intervals (✓ better, ✗ worse; bold: detectable). Search and race are "
        "the two parts of the main command, timed in the same run. What it means: "
        "[tuning.md](tuning.md#picks-on-fresh-draws).",
        "python benchmarks/perf_tables.py record pick_holdout -- --extend 1000", pick_holdout),
    "objective_noise": (
        "Noise of one trial's objective",
        "One parameter set evaluated on disjoint blocks of the study's draws: the standard "
        "deviation between blocks is the noise a single trial's values carry.",
        "python benchmarks/perf_tables.py record objective_noise", objective_noise),
    "tracking_overhead": (
        "MLflow tracking: the parent's cost per trial",
        "The final study with `iterations: 2` (a near-free objective), 200 trials, `--workers 1`, "
        "untracked and then tracked to a local `mlflow server` (SQLite backend) the script "
        "starts: the search loop's time outside the evaluations per trial, and the tracking "
        "call's own time. The runs are sent by a background process, which a near-free study "
        "outruns; the main job's final sync then waits for it ([tracking.md](tracking.md)).",
        "python benchmarks/perf_tables.py record tracking_overhead", tracking_overhead),
    "cli_latency": (
        "Command-line latency",
        "Each command in a fresh process, as a shell runs it, 5 times interleaved.",
        "python benchmarks/perf_tables.py record cli_latency", cli_latency),
}

PREFACE = """# Performance

This page answers: how fast is gw-tune, on what machine, and how was each figure measured? It is
generated by `python benchmarks/perf_tables.py` from the `--json` output that each benchmark in
`benchmarks/` recorded in `benchmarks/results/`; do not edit it by hand. Each section gives the
machine, the date and the commit of its one current measurement and the command that records it
again; a cell over several runs gives min / median / max (two runs: their range). The machines are
shared virtual machines whose speed moves between runs by several per cent, more in their slow
phases: compare ratios measured in one run rather than absolute times measured apart.
"""


def header(data: dict) -> str:
    if data.get("carried_over"):
        return (f"Machine: {data.get('machine', 'not recorded')} · date and commit: not recorded"
                f" · {data['carried_over']}")
    load = data.get("load_before")
    busy = f" · load average {load:.1f} when it started" if load is not None else ""
    return (f"Machine: {data['machine']}{busy} · date: {data['date']} · commit: "
            f"{data['commit']} · `{data['command']}`")


def render() -> str:
    parts = [PREFACE]
    for name, (title, about, command, draw) in BENCHMARKS.items():
        path = RESULTS / f"{name}.json"
        parts.append(f"## {title}\n\n{about}\n")
        if not path.exists():
            parts.append(f"Not recorded yet. Record it with `{command}`.\n")
            continue
        data = json.loads(path.read_text())
        body = draw(data["runs"]) if data.get("runs") else data["table"]
        parts.append(f"{header(data)}\n\n{body}\n\nRecord it again: `{command}`.\n")
    return "\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["record"]:
        parser = argparse.ArgumentParser(prog="perf_tables.py record")
        parser.add_argument("record")
        parser.add_argument("name", choices=sorted(BENCHMARKS))
        parser.add_argument("--runs", type=int, default=1, help="runs of the benchmark")
        split = argv.index("--") if "--" in argv else len(argv)
        args = parser.parse_args(argv[:split])
        print(record(args.name, args.runs, argv[split + 1:]), file=sys.stderr)
        argv = []
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true",
                        help="exit 1 if docs/performance.md differs from what the results give")
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        if PAGE.read_text() != text:
            print(f"{PAGE} is stale: run python benchmarks/perf_tables.py", file=sys.stderr)
            return 1
        return 0
    PAGE.write_text(text)
    print(PAGE, file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
