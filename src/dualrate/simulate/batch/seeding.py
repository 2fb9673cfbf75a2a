"""The seed sequences of many runs at once: :func:`spawned_rngs`.

A run's network is drawn from the children ``SeedSequence(seed).spawn(3)``, which are
``SeedSequence(seed, spawn_key=(j,))``. Building one costs more than drawing a period's
losses; :func:`spawn_states` mirrors :class:`numpy.random.SeedSequence` (its entropy mixing
and ``generate_state``, numpy's ``bit_generator.pyx``) on an array of seeds, and the
generators are made from its words, the ones ``PCG64(SeedSequence(...))`` takes.

Examples
--------
>>> import numpy as np
>>> rng = spawned_rngs([7, 8], 2)[1]
>>> one = np.random.default_rng(np.random.SeedSequence(8, spawn_key=(2,)))
>>> bool((rng.random(4) == one.random(4)).all())
True
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.random.bit_generator import ISeedSequence

U32Array = npt.NDArray[np.uint32]
U64Array = npt.NDArray[np.uint64]

_MASK = 0xFFFFFFFF
_INIT_A, _MULT_A = 0x43B0D7E5, 0x931E8875
_INIT_B, _MULT_B = 0x8B51F9DD, 0x58F38DED
_MIX_L, _MIX_R = 0xCA01F9DD, 0x4973F715
_XSHIFT = np.uint32(16)
_POOL = 4
"""numpy's constants: ``DEFAULT_POOL_SIZE`` and the hash and mix multipliers."""


def spawn_states(seeds: Sequence[int], j: int) -> U64Array:
    """``SeedSequence(seed, spawn_key=(j,)).generate_state(4, np.uint64)`` for every seed,
    ``(R, 4)``; seeds in ``[0, 2**32)`` (one entropy word) and ``0 <= j < 2**32``."""
    s = np.asarray(seeds, dtype=np.int64)
    if s.size and (s.min() < 0 or s.max() > _MASK) or not 0 <= j <= _MASK:
        raise ValueError("seeds: each must be in [0, 2**32)")
    R = s.shape[0]
    h = _INIT_A

    def hashmix(v: U32Array) -> U32Array:
        nonlocal h
        v = v ^ np.uint32(h)
        h = (h * _MULT_A) & _MASK
        v = v * np.uint32(h)
        return v ^ (v >> _XSHIFT)

    def mix(x: U32Array, y: U32Array) -> U32Array:
        r = np.uint32(_MIX_L) * x - np.uint32(_MIX_R) * y
        return r ^ (r >> _XSHIFT)

    zero = np.zeros(R, dtype=np.uint32)
    # get_assembled_entropy: the seed's word, zeros to the pool size, the spawn key
    entropy = [s.astype(np.uint32), zero, zero, zero, np.full(R, j, dtype=np.uint32)]
    pool = [hashmix(entropy[i]) for i in range(_POOL)]  # mix_entropy
    for i_src in range(_POOL):
        for i_dst in range(_POOL):
            if i_src != i_dst:
                pool[i_dst] = mix(pool[i_dst], hashmix(pool[i_src]))
    for word in entropy[_POOL:]:
        for i_dst in range(_POOL):
            pool[i_dst] = mix(pool[i_dst], hashmix(word))
    hb = _INIT_B
    out = np.empty((R, 8), dtype=np.uint32)
    for i in range(8):  # generate_state(4, np.uint64): 8 words, little-endian pairs
        v = pool[i % _POOL] ^ np.uint32(hb)
        hb = (hb * _MULT_B) & _MASK
        v = v * np.uint32(hb)
        out[:, i] = v ^ (v >> _XSHIFT)
    return out.astype("<u4").view("<u8").astype(np.uint64)


class _Words(ISeedSequence):
    """A seed sequence whose state is already made: ``PCG64`` asks it for 4 words."""

    def __init__(self, words: U64Array) -> None:
        self.words = words

    def generate_state(
        self, n_words: int, dtype: Any = np.uint32
    ) -> npt.NDArray[np.uint32 | np.uint64]:
        if n_words != 4 or np.dtype(dtype) != np.uint64:
            raise ValueError("n_words: these words seed a PCG64 only")
        return self.words


def spawned_rngs(seeds: Sequence[int], j: int) -> list[np.random.Generator]:
    """``np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(j,)))`` for every
    seed; the same generators, made from :func:`spawn_states` where the seeds allow."""
    try:
        words = spawn_states(seeds, j)
    except ValueError:
        return [
            np.random.default_rng(np.random.SeedSequence(int(s), spawn_key=(j,))) for s in seeds
        ]
    # numpy's stub names SeedSequence; BitGenerator takes any ISeedSequence.
    return [np.random.Generator(np.random.PCG64(_Words(w))) for w in words]  # type: ignore[arg-type]
