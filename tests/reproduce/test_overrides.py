"""Typed override objects: checked field names, mapping behaviour, conversion from plain dicts."""

import dataclasses

import pytest

from admemo.errors import AdmemoError
from admemo.reproduce.overrides import RL, SFT, Eval, PerceptionCheck, coerce


def test_fields_are_checked_against_the_config():
    assert SFT(epochs=2.0, c1=1.0)["c1"] == 1.0
    with pytest.raises(AdmemoError, match=r"SFT overrides: \['epochz'\] are not fields of SFTConfig"):
        SFT(epochz=2.0)
    with pytest.raises(AdmemoError, match="RLConfig"):
        RL(epochs=1.0)  # an SFT field is not an RL field


def test_an_override_reads_as_the_dict_of_its_values():
    s = SFT(epochs=5.0, tiny={"hidden_size": 8})
    assert "tiny" in s and "c1" not in s and s.get("c1", 0.0) == 0.0 and len(s) == 2
    assert {**s, "init": "x"} == {"epochs": 5.0, "tiny": {"hidden_size": 8}, "init": "x"}
    assert s == {"epochs": 5.0, "tiny": {"hidden_size": 8}} and s != {"epochs": 5.0}
    assert str(s) == str({"epochs": 5.0, "tiny": {"hidden_size": 8}})  # the presets' --help text
    assert repr(s) == "SFT(epochs=5.0, tiny={'hidden_size': 8})"
    assert s.replace(epochs=1.0) == SFT(epochs=1.0, tiny={"hidden_size": 8}) and s["epochs"] == 5.0
    assert Eval(rollouts=2) != RL(k=2) and SFT() != RL()


def test_of_converts_plain_dicts_and_keeps_none():
    assert type(SFT.of({"epochs": 1.0})) is SFT and SFT.of(None) is None
    s = SFT(epochs=1.0)
    assert SFT.of(s) is s
    assert PerceptionCheck.of({"clips": 1, "max_new_tokens": 4}) == PerceptionCheck(1, 4)


def test_coerce_types_the_fields_of_a_frozen_dataclass():
    @dataclasses.dataclass(frozen=True)
    class P:
        sft: SFT
        horizons: tuple = ()

        def __post_init__(self):
            coerce(self, {"sft": SFT})

    p = P({"epochs": 1.0}, [2, 8])
    assert type(p.sft) is SFT and p.horizons == (2, 8)
    assert type(dataclasses.replace(p, sft={"c1": 1.0}).sft) is SFT
