"""Runtime pieces without sockets or the wall clock: keys, receive path, plant, remote session."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dualrate.errors import InputError
from dualrate.runtime.blackchannel import BlackChannel, Rejected
from dualrate.runtime.clock import ScaledClock
from dualrate.runtime.fingerprint import Fingerprint
from dualrate.runtime.keys import load_key, write_key
from dualrate.runtime.netaddr import parse_addr
from dualrate.runtime.plant_io import SimulatedPlant, trajectory
from dualrate.runtime.protocol import (
    CONTROL,
    MEASUREMENT,
    REFUSAL,
    REFUSE_OWNED,
    Datagram,
    decode,
    encode,
)
from dualrate.runtime.remote_session import RemoteSession
from dualrate.scenarios import load_scenario
from dualrate.strategies import get

KEY = bytes(range(32))


# -- keys ------------------------------------------------------------------------------


def test_key_file_raw_and_hex_give_the_same_key(tmp_path) -> None:
    (tmp_path / "raw").write_bytes(KEY)
    (tmp_path / "hex").write_text(KEY.hex() + "\n")
    assert load_key(tmp_path / "raw") == KEY
    assert load_key(tmp_path / "hex") == KEY


@pytest.mark.parametrize("content", [b"", b"short", KEY[:31], b"zz" * 32])
def test_bad_key_file_is_an_input_error(tmp_path, content: bytes) -> None:
    (tmp_path / "k").write_bytes(content)
    with pytest.raises(InputError, match="--key-file"):
        load_key(tmp_path / "k")


def test_missing_key_file_is_an_input_error(tmp_path) -> None:
    with pytest.raises(InputError, match="--key-file"):
        load_key(tmp_path / "absent")


def test_written_key_round_trips_and_is_private(tmp_path) -> None:
    key = write_key(tmp_path / "k")
    assert load_key(tmp_path / "k") == key
    assert (tmp_path / "k").stat().st_mode & 0o077 == 0


# -- addresses, clock ------------------------------------------------------------------


@pytest.mark.parametrize(
    "text", ["nonsense", "127.0.0.1", ":80", "127.0.0.1:http", "1.2.3.4:70000"]
)
def test_bad_address_is_an_input_error(text: str) -> None:
    with pytest.raises(InputError, match="--remote: address"):
        parse_addr(text, "--remote")


def test_scaled_clock_maps_scenario_time_both_ways() -> None:
    wall = [10.0]
    c = ScaledClock(0.25, start=10.0, mono=lambda: wall[0])
    wall[0] = 10.5
    assert_allclose(c.now(), 2.0, rtol=1e-12)
    assert_allclose(c.deadline(c.now()), 10.5, rtol=1e-12)
    assert_allclose(c.to_scenario(11.0), 4.0, rtol=1e-12)


# -- receive path ----------------------------------------------------------------------


def _control(plant_id: int = 1, k: int = 0) -> Datagram:
    return Datagram.control(
        plant_id=plant_id, session=9, seq=0, k=k, sent_at=0.0, u_pi=(0.1, 0.2), measured=True
    )


def test_receive_path_counts_each_refusal_by_reason() -> None:
    rx = BlackChannel(KEY, CONTROL, plant_id=1)
    good = encode(_control(), KEY)
    assert rx.accept(good).k == 0
    for bad in (
        good[:-1] + bytes([good[-1] ^ 1]),  # tag
        encode(_control(), None),  # insecure packet on a keyed link
        encode(_control(plant_id=2), KEY),  # another plant's packet
        b"\x00" * 10,  # size
    ):
        with pytest.raises(Rejected):
            rx.accept(bad)
    assert rx.stats.accepted == 1 and rx.stats.received == 5
    assert rx.stats.rejected == {"tag": 1, "insecure": 1, "plant": 1, "size": 1}


# -- simulated plant -------------------------------------------------------------------


def test_simulated_plant_is_exact_over_irregular_intervals() -> None:
    sc = load_scenario("paper")
    plant = sc.plant()
    rng = np.random.default_rng(3)
    times = np.cumsum(rng.uniform(0.001, 0.15, 40))
    us = rng.uniform(-0.5, 0.5, 40)
    sim = SimulatedPlant(plant)
    x = np.zeros(plant.order)
    t_prev, u_prev = 0.0, 0.0
    for t, u in zip(times, us, strict=True):
        sim.write(float(u), float(t))
        d = plant.discretise(float(t - t_prev))  # python-control's ZOH, the reference
        x = d.step(x, float(plant.actuate(u_prev)))
        t_prev, u_prev = float(t), float(u)
    y, xs = sim.read(float(times[-1]))
    # the plant rounds each interval to the nanosecond: relative errors of order 1e-8 remain
    assert_allclose(xs, x, rtol=1e-7, atol=1e-12)


def test_trajectory_rebuilds_what_the_plant_did() -> None:
    sc = load_scenario("experiment")  # with the dead zone
    plant = sc.plant()
    sim = SimulatedPlant(plant)
    events = [(0.0, 0.3), (0.1037, -0.2), (0.25, 0.05), (0.4, 0.5)]
    for t, u in events:
        sim.write(u, t)
    y_end = sim.read(0.6)[0]
    y, u = trajectory(plant, events, [0.0, 0.1037, 0.3, 0.6])
    assert_allclose(y[-1], y_end, rtol=1e-12)
    assert u.tolist() == [0.3, -0.2, 0.05, 0.5]


# -- remote session (explicit arrival times) --------------------------------------------


def _remote(strategy: str = "di-p") -> RemoteSession:
    sc = load_scenario("paper")
    return RemoteSession(sc.system(), get(strategy), KEY, wait_lr=0.08, session_id=500)


def _meas(k: int, plant_id: int = 5, session: int = 77, strategy: str = "di-p") -> bytes:
    sc = load_scenario("paper")
    d = Datagram.measurement(
        fingerprint=Fingerprint.of(sc.system(), get(strategy)).digest,
        plant_id=plant_id,
        session=session,
        seq=k,
        k=k,
        sent_at=0.0,
        y=0.001 * k,
        x=(0.001 * k, 0.0),
        u_last=0.0,
    )
    return encode(d, KEY)


def test_remote_answers_at_once_to_the_sender() -> None:
    srv = _remote()
    srv.receive_datagram(_meas(0), ("127.0.0.1", 4000), now=100.0)
    sent = srv.datagrams_to_send(100.0)
    assert len(sent) == 1 and srv.datagrams_to_send(100.0) == []
    data, addr = sent[0]
    d = decode(data, KEY)
    assert (d.direction, d.plant_id, d.k, d.measured) == (CONTROL, 5, 0, True)
    assert (addr, d.session, d.sent_at) == (("127.0.0.1", 4000), 500, 100.0)
    assert len(d.u_pi) == srv.config.horizon + 1


def test_remote_sends_the_estimated_packet_when_the_wait_expires() -> None:
    srv = _remote()
    srv.receive_datagram(_meas(0), ("127.0.0.1", 4000), now=100.0)
    srv.datagrams_to_send(100.0)
    deadline = srv.get_timer()
    assert deadline is not None
    assert_allclose(deadline, 100.0 + srv.period + srv.wait, rtol=1e-12)
    srv.handle_timer(deadline - 1e-6)  # not yet
    assert srv.datagrams_to_send(deadline) == []
    srv.handle_timer(deadline)
    ((data, _),) = srv.datagrams_to_send(deadline)
    d = decode(data, KEY)
    assert (d.k, d.measured) == (1, False)
    # the measurement of period 1 arriving after that is late: no second answer
    srv.receive_datagram(_meas(1), ("127.0.0.1", 4000), now=deadline + 0.01)
    assert srv.datagrams_to_send(deadline + 0.01) == []
    assert srv.plants[(5, 77)].stale == 1 and srv.channel.stats.rejected == {"late": 1}


def test_remote_keeps_plants_apart_and_follows_a_restart() -> None:
    """Plant 1's local restarts (a newer session) after 10 NT of silence: it is not live any
    more, so the new session takes the plant over; the old one is then refused and told."""
    srv = _remote()
    srv.receive_datagram(_meas(0, plant_id=1), ("127.0.0.1", 4001), now=0.0)
    srv.receive_datagram(_meas(0, plant_id=2), ("127.0.0.1", 4002), now=0.0)
    srv.receive_datagram(_meas(0, plant_id=1, session=78), ("127.0.0.1", 4003), now=2.0)
    assert sorted(srv.plants) == [(1, 78), (2, 77)]  # plant 1 restarted: session 77 dropped
    sent = srv.datagrams_to_send(2.0)
    assert [a for _, a in sent] == [("127.0.0.1", p) for p in (4001, 4002, 4003)]
    srv.receive_datagram(_meas(1, plant_id=1), ("127.0.0.1", 4001), now=2.2)
    ((data, addr),) = srv.datagrams_to_send(2.2)
    d = decode(data, KEY)
    assert d.refusal is not None and addr == ("127.0.0.1", 4001)
    assert (d.direction, d.refusal.reason, d.refusal.session) == (REFUSAL, REFUSE_OWNED, 77)
    assert srv.channel.stats.rejected == {"old-session": 1} and srv.counts["replaced"] == 1


def test_a_second_session_on_a_live_plant_id_is_refused_not_obeyed() -> None:
    """Session 78 arrives while session 77's last measurement is 1 NT old: 78 gets a refusal
    (``owned``), 77 keeps its controller and its answers."""
    srv = _remote()
    srv.receive_datagram(_meas(0, plant_id=1), ("127.0.0.1", 4001), now=0.0)
    srv.receive_datagram(_meas(0, plant_id=1, session=78), ("127.0.0.1", 4003), now=0.2)
    ctrl, refusal = srv.datagrams_to_send(0.2)
    assert [ctrl[1], refusal[1]] == [("127.0.0.1", 4001), ("127.0.0.1", 4003)]
    r = decode(refusal[0], KEY).refusal
    assert r is not None and (r.reason, r.session) == (REFUSE_OWNED, 78)
    srv.receive_datagram(_meas(1, plant_id=1), ("127.0.0.1", 4001), now=0.2)
    ((data, addr),) = srv.datagrams_to_send(0.2)
    assert decode(data, KEY).direction == CONTROL and addr == ("127.0.0.1", 4001)
    assert list(srv.plants) == [(1, 77)] and srv.channel.stats.rejected == {"owned": 1}
    assert srv.stats()["refused"] == {"mismatch": 0, "owned": 1}


def test_remote_forgets_a_plant_silent_for_30_s() -> None:
    srv = _remote()
    srv.receive_datagram(_meas(0, plant_id=1), ("127.0.0.1", 4001), now=0.0)
    while (t := srv.get_timer()) is not None:  # 25 silent periods, then no more timers
        srv.handle_timer(t)
    assert srv.plants and srv.counts["timeouts"] == 25
    srv.receive_datagram(_meas(0, plant_id=2), ("127.0.0.1", 4002), now=31.0)
    assert list(srv.plants) == [(2, 77)] and srv.counts["expired"] == 1


def test_remote_packets_equal_the_sans_io_controller() -> None:
    """The session adds the protocol only: its packets are the RemoteController's."""
    from dualrate.messages import Measurement
    from dualrate.nodes import RemoteController

    sc = load_scenario("paper")
    srv = _remote("dd-p")
    ref = RemoteController(sc.config, sc.model, "dd", sc.reference, prediction=True)
    ref.on_measurement(Measurement(k=-1, y=0.0, x=(0.0, 0.0)))
    for k in range(5):
        srv.receive_datagram(_meas(k, strategy="dd-p"), ("127.0.0.1", 4000), now=0.2 * k)
        want = ref.on_measurement(Measurement(k=k, y=0.001 * k, x=(0.001 * k, 0.0)))
        ((data, _),) = srv.datagrams_to_send(0.2 * k)
        assert decode(data, KEY).u_pi == want.u_pi


def test_measurement_direction_is_expected_at_the_remote() -> None:
    srv = _remote()
    srv.receive_datagram(encode(_control(), KEY), ("127.0.0.1", 4000), now=0.0)
    assert srv.datagrams_to_send(0.0) == [] and srv.channel.stats.rejected == {"direction": 1}
    assert srv.channel.expect_direction == MEASUREMENT


def test_a_key_readable_by_others_is_warned_about_once(tmp_path, capsys) -> None:
    path = tmp_path / "k"
    key = write_key(path)
    path.chmod(0o640)
    assert load_key(path) == key
    assert capsys.readouterr().err == (
        f"WARNING: key file {path} is readable by others (mode 0640); chmod 600 {path}\n"
    )
    path.chmod(0o600)
    load_key(path)
    assert capsys.readouterr().err == ""


def test_write_key_refuses_an_existing_file_unless_forced(tmp_path) -> None:
    path = tmp_path / "k"
    path.write_text("mine")
    path.chmod(0o644)
    with pytest.raises(FileExistsError):
        write_key(path)
    assert path.read_text() == "mine"
    key = write_key(path, force=True)
    assert load_key(path) == key and path.stat().st_mode & 0o777 == 0o600
