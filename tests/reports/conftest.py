"""A small real study (journal file), and its report, made once for the report tests."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from gw_tune.cli import main
from tests.tuning.conftest import TINY
from tuning import load, open_storage


@dataclasses.dataclass
class Made:
    url: str
    spec_path: Path
    name: str
    report: Path
    tmp: Path

    def study(self):
        return load(open_storage(self.url), self.name)


@pytest.fixture(scope="session")
def made(tmp_path_factory) -> Made:
    tmp = tmp_path_factory.mktemp("report")
    data = {**TINY, "name": "rep",
            "suite": {**TINY["suite"], "envs": ["ES20M5", "ES20M20", "ES100M5"]},
            "constraints": {"deaths": 1}}
    spec_path = tmp / "rep.yaml"
    spec_path.write_text(yaml.safe_dump(data, sort_keys=False))
    url = str(tmp / "rep.journal")
    # The main job: the search, then the confirmation race (the defaults of `confirm`).
    assert main(["--study", str(spec_path), "--storage", url, "--trials", "10", "-q"]) == 0
    report = tmp / "report"
    assert main(["report", "--study", "rep", "--storage", url, "--out", str(report), "-q"]) == 0
    return Made(url, spec_path, "rep", report, tmp)
