"""The batch engine's compiled kernel: a period's output samples and their metrics, fused.

:func:`period_outputs` computes, for every run ``r`` and sample ``l`` of a period, the
output ``y[l, r] = sum_i BT[l, i] XT[i, r]`` (plus, on the samples where the packets'
arrival instants differ, ``TabT[l, rows[r]] dP[r]``), and folds it at once into the run's
extremes and its accumulated error against nominal: no ``(samples, runs)`` matrix is made
unless it is asked for. It is the only place the engine forms its outputs, the nominal run
included (:meth:`~dualrate.simulate.batch.engine.BatchEngine.nominal`).

The arithmetic is plain IEEE double, in a fixed order and without fused multiply-adds
(numba's default, no ``fastmath``): the dot product in the order of ``i``, the error summed
over the period's samples in their order, then added to the run's total. It replaced
BLAS's ``dgemm`` (the outputs) and ``dgemv`` (the column sums), whose order is the one of
the kernel OpenBLAS picks for the processor at run time; the last digits of the figures
moved as much as they move, with the numpy code, from one OpenBLAS kernel to another
(``docs/batch-engine.md``). The state's own products (``BatchEngine._response``) are
still numpy's.

Examples
--------
>>> import numpy as np
>>> BT = np.array([[1.0, 0.0], [1.0, 1.0]])  # two samples, two columns
>>> XT = np.array([[1.0, 2.0], [0.5, -1.0]])  # two runs
>>> E, ymax, ymin = np.zeros(2), np.full(2, -np.inf), np.full(2, np.inf)
>>> Y = np.empty((2, 2))
>>> y_nom, TabT = np.zeros(2), np.zeros((2, 3))
>>> period_outputs(BT, XT, TabT, 0, 0, NO_ROWS, NO_VALUES, y_nom, E, ymax, ymin, Y)
>>> Y.tolist(), E.tolist(), ymax.tolist(), ymin.tolist()
([[1.0, 1.5], [2.0, 1.0]], [2.5, 3.0], [1.5, 2.0], [1.0, 1.0])
"""

from __future__ import annotations

import numpy as np
from numba import njit

from dualrate.plant import FloatArray
from dualrate.simulate.batch.arrays import IntArray

NO_ROWS: IntArray = np.zeros(0, dtype=np.int64)
"""``rows`` where a period has no window."""
NO_VALUES: FloatArray = np.zeros(0)
"""``dP`` where a period has no window."""
NO_OUTPUT: FloatArray = np.zeros((0, 0))
"""``Y`` where the samples are not kept."""


@njit(cache=True, nogil=True, inline="always")
def _fold(y: float, yn: float, hi: float, lo: float, t: float) -> tuple[float, float, float]:
    """One output sample ``y`` folded into a run's extremes and its error sum against
    nominal's ``yn``: a NaN output makes the extremes NaN for good, as ``np.maximum`` does."""
    hi = y if y > hi or y != y else hi  # a select, not a branch
    lo = y if y < lo or y != y else lo
    return hi, lo, t + abs(y - yn)


@njit(cache=True, nogil=True, boundscheck=False)
def period_outputs(
    BT: FloatArray,
    XT: FloatArray,
    TabT: FloatArray,
    n_lo: int,
    n_hi: int,
    rows: IntArray,
    dP: FloatArray,
    y_nom: FloatArray,
    E: FloatArray,
    ymax: FloatArray,
    ymin: FloatArray,
    Y: FloatArray,
) -> None:
    """One period of ``R`` runs: the outputs of its ``len(y_nom)`` first samples.

    Parameters
    ----------
    BT : (L N, K) array
        The period's output rows (:class:`~dualrate.simulate.batch.engine.PeriodResponse`).
    XT : (K, R) array
        The runs' state and input changes, one column per run.
    TabT : (L N, L N + 1) array
        ``C Gam[l - n]`` at ``[l, n]``: the response at ``l`` to a unit change at ``n``.
    n_lo, n_hi : int
        The samples ``n_lo .. n_hi - 1`` where the packets' arrivals differ (the window);
        ``n_lo == n_hi`` for none.
    rows, dP : (R,) arrays
        Each run's packet arrival and input change there (read only inside the window).
    y_nom : (W,) array
        Nominal's output at the samples; ``W <= L N`` samples are formed.
    E, ymax, ymin : (R,) arrays
        Updated in place: ``E += sum_l |y - y_nom|``, and the running extremes (a NaN
        output makes them NaN for good, as ``np.maximum`` does).
    Y : (R, W) array, or (0, 0)
        Receives the outputs, if it has rows.
    """
    width = y_nom.shape[0]
    K, R = XT.shape
    keep = Y.shape[0] > 0
    a0, a1, a2, a3 = np.empty(R), np.empty(R), np.empty(R), np.empty(R)  # four, not rows of one
    acc = (a0, a1, a2, a3)
    s = np.zeros(R)
    x0 = XT[0]
    # Four samples at a time: each load of XT[i] serves four sums, and the fold reads and
    # writes each run's E, max and min once for four samples. Every sum still adds its
    # terms in the order of i, and the fold takes the samples in their order: the same
    # operations, in the same order, as one sample at a time (tests/test_batch_kernel.py).
    # Every loop over the runs is a plain range(R). Blocking the runs, so that a block's sums
    # stay in the L1 cache, gains nothing: on views of the arrays the loops are not
    # vectorised (1.7x slower), on copies of a block they run as fast as they do here.
    for l in range(0, width, 4):
        n = min(4, width - l)  # the block's samples; the last may have fewer
        l0, l1, l2, l3 = l, min(l + 1, width - 1), min(l + 2, width - 1), min(l + 3, width - 1)
        c0, c1, c2, c3 = BT[l0, 0], BT[l1, 0], BT[l2, 0], BT[l3, 0]
        for r in range(R):
            x = x0[r]
            a0[r], a1[r], a2[r], a3[r] = c0 * x, c1 * x, c2 * x, c3 * x
        i = 1
        while i + 2 < K:  # three terms a pass
            p0, q0, r0 = BT[l0, i], BT[l0, i + 1], BT[l0, i + 2]
            p1, q1, r1 = BT[l1, i], BT[l1, i + 1], BT[l1, i + 2]
            p2, q2, r2 = BT[l2, i], BT[l2, i + 1], BT[l2, i + 2]
            p3, q3, r3 = BT[l3, i], BT[l3, i + 1], BT[l3, i + 2]
            xa, xb, xc = XT[i], XT[i + 1], XT[i + 2]
            for r in range(R):
                u, v, w = xa[r], xb[r], xc[r]
                a0[r] = ((a0[r] + p0 * u) + q0 * v) + r0 * w
                a1[r] = ((a1[r] + p1 * u) + q1 * v) + r1 * w
                a2[r] = ((a2[r] + p2 * u) + q2 * v) + r2 * w
                a3[r] = ((a3[r] + p3 * u) + q3 * v) + r3 * w
            i += 3
        while i < K:
            p0, p1, p2, p3 = BT[l0, i], BT[l1, i], BT[l2, i], BT[l3, i]
            xa = XT[i]
            for r in range(R):
                u = xa[r]
                a0[r] += p0 * u
                a1[r] += p1 * u
                a2[r] += p2 * u
                a3[r] += p3 * u
            i += 1
        for j in range(n):
            if n_lo <= l + j < n_hi:
                tab, aj = TabT[l + j], acc[j]
                for r in range(R):
                    aj[r] += tab[rows[r]] * dP[r]
        if keep:
            for j in range(n):
                aj = acc[j]
                for r in range(R):
                    Y[r, l + j] = aj[r]
        if n == 4:
            y0, y1, y2, y3 = y_nom[l0], y_nom[l1], y_nom[l2], y_nom[l3]
            for r in range(R):
                hi, lo, t = ymax[r], ymin[r], s[r]
                hi, lo, t = _fold(a0[r], y0, hi, lo, t)
                hi, lo, t = _fold(a1[r], y1, hi, lo, t)
                hi, lo, t = _fold(a2[r], y2, hi, lo, t)
                ymax[r], ymin[r], s[r] = _fold(a3[r], y3, hi, lo, t)
        else:
            for j in range(n):
                aj, yn = acc[j], y_nom[l + j]
                for r in range(R):
                    ymax[r], ymin[r], s[r] = _fold(aj[r], yn, ymax[r], ymin[r], s[r])
    for r in range(R):
        E[r] += s[r]
