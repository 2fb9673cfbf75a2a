"""Scenario variants (the one way to derive one) and writing a scenario back to TOML."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dualrate.network.delay import Constant, DelayLaw, ShiftedExponential, ShiftedGamma, Uniform
from dualrate.network.loss import Bernoulli, GilbertElliott
from dualrate.scenarios import (
    VARIANT_KEYS,
    builtin_names,
    load_scenario,
    read_document,
    write_scenario,
)
from dualrate.scenarios.loader import DELAY_LAWS
from dualrate.scenarios.toml_writer import dumps
from dualrate.scenarios.writer import delay_table

PAPER = load_scenario("paper")


def test_variant_changes_what_the_keys_say() -> None:
    v = PAPER.variant(p_lr=0.1, M=2, N=3, H=4, q=10.0, eta=0.03, dd_wait=0.05)
    assert v.network.lr == Bernoulli(0.1, 2)
    assert v.network.rl == Bernoulli(0.3, 2)  # M caps both links; p_lr only changes lr
    cfg = v.config
    assert (cfg.M, cfg.H, cfg.timing.N, cfg.dd_wait) == (2, 4, 3, 0.05)
    assert cfg.tau_mode == v.network.delay.mode == 0.03  # eta moves the mode
    assert v.mismatch == (10.0, 0.0)
    assert v.model is PAPER.model and v.reference is PAPER.reference


def test_variant_without_changes_is_the_scenario() -> None:
    assert PAPER.variant() == PAPER


def test_whole_models_replace_the_links_and_the_law() -> None:
    ge = GilbertElliott(0.1, 0.4)
    law = ShiftedGamma(0.04, 2.0, 0.005, 0.09)
    v = PAPER.variant(lr=ge, rl=ge, delay=law, M=6)
    assert v.network.lr is ge and v.network.rl is ge  # M does not cap a given model
    assert v.network.delay is law and v.config.tau_mode == law.mode


@pytest.mark.parametrize(
    ("changes", "key"),
    [
        ({"p": 1.5}, "p"),
        ({"p_rl": -0.1}, "p_rl"),
        ({"N": 0}, "N"),
        ({"M": -1}, "M"),
        ({"q": 100.0}, "q"),
        ({"r": -1.0}, "r"),
        ({"tau_max": 0.3}, "tau_max"),  # beyond NT = 0.2 s
        ({"phi": -0.01}, "phi"),
        ({"shape": 2.0}, "shape"),  # not a variant key
        ({"lr": GilbertElliott(0.1, 0.4), "p": 0.2}, "p_lr"),
        ({"dd_wait": 0.15, "N": 1}, "dd_wait"),  # beyond NT = 0.1 s
    ],
)
def test_bad_variants_name_the_key(changes: dict[str, Any], key: str) -> None:
    with pytest.raises(ValueError, match=f"^{key}: "):
        PAPER.variant(**changes)


def test_a_smaller_n_that_strands_the_scenarios_dd_wait_is_named() -> None:
    with pytest.raises(ValueError, match="^N: must be in"):
        PAPER.variant(dd_wait=0.15).variant(N=1)


def test_bernoulli_keys_need_bernoulli_links() -> None:
    ge = PAPER.variant(lr=GilbertElliott(0.1, 0.4))
    with pytest.raises(ValueError, match="^p: the scenario's lr loss model is not Bernoulli"):
        ge.variant(p=0.2)
    assert ge.variant(p_rl=0.2).network.rl == Bernoulli(0.2, 3)  # the other link may change
    # M recaps a Gilbert-Elliott link as it recaps a Bernoulli one
    assert ge.variant(M=4).network.lr == GilbertElliott(0.1, 0.4, max_consecutive=4)
    assert ge.variant(M=4).network.rl == Bernoulli(0.3, 4)


def test_every_variant_key_is_documented_and_accepted() -> None:
    values = {
        "p": 0.2,
        "p_lr": 0.2,
        "p_rl": 0.2,
        "M": 2,
        "H": 2,
        "N": 3,
        "q": 5.0,
        "r": 5.0,
        "eta": 0.03,
        "phi": 0.02,
        "tau_max": 0.09,
        "delay": ShiftedGamma(0.04, 2.0, 0.005, 0.09),
        "lr": Bernoulli(0.1, 1),
        "rl": Bernoulli(0.1, 1),
        "dd_wait": 0.05,
        "measures": "output",
        "quantum": 1e-5,
        "noise_std": 1e-4,
        "estimator": "difference",
        "process_noise": 0.1,
    }
    assert set(values) == set(VARIANT_KEYS)
    needs = {"measures": {"estimator": "kalman"}}  # output sensing needs an estimator
    for key, value in values.items():
        assert PAPER.variant(**{key: value}, **needs.get(key, {})) != PAPER, key


@pytest.mark.parametrize("name", builtin_names())
def test_a_written_variant_loads_back_as_itself(name: str, tmp_path: Path) -> None:
    sc = load_scenario(name)
    v = sc.variant(p=0.2, M=4, H=5, N=3, q=10.0, r=5.0, dd_wait=0.05, tau_max=0.09)
    v = dataclasses.replace(v, name=f"{name}-v", choices={**v.choices, "note": "a variant"})
    back = write_scenario(tmp_path / "v.toml", v, read_document(name)[0], "a header")
    assert (back.config, back.network, back.mismatch) == (v.config, v.network, v.mismatch)
    assert back.name == f"{name}-v" and back.choices["note"] == "a variant"
    doc = tomllib.loads(text := (tmp_path / "v.toml").read_text())
    assert text.startswith("# a header\n")
    assert "tau_mode" not in doc["controller"]  # the file follows the law's mode


def test_writing_against_another_base_is_refused(tmp_path: Path) -> None:
    other = dataclasses.replace(PAPER, reference=load_scenario("lissajous").reference)
    with pytest.raises(ValueError, match="^reference: "):
        write_scenario(tmp_path / "x.toml", other, read_document("paper")[0])


def test_a_scenario_file_holds_capped_bernoulli_losses_only(tmp_path: Path) -> None:
    ge = PAPER.variant(lr=GilbertElliott(0.1, 0.4))
    with pytest.raises(ValueError, match="^losses: "):
        write_scenario(tmp_path / "x.toml", ge, read_document("paper")[0])


@pytest.mark.parametrize("name", builtin_names())
def test_toml_writer_round_trips_the_builtin_scenarios(name: str) -> None:
    doc = read_document(name)[0]
    assert tomllib.loads(dumps(doc, "a header\nof two lines")) == doc


scalars = (
    st.text(max_size=30) | st.booleans() | st.integers(-(2**40), 2**40) | st.floats(allow_nan=False)
)


@given(
    st.dictionaries(
        st.text(min_size=1, max_size=10),
        scalars
        | st.lists(st.floats(allow_nan=False), max_size=4)
        | st.dictionaries(st.text(min_size=1, max_size=8), scalars, max_size=4),
        max_size=6,
    )
)
def test_toml_writer_round_trips_any_scenario_shaped_document(doc: dict) -> None:
    assert tomllib.loads(dumps(doc)) == doc


def test_the_loader_reads_every_field_of_every_delay_law() -> None:
    for name, (cls, keys) in DELAY_LAWS.items():
        assert cls.name == name
        assert list(keys) == [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "law",
    [
        ShiftedExponential(0.03, 0.02, 0.1),
        ShiftedGamma(0.04, 2.0, 0.005, 0.09),
        Uniform(0.04, 0.08),
        Constant(0.05),
    ],
)
def test_every_delay_law_is_written_and_read_back(law: DelayLaw, tmp_path: Path) -> None:
    back = write_scenario(tmp_path / "d.toml", PAPER.variant(delay=law), read_document("paper")[0])
    assert back.network.delay == law


def test_an_untruncated_law_has_no_max_in_its_table() -> None:
    assert delay_table(ShiftedExponential(0.03, 0.02)) == {
        "law": "shifted-exponential",
        "eta": 0.03,
        "phi": 0.02,
    }
