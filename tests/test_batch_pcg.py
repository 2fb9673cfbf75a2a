"""The batch PCG64 draws against numpy's generators (exact), and the realisations made of them."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dualrate.network.delay import ShiftedExponential, ShiftedGamma, Uniform
from dualrate.network.delay.base import DelayLaw
from dualrate.network.delay.scaled import Scaled
from dualrate.network.loss import Bernoulli, GilbertElliott
from dualrate.network.model import NetworkModel
from dualrate.simulate.batch import realise_batch
from dualrate.simulate.batch.pcg import pcg64_uniforms
from dualrate.simulate.batch.seeding import spawn_states

WORDS = st.lists(
    st.lists(st.integers(0, 2**64 - 1), min_size=4, max_size=4), min_size=1, max_size=6
)


@settings(max_examples=60, deadline=None)
@given(words=WORDS, n=st.integers(0, 40))
def test_uniforms_are_numpys_for_any_words(words: list[list[int]], n: int) -> None:
    """Any 128-bit seed and increment, the carries and the rotations of 0 included."""

    class Words(np.random.bit_generator.ISeedSequence):
        def __init__(self, w: list[int]) -> None:
            self.w = np.array(w, dtype=np.uint64)

        def generate_state(self, n_words: int, dtype: object = np.uint32) -> np.ndarray:
            return self.w

    w = np.array(words, dtype=np.uint64)
    got = pcg64_uniforms(w, n)
    for row, ws in zip(got, words, strict=True):
        ref = np.random.Generator(np.random.PCG64(Words(ws)))  # type: ignore[arg-type]
        np.testing.assert_array_equal(row, ref.random(n))


@settings(max_examples=30, deadline=None)
@given(seeds=st.lists(st.integers(0, 2**32 - 1), min_size=1, max_size=8), j=st.integers(0, 3))
def test_uniforms_of_spawned_seeds_are_numpys(seeds: list[int], j: int) -> None:
    got = pcg64_uniforms(spawn_states(seeds, j), 25)
    for row, s in zip(got, seeds, strict=True):
        ref = np.random.default_rng(np.random.SeedSequence(s, spawn_key=(j,)))
        np.testing.assert_array_equal(row, ref.random(25))


def test_uniforms_refuse_words_of_another_shape() -> None:
    with pytest.raises(ValueError, match="words"):
        pcg64_uniforms(np.zeros((3, 2), dtype=np.uint64), 4)


LAWS: list[DelayLaw] = [
    ShiftedExponential(eta=0.04, phi=0.01, max=0.08),
    ShiftedExponential(eta=0.0, phi=0.03),
    ShiftedGamma(eta=0.02, shape=2.0, scale=0.01, max=0.1),
    Scaled(ShiftedExponential(eta=0.04, phi=0.01, max=0.08), 0.5),
]


@pytest.mark.parametrize("law", LAWS, ids=lambda law: law.name)
def test_a_law_that_draws_uniform_samples_its_uniforms(law: DelayLaw) -> None:
    """``sample(rng, n)`` is ``from_uniform(rng.random(n))``, and ``from_uniform`` of a
    matrix is the rows' one by one."""
    assert law.draws_uniform
    a, b = np.random.default_rng(4), np.random.default_rng(4)
    np.testing.assert_array_equal(law.sample(a, 30), law.from_uniform(b.random(30)))
    u = np.random.default_rng(5).random((3, 30))
    rows = np.array([law.from_uniform(r) for r in u])
    np.testing.assert_array_equal(law.from_uniform(u), rows)


def test_a_law_that_does_not_draw_uniform_says_so() -> None:
    law = Uniform(low=0.01, high=0.05)
    assert not law.draws_uniform
    with pytest.raises(NotImplementedError):
        law.from_uniform(np.zeros(3))


NETWORKS = {
    "bernoulli, shifted exponential": NetworkModel(
        Bernoulli(0.3, max_consecutive=2),
        Bernoulli(0.2),
        ShiftedExponential(eta=0.04, phi=0.01, max=0.12),
    ),
    "gilbert-elliott lr, uniform delay": NetworkModel(
        GilbertElliott(p=0.1, r=0.5, h=0.1), Bernoulli(0.25), Uniform(low=0.01, high=0.09)
    ),
    "bernoulli lr, gilbert-elliott rl, scaled": NetworkModel(
        Bernoulli(0.1), GilbertElliott(p=0.2, r=0.3), Scaled(ShiftedExponential(0.04, 0.01), 0.5)
    ),
}


@pytest.mark.parametrize("name", list(NETWORKS))
@pytest.mark.parametrize("seeds", [[0, 1, 2, 3], [2**32 - 1, 7], [2**32 + 5, 11]])
def test_realise_batch_is_network_realise_whatever_the_models(name: str, seeds: list[int]) -> None:
    """Each stream drawn at once (Bernoulli, a uniform-drawing law) or by numpy's generator
    (Gilbert-Elliott, the uniform law, a seed beyond one word): every run is the scalar's."""
    net, t = NETWORKS[name], 0.001
    real = realise_batch(net, 60, seeds, t)
    for i, seed in enumerate(seeds):
        one = net.realise(60, seed, t)
        np.testing.assert_array_equal(real.lr_lost[i], one.lr_lost)
        np.testing.assert_array_equal(real.rl_lost[i], one.rl_lost)
        np.testing.assert_array_equal(real.tau[i], one.tau)
