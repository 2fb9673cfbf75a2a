"""Gilbert-Elliott and the streaming loss forms used by the relay."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from dualrate.network.loss import Bernoulli, GilbertElliott, cap_runs

N = 200_000


def runs(lost: np.ndarray) -> np.ndarray:
    """Lengths of the runs of consecutive True."""
    padded = np.concatenate([[False], lost, [False]]).astype(int)
    d = np.diff(padded)
    return np.flatnonzero(d == -1) - np.flatnonzero(d == 1)


GE_CASES = [
    GilbertElliott(p=0.1, r=0.4),  # simple Gilbert: loss rate 0.2, bursts 2.5
    GilbertElliott(p=0.05, r=0.3, h=0.2, k=0.99),
    GilbertElliott(p=0.2, r=0.5, h=0.5, k=0.9),
]


@pytest.mark.parametrize("ge", GE_CASES)
def test_ge_long_run_loss_rate_matches_closed_form(ge: GilbertElliott) -> None:
    lost = ge.sample(np.random.default_rng(11), N)
    # 200 000 correlated draws: the standard error is below 0.003 for these channels
    assert_allclose(lost.mean(), ge.loss_rate, atol=0.01)


@pytest.mark.parametrize("ge", GE_CASES)
def test_ge_mean_burst_matches_closed_form(ge: GilbertElliott) -> None:
    lost = ge.sample(np.random.default_rng(12), N)
    assert_allclose(runs(lost).mean(), ge.mean_burst, rtol=0.05)


def test_ge_closed_forms_of_simple_gilbert() -> None:
    ge = GilbertElliott(p=0.1, r=0.25)
    assert_allclose(ge.loss_rate, 0.1 / 0.35, rtol=1e-12)
    assert_allclose(ge.mean_burst, 1 / 0.25, rtol=1e-12)


@pytest.mark.parametrize("cap", [0, 1, 3])
def test_ge_cap_holds(cap: int) -> None:
    ge = GilbertElliott(p=0.3, r=0.05, max_consecutive=cap)  # long bursts of ~20
    lost = ge.sample(np.random.default_rng(3), 20_000)
    r = runs(lost)
    assert (r.max() if len(r) else 0) == cap


def test_ge_cap_changes_only_what_it_must() -> None:
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    free = GilbertElliott(p=0.3, r=0.1).sample(rng_a, 5000)
    capped = GilbertElliott(p=0.3, r=0.1, max_consecutive=3).sample(rng_b, 5000)
    np.testing.assert_array_equal(capped, cap_runs(free, 3))


@pytest.mark.parametrize(
    "model", [Bernoulli(0.3, 3), Bernoulli(0.5, None), GilbertElliott(0.1, 0.3, 0.2, 0.95, 3)]
)
def test_stream_reproduces_sample(model: Bernoulli | GilbertElliott) -> None:
    expected = model.sample(np.random.default_rng(7), 3000)
    s, rng = model.stream(), np.random.default_rng(7)
    got = np.array([s.lost(rng) for _ in range(3000)])
    np.testing.assert_array_equal(got, expected)


def test_bernoulli_stream_matches_network_realisation() -> None:
    """The relay's lr stream for seed s is the simulator's lr_lost for seed s."""
    from dualrate.scenarios import load_scenario

    sc = load_scenario("paper")
    real = sc.realise(4, n_periods=500)
    s_lr = np.random.SeedSequence(4).spawn(3)[0]
    s, rng = sc.network.lr.stream(), np.random.default_rng(s_lr)
    np.testing.assert_array_equal([s.lost(rng) for _ in range(500)], real.lr_lost)


@pytest.mark.parametrize(
    "kw",
    [dict(p=-0.1, r=0.5), dict(p=0.1, r=1.5), dict(p=0, r=0), dict(p=0.1, r=0.1, h=0, k=0)],
)
def test_ge_rejects_bad_parameters(kw: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        GilbertElliott(**kw)


@settings(max_examples=40, deadline=None)
@given(
    p=st.floats(0.0, 1.0),
    r=st.floats(0.01, 1.0),
    h=st.floats(0.0, 1.0),
    k=st.floats(0.0, 1.0),
    cap=st.one_of(st.none(), st.integers(0, 5)),
    seed=st.integers(0, 2**32 - 1),
)
def test_ge_stream_equals_sample_and_cap_holds(
    p: float, r: float, h: float, k: float, cap: int | None, seed: int
) -> None:
    if h == 0 and k == 0:
        return  # rejected by the model (tested above)
    ge = GilbertElliott(p, r, h, k, cap)
    lost = ge.sample(np.random.default_rng(seed), 300)
    s, rng = ge.stream(), np.random.default_rng(seed)
    np.testing.assert_array_equal([s.lost(rng) for _ in range(300)], lost)
    if cap is not None:
        assert (runs(lost).max() if lost.any() else 0) <= cap


def test_a_loss_model_without_a_stream_is_rejected_by_the_impairment() -> None:
    from dualrate.network.loss.base import LossModel
    from dualrate.runtime.impairment import Impairment

    class Batch(LossModel):
        def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
            return np.zeros(n, dtype=bool)

    with pytest.raises(ValueError, match="no per-packet form"):
        Impairment(loss=Batch())
