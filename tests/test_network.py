"""Network models: capped Bernoulli losses, delay laws, independent streams, traces."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dualrate.errors import InputError
from dualrate.network import NetworkModel, Realisation
from dualrate.network.delay import Constant, ShiftedExponential, ShiftedGamma, Uniform
from dualrate.network.loss import Bernoulli

RNG = np.random.default_rng


@pytest.mark.parametrize("cap", [1, 2, 3])
def test_bernoulli_cap(cap: int) -> None:
    lost = Bernoulli(0.6, cap).sample(RNG(3), 20000)
    run = longest = 0
    for v in lost:
        run = run + 1 if v else 0
        longest = max(longest, run)
    assert longest == cap


def test_bernoulli_rate_without_cap() -> None:
    lost = Bernoulli(0.3).sample(RNG(4), 200000)
    assert lost.mean() == pytest.approx(0.3, abs=0.005)


def test_truncated_exponential_mean() -> None:
    """E[tau] of Exp(phi) shifted by eta and truncated at max, in closed form."""
    eta, phi, top = 0.04, 0.01, 0.08
    x = ShiftedExponential(eta, phi, top).sample(RNG(5), 400000)
    c = (top - eta) / phi
    mean = eta + phi * (1 - (c + 1) * math.exp(-c)) / (1 - math.exp(-c))
    assert x.mean() == pytest.approx(mean, abs=2e-4)
    assert x.min() >= eta and x.max() <= top


def test_untruncated_exponential_moments() -> None:
    x = ShiftedExponential(0.04, 0.01).sample(RNG(6), 400000)
    assert x.mean() == pytest.approx(0.05, abs=1e-4)
    assert x.std() == pytest.approx(0.01, abs=1e-4)  # V = phi^2 (section 2)


def test_gamma_and_uniform_and_constant() -> None:
    g = ShiftedGamma(0.03, 2.0, 0.005).sample(RNG(7), 200000)
    assert g.mean() == pytest.approx(0.04, abs=1e-4)
    u = Uniform(0.04, 0.08).sample(RNG(8), 1000)
    assert u.min() >= 0.04 and u.max() <= 0.08
    assert Constant(0.05).upper == Constant(0.05).mode == 0.05


def test_links_draw_from_independent_streams() -> None:
    """Changing the rl loss model leaves the lr pattern and the delays unchanged."""
    d = ShiftedExponential(0.04, 0.01, 0.08)
    a = NetworkModel(Bernoulli(0.3, 3), Bernoulli(0.3, 3), d).realise(500, 9, 0.001)
    b = NetworkModel(Bernoulli(0.3, 3), Bernoulli(0.1, 3), d).realise(500, 9, 0.001)
    assert (a.lr_lost == b.lr_lost).all()
    both = ~a.rl_lost & ~b.rl_lost
    assert_allclose(a.tau[both], b.tau[both])
    assert (a.rl_lost != b.rl_lost).any()


def test_delays_rounded_to_basic_period() -> None:
    r = NetworkModel(Bernoulli(0.0), Bernoulli(0.0), ShiftedExponential(0.04, 0.01, 0.08)).realise(
        100, 1, 0.001
    )
    assert_allclose(r.tau * 1000, np.round(r.tau * 1000), atol=1e-9)


def test_trace_round_trip(tmp_path) -> None:
    r = NetworkModel(Bernoulli(0.3, 3), Bernoulli(0.3, 3), Uniform(0.04, 0.08)).realise(
        50, 2, 0.001
    )
    path = tmp_path / "trace.csv"
    r.write_csv(path)
    back = Realisation.read_csv(path)
    assert (back.lr_lost == r.lr_lost).all() and (back.rl_lost == r.rl_lost).all()
    assert_allclose(back.tau, r.tau, atol=1e-9)


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ("k,lr_lost,tau\n0,0,0.05\n", "rl_lost"),
        ("k,lr_lost,rl_lost,tau\n", "k"),
        ("k,lr_lost,rl_lost,tau\n0,0,0,abc\n", "tau"),
        ("k,lr_lost,rl_lost,tau\n0,0,0,nan\n", "tau"),
        ("k,lr_lost,rl_lost,tau\n0,0,0,-0.01\n", "tau"),
        ("k,lr_lost,rl_lost,tau\n0,2,0,0.05\n", "lr_lost"),
        ("k,lr_lost,rl_lost,tau\n0,0,0,\n", "tau"),
        ("k,lr_lost,rl_lost,tau\n1,0,0,0.05\n", "k"),
    ],
)
def test_trace_bad_input_names_the_field(tmp_path, body: str, field: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(body)
    with pytest.raises(InputError) as err:
        Realisation.read_csv(path)
    assert err.value.field == field and err.value.file == str(path)
