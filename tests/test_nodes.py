"""Actuator patterns (3.10, 3.13, 3.15, 3.17), fallback, and the remote's loss handling."""

from __future__ import annotations

import dataclasses

import pytest

from dualrate.config import ControllerConfig
from dualrate.messages import ControlPacket, Measurement
from dualrate.nodes import Action, Actuator, RemoteController
from dualrate.plant import Plant

KP, D = 12.0, 0.1  # Kp and Td/T of the paper


def pd0(u: float, up: float, k: float = KP, d: float = D) -> float:
    return k * (1 + d) * u - k * d * up


def started(cfg: ControllerConfig, kind: str, stored: ControlPacket) -> Actuator:
    act = Actuator(cfg, kind)  # type: ignore[arg-type]
    act.start_at_rest(stored)
    return act


def test_di_arrival_pattern_3_13(cfg: ControllerConfig) -> None:
    """[0, tau): estimate from the stored packet; from tau: actual actions."""
    act = started(cfg, "di", ControlPacket(k=0, u_pi=(0.1, 0.2, 0.3, 0.4)))
    a0 = act.begin_period(1, now=0.2)
    assert (a0.source, a0.value) == ("predicted", pytest.approx(pd0(0.2, 0.1)))
    a1 = act.on_packet(ControlPacket(k=1, u_pi=(0.25, 0.3, 0.35, 0.4)), now=0.25)
    assert a1 is not None and a1.source == "actual"
    assert a1.value == pytest.approx(pd0(0.25, 0.1))
    a2 = act.on_tick(1, now=0.3)
    assert (a2.source, a2.value) == ("actual", pytest.approx(KP * 0.25))


def test_di_loss_pattern_3_17(cfg: ControllerConfig) -> None:
    """Lost packet: N estimated actions from the period start, uniform."""
    act = started(cfg, "di", ControlPacket(k=0, u_pi=(0.1, 0.2, 0.3, 0.4)))
    act.begin_period(1, 0.2)
    act.on_tick(1, 0.3)
    a = act.begin_period(2, 0.4)
    assert a.value == pytest.approx(pd0(0.3, 0.2))
    assert act.on_tick(1, 0.5).value == pytest.approx(KP * 0.3)


def test_di_late_packet_applies_from_the_current_slot(cfg: ControllerConfig) -> None:
    """tau > T: the actual action enters in slot 1, as K u_PI."""
    act = started(cfg, "di", ControlPacket(k=0, u_pi=(0.1, 0.2, 0.3, 0.4)))
    act.begin_period(1, 0.2)
    act.on_tick(1, 0.3)
    a = act.on_packet(ControlPacket(k=1, u_pi=(0.5, 0.0, 0.0, 0.0)), now=0.33)
    assert a is not None and a.value == pytest.approx(KP * 0.5)


def test_dd_arrival_pattern_3_10(cfg: ControllerConfig) -> None:
    """Hold the previous action on [0, tau), then N actions retuned for tau (4.2)."""
    act = started(cfg, "dd", ControlPacket(k=0, u_pi=(0.1, 0.2, 0.3, 0.4)))
    act.value = 0.77
    a0 = act.begin_period(1, now=0.2)
    assert (a0.source, a0.value) == ("held", 0.77)
    a1 = act.on_packet(ControlPacket(k=1, u_pi=(0.25, 0.0, 0.0, 0.0)), now=0.26)
    tau = 0.06
    k_tau, d_tau = KP - 50 * tau, (0.01 + 0.5 * tau) / 0.1
    assert a1 is not None and a1.value == pytest.approx(pd0(0.25, 0.1, k_tau, d_tau))
    assert act.on_tick(1, 0.3).value == pytest.approx(k_tau * 0.25)
    assert act.on_timeout(0.299) is None


def test_dd_loss_pattern_3_15(cfg: ControllerConfig) -> None:
    """No packet by tau_max = T - t: estimates retuned for tau_max from there."""
    act = started(cfg, "dd", ControlPacket(k=0, u_pi=(0.1, 0.2, 0.3, 0.4)))
    act.value = 0.5
    assert act.timeout == pytest.approx(0.099)
    assert act.begin_period(1, 0.2).value == 0.5
    a = act.on_timeout(0.299)
    tm = 0.099
    k_tau, d_tau = KP - 50 * tm, (0.01 + 0.5 * tm) / 0.1
    assert a is not None and a.source == "predicted"
    assert a.value == pytest.approx(pd0(0.2, 0.1, k_tau, d_tau))
    # A packet arriving after the waiting time is stored but not applied.
    assert act.on_packet(ControlPacket(k=1, u_pi=(9.0, 9.0, 9.0, 9.0)), now=0.31) is None
    assert act.stored is not None and act.stored.k == 1


def test_fallback_after_horizon(cfg: ControllerConfig) -> None:
    """Beyond H estimates the actuator holds its last action (fallback 'hold')."""
    act = started(cfg, "di", ControlPacket(k=0, u_pi=(0.1, 0.2, 0.3, 0.4)))
    for k in (1, 2, 3):
        assert act.begin_period(k, 0.2 * k).source == "predicted"
        act.on_tick(1, 0.2 * k + 0.1)
    last = act.value
    a = act.begin_period(4, 0.8)
    assert (a.source, a.value) == ("fallback", last)


@pytest.mark.parametrize(("mode", "expected"), [("zero", 0.0), ("ramp", None)])
def test_other_fallbacks(cfg: ControllerConfig, mode: str, expected: float | None) -> None:
    c = dataclasses.replace(cfg, fallback=mode, ramp_time=0.4)  # type: ignore[arg-type]
    act = started(c, "di", ControlPacket(k=-1, u_pi=(0.1,)))  # period 0's packet never came
    act.value = 1.0
    a = act.begin_period(1, 0.2)
    b = act.on_tick(1, 0.4)
    if expected is not None:
        assert a.value == b.value == expected
    else:
        assert a.value == pytest.approx(1.0) and b.value == pytest.approx(0.5)


def test_actuator_leaves_fallback_on_next_packet(cfg: ControllerConfig) -> None:
    act = started(cfg, "di", ControlPacket(k=-1, u_pi=(0.1,)))  # period 0's packet never came
    assert act.begin_period(1, 0.2).source == "fallback"
    a = act.on_packet(ControlPacket(k=1, u_pi=(0.3,)), now=0.25)
    assert a is not None and a.source == "actual"


def test_di_without_estimates_holds_until_the_packet_and_falls_back_when_it_is_missing(
    cfg: ControllerConfig,
) -> None:
    """Packets without estimates (nominal): the previous period's packet came, so the
    period is ``held`` until its packet comes (nothing is missing yet); a period that ended
    without its packet makes the next one start in the fallback."""
    act = started(cfg, "di", ControlPacket(k=0, u_pi=(0.1,)))
    act.value = 0.7
    assert act.begin_period(1, 0.2) == Action(0.7, "held")
    a = act.on_packet(ControlPacket(k=1, u_pi=(0.3,)), now=0.201)
    assert a is not None and a.source == "actual"
    assert act.begin_period(2, 0.4).source == "held"
    assert act.on_tick(1, 0.5) == Action(a.value, "held")
    assert act.begin_period(3, 0.6).source == "fallback"
    assert act.on_tick(1, 0.7).source == "fallback"


def test_remote_uses_estimates_on_lost_measurement(
    cfg: ControllerConfig, linear_plant: Plant
) -> None:
    r = RemoteController(cfg, linear_plant, "di", reference=lambda t: 0.02)
    p0 = r.on_measurement(Measurement(k=0, y=0.0, x=(0.0, 0.0)))
    pred = r.last_prediction
    assert pred is not None
    p1 = r.on_timeout(1)
    assert p1 is not None and not p1.measured
    # The estimated PI action of period 1 is the one the previous packet carried.
    assert p1.u_pi[0] == pytest.approx(p0.u_pi[1], abs=1e-15)
    assert len(p1.u_pi) == cfg.horizon + 1


def test_remote_without_prediction(cfg: ControllerConfig, linear_plant: Plant) -> None:
    r = RemoteController(cfg, linear_plant, "dd", reference=lambda t: 0.02, prediction=False)
    p0 = r.on_measurement(Measurement(k=0, y=0.005, x=(0.005, 0.0)))
    assert p0.u_pi == (pytest.approx(0.015),)
    p1 = r.on_timeout(1)  # hold-measurement: y_1 := 0.005
    assert p1 is not None
    alpha = 1 - 0.2 / 3.5
    assert p1.u_pi[0] == pytest.approx(0.015 + 0.015 - alpha * 0.015)
    skip = RemoteController(
        dataclasses.replace(cfg, lr_loss_without_prediction="skip"),
        linear_plant,
        "dd",
        reference=lambda t: 0.02,
        prediction=False,
    )
    skip.on_measurement(Measurement(k=0, y=0.0, x=(0.0, 0.0)))
    assert skip.on_timeout(1) is None
