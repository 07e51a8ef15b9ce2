"""What gw-tune logs to MLflow, as plain dicts: a study's parent run, a trial's child run, the
confirmation race and the pick (no MLflow import here: `_client` sends these).

Naming. A child run's metrics are the trial's means over all its runs under their own names (`MH`,
`MWG`, `deaths`, `death_rate`, …) and the per-environment means as `METRIC/ENV` (`MH/ES20M5`,
`deaths/ES100M5`). Metrics rather than a table artifact, because MLflow's runs table sorts, filters
and compares runs only by metrics and params, and its charts view makes one section per prefix
before the `/` (one for MH across the environments, one for MWG, …); a table artifact would show
one trial at a time. The race's figures go to the candidates' runs as `confirmed/METRIC`, for
the same reason, and the whole race table to the parent run as `confirmation/race.csv`.

Keys. Every run carries `gw_tune.study_id` (the study's fingerprint and creation time: a study
made again from the same file in a new storage is another study) and a trial's run
`gw_tune.trial` (its number): `_client.sync` finds what is logged by them, so logging twice adds
nothing. `gw_tune.logged` marks a trial's run whose batch arrived (a run created just before the
server went away lacks it and is completed by the next sync).
"""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

import optuna
from optuna.trial import FrozenTrial, TrialState

from agent import METRICS
from tuning import (
    StudySpec,
    aggregates,
    baseline_name,
    fail_reason,
    latest_holdout,
    mask_uri,
    runs_frame,
    stored_fingerprint,
    stored_provenance,
    trial_params,
)

TAG = "gw_tune."
STUDY_ID = f"{TAG}study_id"
FINGERPRINT = f"{TAG}fingerprint"
KIND = f"{TAG}kind"
TRIAL = f"{TAG}trial"
LOGGED = f"{TAG}logged"
PICK = f"{TAG}pick"
RACE_LOGGED = f"{TAG}race_logged"
PICK_LOGGED = f"{TAG}pick_logged"
PARENT = "mlflow.parentRunId"
NOTE = "mlflow.note.content"  # the run's description in MLflow's UI
MAX_PARAM = 6000  # MLflow's limit on a param value


@dataclasses.dataclass
class RunRecord:
    """One MLflow run's content: name, tags, params, metrics, status and times (ms)."""

    name: str
    tags: dict[str, str]
    params: dict[str, str] = dataclasses.field(default_factory=dict)
    metrics: dict[str, float] = dataclasses.field(default_factory=dict)
    status: str = "FINISHED"
    start_ms: int | None = None
    end_ms: int | None = None


def study_id(study: optuna.Study) -> str:
    """The key of a study's runs: its fingerprint and the time it was created."""
    created = (stored_provenance(study.user_attrs) or {}).get("date") or "unknown"
    return f"{stored_fingerprint(study.user_attrs)}@{created}"


def study_record(study: optuna.Study, spec: StudySpec) -> RunRecord:
    """The parent run: what the study is and where it came from."""
    prov = stored_provenance(study.user_attrs) or {}
    sampler = spec.sampler
    params = {
        "fingerprint": spec.fingerprint,
        "description": spec.description[:MAX_PARAM],
        "sampler": sampler.name, "sampler.seed": str(sampler.seed),
        "sampler.options": json.dumps(sampler.options, sort_keys=True),
        "suite.envs": ",".join(spec.suite.envs), "suite.draws": str(spec.suite.draws),
        "suite.iterations": str(spec.suite.iterations), "suite.seed": str(spec.suite.seed),
        "objectives": ", ".join(f"{o.metric} {o.direction}" for o in spec.objectives),
        "constraints": json.dumps(spec.constraints, sort_keys=True),
        "search": ", ".join(p.name for p in spec.search),
        "baselines": ",".join(spec.baselines),
        **({"aim.beat": spec.aim} if spec.aim else {}),
        **{f"fixed.{k}": str(v) for k, v in spec.fixed.to_dict().items()
           if k not in {p.name for p in spec.search}},
    }
    tags = {KIND: "study", STUDY_ID: study_id(study), FINGERPRINT: spec.fingerprint,
            NOTE: spec.description or f"gw-tune study `{spec.name}`",
            f"{TAG}version": str(prov.get("gw_tune")),
            f"{TAG}git_commit": str(prov.get("git_commit")),
            f"{TAG}created": str(prov.get("date")), f"{TAG}host": str(prov.get("host")),
            f"{TAG}python": str(prov.get("python")),
            f"{TAG}command": mask_uri(str(prov.get("command")))}
    if prov.get("git_commit"):
        tags["mlflow.source.git.commit"] = str(prov["git_commit"]).removesuffix("+dirty")
    return RunRecord(name=spec.name, tags=tags, params=params, status="RUNNING")


def trial_record(key: str, spec: StudySpec, trial: FrozenTrial) -> RunRecord:
    """A finished trial's child run in the study of `study_id` `key` (`parentRunId` is added
    when it is sent)."""
    baseline = baseline_name(trial)
    tags = {KIND: "trial", STUDY_ID: key, FINGERPRINT: spec.fingerprint,
            TRIAL: str(trial.number), "state": trial.state.name, LOGGED: "1"}
    if baseline:
        tags["baseline"] = baseline
    if trial.state != TrialState.COMPLETE and fail_reason(trial):
        tags["fail_reason"] = str(fail_reason(trial))[:5000]
    params = {name: str(value) for name, value in _searched_values(spec, trial).items()}
    metrics: dict[str, float] = {}
    agg = aggregates(trial)
    metrics.update({k: float(v) for k, v in agg.items()})
    constraints = trial.constraints if trial.state == TrialState.COMPLETE else {}
    for name, value in constraints.items():
        metrics[f"constraint/{name}"] = float(value)
    if trial.state == TrialState.COMPLETE:
        feasible = all(v <= 0 for v in constraints.values())
        tags["feasible"] = str(feasible).lower()
        metrics["feasible"] = float(feasible)
        metrics.update(_per_environment(trial))
    metrics = {k: v for k, v in metrics.items() if math.isfinite(v)}
    name = f"trial {trial.number}" + (f" ({baseline})" if baseline else "")
    return RunRecord(name=name, tags=tags, params=params, metrics=metrics,
                     status="FINISHED" if trial.state == TrialState.COMPLETE else "FAILED",
                     start_ms=_ms(trial.datetime_start), end_ms=_ms(trial.datetime_complete))


def _searched_values(spec: StudySpec, trial: FrozenTrial) -> dict[str, Any]:
    """The searched parameters' agent values (a gap resolved to the value it gives)."""
    names = [p.name for p in spec.search]
    try:
        full = trial_params(trial).to_dict()
    except TypeError:  # a failed trial stores no agent params: resolve its Optuna values
        try:
            full = spec.params_from(trial.params).to_dict()
        except (KeyError, ValueError, TypeError):
            return dict(trial.params)
    return {name: full[name] for name in names}


def _per_environment(trial: FrozenTrial) -> dict[str, float]:
    """`METRIC/ENV` means and `deaths/ENV` over the trial's runs in each environment."""
    runs = runs_frame(trial)
    if runs.empty or "env" not in runs:
        return {}
    grouped = runs.groupby("env", sort=False)
    out: dict[str, float] = {}
    for metric in (*METRICS, "died"):
        if metric not in runs:
            continue
        values = grouped[metric].sum() if metric == "died" else grouped[metric].mean()
        name = "deaths" if metric == "died" else metric
        out.update({f"{name}/{env}": float(v) for env, v in values.items()})
    return out


def _ms(moment: Any) -> int | None:
    return None if moment is None else int(moment.timestamp() * 1000)


def race_metrics(table: Any, spec: StudySpec) -> dict[int, tuple[dict[str, float], dict[str, str]]]:
    """Per candidate trial of a race table (`tuning.race_table`): its `confirmed/…` metrics and
    its `race.…` tags (where it was dropped)."""
    out: dict[int, tuple[dict[str, float], dict[str, str]]] = {}
    for row in table.to_dict(orient="records"):
        metrics = {f"confirmed/{o.metric}": row.get(f"confirmed {o.metric}")
                   for o in spec.objectives}
        metrics.update({"confirmed/deaths": row.get("deaths"), "confirmed/runs": row.get("runs"),
                        "confirmed/death_rate": row.get("death rate"),
                        "confirmed/draws": row.get("draws"), "confirmed/score": row.get("score")})
        clean = {k: float(v) for k, v in metrics.items()
                 if isinstance(v, int | float) and math.isfinite(float(v))}
        tags = {"race.status": str(row["status"]), "race.within": str(bool(row["within"])).lower()}
        out[int(row["trial"])] = (clean, tags)
    return out


def holdout_of(study: optuna.Study, trial: int) -> dict[str, Any] | None:
    """The held-out test of `trial` on the most draws, as stored."""
    return latest_holdout(study.user_attrs, trial)
