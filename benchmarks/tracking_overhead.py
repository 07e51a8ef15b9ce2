"""What MLflow tracking adds to the main job's parent process per trial.

    python benchmarks/tracking_overhead.py [--trials 200] [--to URI] [--json]

The final study with `iterations: 2` (a near-free objective) run to --trials in one process
(`--workers 1`), on a fresh journal file, twice: untracked, then tracked to an MLflow server
(`--to URI`, else one this script starts: `mlflow server` on a throw-away SQLite database, ended
afterwards). Printed: the search loop's overhead per trial (`tuning.RunSummary.overheads`: its
time outside the evaluations) in each run and their difference, the time of the tracking call
itself (`tracking.Tracker.trial_done`, timed around each call), how many trial runs the server
held when the search ended and after the final sync, and the final sync's wait.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
import uuid
from pathlib import Path
from typing import Any

from trial_overhead import near_free

from tracking import Tracker
from tuning import run_study


def start_server(folder: Path) -> tuple[str, subprocess.Popen]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    process = subprocess.Popen(
        [str(Path(sys.executable).parent / "mlflow"), "server", "--backend-store-uri",
         f"sqlite:///{folder / 'm.db'}", "--default-artifact-root", str(folder / "art"),
         "--host", "127.0.0.1", "--port", str(port), "--workers", "1"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
        env={**os.environ, "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"})
    uri = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(f"{uri}/health", timeout=2):
                return uri, process
        except OSError:
            time.sleep(0.5)
    os.killpg(process.pid, signal.SIGKILL)
    raise SystemExit("mlflow server did not start")


def trial_runs(uri: str, name: str) -> int:
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=uri)
    experiment = client.get_experiment_by_name(name)
    if experiment is None:
        return 0
    return len(client.search_runs([experiment.experiment_id], max_results=5000,
                                  filter_string="tags.`gw_tune.kind` = 'trial'"))


def measure(folder: Path, trials: int, uri: str | None) -> dict[str, Any]:
    spec = near_free(f"tracking-{uuid.uuid4().hex[:8]}")
    storage = str(folder / f"{spec.name}.journal")
    calls: list[float] = []
    tracker = None
    on_trial = None
    if uri is not None:
        tracker = Tracker(uri, spec, storage, warn=lambda m: print(m, file=sys.stderr),
                          log=lambda _: None)

        def on_trial(trial: Any) -> None:
            start = time.perf_counter()
            tracker.trial_done(trial)
            calls.append(time.perf_counter() - start)

    result = run_study(spec, storage_url=storage, trials=trials, on_trial=on_trial)
    out: dict[str, Any] = {"trials": len(result.overheads), "wall_s": result.elapsed,
                           "overhead_ms_mean": 1000 * statistics.fmean(result.overheads),
                           "overhead_ms_median": 1000 * statistics.median(result.overheads)}
    if tracker is not None and uri is not None:
        out["logged_when_search_ended"] = trial_runs(uri, spec.name)
        start = time.perf_counter()
        tracker.finish()
        out["final_sync_s"] = time.perf_counter() - start
        out["logged_after_sync"] = trial_runs(uri, spec.name)
        out["call_ms_mean"] = 1000 * statistics.fmean(calls)
        out["call_ms_max"] = 1000 * max(calls)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--to", metavar="URI",
                        help="an MLflow tracking server (default: start one)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    os.environ["MLFLOW_SUPPRESS_PRINTING_URL_TO_STDOUT"] = "true"
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        uri, server = (args.to, None) if args.to else start_server(folder)
        try:
            untracked = measure(folder, args.trials, None)
            tracked = measure(folder, args.trials, uri)
        finally:
            if server is not None:
                os.killpg(server.pid, signal.SIGKILL)
                server.wait()
    rows = {"untracked": untracked, "tracked": tracked,
            "added_ms_per_trial": tracked["overhead_ms_mean"] - untracked["overhead_ms_mean"]}
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    for name in ("untracked", "tracked"):
        r = rows[name]
        print(f"{name:>10}: overhead {r['overhead_ms_mean']:.2f} ms/trial mean "
              f"({r['overhead_ms_median']:.2f} median), wall {r['wall_s']:.1f} s")
    print(f"added by tracking: {rows['added_ms_per_trial']:+.2f} ms/trial; the call itself "
          f"{tracked['call_ms_mean']:.3f} ms mean ({tracked['call_ms_max']:.2f} max); "
          f"{tracked['logged_when_search_ended']} of {tracked['trials']} runs logged when the "
          f"search ended, {tracked['logged_after_sync']} after the final sync "
          f"({tracked['final_sync_s']:.1f} s)")


if __name__ == "__main__":
    main()
