"""PI (3.5), rate converter (3.6), PD (3.9, 3.12) and the schedule (4.2), worked by hand."""

from __future__ import annotations

import pytest

from dualrate.controllers import PD, PI, LinearSchedule, fast_actions, hold


def test_pi_difference_equation() -> None:
    pi = PI(NT=0.2, Ti=3.5)
    alpha = 1 - 0.2 / 3.5
    # u_k = u_{k-1} + (r_k - y_k) - (1 - NT/Ti)(r_{k-1} - y_{k-1})
    assert pi.update(0.3, 0.2, 1.0, 0.4) == pytest.approx(0.3 + 0.6 - alpha * 0.2, abs=1e-15)


def test_pi_integrates_a_constant_error() -> None:
    """A constant error e gives increments of e NT/Ti after the first step."""
    pi = PI(NT=0.2, Ti=3.5)
    u, e = 0.0, 0.0
    us = []
    for _ in range(4):
        u = pi.update(u, e, 1.0, 0.0)
        e = 1.0
        us.append(u)
    assert us[0] == pytest.approx(1.0)
    for a, b in zip(us, us[1:], strict=False):
        assert b - a == pytest.approx(0.2 / 3.5, abs=1e-12)


def test_rate_converter_is_a_hold() -> None:
    assert hold([0.5, -1.0, 2.0], 3) == [0.5, 0.5, 0.5, -1.0, -1.0, -1.0, 2.0, 2.0, 2.0]


def test_pd_slots() -> None:
    pd = PD(Kp=12.0, Td=0.01, T=0.1)
    # slot 0: Kp (1 + Td/T) u_k - Kp (Td/T) u_{k-1}; slots j>0: ubar_{j-1} = u_k
    assert fast_actions(pd, 0.2, 0.1, 3) == pytest.approx(
        [12 * 1.1 * 0.2 - 12 * 0.1 * 0.1, 12 * 0.2, 12 * 0.2]
    )


def test_paper_schedule() -> None:
    k, td = LinearSchedule()(0.06, 12.0, 0.01)
    assert (k, td) == pytest.approx((12.0 - 50 * 0.06, 0.01 + 0.5 * 0.06))


@pytest.mark.parametrize("bad", [dict(NT=0.0, Ti=1.0), dict(NT=0.2, Ti=-1.0)])
def test_pi_rejects_bad_periods(bad: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        PI(**bad)
