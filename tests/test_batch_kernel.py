"""The batch engine's kernel (``period_outputs``) against the equations it computes.

The output of sample ``l`` and run ``r`` is ``sum_i BT[l, i] XT[i, r]`` plus, inside the
window, ``TabT[l, rows[r]] dP[r]``; the error is ``sum_l |y - y_nom|``, the extremes the
running max and min, NaN for good once an output is NaN (as ``np.maximum`` has it).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dualrate.simulate.batch.kernel import NO_OUTPUT, NO_ROWS, NO_VALUES, period_outputs


def case(seed: int, R: int, K: int, LN: int = 12) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "BT": rng.normal(size=(LN, K)),
        "XT": rng.normal(size=(K, R)),
        "TabT": rng.normal(size=(LN, LN + 1)),
        "rows": rng.integers(0, LN + 1, R),
        "dP": rng.normal(size=R),
        "y_nom": rng.normal(size=LN),
    }


def sequential(c: dict[str, np.ndarray], n_lo: int, n_hi: int, width: int) -> np.ndarray:
    """The outputs ``(R, width)`` by plain Python floats, in the kernel's stated order."""
    BT, XT = c["BT"], c["XT"]
    K, R = XT.shape
    Y = np.empty((R, width))
    for r in range(R):
        for lo in range(width):
            acc = float(BT[lo, 0]) * float(XT[0, r])
            for i in range(1, K):
                acc = acc + float(BT[lo, i]) * float(XT[i, r])
            if n_lo <= lo < n_hi:
                acc = acc + float(c["TabT"][lo, c["rows"][r]]) * float(c["dP"][r])
            Y[r, lo] = acc
    return Y


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    R=st.integers(1, 9),
    K=st.integers(1, 9),
    window=st.tuples(st.integers(0, 12), st.integers(0, 12)),
    width=st.integers(1, 12),
)
def test_outputs_and_metrics_are_the_equations(
    seed: int, R: int, K: int, window: tuple[int, int], width: int
) -> None:
    c = case(seed, R, K)
    n_lo, n_hi = min(window), max(window)
    E0 = np.random.default_rng(seed + 1).random(R)
    E, ymax, ymin = E0.copy(), np.full(R, -np.inf), np.full(R, np.inf)
    Y = np.empty((R, width))
    y_nom = c["y_nom"][:width]
    period_outputs(
        c["BT"], c["XT"], c["TabT"], n_lo, n_hi, c["rows"], c["dP"], y_nom, E, ymax, ymin, Y
    )
    # the products in the stated order, bit for bit (no fused multiply-add, no reordering)
    want = sequential(c, n_lo, n_hi, width)
    np.testing.assert_array_equal(Y, want)
    # and the equations as numpy writes them
    full = c["BT"][:width] @ c["XT"]
    gather = c["TabT"][:width][:, c["rows"]] * c["dP"]
    inside = (np.arange(width) >= n_lo) & (np.arange(width) < n_hi)
    np.testing.assert_allclose(Y.T, full + np.where(inside[:, None], gather, 0.0), atol=1e-12)
    np.testing.assert_allclose(E, E0 + np.abs(Y - y_nom).sum(axis=1), rtol=1e-13)
    # the error summed over the samples in their order, then added to the run's total
    # (a loop, not sum(): Python 3.12's sum of floats compensates)
    want_E = []
    for e, row in zip(E0, Y, strict=True):
        t = 0.0
        for y, n in zip(row, y_nom, strict=True):
            t = t + abs(float(y) - float(n))
        want_E.append(float(e) + t)
    np.testing.assert_array_equal(E, want_E)
    np.testing.assert_array_equal(ymax, Y.max(axis=1))
    np.testing.assert_array_equal(ymin, Y.min(axis=1))


def test_the_samples_are_kept_only_when_asked_and_the_metrics_do_not_depend_on_it() -> None:
    c = case(3, R=7, K=5)
    args = (c["BT"], c["XT"], c["TabT"], 2, 9, c["rows"], c["dP"], c["y_nom"])
    got = []
    for Y in (NO_OUTPUT, np.empty((7, 12))):
        E, ymax, ymin = np.zeros(7), np.full(7, -np.inf), np.full(7, np.inf)
        period_outputs(*args, E, ymax, ymin, Y)
        got.append((E, ymax, ymin))
    for a, b in zip(*got, strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_nan_output_makes_the_metrics_nan_for_good() -> None:
    """As ``np.maximum``/``np.minimum`` do: a later finite output does not clear it."""
    c = case(5, R=3, K=2)
    c["XT"][1, 1] = np.nan  # run 1's outputs are all NaN this period
    E, ymax, ymin = np.zeros(3), np.full(3, -np.inf), np.full(3, np.inf)
    period_outputs(
        c["BT"], c["XT"], c["TabT"], 0, 0, NO_ROWS, NO_VALUES, c["y_nom"], E, ymax, ymin, NO_OUTPUT
    )
    assert np.isnan([E[1], ymax[1], ymin[1]]).all()
    assert np.isfinite(np.r_[E[[0, 2]], ymax[[0, 2]], ymin[[0, 2]]]).all()
    c["XT"][1, 1] = 0.0  # the next period is finite
    period_outputs(
        c["BT"], c["XT"], c["TabT"], 0, 0, NO_ROWS, NO_VALUES, c["y_nom"], E, ymax, ymin, NO_OUTPUT
    )
    assert np.isnan([E[1], ymax[1], ymin[1]]).all()


@pytest.mark.parametrize("R", [1, 4, 2500])
def test_every_run_is_formed_whatever_their_number(R: int) -> None:
    """No run is left out at the end of a vectorised loop."""
    c = case(11, R=R, K=7, LN=20)
    E, ymax, ymin = np.zeros(R), np.full(R, -np.inf), np.full(R, np.inf)
    Y = np.empty((R, 20))
    period_outputs(
        c["BT"], c["XT"], c["TabT"], 3, 15, c["rows"], c["dP"], c["y_nom"], E, ymax, ymin, Y
    )
    np.testing.assert_array_equal(Y[-1], sequential({**c, "XT": c["XT"][:, -1:],
        "rows": c["rows"][-1:], "dP": c["dP"][-1:]}, 3, 15, 20)[0])  # fmt: skip
    assert np.isfinite(E).all() and (E > 0).all()
