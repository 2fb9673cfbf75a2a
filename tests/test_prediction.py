"""Prediction stage (3.18-3.23) against a hand-written iteration of the paper's equations."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from dualrate.config import ControllerConfig
from dualrate.plant import Plant
from dualrate.prediction import Predictor
from test_plant import zoh_closed_form

REFS = [0.02, 0.025, 0.03, 0.035]


def hand_di(cfg: ControllerConfig, x0, y0, u0, u_prev, e0):
    """(3.18) reset, (3.20) PD, (3.22) plant at T, (3.23) PI, for i = 1..H."""
    A, B = zoh_closed_form(cfg.timing.T)
    Kp, d = cfg.Kp, cfg.Td / cfg.timing.T
    alpha = 1 - cfg.timing.NT / cfg.Ti
    x, u, up, e = np.array(x0, float), u0, u_prev, e0
    out = []
    for i in range(1, cfg.horizon + 1):
        for j in range(cfg.timing.N):
            prev = up if j == 0 else u
            a = Kp * (1 + d) * u - Kp * d * prev
            x = A @ x + B[:, 0] * a
        y = x[0]
        u_next = u + (REFS[i] - y) - alpha * e
        out.append((u_next, y, tuple(x)))
        up, u, e = u, u_next, REFS[i] - y
    return out


def hand_dd(cfg: ControllerConfig, x0, u0, u_prev, e0, u_held):
    """(3.19) retuned PD, (3.21) plant at t with the non-uniform pattern, (3.23) PI."""
    tm = cfg.timing
    A, B = zoh_closed_form(tm.t)
    alpha = 1 - tm.NT / cfg.Ti
    x, u, up, e, held = np.array(x0, float), u0, u_prev, e0, u_held
    out = []
    for i in range(1, cfg.horizon + 1):
        tau = cfg.tau_mode if i == 1 else tm.T - tm.t
        k_tau, td_tau = 12.0 - 50 * tau, 0.01 + 0.5 * tau
        d = td_tau / tm.T
        last = held
        for l in range(tm.steps_per_period):
            if l * tm.t < tau - 1e-12:
                a = held
            else:
                j = l // tm.L
                prev = up if j == 0 else u
                a = k_tau * (1 + d) * u - k_tau * d * prev
                last = a
            x = A @ x + B[:, 0] * a
        y = x[0]
        u_next = u + (REFS[i] - y) - alpha * e
        out.append((u_next, y, tuple(x), last))
        up, u, e, held = u, u_next, REFS[i] - y, last
    return out


def test_di_prediction_matches_equations(cfg: ControllerConfig, linear_plant: Plant) -> None:
    x0, y0, u0, up, e0 = (0.01, 0.05), 0.01, 0.013, 0.011, 0.01
    p = Predictor(cfg, linear_plant, "di").predict(
        k=5, x=x0, y=y0, u_pi=u0, u_pi_prev=up, e=e0, references=REFS, u_held=0.0
    )
    ref = hand_di(cfg, x0, y0, u0, up, e0)
    assert len(p.u_pi) == cfg.horizon == 3
    assert_allclose(p.u_pi, [r[0] for r in ref], rtol=1e-10, atol=1e-14)
    assert_allclose(p.y, [r[1] for r in ref], rtol=1e-10, atol=1e-14)
    assert_allclose(np.array(p.x), np.array([r[2] for r in ref]), rtol=1e-10, atol=1e-14)


def test_dd_prediction_matches_equations(cfg: ControllerConfig, linear_plant: Plant) -> None:
    x0, u0, up, e0, held = (0.01, 0.05), 0.013, 0.011, 0.01, 0.12
    p = Predictor(cfg, linear_plant, "dd").predict(
        k=5, x=x0, y=0.01, u_pi=u0, u_pi_prev=up, e=e0, references=REFS, u_held=held
    )
    ref = hand_dd(cfg, x0, u0, up, e0, held)
    assert_allclose(p.u_pi, [r[0] for r in ref], rtol=1e-9, atol=1e-13)
    assert_allclose(p.y, [r[1] for r in ref], rtol=1e-9, atol=1e-13)
    assert_allclose(p.u_held, [r[3] for r in ref], rtol=1e-12)


def test_prediction_resets_from_the_given_state(cfg: ControllerConfig, linear_plant: Plant) -> None:
    """(3.18): the cascade starts from x_k; a different x_k changes every estimate."""
    pred = Predictor(cfg, linear_plant, "di")
    kw = dict(k=0, y=0.0, u_pi=0.0, u_pi_prev=0.0, e=0.0, references=REFS, u_held=0.0)
    a = pred.predict(x=(0.0, 0.0), **kw)
    b = pred.predict(x=(0.01, 0.0), **kw)
    assert all(abs(ya - yb) > 1e-4 for ya, yb in zip(a.y, b.y, strict=True))


def test_prediction_horizon_follows_H(cfg: ControllerConfig, linear_plant: Plant) -> None:
    import dataclasses

    c = dataclasses.replace(cfg, H=5)
    p = Predictor(c, linear_plant, "di").predict(
        k=0, x=(0.0, 0.0), y=0.0, u_pi=0.0, u_pi_prev=0.0, e=0.0, references=[0.01] * 6, u_held=0.0
    )
    assert len(p.u_pi) == 5
    with pytest.raises(ValueError, match="references"):
        Predictor(c, linear_plant, "di").predict(
            k=0, x=(0.0, 0.0), y=0.0, u_pi=0.0, u_pi_prev=0.0, e=0.0, references=[0.0], u_held=0.0
        )


_finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(n=st.sampled_from([1, 2, 3, 4]), data=st.data())
def test_written_out_arithmetic_is_the_loop_bit_for_bit(n: int, data: st.DataObject) -> None:
    """``dot_of`` and ``affine_of`` (the orders 2 and 3 written out) give the very floats
    of the generic loop, so that the reference simulator's numbers do not move."""
    from dualrate.prediction import _affine, _dot, affine_of, dot_of

    vec = st.tuples(*[_finite] * n)
    A = data.draw(st.tuples(*[vec] * n))
    x, b, a = data.draw(vec), data.draw(vec), data.draw(vec)
    u = data.draw(_finite)
    assert dot_of(n)(a, x).hex() == _dot(a, x).hex()
    assert [v.hex() for v in affine_of(n)(A, x, b, u)] == [v.hex() for v in _affine(A, x, b, u)]


def test_di_period_forms_each_later_slot_once_with_the_same_actions() -> None:
    """DI's slots 1..N-1 share one action (PD.slot); the period's end state equals N steps
    of the model with the actions of ``fast_actions``."""
    from dualrate.config import Timing
    from dualrate.controllers.pd import fast_actions

    cfg = ControllerConfig(Timing(T=0.02, N=5, t=0.001), Kp=12.0, Td=0.01, Ti=3.5, M=2)
    model = Plant.from_tf([6.3], [1.0, 17.7, 0.0], saturation=1.0)
    pred = Predictor(cfg, model, "di")
    x, a = pred._period_di((0.01, -0.2), 0.09, 0.05)
    A, b = pred._fA, pred._fb
    xs: tuple[float, ...] = (0.01, -0.2)
    acts = fast_actions(cfg.pd(), 0.09, 0.05, N=5)
    for act in acts:
        xs = tuple(
            sum((r * v for r, v in zip(row, xs, strict=True)), 0.0) + bi * max(-1.0, min(1.0, act))
            for row, bi in zip(A, b, strict=True)
        )
    assert a == acts[-1]
    assert_allclose(x, xs, rtol=1e-13, atol=1e-15)
