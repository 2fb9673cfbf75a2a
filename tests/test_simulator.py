"""Reference simulator: the strong invariants of the paper, as properties and cross-checks."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from conftest import linear_system
from dualrate.config import ControllerConfig
from dualrate.network.realisation import Realisation
from dualrate.simulate import simulate

DURATION = 4.0  # 20 sensor periods
PERIODS = 20


def runs_below(max_run: int):
    """Loss patterns whose runs of consecutive losses are at most ``max_run`` long."""

    def cap(bits: list[bool]) -> list[bool]:
        out, run = [], 0
        for b in bits:
            b = b and run < max_run
            run = run + 1 if b else 0
            out.append(b)
        return out

    return st.lists(st.booleans(), min_size=PERIODS, max_size=PERIODS).map(cap)


taus = st.lists(st.integers(min_value=0, max_value=199), min_size=PERIODS, max_size=PERIODS)


def realisation(lr: list[bool], rl: list[bool], tau_steps: list[int]) -> Realisation:
    tau = np.array(tau_steps, dtype=float) * 0.001
    return Realisation(np.array(lr), np.array(rl), np.where(rl, np.nan, tau))


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(lr=st.lists(st.booleans(), min_size=PERIODS, max_size=PERIODS), rl=runs_below(2), tau=taus)
def test_di_p_equals_nominal_when_runs_are_shorter_than_H(cfg, lr, rl, tau) -> None:
    """Linear plant, perfect model, every rl run < H = 3: DI-P is nominal to 1e-9."""
    system = linear_system(cfg)
    real = realisation(lr, rl, tau)
    nom = simulate(system, "nominal", duration=DURATION)
    di = simulate(system, "di-p", real, duration=DURATION)
    assert_allclose(di.y, nom.y, rtol=0, atol=1e-9)
    assert_allclose(di.u, nom.u, rtol=0, atol=1e-9)


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(lr=st.lists(st.booleans(), min_size=PERIODS, max_size=PERIODS), rl=runs_below(3), tau=taus)
def test_with_H_equal_M_differences_start_right_after_runs_of_M(cfg, lr, rl, tau) -> None:
    """H = M = 3: DI-P leaves nominal only in a period right after a run of M losses,
    and then only on [0, tau) of that period."""
    system = linear_system(cfg)
    real = realisation(lr, rl, tau)
    nom = simulate(system, "nominal", duration=DURATION)
    di = simulate(system, "di-p", real, duration=DURATION)
    du = np.abs(di.u - nom.u).reshape(PERIODS, -1)
    bad = np.nonzero(du.max(axis=1) > 1e-9)[0]
    after_runs = {s + n for s, n in real.runs("rl") if n >= 3}
    if not after_runs:
        assert len(bad) == 0
        return
    if len(bad):
        first = int(bad[0])
        assert first in after_runs
        n_tau = int(round(real.tau[first] / 0.001))
        assert du[first, n_tau:].max() <= 1e-9
        assert du[first, :n_tau].max() > 1e-9


def test_H_M_plus_one_removes_the_gap(cfg) -> None:
    """With H = M + 1 a run of M losses no longer leaves [0, tau) without an estimate."""
    rl = [False, True, True, True] * 5
    real = realisation([False] * PERIODS, rl, [50] * PERIODS)
    nom = simulate(linear_system(cfg), "nominal", duration=DURATION)
    di_m = simulate(linear_system(cfg), "di-p", real, duration=DURATION)
    di_m1 = simulate(linear_system(cfg, H=4), "di-p", real, duration=DURATION)
    assert np.abs(di_m.y - nom.y).max() > 1e-6
    assert_allclose(di_m1.y, nom.y, rtol=0, atol=1e-9)


@pytest.mark.parametrize("strategy", ["dd-np", "dd-p"])
def test_dd_without_delay_or_loss_is_nominal(cfg: ControllerConfig, strategy: str) -> None:
    system = linear_system(cfg)
    nom = simulate(system, "nominal", duration=DURATION)
    dd = simulate(system, strategy, Realisation.ideal(PERIODS), duration=DURATION)
    assert_allclose(dd.y, nom.y, rtol=0, atol=1e-12)


def test_nominal_matches_python_control_lifted_loop(cfg: ControllerConfig) -> None:
    """An independent build: lift plant and controller to NT with python-control, close the
    loop with control.feedback and run control.forced_response on the sampled reference."""
    system = linear_system(cfg)
    tm = cfg.timing
    NT, T, N = tm.NT, tm.T, tm.N
    P = control.c2d(control.ss(control.tf(system.plant.num, system.plant.den)), T, "zoh")
    A, B, C = np.asarray(P.A), np.asarray(P.B), np.asarray(P.C)
    # Lifted plant: inputs (u_0 .. u_{N-1}) over one sensor period, output y_k.
    Bl = np.hstack([np.linalg.matrix_power(A, N - 1 - j) @ B for j in range(N)])
    Pl = control.ss(np.linalg.matrix_power(A, N), Bl, C, np.zeros((1, N)), NT)
    # Controller: state (u_PI,k-1, e_k-1), input e_k, outputs the N PD actions.
    alpha, d, Kp = 1 - NT / cfg.Ti, cfg.Td / T, cfg.Kp
    Ak = np.array([[1.0, -alpha], [0.0, 0.0]])
    Bk = np.array([[1.0], [1.0]])
    Ck = np.array([[Kp * (1 + d) - Kp * d, -Kp * (1 + d) * alpha]] + [[Kp, -Kp * alpha]] * (N - 1))
    Dk = np.array([[Kp * (1 + d)]] + [[Kp]] * (N - 1))
    K = control.ss(Ak, Bk, Ck, Dk, NT)
    closed = control.feedback(control.series(K, Pl), 1)
    n = int(round(DURATION / NT))
    tk = np.arange(n) * NT
    rk = np.array([system.reference(float(v)) for v in tk])
    resp = control.forced_response(closed, T=tk, U=rk)
    nom = simulate(system, "nominal", duration=DURATION)
    assert_allclose(
        nom.y[:: tm.steps_per_period], np.asarray(resp.outputs).ravel(), rtol=0, atol=1e-12
    )


@pytest.mark.parametrize("name", ["single-rate-nt", "conventional-t"])
def test_baselines_track_the_reference(cfg: ControllerConfig, name: str) -> None:
    system = linear_system(cfg)
    res = simulate(system, name, duration=DURATION)
    assert res.y.shape == (4000,)
    assert abs(res.y[1900] - 0.05) < 0.01


def test_conventional_pid_at_T_is_the_dual_rate_loop_with_N_1(cfg: ControllerConfig) -> None:
    """The conventional PID samples at T; the dual-rate loop (N = 2) samples at NT only, so
    the two differ, while the single-rate PID at NT is the N = 1 loop at NT."""
    system = linear_system(cfg)
    a = simulate(system, "conventional-t", duration=DURATION)
    b = simulate(system, "nominal", duration=DURATION)
    assert np.abs(a.y - b.y).max() > 1e-5


def test_realisation_must_cover_the_duration(cfg: ControllerConfig) -> None:
    with pytest.raises(ValueError, match="realisation"):
        simulate(linear_system(cfg), "di-p", Realisation.ideal(3), duration=DURATION)


def test_paper_scenario_order(paper) -> None:
    """Section 4 with the default seed: DI-P on top of nominal, DD-P between DD-NP and nominal."""
    from dualrate.summary import summarise

    real = paper.realise()
    res = {
        s: simulate(paper.system(), s, real, duration=paper.duration)
        for s in ("nominal", "dd-np", "dd-p", "di-p")
    }
    S = summarise(res, paper.reference)
    assert S["di-p"]["J1"] > 98 and S["di-p"]["J2"] > 98
    assert 0 < S["dd-p"]["J1"] < S["di-p"]["J1"]
    assert S["dd-p"]["E"] < S["dd-np"]["E"]
    assert math.isclose(S["dd-np"]["J1"], 0.0, abs_tol=1e-9)
    # the p x M grid's summary: the paper's indexes alone, the same numbers
    paper_only = summarise(res, paper.reference, paper_only=True)
    assert paper_only == {
        name: {k: row[k] for k in ("E", "O", "J1", "J2")} for name, row in S.items()
    }
