"""Export of a trial's parameter set as a YAML file `simulate --params` and `fixed:` accept."""

from __future__ import annotations

from datetime import datetime, timezone

import optuna
import yaml
from optuna.trial import FrozenTrial

from tuning import metric_names, stored_pick, trial_params


def export_document(study: optuna.Study, trial: FrozenTrial) -> str:
    """Every agent parameter of the trial, then a `provenance` mapping (ignored when read back)."""
    from gw_tune import __version__

    params = trial_params(trial)
    names = metric_names(study)
    provenance = {
        "study": study.study_name,
        "trial": trial.number,
        "values": {name: float(v) for name, v in zip(names, trial.values)},
        "constraints": {k: float(v) for k, v in trial.constraints.items()},
        "fingerprint": study.user_attrs.get("fingerprint"),
        "confirmed": _confirmation(study, trial),
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "gw_tune": __version__,
    }
    header = (f"# gw-tune parameter set: study {study.study_name}, trial {trial.number}.\n"
              f"# Use with `gw-tune simulate --params FILE` or under a study's `fixed:`.\n")
    return header + yaml.safe_dump({**params.to_dict(), "provenance": provenance}, sort_keys=False)


def _confirmation(study: optuna.Study, trial: FrozenTrial) -> str:
    pick = stored_pick(study)
    if pick is None or pick.trial != trial.number:
        return "no: not the confirmation race's pick"
    return (f"yes: the pick of confirmation race {pick.race} ({pick.draws} draws"
            f"{'' if pick.confident else ', not confidently within the constraints'})")
