"""The report folder as one thing (issue 21, N6): built aside and swapped in, so a kill -9 at any
moment leaves the old report or the new one, never a mix, and no stray temporary files once the
next report is written; and the study read once, so every section counts the same trials however
the study grows while the report is made."""

from __future__ import annotations

import copy
import hashlib
import re
import shutil
import signal
import time
from pathlib import Path

import optuna
import pandas as pd
import pytest
from optuna.trial import TrialState

from tests.conftest import one_line_error
from tests.tuning.conftest import gw_tune_subprocess

STAGES = ["summary.csv", "validation_per_draw.csv", "index.html"]
"""Files a report writes early, midway and last: a kill is sent once each has been written."""


@pytest.fixture
def copied(made, tmp_path):
    """The `made` study in a journal of this test's own (reports store held-out tests), and its
    report as the old folder; (journal, old report)."""
    for suffix in ("", ".runs"):
        shutil.copyfile(made.url + suffix, tmp_path / f"rep.journal{suffix}")
    old = tmp_path / "old"
    shutil.copytree(made.report, old)
    return str(tmp_path / "rep.journal"), old


def digest(folder: Path) -> dict[str, str]:
    """Every file under `folder` (hidden ones too) → its content's hash."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def written(folder: Path, name: str, since: int) -> bool:
    """`name` written since `since` (ns) into `folder` or a temporary folder beside it."""
    places = [folder, *folder.parent.glob(f".{folder.name}.*")]
    for place in places:
        try:
            if (place / name).stat().st_mtime_ns >= since:
                return True
        except OSError:
            continue
    return False


def which(folder: Path, old: dict[str, str], since: int) -> str:
    """"old": the old report, untouched; "new": every file of a report, each written since
    `since` (ns; the tables hold timings, so two reports never match byte for byte); else
    "mixed"."""
    files = [p for p in folder.rglob("*") if p.is_file()]
    if digest(folder) == old and all(p.stat().st_mtime_ns < since for p in files):
        return "old"
    if {str(p.relative_to(folder)) for p in files} == set(old) \
            and all(p.stat().st_mtime_ns >= since for p in files):
        return "new"
    return "mixed"


@pytest.mark.slow
def test_kill_9_of_report_leaves_the_old_or_the_new_folder(copied, tmp_path):
    """It wrote into the folder in place: a kill left new CSVs beside the old index.html and
    PNGs, and a stray `.NAME.*.tmp` for good."""
    journal, old = copied
    old_files = digest(old)
    args = ["report", "--study", "rep", "--storage", journal, "-q"]
    out = tmp_path / "out"
    outcomes = []
    for stage in STAGES:
        shutil.rmtree(out, ignore_errors=True)
        shutil.copytree(old, out)  # its files keep the old times
        since = time.time_ns()
        proc = gw_tune_subprocess(*args, "--out", out, cwd=tmp_path)
        while not written(out, stage, since) and proc.poll() is None:
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
        outcomes.append(which(out, old_files, since))
        assert outcomes[-1] != "mixed", f"killed once {stage} was written: a mix of two reports"
    assert "old" in outcomes, outcomes  # the kills landed while the report was being made

    since = time.time_ns()
    proc = gw_tune_subprocess(*args, "--out", out, cwd=tmp_path)
    assert proc.wait(timeout=600) == 0, proc.communicate()
    assert which(out, old_files, since) == "new"
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".out")], \
        "temporary folders of killed reports are left"


def test_a_folder_that_is_not_a_report_is_refused(copied, tmp_path, cli):
    """The folder is replaced whole: one holding anything else is refused, untouched."""
    journal, _ = copied
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    code, _, err = cli("report", "--study", "rep", "--storage", journal, "--out", mine, "-q")
    assert code == 2 and "not one gw-tune wrote" in one_line_error(err), err
    assert [p.name for p in mine.iterdir()] == ["thesis.tex"]


def test_a_study_growing_while_the_report_is_made_is_read_once(copied, tmp_path, cli,
                                                                monkeypatch):
    """A run adds trials while a report reads the study: each read of the trials here is
    preceded by another writer's new complete trial (a second storage on the same journal, as a
    run in another process). The sections read the study at several moments (Summary "complete
    298", Chosen "the study now has 462"); now once."""
    journal, _ = copied
    writer = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(journal))
    study_id = writer.get_study_id_from_name("rep")
    template = next(t for t in writer.get_all_trials(study_id) if t.state == TrialState.COMPLETE)
    reads = []
    real = optuna.storages.JournalStorage.get_all_trials

    def grown_then_read(self, *args, **kwargs):
        if self is not writer:
            reads.append(1)
            writer.create_new_trial(study_id, template_trial=copy.deepcopy(template))
        return real(self, *args, **kwargs)

    monkeypatch.setattr(optuna.storages.JournalStorage, "get_all_trials", grown_then_read)
    out = tmp_path / "grown"
    code, _, err = cli("report", "--study", "rep", "--storage", journal, "--out", out, "-q")
    assert code == 0, err
    assert len(reads) == 1, f"the report read the study's trials {len(reads)} times"
    summary = pd.read_csv(out / "summary.csv").set_index("item")["value"]
    trials = pd.read_csv(out / "trials.csv")
    complete = int((trials["state"] == "COMPLETE").sum())
    assert f"complete {complete}," in summary["trials"], (summary["trials"], complete)
    page = (out / "index.html").read_text()
    assert re.findall(r"the study now has (\d+)", page) == [str(complete)]  # the Chosen section
