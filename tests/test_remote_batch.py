"""The remote answers a batch of datagrams as it answers them one by one, and as each plant's
own :class:`~dualrate.nodes.RemoteController` would: generated plants, measurements, losses,
late arrivals and batch boundaries, over every sensing, estimator and strategy."""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from dualrate.messages import Measurement
from dualrate.nodes import RemoteController
from dualrate.runtime import protocol as P
from dualrate.runtime.fingerprint import Fingerprint
from dualrate.runtime.remote_session import RemoteSession
from dualrate.scenarios import load_scenario
from dualrate.strategies import STRATEGIES, get
from dualrate.system import System

KEY = bytes(range(32))
WAIT = 0.08
ESTIMATORS = ("state", "kalman", "difference")
TOL = 1e-12  # c.a.u.: the array formulas against the scalar ones, rounding only


@cache
def system(estimator: str) -> System:
    """The experiment scenario with state sensing, or output sensing and ``estimator``."""
    sc = load_scenario("experiment")
    if estimator == "state":
        return sc.variant(measures="state").system()
    return sc.variant(estimator=estimator).system()


def arrivals(sys_: System, seed: int, strategy: str) -> list[tuple[float, bytes, Any, Measurement]]:
    """Measurements of 1-6 plants over 4-12 periods, each lost with probability 0.3 and
    delayed by up to 1.5 times the waiting time, sorted by arrival; they carry the
    fingerprint of ``strategy``'s loop."""
    fingerprint = Fingerprint.of(sys_, get(strategy)).digest
    rng = np.random.default_rng(seed)
    LN = sys_.config.timing.steps_per_period
    NT = sys_.config.timing.NT
    out = []
    for pid in range(1, int(rng.integers(1, 7)) + 1):
        phase = float(rng.uniform(0, NT))
        for k in range(int(rng.integers(4, 13))):
            if rng.random() < 0.3:
                continue
            n = np.sort(rng.choice(np.arange(1, LN), size=int(rng.integers(0, 4)), replace=False))
            u = rng.normal(0, 0.3, len(n) + 1)
            applied = tuple((int(a), float(v)) for a, v in zip([0, *n], u, strict=True))
            m = Measurement(
                k=k,
                y=float(rng.normal(0, 0.02)),
                x=tuple(rng.normal(0, 0.02, 2)) if sys_.sensor.measures == "state" else (),
                u_last=float(rng.normal(0, 0.3)),
                plant_id=pid,
                applied=applied if sys_.sensor.measures == "output" else (),
            )
            d = P.Datagram.measurement(
                plant_id=pid, session=40 + pid, seq=k, k=k, sent_at=0.0, y=m.y, x=m.x,
                u_last=m.u_last, applied=m.applied, fingerprint=fingerprint,
            )  # fmt: skip
            t = 10.0 + phase + k * NT + float(rng.uniform(0, 1.5 * WAIT))
            out.append((t, P.encode(d, KEY), ("local", pid), m))
    out.sort(key=lambda a: a[0])
    return out


def drive(remote: RemoteSession, items: list, cuts: list[int], batched: bool) -> list[P.Datagram]:
    """Feed ``items`` in the batches between ``cuts``, the expired waiting times before each
    batch; returns the control packets sent, in order."""
    sent = []
    bounds = [0, *cuts, len(items)]
    for lo, hi in zip(bounds, bounds[1:], strict=False):
        batch = items[lo:hi]
        if not batch:
            continue
        while (t := remote.get_timer()) is not None and t <= batch[0][0]:
            remote.handle_timer(t)
            sent += remote.datagrams_to_send(t)
        now = batch[-1][0]
        if batched:
            remote.receive_datagrams([(b, a) for _, b, a, _ in batch], now)
        else:
            for _, b, a, _ in batch:
                remote.receive_datagram(b, a, now)
        sent += remote.datagrams_to_send(now)
    return [P.decode(d, KEY) for d, _ in sent]


def sessions(sys_: System, strategy: str) -> tuple[RemoteSession, RemoteSession]:
    def one() -> RemoteSession:
        return RemoteSession(sys_, get(strategy), KEY, wait_lr=WAIT, session_id=9)

    return one(), one()


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    estimator=st.sampled_from(ESTIMATORS),
    strategy=st.sampled_from(sorted(STRATEGIES)),
    data=st.data(),
)
def test_a_batch_is_answered_as_its_datagrams_one_by_one(
    seed: int, estimator: str, strategy: str, data: st.DataObject
) -> None:
    sys_ = system(estimator)
    items = arrivals(sys_, seed, strategy)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(items)), max_size=len(items) // 2)))
    a, b = sessions(sys_, strategy)
    one_by_one = drive(a, items, cuts, batched=False)
    batched = drive(b, items, cuts, batched=True)
    assert [(d.plant_id, d.k, d.measured, d.seq) for d in batched] == [
        (d.plant_id, d.k, d.measured, d.seq) for d in one_by_one
    ]
    for x, y in zip(batched, one_by_one, strict=True):
        assert_allclose(x.u_pi, y.u_pi, rtol=0, atol=TOL)
    assert a.stats() == b.stats()


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    estimator=st.sampled_from(ESTIMATORS),
    strategy=st.sampled_from(sorted(STRATEGIES)),
    data=st.data(),
)
def test_a_batch_is_answered_as_each_plants_own_controller(
    seed: int, estimator: str, strategy: str, data: st.DataObject
) -> None:
    """Each plant's packets, in order, are those of a :class:`RemoteController` fed that
    plant's measurements and, where the remote sent an estimated packet or skipped a
    period, its timeouts."""
    sys_ = system(estimator)
    items = arrivals(sys_, seed, strategy)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(items)), max_size=len(items) // 2)))
    remote, _ = sessions(sys_, strategy)
    sent = drive(remote, items, cuts, batched=True)
    meas = {(m.plant_id, m.k): m for *_, m in items}
    alone: dict[int, tuple[RemoteController, int]] = {}
    for d in sent:
        if d.plant_id not in alone:
            c = RemoteController.for_system(sys_, get(strategy), plant_id=d.plant_id)
            c.start_at_rest(d.k)
            alone[d.plant_id] = (c, d.k)
        c, k_next = alone[d.plant_id]
        for k in range(k_next, d.k):  # periods handled without a packet sent
            c.on_timeout(k)
        want = c.on_measurement(meas[(d.plant_id, d.k)]) if d.measured else c.on_timeout(d.k)
        assert want is not None and want.measured == d.measured
        assert_allclose(d.u_pi, want.u_pi, rtol=0, atol=TOL)
        alone[d.plant_id] = (c, d.k + 1)
    assert len(sent) == remote.counts["sent_rl"]


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_the_generated_sets_exercise_losses_late_arrivals_and_catch_up(estimator: str) -> None:
    """The generator makes what the equality tests must cover: estimated packets, stale
    measurements, and measurements answered after periods whose timeout had not fired."""
    sys_ = system(estimator)
    counts: dict[str, int] = {"timeouts": 0, "stale_lr": 0, "catch_up": 0}
    for seed in range(40):
        items = arrivals(sys_, seed, "di-p")
        remote, _ = sessions(sys_, "di-p")
        sent = drive(remote, items, list(range(0, len(items), 3)), batched=True)
        counts["timeouts"] += remote.counts["timeouts"]
        counts["stale_lr"] += remote.counts["stale_lr"]
        last: dict[int, int] = {}
        for d in sent:
            counts["catch_up"] += d.plant_id in last and d.k > last[d.plant_id] + 1
            last[d.plant_id] = d.k
    assert all(v > 0 for v in counts.values()), counts


@given(
    plant_id=st.integers(0, 2**32 - 1),
    seq=st.integers(0, 2**32 - 1),
    k=st.integers(-(2**31), 2**31 - 1),
    sent_at=st.floats(allow_nan=False, allow_infinity=False),
    u_pi=st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=64),
    measured=st.booleans(),
    key=st.sampled_from([KEY, None]),
)
def test_the_remotes_encoder_gives_the_bytes_of_encode(
    plant_id: int, seq: int, k: int, sent_at: float, u_pi: list, measured: bool, key: Any
) -> None:
    fields = dict(plant_id=plant_id, session=7, seq=seq, k=k, sent_at=sent_at, measured=measured)
    want = P.encode(P.Datagram.control(**fields, u_pi=tuple(u_pi)), key)
    assert P.encode_control(**fields, u_pi=tuple(u_pi), key=key) == want


@pytest.mark.parametrize("adaptive", [False, True])
def test_the_window_keeps_reads_apart_and_adapts_to_a_busy_remote(
    monkeypatch: pytest.MonkeyPatch, adaptive: bool
) -> None:
    """A datagram waiting within a window of the last read is read at the window's end, with
    the datagrams that arrive meanwhile (sent here from inside the wait, so no clock
    decides): one batch. With ``adaptive``, only a read that found ``BUSY`` or more waiting
    makes the next one wait. The datagrams of each read are sent from the server's ``stop``
    check, right after the read before (well within the window of 5 s)."""
    import socket

    from dualrate.runtime import remote as remote_module
    from dualrate.runtime.remote import BUSY, RemoteServer

    sys_ = system("state")
    fingerprint = Fingerprint.of(sys_, get("di-p")).digest

    def measurement(pid: int, k: int) -> bytes:
        d = P.Datagram.measurement(
            plant_id=pid, session=40 + pid, seq=k, k=k, sent_at=0.0, y=0.0, x=(0.0, 0.0),
            u_last=0.0, fingerprint=fingerprint,
        )  # fmt: skip
        return P.encode(d, KEY)

    # The reads: plant 1 alone; BUSY plants at once; plant 1 with BUSY more plants, these
    # sent from inside the wait before that read; plant 1 alone.
    late = [measurement(p, 0) for p in range(BUSY + 2, 2 * BUSY + 2)]
    phases = [
        [measurement(1, 0)],
        [measurement(p, 0) for p in range(2, BUSY + 2)],
        [measurement(1, 1)],
        [measurement(1, 2)],
    ]
    bounds = np.cumsum([len(p) for p in phases]).tolist()  # datagrams read after each read
    bounds[2:] = [b + len(late) for b in bounds[2:]]
    server_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server_sock.bind(("127.0.0.1", 0))
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    addr = server_sock.getsockname()
    session = RemoteSession(sys_, get("di-p"), KEY, wait_lr=WAIT, session_id=9)
    server = RemoteServer(session, server_sock, window=5.0, adaptive=adaptive)
    windows: list[tuple[int, float]] = []  # (datagrams read before, seconds)

    def wait(seconds: float) -> None:
        windows.append((server.read, seconds))
        if server.read == bounds[1]:  # plant 1's second measurement is waiting
            for data in late:
                client.sendto(data, addr)

    monkeypatch.setattr(remote_module.time, "sleep", wait)
    sent = [0]

    def stop() -> bool:
        if sent[0] < len(phases) and server.read == ([0, *bounds])[sent[0]]:
            for data in phases[sent[0]]:
                client.sendto(data, addr)
            sent[0] += 1
        return server.read >= bounds[-1]

    try:
        server.run(stop, max_wall=30.0)
    finally:
        server_sock.close()
    client.settimeout(5.0)
    answers = [P.decode(client.recv(P.MAX_SIZE), KEY) for _ in range(bounds[-1])]
    client.close()
    assert all(d.measured for d in answers)
    assert sorted(d.plant_id for d in answers) == [1, 1, 1, *range(2, 2 * BUSY + 2)]
    # With a fixed window every read but the first waited; with an adaptive one, the reads
    # after the two busy ones. The third read has plant 1's measurement and the late ones.
    want = [0, 1, 2] if not adaptive else [1, 2]
    assert [bounds.index(r) for r, _ in windows] == want
    assert all(0 < s < 5.0 for _, s in windows)  # the window's rest, from the last read
    assert (server.batches, server.read) == (len(phases), bounds[-1])
    assert server.stats()["batches"]["windowed"] == len(want)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:
        with pytest.raises(ValueError, match="^window: must be non-negative"):
            RemoteServer(session, other, window=-1.0)
