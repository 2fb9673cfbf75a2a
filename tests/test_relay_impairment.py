"""The sans-I/O Impairer: fixed seeds, a fake clock, no sockets and no sleeping."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dualrate.network.delay import Constant, ShiftedExponential
from dualrate.network.loss import Bernoulli, GilbertElliott
from dualrate.runtime.impairment import (
    Decision,
    Impairer,
    Impairment,
    flip_bit,
    link_impairments,
)
from dualrate.scenarios import load_scenario

NT = 0.2


def drive(imp: Impairer, n: int, size: int = 40) -> list[list[Decision]]:
    """Feed ``n`` datagrams, one per sensor period, on a fake clock starting at 100 s."""
    return [imp.process(bytes(range(size)), 100.0 + k * NT) for k in range(n)]


@pytest.fixture(scope="module")
def paper():  # type: ignore[no-untyped-def]
    return load_scenario("paper")


@pytest.mark.parametrize("direction", ["lr", "rl"])
def test_losses_reproduce_the_simulators_realisation(paper, direction: str) -> None:  # type: ignore[no-untyped-def]
    imps = link_impairments(paper)
    out = drive(Impairer(imps[direction], direction, seed=9), 400)
    real = paper.realise(9, n_periods=400)
    expected = real.lr_lost if direction == "lr" else real.rl_lost
    np.testing.assert_array_equal([ds[0].lost for ds in out], expected)


def test_split_delays_keep_the_round_trip_range_and_mean(paper) -> None:  # type: ignore[no-untyped-def]
    imps = link_impairments(paper, split=0.5)
    no_loss = {d: Impairment(imps[d].delay) for d in ("lr", "rl")}
    lr = [ds[0].delay_ms for ds in drive(Impairer(no_loss["lr"], "lr", 2), 4000)]
    rl = [ds[0].delay_ms for ds in drive(Impairer(no_loss["rl"], "rl", 2), 4000)]
    a, b = np.array(lr) / 1e3, np.array(rl) / 1e3
    law = paper.network.delay  # eta 0.04, phi 0.01, max 0.08
    assert a.min() >= law.eta / 2 and a.max() <= law.max / 2
    assert b.min() >= law.eta / 2 and b.max() <= law.max / 2
    rt = a + b
    # the mean of the truncated law is eta + phi - (max-eta) e^-4 / (1 - e^-4) = 0.04926 s
    mean = law.sample(np.random.default_rng(0), 200_000).mean()
    assert_allclose(rt.mean(), mean, atol=5e-4)
    # the sum of two halved exponentials is narrower than the exponential (documented)
    assert rt.std() < 0.8 * law.sample(np.random.default_rng(0), 200_000).std()


@pytest.mark.parametrize("split", [0.0, 1.0])
def test_split_all_on_one_link_gives_the_round_trip_law(paper, split: float) -> None:  # type: ignore[no-untyped-def]
    imps = link_impairments(paper, split=split)
    d = "lr" if split == 1.0 else "rl"
    other = "rl" if d == "lr" else "lr"
    x = np.array([ds[0].delay_ms for ds in drive(Impairer(Impairment(imps[d].delay), d, 1), 3000)])
    y = [ds[0].delay_ms for ds in drive(Impairer(Impairment(imps[other].delay), other, 1), 10)]
    assert y == [0.0] * 10
    assert x.min() >= 40.0 and x.max() <= 80.0
    assert_allclose(np.median(x), 40.0 + 10.0 * np.log(2) - 0.1, atol=1.0)


@pytest.mark.parametrize("scale", [1.0, 0.1, 2.5])
def test_time_scale_scales_the_hold(scale: float) -> None:
    imp = Impairer(Impairment(ShiftedExponential(0.02, 0.005, 0.04)), "lr", 4, time_scale=scale)
    for ds in drive(imp, 50):
        d = ds[0]
        assert d.send_time is not None and d.delay_ms is not None
        assert_allclose(d.send_time - d.time, d.delay_ms / 1e3 * scale, rtol=1e-9)


def test_no_impairment_passes_everything_at_once() -> None:
    imp = Impairer(Impairment.none(), "rl", 1)
    for k, ds in enumerate(drive(imp, 20)):
        assert len(ds) == 1
        d = ds[0]
        assert (d.action, d.send_time, d.delay_ms, d.seq) == ("passed", d.time, 0.0, k)
        assert d.data == bytes(range(40))


def test_full_duplication_sends_two_copies() -> None:
    imp = Impairer(Impairment(Constant(0.01), duplicate=100.0), "lr", 1)
    for ds in drive(imp, 20):
        assert [d.copy for d in ds] == [0, 1]
        assert [d.action for d in ds] == ["delayed", "delayed+duplicated"]
        assert ds[0].data == ds[1].data


def test_duplication_rate_and_independence_from_losses() -> None:
    loss = Bernoulli(0.3, 3)
    law = ShiftedExponential(0.02, 0.005, 0.04)
    plain = drive(Impairer(Impairment(law, loss), "lr", 5), 5000)
    dup = drive(Impairer(Impairment(law, loss, duplicate=20.0), "lr", 5), 5000)
    assert [ds[0].lost for ds in plain] == [ds[0].lost for ds in dup]
    assert [ds[0].delay_ms for ds in plain] == [ds[0].delay_ms for ds in dup]
    delivered = sum(not ds[0].lost for ds in dup)
    copies = sum(len(ds) == 2 for ds in dup)
    assert_allclose(copies / delivered, 0.20, atol=0.02)  # ~3500 trials: sd 0.007


def test_corruption_flips_exactly_one_bit_at_the_stated_rate() -> None:
    imp = Impairer(Impairment(corrupt=10.0), "rl", 6)
    payload = bytes(range(40))
    n_corrupt = 0
    for ds in drive(imp, 5000):
        d = ds[0]
        diff = np.unpackbits(
            np.frombuffer(bytes(a ^ b for a, b in zip(d.data, payload, strict=True)), np.uint8)
        )
        if "corrupted" in d.action:
            n_corrupt += 1
            assert d.bit is not None and int(diff.sum()) == 1
            assert d.data == flip_bit(payload, d.bit)
        else:
            assert d.bit is None and d.data == payload
    assert_allclose(n_corrupt / 5000, 0.10, atol=0.015)  # sd 0.004


def test_an_empty_datagram_cannot_be_corrupted() -> None:
    d = Impairer(Impairment(corrupt=100.0), "lr", 1).process(b"", 0.0)[0]
    assert d.action == "passed" and d.data == b""


def test_reordered_datagram_arrives_after_its_successor(paper) -> None:  # type: ignore[no-untyped-def]
    imps = link_impairments(paper, reorder=25.0)
    imp = Impairment(imps["lr"].delay, None, reorder=25.0, reorder_gap=imps["lr"].reorder_gap)
    out = [ds[0] for ds in drive(Impairer(imp, "lr", 8), 2000)]
    held = [k for k, d in enumerate(out[:-1]) if d.action == "reordered"]
    assert_allclose(len(held) / 1999, 0.25, atol=0.03)
    overtaken = [k for k in held if out[k + 1].action != "reordered"]
    assert len(overtaken) > 300
    for k in overtaken:
        assert out[k].send_time > out[k + 1].send_time  # type: ignore[operator]
    for k in held:
        assert out[k].delay_ms >= 1e3 * imp.reorder_gap  # type: ignore[operator]


def test_gilbert_elliott_links_are_capped_at_m(paper) -> None:  # type: ignore[no-untyped-def]
    imps = link_impairments(paper, loss_model="gilbert-elliott", ge=(0.2, 0.1, 0.0, 1.0))
    assert isinstance(imps["lr"].loss, GilbertElliott)
    lost = np.array([ds[0].lost for ds in drive(Impairer(imps["lr"], "lr", 3), 3000)])
    run, longest = 0, 0
    for v in lost:
        run = run + 1 if v else 0
        longest = max(longest, run)
    assert longest == paper.config.M
    assert 0.3 < lost.mean() < 0.7


def test_a_scenarios_gilbert_elliott_link_is_the_relays_by_default(paper) -> None:  # type: ignore[no-untyped-def]
    import dataclasses

    from dualrate.network.model import NetworkModel

    ge = GilbertElliott(p=0.05, r=0.4, max_consecutive=3)
    sc = dataclasses.replace(paper, network=NetworkModel(ge, paper.network.rl, paper.network.delay))
    imps = link_impairments(sc)
    assert imps["lr"].loss == ge and imps["rl"].loss == paper.network.rl
    with pytest.raises(ValueError, match="^loss_model: the scenario's lr losses are not Bernoulli"):
        link_impairments(sc, loss_model="bernoulli")
    assert link_impairments(paper, loss_model="bernoulli")["lr"].loss == paper.network.lr


def test_same_seed_same_decisions_other_seed_others(paper) -> None:  # type: ignore[no-untyped-def]
    imp = link_impairments(paper, duplicate=10, reorder=10, corrupt=10)["lr"]
    a = [d.record() for ds in drive(Impairer(imp, "lr", 1), 300) for d in ds]
    b = [d.record() for ds in drive(Impairer(imp, "lr", 1), 300) for d in ds]
    c = [d.record() for ds in drive(Impairer(imp, "lr", 2), 300) for d in ds]
    assert a == b and a != c


def test_records_are_json_lines_with_the_fields(paper) -> None:  # type: ignore[no-untyped-def]
    imp = Impairer(link_impairments(paper)["rl"], "rl", 1)
    recs = [json.loads(json.dumps(d.record())) for ds in drive(imp, 50) for d in ds]
    assert {"time", "direction", "seq", "size", "action", "delay_ms"} <= set(recs[0])
    assert {r["action"] for r in recs} == {"lost", "delayed"}
    assert all(r["delay_ms"] is None for r in recs if r["action"] == "lost")


@pytest.mark.parametrize(
    "kw",
    [
        dict(duplicate=-1.0),
        dict(corrupt=101.0),
        dict(reorder=10.0),  # no gap
        dict(reorder=10.0, reorder_gap=float("nan")),
    ],
)
def test_bad_impairment_is_rejected(kw: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        Impairment(**kw)  # type: ignore[arg-type]


def test_bad_impairer_arguments_are_rejected() -> None:
    with pytest.raises(ValueError, match="direction"):
        Impairer(Impairment.none(), "up", 1)
    with pytest.raises(ValueError, match="time_scale"):
        Impairer(Impairment.none(), "lr", 1, time_scale=0.0)
