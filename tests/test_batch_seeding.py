"""The batch seed sequences against numpy's SeedSequence (exact: the same words and draws)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dualrate.simulate.batch.seeding import spawn_states, spawned_rngs

SEEDS = st.lists(st.integers(0, 2**32 - 1), min_size=1, max_size=20)


@settings(max_examples=50, deadline=None)
@given(seeds=SEEDS, j=st.integers(0, 5))
def test_spawn_states_are_numpys_words(seeds: list[int], j: int) -> None:
    want = [np.random.SeedSequence(s, spawn_key=(j,)).generate_state(4, np.uint64) for s in seeds]
    np.testing.assert_array_equal(spawn_states(seeds, j), np.array(want))


@pytest.mark.parametrize("seeds", [[0, 2**32 - 1], [2**32, 5], [2**40 + 3]])
def test_spawned_rngs_draw_as_numpys(seeds: list[int]) -> None:
    want = [np.random.default_rng(np.random.SeedSequence(s, spawn_key=(1,))) for s in seeds]
    for got, ref in zip(spawned_rngs(seeds, 1), want, strict=True):
        np.testing.assert_array_equal(got.random(8), ref.random(8))


def test_spawn_states_refuse_a_seed_of_two_words() -> None:
    with pytest.raises(ValueError, match="seeds"):
        spawn_states([2**32], 0)
