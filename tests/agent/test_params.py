"""Parameters (docs/model.md §6): the presets, validation, YAML, replace, immutability."""

from __future__ import annotations

import dataclasses
import math

import pytest

from agent import Params

# docs/model.md §6, column by column.
TABLE = {
    "initial": dict(iterations=100, h0=5, fatigue=0.1, tau_d=2, tau_c=3, tau_r=4,
                    attentional_limit=2, stm_capacity=3, beta_s=2, ltm_capacity=2, beta_l=4,
                    lambda_l=0.05, lambda_m=0.1, lambda_h=0.2, eta=0.05),
    "paper-final": dict(iterations=500, h0=5, fatigue=0.05, tau_d=2, tau_c=3.5, tau_r=4.5,
                        attentional_limit=2, stm_capacity=5, beta_s=1.5, ltm_capacity=6, beta_l=4,
                        lambda_l=0.05, lambda_m=0.15, lambda_h=0.2, eta=0.05),
}
TABLE["paper-final-literal"] = {**TABLE["paper-final"], "lambda_m": 1.5, "lambda_h": 2.0}


@pytest.mark.parametrize("name", list(TABLE))
def test_preset_matches_the_table(name):
    assert Params.preset(name).to_dict() == TABLE[name]


def test_presets_are_listed_and_the_default_is_initial():
    assert Params.PRESETS == tuple(TABLE)
    assert Params() == Params.preset("initial")


def test_unknown_preset_is_refused_with_a_suggestion():
    with pytest.raises(ValueError, match="did you mean `paper-final`"):
        Params.preset("paper_final")


def test_float_fields_are_stored_as_floats():
    p = Params(h0=5, tau_c=3)
    assert type(p.h0) is float and type(p.tau_c) is float
    assert type(p.iterations) is int


# (changes, field the message must name, value it must show)
INVALID = {
    "capacity-not-integer": ({"stm_capacity": 2.5}, "stm_capacity", "2.5"),
    "iterations-string": ({"iterations": "100"}, "iterations", "'100'"),
    "iterations-bool": ({"iterations": True}, "iterations", "True"),
    "limit-bool": ({"attentional_limit": False}, "attentional_limit", "False"),
    "float-field-bool": ({"h0": True}, "h0", "True"),
    "float-field-string": ({"beta_s": "2"}, "beta_s", "'2'"),
    "nan": ({"fatigue": math.nan}, "fatigue", "nan"),
    "inf": ({"lambda_h": math.inf}, "lambda_h", "inf"),
    "minus-inf": ({"tau_d": -math.inf}, "tau_d", "-inf"),
    "stm-capacity-0": ({"stm_capacity": 0}, "stm_capacity", "stm_capacity=0"),
    "ltm-capacity-0": ({"ltm_capacity": 0}, "ltm_capacity", "ltm_capacity=0"),
    "limit-0": ({"attentional_limit": 0}, "attentional_limit", "attentional_limit=0"),
    "iterations-0": ({"iterations": 0}, "iterations", "iterations=0"),
    "tau_d-equals-tau_c": ({"tau_d": 3.0}, "tau_c", "tau_d=3.0"),
    "tau_d-above-tau_c": ({"tau_d": 3.5}, "tau_c", "tau_d=3.5"),
    "tau_c-equals-tau_r": ({"tau_c": 4.0}, "tau_r", "tau_c=4.0"),
    "tau_c-above-tau_r": ({"tau_c": 4.5}, "tau_r", "tau_c=4.5"),
    "tau_r-above-10": ({"tau_r": 10.5}, "tau_r", "tau_r=10.5"),
    "negative-tau_d": ({"tau_d": -0.5}, "tau_d", "tau_d=-0.5"),
    "h0-above-10": ({"h0": 11.0}, "h0", "h0=11.0"),
    "h0-negative": ({"h0": -1.0}, "h0", "h0=-1.0"),
    "beta_s-equals-beta_l": ({"beta_s": 4.0}, "beta_l", "beta_s=4.0"),
    "beta_s-above-beta_l": ({"beta_s": 4.5}, "beta_l", "beta_s=4.5"),
    "negative-beta_s": ({"beta_s": -0.1}, "beta_s", "beta_s=-0.1"),
    "negative-lambda_l": ({"lambda_l": -0.01}, "lambda_l", "lambda_l=-0.01"),
    "negative-lambda_m": ({"lambda_m": -0.01}, "lambda_m", "lambda_m=-0.01"),
    "negative-lambda_h": ({"lambda_h": -0.01}, "lambda_h", "lambda_h=-0.01"),
    "negative-eta": ({"eta": -0.05}, "eta", "eta=-0.05"),
    "negative-fatigue": ({"fatigue": -0.1}, "fatigue", "fatigue=-0.1"),
}


@pytest.mark.parametrize(("changes", "field", "shown"), list(INVALID.values()), ids=list(INVALID))
def test_invalid_value_is_refused_naming_field_and_value(changes, field, shown):
    for build in (lambda: Params(**changes), lambda: Params.preset("initial").replace(**changes)):
        with pytest.raises(ValueError) as info:
            build()
        message = str(info.value)
        assert f"`{field}`" in message
        assert shown in message


@pytest.mark.parametrize("changes", [{"tau_c": 3.0 + 1e-12}, {"beta_s": 3.999}, {"fatigue": 0.0},
                                     {"lambda_l": 0.0}, {"h0": 10.0}, {"tau_r": 10.0}],
                         ids=["tau_c-just-above-tau_d", "beta_s-just-below-beta_l", "no-fatigue",
                              "zero-rate", "h0-at-10", "tau_r-at-10"])
def test_values_on_the_edge_of_the_rules_are_accepted(changes):
    p = Params.preset("initial").replace(**changes)
    assert all(getattr(p, k) == v for k, v in changes.items())


@pytest.mark.parametrize("name", list(TABLE))
def test_yaml_round_trip(name, tmp_path):
    p = Params.preset(name).replace(stm_capacity=7, beta_s=1.25)
    path = tmp_path / "params.yaml"
    path.write_text(p.to_yaml())
    assert Params.from_yaml(path) == p


def test_yaml_base_preset_with_overrides(tmp_path):
    path = tmp_path / "params.yaml"
    path.write_text("base: paper-final\nstm_capacity: 7\nlambda_h: 0.3\n"
                    "provenance: {study: x, trial: 3}\n")
    expected = Params.preset("paper-final").replace(stm_capacity=7, lambda_h=0.3)
    assert Params.from_yaml(path) == expected


@pytest.mark.parametrize(("text", "match"), [
    ("base: paper-final\nstm_capcity: 7\n",
     r"unknown parameter `stm_capcity`.*did you mean `stm_capacity`"),
    ("h0: 5\nfatigue: 0.1\n", r"missing parameter\(s\) iterations, tau_d"),
    ("base: paper-final\nstm_capacity: 0\n", r"`stm_capacity`.*stm_capacity=0"),
    ("base: paper-finl\n", r"did you mean `paper-final`"),
    ("base: 3\n", r"`base` must be a preset name"),
    ("- 1\n- 2\n", r"expected a mapping"),
    ("h0: [1,\n", r"not valid YAML"),
], ids=["unknown-key", "missing-keys", "invalid-value", "unknown-base", "base-not-a-name",
        "not-a-mapping", "broken-yaml"])
def test_bad_yaml_is_refused_naming_the_file(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match) as info:
        Params.from_yaml(path)
    assert str(info.value).startswith(str(path))


def test_missing_yaml_file_is_refused(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        Params.from_yaml(tmp_path / "absent.yaml")


def test_replace_changes_only_the_named_fields():
    p = Params.preset("initial")
    q = p.replace(eta=0.1, attentional_limit=3)
    assert (q.eta, q.attentional_limit) == (0.1, 3)
    assert {k: v for k, v in q.to_dict().items() if k not in ("eta", "attentional_limit")} == \
        {k: v for k, v in p.to_dict().items() if k not in ("eta", "attentional_limit")}
    assert p.eta == 0.05  # the original is untouched


def test_replace_refuses_unknown_names_with_a_suggestion():
    with pytest.raises(ValueError, match="unknown parameter `lamda_h`.*did you mean `lambda_h`"):
        Params.preset("initial").replace(lamda_h=0.3)


def test_params_are_frozen():
    p = Params.preset("initial")
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.h0 = 6.0  # type: ignore[misc]
    assert p.h0 == 5.0


def test_params_are_hashable_and_compare_by_value():
    assert Params.preset("initial") == Params.preset("initial")
    presets = {Params.preset("initial"), Params.preset("initial"), Params.preset("paper-final")}
    assert len(presets) == 2
