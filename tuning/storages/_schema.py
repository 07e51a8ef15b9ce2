"""What a stored study means: every user attr gw-tune writes, named here and read back here.

Optuna stores a study's trials, parameters, values and constraints; everything else gw-tune needs
to read a study back without re-running it is a user attr of the study or of a trial.

Study attrs:
    fingerprint          `StudySpec.fingerprint` of the file the study was made from; written last
                         at set-up, so a study without it was never fully set up
    spec                 `StudySpec.meaning()`, plus `definition` (`StudySpec.to_dict()`) and `file`
    provenance           versions, commit, host and command of the session that created it
    baselines_enqueued   true once the study's baselines are queued
    session:<time>:<id>  one per run of the main job: provenance, `trials`, `worker_count`,
                         `worker_seeds` (its one sampler's), `workers` (its own id and its
                         evaluators', which the reaper judges) and `ended` once its search stops
    race:<id>:meta       a confirmation race: settings, reference, candidates, complete_at_start
    race:<id>:block:<b>  its block b: the draws and every candidate's runs (packed as a trial's;
                         JSON lists in older studies, still read)
    pick                 the last finished race's pick (`Pick`)
    holdout:<t>:<s>:<n>  the held-out test of trial t on n draws of suite seed s (`reports.
                         _validate.Validation.to_record`: per-draw means, differences, death
                         rates, the sentence and the headline)
    benchmark:<c>        in a study of a tuner benchmark (`pick._benchmark`): its record at
                         checkpoint c (the pick, the race's runs, the held-out test)

Trial attrs:
    result               one attr (one row to write and read on an RDB storage) holding:
      worker             the id of the process that evaluated it (`_storage.worker_id`)
      agent_params       the full agent `Params` it ran
      runs               its per-(draw, environment) metrics, as columns packed by
                         `_columns`; in a journal, the header here and the bytes in the
                         journal's run file (`_runfile`). gw-tune 0.2 stored them as
                         JSON lists; still read
      aggregates         the metric means, `deaths` and `death_rate` over those runs
      wall_time          seconds spent in the evaluation
    (gw-tune before 0.2 stored those five as attrs of their own; they are still read.)
    worker               of an enqueued trial while it runs: the process that claimed it
    fail_reason          why it failed, one line
    baseline             the preset or parameter file an enqueued baseline repeats
    retries, retry_of    on a trial enqueued again after its worker died: how often, and which trial
    oat                  under the one-at-a-time sampler: the step that proposed the trial, its
                         incumbent and value (`_oat.Proposal.tag`), written before its params
"""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import optuna
from optuna.trial import FrozenTrial, TrialState

from agent import Params
from tuning.spec import ConfigError, StudySpec, hide_passwords, parse_study
from tuning.storages import _columns as columns
from tuning.storages import _runfile as runfile

if TYPE_CHECKING:
    import pandas as pd

# ----------------------------------------------------------------------------- names

ATTR_FINGERPRINT = "fingerprint"
ATTR_SPEC = "spec"
ATTR_PROVENANCE = "provenance"
ATTR_BASELINES_ENQUEUED = "baselines_enqueued"
SESSION_PREFIX = "session:"
SESSION_WORKERS = "workers"  # in a session record: the worker ids of that session
RACE_PREFIX = "race:"
ATTR_PICK = "pick"
BENCHMARK_PREFIX = "benchmark:"
HOLDOUT_PREFIX = "holdout:"

ATTR_WORKER = "worker"
ATTR_PARAMS = "agent_params"
ATTR_RUNS = "runs"
ATTR_AGGREGATES = "aggregates"
ATTR_WALL = "wall_time"
ATTR_FAIL = "fail_reason"
SURPLUS = "surplus: the study already held its count when this trial finished (another process)"
"""The `fail_reason` of a trial that ran fine but came after other hosts completed the count."""
ATTR_RESULT = "result"
ATTR_BASELINE = "baseline"
ATTR_RETRIES = "retries"
ATTR_RETRY_OF = "retry_of"
ATTR_OAT = "oat"


class NotAGwTuneStudy(LookupError):
    """The study has no usable stored definition (made by another tool, or by an older gw-tune)."""


# ----------------------------------------------------------------------------- trials

def result_attrs(params: Params, runs: dict[str, Any], aggregates: dict[str, float],
                 wall: float, worker: str) -> dict[str, Any]:
    """The user attrs of a complete trial: who ran it, the full parameter set, every run's
    metrics (columns, packed here unless `pack_runs` packed them already), their aggregates and
    the objective's wall time."""
    return {ATTR_RESULT: {ATTR_WORKER: worker, ATTR_PARAMS: params.to_dict(),
                          ATTR_RUNS: pack_runs(runs), ATTR_AGGREGATES: aggregates,
                          ATTR_WALL: wall}}


def pack_runs(runs: dict[str, list[Any]]) -> dict[str, Any]:
    """Per-run columns as stored (`tuning.storages._columns`); the evaluators pack their own, so the
    search loop does not."""
    return columns.pack(runs)


def runs_moved(attrs: dict[str, Any],
               store: Callable[[dict[str, Any]], dict[str, Any]]) -> dict[str, Any]:
    """A trial's user attrs as a journal record holds them, with the packed runs of its result
    handed to `store` (the journal's run file), which returns what the attr keeps instead:
    `attrs` itself when there is nothing to move."""
    result = attrs.get(ATTR_RESULT)
    if not isinstance(result, dict):
        return attrs
    runs = result.get(ATTR_RUNS)
    if not (isinstance(runs, dict) and columns.is_packed(runs) and "data" in runs):
        return attrs
    return {**attrs, ATTR_RESULT: {**result, ATTR_RUNS: store(runs)}}


def _field(trial: FrozenTrial, key: str) -> Any:
    """One part of a trial's result: inside its `result` attr, or (stored by gw-tune before
    0.2, and `worker` on a claimed trial still running) an attr of its own."""
    result = trial.user_attrs.get(ATTR_RESULT)
    if isinstance(result, dict) and key in result:
        return result[key]
    return trial.user_attrs.get(key)


RESULT_ATTRS = (ATTR_RESULT, ATTR_RUNS, ATTR_PARAMS)
"""The user attrs that hold a trial's results (the last two as gw-tune before 0.2 stored them)."""


def sampler_view(trial: FrozenTrial) -> FrozenTrial:
    """`trial` without its result attrs (samplers read values, constraints and the OAT tag,
    never the per-run metrics), for the search's in-memory copy of the study."""
    view = copy.copy(trial)
    view.user_attrs = {k: v for k, v in trial.user_attrs.items() if k not in RESULT_ATTRS}
    return view


def write_trial_attrs(storage: optuna.storages.BaseStorage, trial_id: int,
                      attrs: dict[str, Any]) -> None:
    """Write `attrs` to a stored trial by id (one write each: for the few trials the search
    claims from the queue rather than storing whole)."""
    for key, value in attrs.items():
        storage.set_trial_user_attr(trial_id, key, value)


def failure_attrs(reason: str, wall: float, worker: str) -> dict[str, Any]:
    """The user attrs of a failed trial: who ran it, why it failed (one line), how long."""
    return {ATTR_FAIL: reason, ATTR_RESULT: {ATTR_WORKER: worker, ATTR_WALL: wall}}


def record_dead_worker(study: optuna.Study, trial: FrozenTrial, reason: str) -> None:
    """The failure reason of a RUNNING trial whose worker died (Optuna has no public API for
    writing to another process's running trial)."""
    write_trial_attrs(study._storage, trial._trial_id, {ATTR_FAIL: reason})  # noqa: SLF001


def trial_params(trial: FrozenTrial) -> Params:
    """The full agent parameter set a trial ran."""
    return Params(**_field(trial, ATTR_PARAMS))


def runs_frame(trial: FrozenTrial) -> pd.DataFrame:
    """The per-(draw, environment) metrics a trial stored: packed in its attr or in its
    journal's run file, or (before) as JSON lists."""
    import pandas as pd  # here: reading a study's summary needs no pandas

    return pd.DataFrame(runfile.unpack(_field(trial, ATTR_RUNS)))


def aggregates(trial: FrozenTrial) -> dict[str, float]:
    """A trial's aggregates on the search draws (empty for a trial that did not complete)."""
    return dict(_field(trial, ATTR_AGGREGATES) or {})


def baseline_name(trial: FrozenTrial) -> str | None:
    """The preset or file a baseline trial repeats; None for a searched trial."""
    return trial.user_attrs.get(ATTR_BASELINE)


def fail_reason(trial: FrozenTrial) -> str | None:
    return trial.user_attrs.get(ATTR_FAIL)


def is_surplus(trial: FrozenTrial) -> bool:
    """A FAIL trial that ran fine but finished after other hosts had completed the count."""
    return trial.state == TrialState.FAIL and fail_reason(trial) == SURPLUS


def wall_time(trial: FrozenTrial) -> float | None:
    """Seconds the trial spent in the objective (None for one that never reached it)."""
    return _field(trial, ATTR_WALL)


def worker_of(trial: FrozenTrial) -> str | None:
    return _field(trial, ATTR_WORKER)


def retry_attrs(trial: FrozenTrial) -> dict[str, Any]:
    """User attrs of the trial that repeats `trial` (its worker died): a baseline stays one."""
    attrs = {k: v for k, v in trial.user_attrs.items() if k == ATTR_BASELINE}
    return {**attrs, ATTR_RETRIES: retries(trial) + 1, ATTR_RETRY_OF: trial.number}


def retries(trial: FrozenTrial) -> int:
    """How often the trial's parameters have been enqueued again after a dead worker."""
    return int(trial.user_attrs.get(ATTR_RETRIES, 0))


def retry_of(trial: FrozenTrial) -> int | None:
    """The number of the trial this one repeats (its worker died), if it is a retry."""
    return trial.user_attrs.get(ATTR_RETRY_OF)


def record_oat_tag(study: optuna.Study, trial: FrozenTrial, tag: dict[str, Any]) -> None:
    """Tag a RUNNING trial with the one-at-a-time step that proposed it, before its params are
    stored (other workers then see its point as taken)."""
    write_trial_attrs(study._storage, trial._trial_id, {ATTR_OAT: tag})  # noqa: SLF001


def oat_tag(trial: FrozenTrial) -> dict[str, Any] | None:
    return trial.user_attrs.get(ATTR_OAT)


def baseline_attrs(name: str) -> dict[str, Any]:
    """User attrs of an enqueued baseline trial."""
    return {ATTR_BASELINE: name}


def baseline_trials(study: optuna.Study) -> dict[str, FrozenTrial]:
    """The first COMPLETE trial of each baseline, by baseline name."""
    out: dict[str, FrozenTrial] = {}
    for trial in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        name = baseline_name(trial)
        if name and name not in out:
            out[name] = trial
    return out


def baseline_trial(study: optuna.Study, name: str) -> FrozenTrial | None:
    """The first trial (in any state) that runs baseline `name`."""
    return next((t for t in study.get_trials(deepcopy=False) if baseline_name(t) == name), None)


def trial_with_params(study: optuna.Study, params: Params) -> FrozenTrial | None:
    """A COMPLETE trial that ran exactly `params`, if any."""
    wanted = params.to_dict()
    for trial in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        if _field(trial, ATTR_PARAMS) == wanted:
            return trial
    return None


# ----------------------------------------------------------------------------- the study

def describe_study(study: optuna.Study, spec: StudySpec, provenance: dict[str, Any]) -> None:
    """Store what the study is; the fingerprint goes last, as the mark of a complete set-up."""
    study.set_user_attr(ATTR_SPEC, {**spec.meaning(), "definition": spec.to_dict(),
                                    "file": spec.path})
    study.set_user_attr(ATTR_PROVENANCE, provenance)
    study.set_metric_names([o.metric for o in spec.objectives])
    study.set_user_attr(ATTR_FINGERPRINT, spec.fingerprint)


def stored_fingerprint(attrs: dict[str, Any]) -> str | None:
    """The fingerprint in a study's user attrs (None: the set-up never finished)."""
    return attrs.get(ATTR_FINGERPRINT)


def stored_meaning(attrs: dict[str, Any]) -> dict[str, Any]:
    """`StudySpec.meaning()` as stored when the study was made (empty if never stored)."""
    return attrs.get(ATTR_SPEC) or {}


def stored_provenance(attrs: dict[str, Any]) -> dict[str, Any] | None:
    return _command_hidden(attrs.get(ATTR_PROVENANCE))


def _command_hidden(record: Any) -> Any:
    """A provenance record as read: a password that an earlier gw-tune stored in its command (the
    `--storage` URL's) is hidden."""
    if not isinstance(record, dict) or not isinstance(record.get("command"), str):
        return record
    return {**record, "command": hide_passwords(record["command"])}


def stored_spec(study: optuna.Study) -> StudySpec:
    """The study's own definition, as stored when it was made (the YAML file may have moved on)."""
    stored = stored_meaning(study.user_attrs)
    if "definition" not in stored:
        raise NotAGwTuneStudy(f"study `{study.study_name}` was not made by gw-tune "
                              f"(no stored definition)")
    definition = dict(stored["definition"])
    definition["baselines"] = [b for b in definition.get("baselines", []) if b in Params.PRESETS]
    try:
        return parse_study(definition, source=f"study `{study.study_name}` (stored definition)")
    except ConfigError as exc:  # stored by a gw-tune whose rules differ: the data, not the user
        raise NotAGwTuneStudy(str(exc)) from None


def baselines_enqueued(attrs: dict[str, Any]) -> bool:
    return bool(attrs.get(ATTR_BASELINES_ENQUEUED))


def mark_baselines_enqueued(study: optuna.Study) -> None:
    study.set_user_attr(ATTR_BASELINES_ENQUEUED, True)


# ----------------------------------------------------------------------------- sessions

def new_session_key(worker: str) -> str:
    """The key of a new session record: its start time and the worker id of its process."""
    return f"{SESSION_PREFIX}{time.strftime('%Y%m%dT%H%M%S')}:{worker}"


def write_session(study: optuna.Study, key: str, record: dict[str, Any]) -> None:
    study.set_user_attr(key, record)


def session_keys(attrs: dict[str, Any]) -> list[str]:
    return sorted(k for k in attrs if k.startswith(SESSION_PREFIX))


def sessions(attrs: dict[str, Any]) -> dict[str, Any]:
    """Every session record, keyed by what follows the prefix, oldest first."""
    return {k.removeprefix(SESSION_PREFIX): _command_hidden(attrs[k]) for k in session_keys(attrs)}


SESSION_ENDED = "ended"  # in a session record: true once its search has stopped


def end_session(study: optuna.Study, key: str, record: dict[str, Any], **extra: Any) -> None:
    """Mark session `key` ended (its latest record, or `record`), with `extra` fields."""
    latest = study.user_attrs.get(key, record)
    write_session(study, key, {**latest, **extra, SESSION_ENDED: True})


def open_sessions(attrs: dict[str, Any], besides: str) -> list[str]:
    """Keys of the sessions other than `besides` whose search has not said it ended (running
    elsewhere, or killed)."""
    return [k for k in session_keys(attrs) if k != besides and isinstance(attrs[k], dict)
            and not attrs[k].get(SESSION_ENDED)]


def listed_workers(attrs: dict[str, Any]) -> list[str]:
    """The worker ids every session lists (a malformed record, such as an older gw-tune's count
    written before its list, lists none)."""
    out: list[str] = []
    for record in sessions(attrs).values():
        workers = record.get(SESSION_WORKERS) if isinstance(record, dict) else None
        if isinstance(workers, list):
            out.extend(w for w in workers if isinstance(w, str))
    return out


# ----------------------------------------------------------------------------- races and the pick

@dataclasses.dataclass(frozen=True)
class Pick:
    """The race's winner and why; `confident` is False when no candidate is confidently within
    every constraint (then the pick is the one with the lowest death rate)."""

    race: str
    trial: int
    confident: bool
    reason: str
    blocks: int
    draws: int
    trials: int = 0
    """COMPLETE trials in the study when the race started (its candidates came from those)."""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _race_key(race: str, part: str) -> str:
    return f"{RACE_PREFIX}{race}:{part}"


def race_meta(study: optuna.Study, race: str) -> dict[str, Any] | None:
    return study.user_attrs.get(_race_key(race, "meta"))


def write_race_meta(study: optuna.Study, race: str, meta: dict[str, Any]) -> None:
    study.set_user_attr(_race_key(race, "meta"), meta)


def race_blocks(study: optuna.Study, race: str) -> list[dict[str, Any]]:
    """The race's stored blocks, in order (block b is stored as `race:<id>:block:<b>`)."""
    attrs = study.user_attrs
    blocks: list[dict[str, Any]] = []
    while _race_key(race, f"block:{len(blocks) + 1}") in attrs:
        block = attrs[_race_key(race, f"block:{len(blocks) + 1}")]
        blocks.append({**block, "runs": {trial: columns.unpack(runs)
                                         for trial, runs in block["runs"].items()}})
    return blocks


def write_race_block(study: optuna.Study, race: str, number: int, block: dict[str, Any]) -> None:
    """Store block `number`: `block["runs"]` holds every candidate's columns (packed here)."""
    packed = {trial: columns.pack(runs) for trial, runs in block["runs"].items()}
    study.set_user_attr(_race_key(race, f"block:{number}"), {**block, "runs": packed})


def _holdout_key(trial: int, seed: int, draws: int) -> str:
    return f"{HOLDOUT_PREFIX}{trial}:{seed}:{draws}"


def stored_holdout(study: optuna.Study, trial: int, seed: int,
                   draws: int) -> dict[str, Any] | None:
    """The stored held-out test of `trial` on `draws` draws of suite seed `seed`, if any."""
    return holdout_record(study.user_attrs, trial, seed, draws)


def holdout_record(attrs: dict[str, Any], trial: int, seed: int,
                   draws: int) -> dict[str, Any] | None:
    record = attrs.get(_holdout_key(trial, seed, draws))
    return record if isinstance(record, dict) else None


def latest_holdout(attrs: dict[str, Any], trial: int) -> dict[str, Any] | None:
    """The held-out test of `trial` on the most draws (any seed), if the study holds one."""
    prefix = f"{HOLDOUT_PREFIX}{trial}:"
    keys = [k for k in attrs if k.startswith(prefix) and isinstance(attrs[k], dict)]
    if not keys:
        return None
    return attrs[max(keys, key=lambda k: (int(k.rsplit(":", 1)[1]), k))]


def write_holdout(study: optuna.Study, trial: int, seed: int, draws: int,
                  record: dict[str, Any]) -> None:
    study.set_user_attr(_holdout_key(trial, seed, draws), record)


def pick_record(attrs: dict[str, Any]) -> dict[str, Any] | None:
    """The stored pick as written (`Pick.to_dict()`), if any."""
    return attrs.get(ATTR_PICK) or None


def stored_pick(study: optuna.Study) -> Pick | None:
    """The pick of the study's last finished race, if any."""
    data = pick_record(study.user_attrs)
    return Pick(**data) if data else None


def write_pick(study: optuna.Study, pick: Pick) -> None:
    study.set_user_attr(ATTR_PICK, pick.to_dict())


# ----------------------------------------------------------------------------- tuner benchmarks

def benchmark_key(checkpoint: int) -> str:
    return f"{BENCHMARK_PREFIX}{checkpoint}"


def benchmark_record(attrs: dict[str, Any], checkpoint: int) -> dict[str, Any] | None:
    """A benchmark study's record at `checkpoint` (None: not reached yet)."""
    return attrs.get(benchmark_key(checkpoint))


def write_benchmark_record(study: optuna.Study, checkpoint: int, record: dict[str, Any]) -> None:
    study.set_user_attr(benchmark_key(checkpoint), record)
