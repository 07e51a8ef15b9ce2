"""Export of a trial's parameter set as a YAML file `simulate --params` and `fixed:` accept."""

from __future__ import annotations

from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

import optuna
import yaml
from optuna.trial import FrozenTrial

from reports._files import write_text
from tuning import ConfigError, metric_names, stored_fingerprint, stored_pick, trial_params

HEADER = "# gw-tune parameter set:"


def export_document(study: optuna.Study, trial: FrozenTrial) -> str:
    """Every agent parameter of the trial, then a `provenance` mapping (ignored when read back)."""
    params = trial_params(trial)
    names = metric_names(study)
    provenance = {
        "study": study.study_name,
        "trial": trial.number,
        "values": {name: float(v) for name, v in zip(names, trial.values)},
        "constraints": {k: float(v) for k, v in trial.constraints.items()},
        "fingerprint": stored_fingerprint(study.user_attrs),
        "confirmed": _confirmation(study, trial),
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "gw_tune": metadata.version("gw-tune"),
    }
    header = (f"{HEADER} study {study.study_name}, trial {trial.number}.\n"
              f"# Use with `gw-tune simulate --params FILE` or under a study's `fixed:`.\n")
    return header + yaml.safe_dump({**params.to_dict(), "provenance": provenance}, sort_keys=False)


def _confirmation(study: optuna.Study, trial: FrozenTrial) -> str:
    pick = stored_pick(study)
    if pick is None or pick.trial != trial.number:
        return "no: not the confirmation race's pick"
    return (f"yes: the pick of confirmation race {pick.race} ({pick.draws} draws"
            f"{'' if pick.confident else ', not confidently within the constraints'})")


class RefusedOutput(ConfigError):
    """The export's target is something other than an earlier export: it is not replaced."""


def write_export(path: Path, text: str) -> None:
    """Write `text` to `path`, replacing only a missing file or an earlier gw-tune export."""
    if path.exists():
        if not path.is_file():
            raise RefusedOutput(f"-o {path}: not a regular file")
        with open(path, "rb") as f:
            head = f.read(len(HEADER))
        if head != HEADER.encode():
            raise RefusedOutput(f"-o {path}: the file exists and is not a gw-tune export; refusing "
                                f"to replace it (remove it or choose another name)")
    write_text(path, text)
