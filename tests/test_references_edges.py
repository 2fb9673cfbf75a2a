"""Edge cases of the references: a vanishing prefilter, and a ramp before the start."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dualrate.references import FilteredSteps, Sinusoid


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("tau", [5e-324, 1e-300, 1e-12])
def test_a_tiny_filter_time_constant_is_a_plain_step(order: int, tau: float) -> None:
    r = FilteredSteps((0.0, 1.0), (0.5, 1.5), tau, order)
    ts = np.array([0.0, 0.5, 1.0, 2.0])
    # at a step instant itself s = 0, so the step has not started yet (g = 0)
    want = [0.0, 0.5, 0.5, 1.5]
    assert_allclose(r.sample(ts), want, rtol=0, atol=0)
    assert [r(float(t)) for t in ts] == want


@pytest.mark.parametrize("order", [1, 2])
def test_clamping_the_filter_changes_no_value_of_an_ordinary_filter(order: int) -> None:
    r = FilteredSteps((0.0,), (1.0,), 0.01, order)
    ts = np.linspace(0.0, 20.0, 2001)
    a = ts / 0.01
    g = 1 - np.exp(-a) if order == 1 else 1 - (1 + a) * np.exp(-a)
    assert_allclose(r.sample(ts), g, rtol=0, atol=0)


def test_the_ramp_weight_is_zero_before_the_start() -> None:
    s = Sinusoid(amplitude=1.0, frequency=0.25, phase=math.pi / 2, offset=0.1, ramp=2.0)
    assert s(-1.0) == 0.1
    assert_allclose(s.sample(np.array([-1.0, -0.5])), [0.1, 0.1], rtol=0, atol=0)
    assert_allclose(s(1.0), 0.1 + 0.5 * math.sin(2 * math.pi * 0.25 + math.pi / 2), rtol=1e-15)
