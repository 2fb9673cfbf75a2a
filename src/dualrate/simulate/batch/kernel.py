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
    acc = np.empty(R)
    s = np.zeros(R)
    x0 = XT[0]
    # Every loop over the runs is a plain range(R): with an offset (runs a block at a time)
    # the loops are not vectorised, and the kernel takes twice as long, 2,500 runs or 512.
    for l in range(width):
        # acc = sum_i BT[l, i] XT[i], in the order of i; three terms a pass keep the order
        # and a third of the loads and stores of acc
        b = BT[l, 0]
        for r in range(R):
            acc[r] = b * x0[r]
        i = 1
        while i + 2 < K:
            b0, b1, b2 = BT[l, i], BT[l, i + 1], BT[l, i + 2]
            xa, xb, xc = XT[i], XT[i + 1], XT[i + 2]
            for r in range(R):
                acc[r] = ((acc[r] + b0 * xa[r]) + b1 * xb[r]) + b2 * xc[r]
            i += 3
        while i < K:
            b0 = BT[l, i]
            xa = XT[i]
            for r in range(R):
                acc[r] += b0 * xa[r]
            i += 1
        if n_lo <= l < n_hi:
            tab = TabT[l]
            for r in range(R):
                acc[r] += tab[rows[r]] * dP[r]
        if keep:
            for r in range(R):
                Y[r, l] = acc[r]
        yn = y_nom[l]
        for r in range(R):
            y = acc[r]
            hi, lo = ymax[r], ymin[r]
            ymax[r] = y if y > hi or y != y else hi  # a select, not a branch
            ymin[r] = y if y < lo or y != y else lo
            s[r] += abs(y - yn)
    for r in range(R):
        E[r] += s[r]
