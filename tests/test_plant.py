"""Plant: ZOH discretisation (3.1-3.2a) against closed forms, nonlinearities, mismatch."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from dualrate.plant import _STACKED_MAX, Actuation, Plant, Segments

K, a = 6.3, 17.7


def zoh_closed_form(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH of K/(s(s+a)) in [y, dy/dt] coordinates, worked by hand."""
    e = math.exp(-a * dt)
    A = np.array([[1.0, (1 - e) / a], [0.0, e]])
    B = np.array([[K * (dt / a - (1 - e) / a**2)], [K * (1 - e) / a]])
    return A, B


@pytest.mark.parametrize("dt", [0.001, 0.1, 0.2])
def test_zoh_matches_closed_form(linear_plant: Plant, dt: float) -> None:
    d = linear_plant.discretise(dt)
    A, B = zoh_closed_form(dt)
    assert_allclose(d.A, A, rtol=1e-10, atol=1e-13)
    assert_allclose(d.B, B, rtol=1e-10, atol=1e-13)
    assert_allclose(d.C, [[1.0, 0.0]], atol=1e-12)


def test_rates_share_state_coordinates(linear_plant: Plant) -> None:
    """Two steps at T equal one step at NT = 2T with the same input (consistent x)."""
    dT, dNT = linear_plant.discretise(0.1), linear_plant.discretise(0.2)
    x = np.array([0.01, -0.2])
    assert_allclose(dT.step(dT.step(x, 0.3), 0.3), dNT.step(x, 0.3), rtol=1e-12)


def test_segments_equal_repeated_steps(linear_plant: Plant) -> None:
    d = linear_plant.discretise(0.001)
    seg = Segments.build(d, 200)
    x0 = np.array([0.02, 0.1])
    x, ys = x0.copy(), []
    for _ in range(137):
        ys.append(d.output(x))
        x = d.step(x, -0.4)
    y_seg, x_seg = seg.advance(x0, -0.4, 137)
    assert_allclose(y_seg, ys, rtol=1e-12, atol=1e-15)
    assert_allclose(x_seg, x, rtol=1e-12, atol=1e-15)


def test_segments_advance_is_the_products_bit_for_bit(linear_plant: Plant) -> None:
    """``advance`` takes one product of stacked rows (the two products past
    ``_STACKED_MAX`` instants): every ``n``, the same floats as the products written on the
    arrays."""
    seg = Segments.build(linear_plant.discretise(0.001), _STACKED_MAX + 3)
    rng = np.random.default_rng(5)
    for n in [*range(41), _STACKED_MAX, _STACKED_MAX + 1, _STACKED_MAX + 3]:
        x, u = rng.normal(size=2), float(rng.normal())
        y, x1 = seg.advance(x, u, n)
        assert y.tobytes() == (seg.CA[:n] @ x + seg.CG[:n] * u).tobytes()
        assert x1.tobytes() == (seg.Apow[n] @ x + seg.Gam[n] * u).tobytes()


@pytest.mark.parametrize(
    ("act", "u", "expected"),
    [
        (Actuation(saturation=1.0), 1.7, 1.0),
        (Actuation(saturation=1.0), -3.0, -1.0),
        (Actuation(dead_zone=0.06), 0.05, 0.0),
        (Actuation(dead_zone=0.06), 0.5, 0.44),
        (Actuation(dead_zone=0.06), -0.5, -0.44),
        (Actuation(dead_zone=0.06, dead_zone_model="cut"), 0.5, 0.5),
        (Actuation(saturation=1.0, dead_zone=0.06), 2.0, 0.94),
        (Actuation(dead_zone=0.06, compensation=True), 0.01, 0.01),
        (Actuation(dead_zone=0.06, compensation=True), -0.3, -0.3),
        (Actuation(), 5.0, 5.0),
    ],
)
def test_actuation(act: Actuation, u: float, expected: float) -> None:
    assert act(u) == pytest.approx(expected, abs=1e-12)


def test_mismatch_reads_K_over_s_s_plus_one_over_tau(linear_plant: Plant) -> None:
    """q % less K and r % less tau: 6.3 (1-q) / (s (s + 17.7 / (1-r))) (DESIGN finding 3)."""
    num, den = linear_plant.with_mismatch(30, 12).tf_coefficients()
    assert_allclose(num, [6.3 * 0.7], rtol=1e-12)
    assert_allclose(den, [1.0, 17.7 / 0.88, 0.0], rtol=1e-12, atol=1e-12)


def test_mismatch_keeps_actuator() -> None:
    p = Plant.from_tf([6.3], [1.0, 17.7, 0.0], saturation=1.0, dead_zone=0.06)
    assert p.with_mismatch(20, 8).actuation == p.actuation


@pytest.mark.parametrize(("q", "r"), [(-1, 0), (100, 0), (0, 100)])
def test_mismatch_rejects_bad_percentages(linear_plant: Plant, q: float, r: float) -> None:
    with pytest.raises(ValueError, match="^[qr]:"):
        linear_plant.with_mismatch(q, r)


def test_rejects_improper() -> None:
    with pytest.raises(ValueError, match="strictly proper"):
        Plant.from_tf([1.0, 1.0], [1.0, 2.0])


def test_discretisations_are_remembered(linear_plant: Plant) -> None:
    assert linear_plant.discretise(0.1) is linear_plant.discretise(0.1)
    assert linear_plant.discretise(0.1) is not linear_plant.discretise(0.2)


def test_vectorised_reference_sampling_matches_scalar_calls() -> None:
    from dualrate.references import FilteredSteps, Sinusoid, Table, sample

    ts = np.linspace(-1.0, 12.0, 2001)
    for ref in (
        FilteredSteps((0.0, 5.0), (0.05, -0.05), 0.5, 2),
        FilteredSteps((1.0,), (1.0,), 0.0, 1),
        Sinusoid(0.05, 0.1, 0.3, 0.01, 2.0),
        Table((0.0, 1.0, 3.0), (0.0, 0.05, -0.05)),
    ):
        assert_allclose(sample(ref, ts), [ref(float(t)) for t in ts], rtol=0, atol=1e-15)


def _rule(a: Actuation, v: float) -> float:
    """The actuator map as the class docstring states it, step by step."""
    dz = a.dead_zone or 0.0
    if a.compensation and dz and v != 0.0:
        v += math.copysign(dz, v)
    if a.saturation is not None:
        v = min(max(v, -a.saturation), a.saturation)
    if dz and abs(v) <= dz:
        return 0.0
    if dz and a.dead_zone_model == "shift":
        v -= math.copysign(dz, v)
    return v


@settings(max_examples=300, deadline=None)
@given(
    sat=st.one_of(st.none(), st.floats(0.1, 10.0)),
    dz=st.one_of(st.none(), st.just(0.0), st.floats(0.0, 0.5)),
    model=st.sampled_from(["shift", "cut"]),
    comp=st.booleans(),
    u=st.floats(-20.0, 20.0) | st.sampled_from([0.0, -0.0, 0.06, -0.06]),
)
def test_float_map_is_the_rule_and_the_array_map(
    sat: float | None, dz: float | None, model: str, comp: bool, u: float
) -> None:
    """``on_floats`` (the simulators' hot path) is the written rule, bit for bit, and agrees
    with ``on_arrays`` (the batch engine's)."""
    a = Actuation(saturation=sat, dead_zone=dz, dead_zone_model=model, compensation=comp)  # type: ignore[arg-type]
    v = a.on_floats()(u)
    assert v.hex() == _rule(a, u).hex()
    assert a(u) == v
    assert v == pytest.approx(float(a.on_arrays()(np.array([u]))[0]), rel=1e-15, abs=1e-15)
