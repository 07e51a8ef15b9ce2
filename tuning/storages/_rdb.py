"""Optuna's RDB storage with a finished trial written in two statements, and the search's
light reads of a study's trials.

`RDBStorage.create_new_trial(template_trial=...)` writes a trial row by row through the ORM:
for every parameter a lookup of the study's earlier distribution and an insert, for every attr
a lookup and an upsert — about 50 statements for a trial of the final study, ~35 ms on a local
PostgreSQL. The search stores every trial that way, so this subclass writes the same rows into
Optuna's own tables in one short transaction. On PostgreSQL: the study-row lock Optuna takes,
then one fixed statement (`_PG_INSERT`) that inserts the trial's row, numbered as Optuna numbers
it (the study's trials counted under that lock), and every row of its values, parameters,
attrs and intermediate values; the lock is held for that statement and the commit (~3 ms).
Elsewhere (SQLite, MySQL) the same rows through the ORM in eight statements. The JSON is
encoded before the lock is taken. Each parameter's distribution is checked against the study's
stored record of it until one has passed, then no more in this process (Optuna checks on every
trial; a study's distributions do not change under it).

`SamplerRows` reads what a sampler needs of a study's trials — everything but the per-run
metrics (~27 KB of JSON a trial of the final study, 1 ms to decode) — and only what changed:
trials past the last finished one it read, the unfinished ones again, and not the trials this
process wrote itself; near the study's count it completes a trial in one conditional update.
Everything else is Optuna's. `tuning.storages._rdb_gate` builds this storage only on the Optuna
versions its tests (`tests/tuning/test_speedups.py`) passed on.
"""

from __future__ import annotations

import copy
import datetime
import enum
import functools
import json
import time
from collections.abc import Collection
from typing import Any

import optuna
from optuna import distributions
from optuna.distributions import BaseDistribution
from optuna.storages import RDBStorage
from optuna.trial import FrozenTrial, TrialState
from sqlalchemy import and_, exists, func, insert, or_, select, update
from sqlalchemy.dialects import postgresql

from tuning.storages._rdb_gate import _create_scoped_session, models

_CHUNK = 500  # trial ids per IN (...) of a read


class BulkRDBStorage(RDBStorage):
    """`optuna.storages.RDBStorage` whose `create_new_trial` with a template is one short
    transaction (same rows, same numbering)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._checked: dict[tuple[int, str], str] = {}  # (study, param) → distribution json

    def _create_new_trial(self, study_id: int,
                          template_trial: FrozenTrial | None = None) -> FrozenTrial:
        if template_trial is None:
            return super()._create_new_trial(study_id, template_trial)
        write = self._insert if self.engine.dialect.name == "postgresql" else self._insert_orm
        for attempt in range(1, 6):  # Optuna's retries: a deadlock between hosts is retried
            try:
                with _create_scoped_session(self.scoped_session) as session:
                    return write(session, study_id, template_trial)
            except optuna.exceptions.StorageInternalError:
                if attempt == 5:
                    raise
                time.sleep(0.1 * attempt)
        raise AssertionError("unreachable")

    def _insert(self, session: Any, study_id: int, template: FrozenTrial) -> FrozenTrial:
        """PostgreSQL: the study's row locked, then the trial and all its rows in one statement
        (`_PG_INSERT`), its number counted under the lock."""
        tables = _rows(template)  # encoded before the lock: other hosts wait only for the SQL
        conn = session.connection()
        self._lock_study(session, study_id, template, tables)
        times = _utc_times(template)
        params: dict[str, Any] = {
            "study_id": study_id, "state": template.state.name,
            "start": times._datetime_start_utc,  # noqa: SLF001
            "complete": times._datetime_complete_utc}  # noqa: SLF001
        for model, rows in tables:
            for column in _COLUMNS[model]:
                params[f"{model.__tablename__}.{column}"] = [_plain(r[column]) for r in rows]
        trial_id, number = conn.exec_driver_sql(_PG_INSERT, params).one()
        return _as_stored(template, number, trial_id, times.datetime_start)

    def _insert_orm(self, session: Any, study_id: int, template: FrozenTrial) -> FrozenTrial:
        """The same rows through the ORM (SQLite, MySQL, …): eight statements."""
        tables = _rows(template)
        self._lock_study(session, study_id, template, tables)
        row = models.TrialModel(study_id=study_id, number=None, state=template.state,
                                datetime_start=template.datetime_start,
                                datetime_complete=template.datetime_complete)
        session.add(row)
        session.flush()
        number = row.count_past_trials(session)  # after the insert, as Optuna counts
        row.number = number
        for model, rows in tables:
            if rows:
                session.execute(insert(model), [{**r, "trial_id": row.trial_id} for r in rows])
        return _as_stored(template, number, row.trial_id, row.datetime_start)

    def _lock_study(self, session: Any, study_id: int, template: FrozenTrial,
                    tables: list[tuple[Any, list[dict[str, Any]]]]) -> None:
        """Optuna's lock on the study's row (trials of a study are numbered one at a time) and
        its distribution check."""
        models.StudyModel.find_or_raise_by_id(study_id, session, for_update=True)
        encoded = {r["param_name"]: r["distribution_json"]
                   for r in dict(tables)[models.TrialParamModel]}
        self._check_distributions(session, study_id, template, encoded)

    def _check_distributions(self, session: Any, study_id: int, template: FrozenTrial,
                             encoded: dict[str, str]) -> None:
        """Optuna's compatibility check of each parameter with the study's record of it, once per
        parameter and process after a stored record has passed it (until then a rolled-back
        first write would leave nothing to have checked against); `encoded`: each parameter's
        distribution as the JSON its row stores."""
        for name, dist in template.distributions.items():
            as_json = encoded[name]
            if self._checked.get((study_id, name)) == as_json:
                continue
            earlier = session.scalar(
                select(models.TrialParamModel.distribution_json)
                .join(models.TrialModel)
                .where(models.TrialModel.study_id == study_id,
                       models.TrialParamModel.param_name == name).limit(1))
            if earlier is not None:
                distributions.check_distribution_compatibility(
                    distributions.json_to_distribution(earlier), dist)
                self._checked[(study_id, name)] = as_json


def _utc_times(template: FrozenTrial) -> models.TrialModel:
    """A transient trial row holding `template`'s times as Optuna stores them (naive UTC)."""
    return models.TrialModel(datetime_start=template.datetime_start,
                             datetime_complete=template.datetime_complete)


def _as_stored(template: FrozenTrial, number: int, trial_id: int, start: Any) -> FrozenTrial:
    """`template` as the storage returns a new trial: numbered, with its id and stored start."""
    # Optuna deep-copies the template; its top-level dicts are enough (a finished trial's
    # nested values, the per-run metrics, are never changed in place) and save ~4 ms.
    frozen = copy.copy(template)
    frozen.params, frozen.distributions = dict(template.params), dict(template.distributions)
    frozen.user_attrs = dict(template.user_attrs)
    frozen.system_attrs = dict(template.system_attrs)
    frozen.intermediate_values = dict(template.intermediate_values)  # a plain attribute
    frozen.number, frozen._trial_id = number, trial_id  # noqa: SLF001
    frozen.datetime_start = start
    return frozen


def _rows(template: FrozenTrial) -> list[tuple[Any, list[dict[str, Any]]]]:
    """The rows of `template` Optuna's tables hold (without their trial id), table by table."""
    values = template.values or []
    dists = template.distributions
    return [
        (models.TrialValueModel, [
            dict(zip(("value", "value_type"), models.TrialValueModel.value_to_stored_repr(v),
                     strict=True), objective=i) for i, v in enumerate(values)]),
        (models.TrialParamModel, [
            {"param_name": name, "param_value": dists[name].to_internal_repr(value),
             "distribution_json": distributions.distribution_to_json(dists[name])}
            for name, value in template.params.items()]),
        (models.TrialUserAttributeModel, [
            {"key": k, "value_json": json.dumps(v)} for k, v in template.user_attrs.items()]),
        (models.TrialSystemAttributeModel, [
            {"key": k, "value_json": json.dumps(v)} for k, v in template.system_attrs.items()]),
        (models.TrialIntermediateValueModel, [
            dict(zip(("intermediate_value", "intermediate_value_type"),
                     models.TrialIntermediateValueModel.intermediate_value_to_stored_repr(v),
                     strict=True), step=step)
            for step, v in template.intermediate_values.items()]),
    ]


_CHILDREN: dict[str, tuple[Any, tuple[str, ...], str]] = {
    # key: (table, the columns `_rows` fills in insert order, the id Optuna reads them by)
    "values": (models.TrialValueModel, ("objective", "value", "value_type"), "trial_value_id"),
    "params": (models.TrialParamModel, ("param_name", "param_value", "distribution_json"),
               "param_id"),
    "user": (models.TrialUserAttributeModel, ("key", "value_json"), "trial_user_attribute_id"),
    "system": (models.TrialSystemAttributeModel, ("key", "value_json"),
               "trial_system_attribute_id"),
    "steps": (models.TrialIntermediateValueModel,
              ("step", "intermediate_value", "intermediate_value_type"),
              "trial_intermediate_value_id"),
}
"""The tables of a trial's rows besides its own, as the write and the light read use them."""
_COLUMNS = {model: columns for model, columns, _ in _CHILDREN.values()}


def _plain(value: Any) -> Any:
    """A row's value as psycopg2 takes it (an enum by its name, as SQLAlchemy stores it)."""
    return value.name if isinstance(value, enum.Enum) else value


def _pg_insert() -> str:
    """One PostgreSQL statement storing a trial and all its rows: the trial's row (numbered by
    counting its study's trials: the caller holds the study's lock) and, as data-modifying CTEs
    that read its id, each table's rows from one array per column (an empty array: no row), in
    order — a fixed text, so nothing is compiled per trial, whatever its shape."""
    dialect = postgresql.dialect()
    trials = models.TrialModel.__table__
    state = trials.c.state.type.compile(dialect=dialect)
    ctes = [f"""new AS (INSERT INTO trials (number, study_id, state, datetime_start,
    datetime_complete) VALUES ((SELECT count(*) FROM trials WHERE study_id = %(study_id)s),
    %(study_id)s, CAST(%(state)s AS {state}), %(start)s, %(complete)s)
    RETURNING trial_id, number)"""]
    for model, columns in _COLUMNS.items():
        table = model.__table__
        arrays = ", ".join(
            f"CAST(%({table.name}.{c})s AS {table.c[c].type.compile(dialect=dialect)}[])"
            for c in columns)
        names = ", ".join(columns)
        ctes.append(f"""{table.name} AS (INSERT INTO {table.name} (trial_id, {names})
    SELECT new.trial_id, {names} FROM new,
    unnest({arrays}) WITH ORDINALITY AS x({names}, i) ORDER BY i)""")
    return "WITH " + ",\n".join(ctes) + "\nSELECT trial_id, number FROM new"


_PG_INSERT = _pg_insert()


# ----------------------------------------------------------------------------- the light read

class SamplerRows:
    """A study's trials as a sampler sees them, kept up to date from an RDB storage in a few
    statements a read: every trial but the user attrs in `omit` (the per-run metrics).

    Like Optuna's cache it reads the trials after the last finished one it has read and the
    unfinished ones again (a study's trials are inserted one at a time under its lock, so ids
    grow with the commits); unlike it, of a trial this process wrote finished (`wrote`) it
    reads back only the number and state.
    """

    def __init__(self, storage: RDBStorage, study_id: int, omit: Collection[str]) -> None:
        self.storage, self.study_id, self.omit = storage, study_id, tuple(omit)
        self._trials: dict[int, FrozenTrial] = {}  # by trial id, every trial read
        self._finished_up_to = -1  # every trial id up to it was finished when read
        self._unfinished: set[int] = set()
        self._written: dict[int, FrozenTrial] = {}  # finished, by this process, not yet read

    def wrote(self, trial: FrozenTrial) -> None:
        """A finished trial this process stored (its id set): the next read takes its rows
        from it, its number and state from the storage."""
        self._written[trial._trial_id] = trial  # noqa: SLF001

    def read(self) -> list[FrozenTrial]:
        """Every trial of the study, by number, as the storage holds it now."""
        t = models.TrialModel.__table__
        with self.storage.engine.connect() as conn:
            where = t.c.trial_id > self._finished_up_to
            if self._unfinished:
                where = or_(where, t.c.trial_id.in_(sorted(self._unfinished)))
            rows = conn.execute(
                select(t.c.trial_id, t.c.number, t.c.state, t.c.datetime_start,
                       t.c.datetime_complete)
                .where(t.c.study_id == self.study_id, where).order_by(t.c.trial_id)).all()
            parts = self._parts(conn, [r.trial_id for r in rows if r.trial_id not in self._written])
        for r in rows:
            written = self._written.pop(r.trial_id, None)
            self._trials[r.trial_id] = self._trial(r, parts) if written is None else \
                self._own(written, r.number)
        finished = {r.trial_id for r in rows if r.state.is_finished()}
        self._unfinished = (self._unfinished | {r.trial_id for r in rows}) - finished
        if finished:
            self._finished_up_to = max(self._finished_up_to, *finished)
        return sorted(self._trials.values(), key=lambda trial: trial.number)

    def complete_within(self, trial_id: int, number: int, target: int) -> tuple[bool, int]:
        """Complete the RUNNING trial `trial_id` (numbered `number`, its values stored) if fewer
        than `target` trials numbered before it are complete or being completed (`ahead_of`),
        in one conditional update; returns whether it did, and how many other trials of the
        study are complete."""
        t, v = models.TrialModel.__table__, models.TrialValueModel.__table__
        other = t.alias("other")
        ahead = select(func.count()).select_from(other).where(
            other.c.study_id == self.study_id, other.c.number < number,
            or_(other.c.state == TrialState.COMPLETE,
                and_(other.c.state == TrialState.RUNNING,
                     exists().where(v.c.trial_id == other.c.trial_id)))).scalar_subquery()
        now = models.TrialModel(datetime_complete=datetime.datetime.now())  # stored as Optuna's
        with self.storage.engine.begin() as conn:
            done = conn.execute(
                update(t).where(t.c.trial_id == trial_id, t.c.state == TrialState.RUNNING,
                                ahead < target)
                .values(state=TrialState.COMPLETE,
                        datetime_complete=now._datetime_complete_utc)  # noqa: SLF001
                ).rowcount == 1
            complete = conn.execute(select(func.count()).select_from(t).where(
                t.c.study_id == self.study_id, t.c.state == TrialState.COMPLETE)).scalar_one()
        return done, complete - done

    def _own(self, trial: FrozenTrial, number: int) -> FrozenTrial:
        """A trial this process wrote, as a read returns it."""
        view = copy.copy(trial)
        view.number = number
        view.user_attrs = {k: v for k, v in trial.user_attrs.items() if k not in self.omit}
        return view

    def _parts(self, conn: Any, ids: list[int]) -> dict[str, dict[int, list[Any]]]:
        """The child rows of trials `ids`, table by table, grouped by trial id."""
        parts: dict[str, dict[int, list[Any]]] = {k: {} for k in _CHILDREN}
        for start in range(0, len(ids), _CHUNK):
            chunk = ids[start:start + _CHUNK]
            for key, (model, columns, order) in _CHILDREN.items():
                table = model.__table__
                query = select(table.c.trial_id, *(table.c[c] for c in columns)).where(
                    table.c.trial_id.in_(chunk))
                if key == "user":
                    query = query.where(table.c.key.not_in(self.omit))
                for row in conn.execute(query.order_by(table.c[order])):
                    parts[key].setdefault(row[0], []).append(row[1:])
        return parts

    def _trial(self, row: Any, parts: dict[str, dict[int, list[Any]]]) -> FrozenTrial:
        """One trial, built as Optuna's `_build_frozen_trial_from_trial_model` builds it."""
        i = row.trial_id
        values = [0.0] * len(parts["values"].get(i, []))
        for objective, value, kind in parts["values"].get(i, []):
            values[objective] = models.TrialValueModel.stored_repr_to_value(value, kind)
        params, dists = {}, {}
        for name, value, as_json in parts["params"].get(i, []):
            dist = _distribution(as_json)
            params[name], dists[name] = dist.to_external_repr(value), dist
        times = models.TrialModel()  # its properties turn the stored naive UTC into local time
        times._datetime_start_utc = row.datetime_start  # noqa: SLF001
        times._datetime_complete_utc = row.datetime_complete  # noqa: SLF001
        return FrozenTrial(
            number=row.number, state=row.state, value=None, values=values or None,
            datetime_start=times.datetime_start, datetime_complete=times.datetime_complete,
            params=params, distributions=dists,
            user_attrs={k: json.loads(v) for k, v in parts["user"].get(i, [])},
            system_attrs={k: json.loads(v) for k, v in parts["system"].get(i, [])},
            intermediate_values={
                step: models.TrialIntermediateValueModel.stored_repr_to_intermediate_value(v, k)
                for step, v, k in parts["steps"].get(i, [])},
            trial_id=i)


@functools.cache
def _distribution(as_json: str) -> BaseDistribution:
    """A stored distribution (a study has one per parameter: parsed once)."""
    return distributions.json_to_distribution(as_json)
