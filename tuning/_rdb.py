"""Optuna's RDB storage with a finished trial written in a handful of statements.

`RDBStorage.create_new_trial(template_trial=...)` writes a trial row by row through the ORM:
for every parameter a lookup of the study's earlier distribution and an insert, for every attr
a lookup and an upsert — about 50 statements for a trial of the final study, ~35 ms on a local
PostgreSQL. The search stores every trial that way, so this subclass writes the same rows into
Optuna's own tables in one transaction of eight statements: the study-row lock Optuna takes,
the trial row, its number (counted and set as Optuna does) and one multi-row insert per table
(values, parameters, user and system attrs), with the JSON encoded before the lock is taken.
Each parameter's distribution is checked against the study's stored record of it until one has
passed, then no more in this process (Optuna checks on every trial; a study's distributions do
not change under it).
Everything else is Optuna's.
"""

from __future__ import annotations

import copy
import json
import time
from typing import Any

import optuna
from optuna import distributions
from optuna.storages import RDBStorage
from optuna.storages._rdb import models
from optuna.storages._rdb.storage import _create_scoped_session
from optuna.trial import FrozenTrial
from sqlalchemy import insert, select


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
        for attempt in range(1, 6):  # Optuna's retries: a deadlock between hosts is retried
            try:
                with _create_scoped_session(self.scoped_session) as session:
                    return self._insert(session, study_id, template_trial)
            except optuna.exceptions.StorageInternalError:
                if attempt == 5:
                    raise
                time.sleep(0.1 * attempt)
        raise AssertionError("unreachable")

    def _insert(self, session: Any, study_id: int, template: FrozenTrial) -> FrozenTrial:
        tables = _rows(template)  # encoded before the lock: other hosts wait only for the SQL
        encoded = {r["param_name"]: r["distribution_json"]
                   for r in dict(tables)[models.TrialParamModel]}
        # The lock Optuna takes: numbers are counted, so trials of a study are made one at a time.
        models.StudyModel.find_or_raise_by_id(study_id, session, for_update=True)
        self._check_distributions(session, study_id, template, encoded)
        row = models.TrialModel(study_id=study_id, number=None, state=template.state,
                                datetime_start=template.datetime_start,
                                datetime_complete=template.datetime_complete)
        session.add(row)
        session.flush()
        # Counted after the insert, as Optuna does: SQLite ignores FOR UPDATE, but the insert
        # holds its write lock, so a trial's number never repeats on any backend.
        number = row.count_past_trials(session)
        row.number = number
        for model, rows in tables:
            if rows:
                session.execute(insert(model), [{**r, "trial_id": row.trial_id} for r in rows])
        # Optuna deep-copies the template; its top-level dicts are enough (a finished trial's
        # nested values, the per-run metrics, are never changed in place) and save ~4 ms.
        frozen = copy.copy(template)
        frozen.params, frozen.distributions = dict(template.params), dict(template.distributions)
        frozen.user_attrs = dict(template.user_attrs)
        frozen.system_attrs = dict(template.system_attrs)
        frozen.intermediate_values = dict(template.intermediate_values)  # a plain attribute
        frozen.number, frozen._trial_id = number, row.trial_id  # noqa: SLF001
        frozen.datetime_start = row.datetime_start
        return frozen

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
