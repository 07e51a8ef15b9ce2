"""Export of a trial's parameter set as a YAML file `simulate --params` and `fixed:` accept."""

from __future__ import annotations

from datetime import datetime, timezone
from importlib import metadata

import optuna
import yaml
from optuna.trial import FrozenTrial

from tuning import metric_names, trial_params


def export_document(study: optuna.Study, trial: FrozenTrial) -> str:
    """Every agent parameter of the trial, then a `provenance` mapping (ignored when read back)."""
    params = trial_params(trial)
    names = metric_names(study)
    provenance = {
        "study": study.study_name,
        "trial": trial.number,
        "values": {name: float(v) for name, v in zip(names, trial.values)},
        "constraints": {k: float(v) for k, v in trial.constraints.items()},
        "fingerprint": study.user_attrs.get("fingerprint"),
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "gw_tune": metadata.version("gw-tune"),
    }
    header = (f"# gw-tune parameter set: study {study.study_name}, trial {trial.number}.\n"
              f"# Use with `gw-tune simulate --params FILE` or under a study's `fixed:`.\n")
    return header + yaml.safe_dump({**params.to_dict(), "provenance": provenance}, sort_keys=False)
