"""Study YAML: every rule, the suggestions, the shipped studies, and the docs covering every key."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import numpy as np
import pytest

from agent import SUITE, Params
from tuning import ConfigError, load_study, parse_study
from tuning.spec._spec import KEYS, shipped_studies

from .conftest import TINY

DOCS = Path(__file__).resolve().parents[2] / "docs" / "studies.md"


def parse(**changes):
    data = copy.deepcopy(TINY)
    for dotted, value in changes.items():
        node = data
        *path, last = dotted.split("__")
        for key in path:
            node = node[key]
        if value is _DELETE:
            del node[last]
        else:
            node[last] = value
    return parse_study(data, source="s.yaml")


_DELETE = object()


@pytest.mark.parametrize("name", ["final", "smoke", "initial", "paper-final"])
def test_shipped_studies_load(name):
    spec = load_study(name)
    assert spec.name == name
    assert spec.fixed.iterations == spec.suite.iterations


def test_final_study_is_the_main_one():
    spec = load_study("final")
    assert spec.suite.envs == SUITE
    objectives = [(o.metric, o.direction) for o in spec.objectives]
    assert objectives == [("MH", "maximize"), ("MWG", "minimize")]
    assert spec.constraints == {"death_rate": 0.10}
    assert spec.confirm.reference == "paper-final"
    assert spec.confirm.block * spec.confirm.blocks == 100  # a difference of 0.05 needs ~100
    assert spec.confirm.candidates == 30 and spec.confirm.finalists == 3
    searched = {p.name for p in spec.search}
    assert searched.isdisjoint({"h0", "tau_d", "fatigue"})  # the world stays fixed
    assert searched == {"tau_c", "tau_r", "attentional_limit", "stm_capacity", "ltm_capacity",
                        "beta_s", "beta_l", "lambda_l", "lambda_m", "lambda_h", "eta"}
    assert set(spec.baselines) == {"initial", "paper-final"}


def test_shipped_list():
    assert {"final", "smoke", "initial", "paper-final"} <= set(shipped_studies())


@pytest.mark.parametrize("changes, message", [
    ({"suite__draw": 3}, r"unknown key `suite.draw` \(did you mean `suite.draws`\?\)"),
    ({"sampler__sed": 3}, r"unknown key `sampler.sed` \(did you mean `sampler.seed`\?\)"),
    ({"objectivs": []}, r"unknown key `objectivs` \(did you mean `objectives`\?\)"),
    ({"search__tau_c__hihg": 3},
     r"unknown key `search.tau_c.hihg` \(did you mean `search.tau_c.high`\?\)"),
    ({"search__tau_cc": {"type": "float", "low": 1, "high": 2}},
     r"`search.tau_cc`: unknown parameter \(did you mean `tau_c`\?\)"),
    ({"search__iterations": {"type": "int", "low": 1, "high": 2}}, r"set by `suite.iterations`"),
    ({"suite__draws": 0}, r"`suite.draws`: must be an integer >= 1, got 0"),
    ({"suite__draws": "3"}, r"`suite.draws`: must be an integer"),
    ({"suite__seed": -1}, r"`suite.seed`"),
    ({"suite__envs": ["ES20M5", "ES2OM5"]}, r"`suite.envs`: unknown environment 'ES2OM5'"),
    ({"search__tau_c__low": 4.0},
     r"`search.tau_c`: `low < high` must hold, but got \(low=4.0, high=4.0\)"),
    ({"search__tau_c__low": "a"}, r"`search.tau_c.low`: must be a finite number"),
    ({"search__tau_c__high": float("nan")}, r"`search.tau_c.high`: must be a finite number"),
    ({"search__lambda_h__low": 0.0}, r"`search.lambda_h.low`: a log range needs low > 0"),
    ({"search__tau_c__type": "real"}, r"`search.tau_c.type`: must be float, int or categorical"),
    ({"search__attentional_limit__type": "float"}, r"integer parameter"),
    ({"search__tau_c__type": "int"}, r"real parameter"),
    ({"search__attentional_limit__low": 1.5}, r"must be an integer for an int parameter"),
    ({"search__tau_c__log": "yes"}, r"`search.tau_c.log`: must be true or false"),
    ({"search__tau_c__step": -0.1}, r"`search.tau_c.step`: must be > 0"),
    ({"search__tau_c__choices": [1, 2]}, r"applies only to categorical"),
    ({"search__attentional_limit__step": 0.5},
     r"`search.attentional_limit.step`: must be an integer"),
    ({"search__tau_c": {"type": "categorical", "choices": [3.0, "high"]}},
     r"`search.tau_c.choices`: `tau_c` takes numbers, got 'high'"),
    ({"search__attentional_limit": {"type": "categorical", "choices": [1, 2.5]}},
     r"`search.attentional_limit.choices`: `attentional_limit` takes integers, got 2.5"),
    ({"search__tau_r__above": "tau_x"}, r"`search.tau_r.above`: unknown parameter 'tau_x'"),
    ({"search__tau_r__low": 0.0}, r"a gap above `tau_c` needs low > 0"),
    ({"search__tau_c__max": 3.0}, r"`search.tau_c.max`: applies only with `above`"),
    ({"objectives": [{"metric": "MHH", "direction": "maximize"}]},
     r"`objectives\[0\].metric`: unknown metric 'MHH' \(did you mean `MH`\?\)"),
    ({"objectives": [{"metric": "MH", "direction": "up"}]}, r"`objectives\[0\].direction`"),
    ({"objectives": []}, r"`objectives`: must be a non-empty list"),
    ({"constraints": {"death": 0}},
     r"`constraints.death`: unknown metric \(did you mean `deaths`\?\)"),
    ({"constraints": {"deaths": "none"}}, r"`constraints.deaths`: must be a finite number"),
    ({"sampler__name": "tpee"},
     r"`sampler.name`: unknown sampler 'tpee' \(did you mean `tpe`\?\)"),
    ({"baselines": ["paper-finale"]},
     r"`baselines\[0\]`: unknown preset .*did you mean `paper-final`"),
    ({"fixed": {"base": "paper-final", "fatigeu": 0.1}},
     r"`fixed`: unknown parameter `fatigeu` \(did you mean `fatigue`\?\)"),
    ({"fixed": {"base": "paper-final", "iterations": 10}},
     r"`fixed.iterations`: is 10 but `suite.iterations` is 40"),
    ({"fixed": {"base": "paper-final", "tau_d": 3.0}}, r"at the low end .*tau_d < tau_c"),
    ({"selection": {"rule": "knee-point"}}, r"`selection.rule`: unknown rule"),
    ({"name": ""}, r"`name`: must be a non-empty string"),
    ({"name": _DELETE}, r"`name`: is required"),
])
def test_rules(changes, message):
    with pytest.raises(ConfigError, match=message) as info:
        parse(**changes)
    text = str(info.value)
    assert text.startswith("s.yaml: ") and "\n" not in text


def test_searched_relation_must_come_first():
    data = copy.deepcopy(TINY)
    data["search"] = {"tau_r": data["search"]["tau_r"], "tau_c": data["search"]["tau_c"]}
    with pytest.raises(ConfigError, match=r"`tau_c` is searched: declare it before `tau_r`"):
        parse_study(data, source="s.yaml")


def test_file_errors(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: not valid YAML"):
        load_study(str(bad))
    with pytest.raises(ConfigError, match=r"unknown study 'finl' \(did you mean `final`\?\)"):
        load_study("finl")
    with pytest.raises(ConfigError, match=r"no such study file"):
        load_study(str(tmp_path / "missing.yaml"))


def test_every_suggestion_satisfies_the_model():
    """Random points of the final space, gaps and the β_l cap included, all give valid Params."""
    spec = load_study("final")
    rng = np.random.default_rng(0)
    for _ in range(500):
        values = {}
        for p in spec.search:
            if p.type == "int":
                values[p.optuna_name] = int(rng.integers(p.low, p.high + 1))
            elif p.log:
                values[p.optuna_name] = float(np.exp(rng.uniform(np.log(p.low), np.log(p.high))))
            else:
                values[p.optuna_name] = float(rng.uniform(p.low, p.high))
        params = spec.params_from(values)
        assert params.tau_d < params.tau_c < params.tau_r
        assert params.beta_s < params.beta_l <= 4.99


def test_gap_round_trip():
    spec = load_study("final")
    preset = Params.preset("paper-final").replace(iterations=spec.suite.iterations)
    values = spec.optuna_values(preset)
    assert values["tau_r_gap"] == pytest.approx(1.0) and values["beta_l_gap"] == pytest.approx(2.5)
    assert spec.params_from(values) == preset


def test_fingerprint_covers_meaning_only():
    base = parse()
    assert parse(description="other words").fingerprint == base.fingerprint
    assert parse(sampler={"name": "nsga2", "seed": 1}).fingerprint == base.fingerprint
    assert parse(suite__draws=3).fingerprint != base.fingerprint
    assert parse(search__tau_c__high=3.9).fingerprint != base.fingerprint
    one = parse(objectives=[{"metric": "MH", "direction": "maximize"}])
    assert one.fingerprint != base.fingerprint
    assert parse(constraints={"deaths": 1}).fingerprint != base.fingerprint


def test_docs_cover_every_key():
    text = DOCS.read_text()
    documented = set(re.findall(r"`([a-z_\[\]\.]+)`", text))
    for section, keys in KEYS.items():
        for key in keys:
            full = key if not section else f"{section.replace('.*', '.NAME')}.{key}"
            assert key in documented or full in documented, f"{full} is not documented in {DOCS}"
    for section in ("suite", "sampler", "selection", "confirm"):
        for key in KEYS[section]:
            assert f"`{section}.{key}`" in text, f"`{section}.{key}` missing from {DOCS.name}"
    for key in KEYS["search.*"]:
        assert f"| `{key}` |" in text, f"search entry key `{key}` missing from {DOCS.name}"
    for key in KEYS[""]:
        assert f"| `{key}` |" in text, f"top-level key `{key}` missing from {DOCS.name}"


@pytest.mark.parametrize("name", ["final", "smoke", "initial", "paper-final"])
def test_to_dict_round_trips(name):
    spec = load_study(name)
    again = parse_study(spec.to_dict(), source="again")
    assert again.to_dict() == spec.to_dict() and again.fingerprint == spec.fingerprint
