"""The uniform draws of many PCG64 generators at once: :func:`pcg64_uniforms`.

A run's network draws ``rng.random(n)`` from three generators, ``PCG64`` seeded by the words
of :func:`~dualrate.simulate.batch.seeding.spawn_states`. Building 3 numpy generators per run
and drawing from each costs more than the rest of a run's realisation. This compiled kernel
runs numpy's PCG64 (``pcg64.h`` of numpy's ``random`` library: the 128-bit linear
congruential step and the XSL-RR output) for every run's words, and turns each 64-bit output
into a double as ``Generator.random`` does (its top 53 bits times ``2**-53``). The numbers are
numpy's, bit for bit (``tests/test_batch_pcg.py`` checks them against ``Generator.random``).

Examples
--------
>>> import numpy as np
>>> from dualrate.simulate.batch.seeding import spawn_states
>>> words = spawn_states([7, 8], 2)
>>> u = pcg64_uniforms(words, 4)
>>> one = np.random.default_rng(np.random.SeedSequence(8, spawn_key=(2,)))
>>> bool((u[1] == one.random(4)).all())
True
"""

from __future__ import annotations

import numpy as np
from numba import njit

from dualrate.plant import FloatArray
from dualrate.simulate.batch.seeding import U64Array

_MULT_HI = np.uint64(2549297995355413924)
_MULT_LO = np.uint64(4865540595714422341)
"""numpy's ``PCG_DEFAULT_MULTIPLIER_128``, high and low words."""
_M32 = np.uint64(0xFFFFFFFF)
_ONE = np.uint64(1)
_S32, _S11, _S58, _S63, _S64 = (np.uint64(n) for n in (32, 11, 58, 63, 64))
_TO_DOUBLE = 1.0 / 9007199254740992.0
"""``2**-53``: numpy's ``next_double``."""


@njit(cache=True, nogil=True, inline="always")
def _mulhi(a: np.uint64, b: np.uint64) -> np.uint64:
    """The high 64 bits of the 128-bit product ``a b``."""
    a0, a1 = a & _M32, a >> _S32
    b0, b1 = b & _M32, b >> _S32
    p00, p01, p10, p11 = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    mid = (p00 >> _S32) + (p01 & _M32) + (p10 & _M32)
    return p11 + (p01 >> _S32) + (p10 >> _S32) + (mid >> _S32)


@njit(cache=True, nogil=True, inline="always")
def _step(
    hi: np.uint64, lo: np.uint64, inc_hi: np.uint64, inc_lo: np.uint64
) -> tuple[np.uint64, np.uint64]:
    """``state * MULT + inc`` modulo ``2**128`` (``pcg_setseq_128_step_r``)."""
    new_hi = _mulhi(lo, _MULT_LO) + lo * _MULT_HI + hi * _MULT_LO
    new_lo = lo * _MULT_LO
    s_lo = new_lo + inc_lo
    carry = _ONE if s_lo < new_lo else np.uint64(0)
    return new_hi + inc_hi + carry, s_lo


@njit(cache=True, nogil=True, boundscheck=False)
def _uniforms(words: U64Array, out: FloatArray) -> None:
    R, n = out.shape
    for r in range(R):
        # pcg64_set_seed: seed = words[0:2], inc = words[2:4], high word first;
        # pcg_setseq_128_srandom_r: inc = initseq << 1 | 1, state = 0, step, += seed, step
        s_hi, s_lo = words[r, 0], words[r, 1]
        q_hi, q_lo = words[r, 2], words[r, 3]
        inc_hi = (q_hi << _ONE) | (q_lo >> _S63)
        inc_lo = (q_lo << _ONE) | _ONE
        hi, lo = _step(np.uint64(0), np.uint64(0), inc_hi, inc_lo)
        lo2 = lo + s_lo
        hi = hi + s_hi + (_ONE if lo2 < lo else np.uint64(0))
        hi, lo = _step(hi, lo2, inc_hi, inc_lo)
        for i in range(n):
            # pcg_setseq_128_xsl_rr_64_random_r: step, then rotr64(hi ^ lo, hi >> 58)
            hi, lo = _step(hi, lo, inc_hi, inc_lo)
            v = hi ^ lo
            rot = hi >> _S58
            v = (v >> rot) | (v << ((_S64 - rot) & np.uint64(63)))
            out[r, i] = np.float64(v >> _S11) * _TO_DOUBLE


def pcg64_uniforms(words: U64Array, n: int) -> FloatArray:
    """``np.random.Generator(PCG64(w)).random(n)`` for every row ``w`` of ``words``
    (``(R, 4)`` uint64, the words ``PCG64`` takes from its seed sequence): ``(R, n)``."""
    w = np.ascontiguousarray(words, dtype=np.uint64)
    if w.ndim != 2 or w.shape[1] != 4:
        raise ValueError("words: need (runs, 4) words")
    out = np.empty((w.shape[0], int(n)))
    _uniforms(w, out)
    return out
