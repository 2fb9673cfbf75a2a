"""Output-only sensing in the runtime: the local sends the measured position and the applied
pieces, the remote runs each plant's state estimator.

In memory (``tests/inmemory.py``) the sessions through the relay's seeded impairers give
``simulate``'s output on the same realisation and the same sensor draws to round-off; one
real-process test runs ``dualrate experiment`` with an output-sensing scenario file and
replays it.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

import rt
from dualrate.commands.simulate import load_trace
from dualrate.estimation import applied_pieces
from dualrate.messages import Measurement
from dualrate.network.delay import Constant
from dualrate.network.realisation import Realisation
from dualrate.nodes import RemoteController
from dualrate.runtime import protocol as P
from dualrate.runtime.experiment import relay_lr_lost
from dualrate.runtime.fingerprint import Fingerprint
from dualrate.runtime.impairment import Impairer, link_impairments
from dualrate.runtime.plant_io import trajectory
from dualrate.runtime.remote_plants import default_wait_lr
from dualrate.runtime.remote_session import RemoteSession
from dualrate.scenarios import Scenario, load_scenario
from dualrate.sensing import Sensor, sensor_noise
from dualrate.simulate import simulate
from dualrate.strategies import get
from inmemory import KEY, Link, local_session, remote_session

QUANTUM = 1e-5  # m
NOISE = 2e-4  # m
SEED = 7


def output_scenario(kind: str = "kalman", quantum: float = QUANTUM, noise: float = NOISE):
    """The paper's scenario with a constant 40 ms round trip, sensing the output only."""
    sc = load_scenario("paper").variant(delay=Constant(0.04))
    return sc.variant(measures="output", quantum=quantum, noise_std=noise, estimator=kind)


def run_through_relay(sc: Scenario, strategy: str, duration: float, seed: int = SEED):
    """Local and remote sessions through the relay's impairers (the scenario's seeded
    losses, the round trip split in halves); the report, the link and the replay of the run:
    its own trace (lr losses from the relay's decisions) with the sensor's draws of ``seed``."""
    local, plant = local_session(sc, strategy, duration=duration, seed=seed)
    remote = remote_session(sc, strategy, wait_lr=default_wait_lr(sc.config, 0.04))
    imps = link_impairments(sc)
    link = Link(
        local, remote, plant, lr=Impairer(imps["lr"], "lr", 4), rl=Impairer(imps["rl"], "rl", 4)
    )
    report = link.run()
    trace = report.realisation()
    lr_lost = np.array([d.lost for d in link.decisions["lr"]])
    real = Realisation(lr_lost, trace.rl_lost, trace.tau)
    return report, link, real.with_noise(sensor_noise(seed, len(real)))


@pytest.mark.parametrize(
    ("strategy", "kind"),
    [("dd-np", "kalman"), *[(s, k) for s in ("dd-p", "di-p") for k in ("kalman", "difference")]],
)
def test_sessions_with_output_sensing_make_the_simulators_trajectory(
    strategy: str, kind: str
) -> None:
    """Quantised, noisy positions; with prediction the remote estimates the state from them
    and the applied pieces (DD-NP's PI uses the position as read). Against ``simulate`` on
    the run's trace and the same draws: equal to round-off."""
    sc = output_scenario(kind)
    duration = 6.0
    report, link, replay = run_through_relay(sc, strategy, duration)
    assert replay.lr_lost.any() and replay.rl_lost.any(), "the seed should lose both ways"
    sim = simulate(sc.system(), strategy, replay, duration=duration)
    y, _ = trajectory(sc.plant(), report.events, sim.t)
    assert_allclose(y, sim.y, rtol=0, atol=1e-12)  # m; the step is 0.05 m
    other = simulate(
        sc.system(),
        strategy,
        replay.with_noise(sensor_noise(SEED + 1, len(replay))),
        duration=duration,
    )
    assert np.max(np.abs(other.y - sim.y)) > 1e-6  # the draws matter: the replay is not loose


def test_measurements_carry_the_position_and_the_pieces_the_plant_saw() -> None:
    """Each measurement has an empty state, a whole number of counts, and the pieces of the
    previous period that the plant's own actuation events give."""
    sc = output_scenario()
    report, link, _ = run_through_relay(sc, "di-p", 2.0)
    tm = sc.config.timing
    sent = [P.decode(d, KEY) for d in link.sent["lr"]]
    assert [d.k for d in sent] == list(range(10))
    events = report.events
    for d in sent:
        assert d.x == () and d.y / QUANTUM == pytest.approx(round(d.y / QUANTUM), abs=1e-6)
        start = (d.k - 1) * tm.NT
        before = [u for t, u in events if t < start - 1e-12]
        log = [(0, before[-1] if before else 0.0)]
        log += [(tm.steps(t - start), u) for t, u in events if start - 1e-12 <= t < d.k * tm.NT]
        assert d.applied == applied_pieces(log), d.k


@pytest.mark.parametrize("strategy", ["nominal", "di-p"])
def test_exact_output_sensing_equals_state_sensing(strategy: str) -> None:
    """An exact sensor: the nominal loop does not use the state, and the Kalman filter on the
    perfect model estimates it exactly, so the runs equal those with state sensing."""
    exact = output_scenario("kalman", quantum=0.0, noise=0.0)
    state = load_scenario("paper").variant(delay=Constant(0.04))
    out, _, _ = run_through_relay(exact, strategy, 4.0)
    ref, _, _ = run_through_relay(state, strategy, 4.0)
    t = np.arange(4000) * exact.config.timing.t
    a, _ = trajectory(exact.plant(), out.events, t)
    b, _ = trajectory(state.plant(), ref.events, t)
    assert_allclose(a, b, rtol=0, atol=1e-12)  # m


def test_the_remote_runs_one_estimator_per_plant() -> None:
    """Two plants' measurements interleaved at one remote: each plant's packets are those of
    its own controller fed its measurements alone."""
    sc = output_scenario()
    system, strat = sc.system(), get("di-p")
    remote = RemoteSession(system, strat, KEY, wait_lr=0.08, session_id=9)
    alone = {pid: RemoteController.for_system(system, strat, plant_id=pid) for pid in (1, 2)}
    for c in alone.values():
        c.start_at_rest()
    for k in range(6):
        for pid in (1, 2):
            y = round(0.001 * k * pid / QUANTUM) * QUANTUM
            applied = ((0, 0.01 * pid * k), (40 + pid, 0.02 * k))
            m = P.Datagram.measurement(
                fingerprint=Fingerprint.of(system, strat).digest,
                plant_id=pid,
                session=50 + pid,
                seq=k,
                k=k,
                sent_at=0.0,
                y=y,
                x=(),
                u_last=0.0,
                applied=applied,
            )
            remote.receive_datagram(P.encode(m, KEY), ("local", pid), now=0.2 * k)
            ((data, _),) = remote.datagrams_to_send(0.2 * k)
            want = alone[pid].on_measurement(Measurement(k=k, y=y, x=(), applied=applied))
            # the remote's estimator runs on arrays (one formula for the period's input):
            # equal to rounding, c.a.u.
            assert_allclose(P.decode(data, KEY).u_pi, want.u_pi, rtol=0, atol=1e-12)
    rows = [st.row for st in remote.plants.values()]
    assert len(rows) == 2 and rows[0] != rows[1]


def test_a_measurement_without_what_the_remote_needs_is_refused_as_sensing() -> None:
    """A state measurement at an estimating remote, and an output one at a remote that
    needs the state, are refused (``sensing``) and counted, never passed to a controller."""
    out = RemoteSession(output_scenario().system(), get("di-p"), KEY, wait_lr=0.08, session_id=1)
    state = RemoteSession(
        load_scenario("paper").system(), get("di-p"), KEY, wait_lr=0.08, session_id=2
    )
    # the fingerprints agree (a sensor that reads both, say): only the payload lacks
    with_x = P.Datagram.measurement(
        plant_id=1,
        session=5,
        seq=0,
        k=0,
        sent_at=0.0,
        y=0.0,
        x=(0.0, 0.0),
        u_last=0.0,
        fingerprint=out.refusals.digest,
    )
    with_pieces = P.Datagram.measurement(
        fingerprint=state.refusals.digest,
        plant_id=1,
        session=5,
        seq=1,
        k=0,
        sent_at=0.0,
        y=0.0,
        x=(),
        u_last=0.0,
        applied=((0, 0.0),),
    )
    for remote, d in ((out, with_x), (state, with_pieces)):
        remote.receive_datagram(P.encode(d, KEY), ("local", 1), now=0.0)
        assert remote.datagrams_to_send(0.0) == [] and remote.plants == {}
        s = remote.stats()
        assert s["rejected"] == {"sensing": 1} and s["accepted"] == 0 and s["received"] == 1


GENUINE = P.encode(
    P.Datagram.measurement(
        fingerprint=Fingerprint.of(output_scenario().system(), get("di-p")).digest,
        plant_id=1,
        session=5,
        seq=0,
        k=0,
        sent_at=0.0,
        y=1e-5,
        x=(),
        u_last=0.1,
        applied=((0, 0.1), (40, 0.2), (100, 0.3)),
    ),
    None,
)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, len(GENUINE) - 1), st.integers(0, 255)), max_size=6))
def test_rewritten_output_measurements_never_crash_the_remote(
    edits: list[tuple[int, int]],
) -> None:
    """Insecure (no tag protects the bytes): any rewrite of the count, the pieces or the rest
    is either a measurement the estimator takes, or refused with a reason and counted (a
    rewritten fingerprint or tag is answered with a refusal)."""
    remote = RemoteSession(
        output_scenario().system(), get("di-p"), None, wait_lr=0.08, session_id=1
    )
    raw = bytearray(GENUINE)
    for i, v in edits:
        raw[i] = v
    remote.receive_datagram(bytes(raw), ("local", 1), now=0.0)
    s = remote.stats()
    assert s["received"] == 1 == s["accepted"] + sum(s["rejected"].values())
    sent = [P.decode(d, None) for d, _ in remote.datagrams_to_send(0.0)]
    assert sum(d.direction == P.CONTROL for d in sent) == s["accepted"]
    assert len(sent) == s["accepted"] + sum(d.direction == P.REFUSAL for d in sent) <= 1


def test_a_noisy_sensor_needs_a_seed() -> None:
    sc = output_scenario()
    from dualrate.runtime.local_session import LocalSession

    with pytest.raises(ValueError, match="seed"):
        LocalSession(sc.system(), get("di-p"), None, duration=1.0, session_id=1)


# -- real processes ------------------------------------------------------------------------


def experiment_output_scenario(tmp_path: Path, noise: float) -> Path:
    """The built-in ``experiment`` scenario (position-only sensing, Kalman filter) with the
    encoder's count ``QUANTUM`` and Gaussian noise ``noise`` added."""
    import re
    from importlib import resources

    text = (resources.files("dualrate.scenarios") / "experiment.toml").read_text()
    sensor = (
        f'[sensor]\nmeasures = "output"\nquantum = {QUANTUM}\nnoise_std = {noise}\n\n'
        '[estimator]\nkind = "kalman"\n\n'
    )
    text, n = re.subn(r"\[sensor\]\n.*?(?=\[reference\]\n)", sensor, text, count=1, flags=re.S)
    assert n == 1
    path = tmp_path / "output.toml"
    path.write_text(text)
    return path


@rt.realtime
def test_experiment_with_output_sensing_is_replayed_by_simulate(tmp_path: Path) -> None:
    """``dualrate experiment --strategy di-p`` with an output-sensing scenario (quantised,
    noisy, Kalman filter), then ``simulate``'s replay of the DI-P run's own trace with the
    sensor's draws of the same seed.

    The local's log holds the positions it sent: each is the sensor's reading, with the
    draw of its period, of the plant's output at the sample, which the wall clock takes
    after ``k NT`` by the run's lateness; so it is within a count plus the fastest motion
    times the worst lateness of the reading at ``k NT``. The output agrees with the replay
    as in ``test_runtime_loopback.py``'s parity test: within 1 % of the step per
    millisecond of the worst lateness in scenario time, and never above 1 %.
    """
    noise, seed, duration, scale = 2e-4, 5, 6.0, 0.5
    scenario = experiment_output_scenario(tmp_path, noise)
    out = tmp_path / "exp"
    res = rt.run(
        [
            "experiment",
            "--scenario",
            str(scenario),
            "--strategy",
            "di-p",
            "--duration",
            str(duration),
            "--time-scale",
            str(scale),
            "--seed",
            str(seed),
            "--out",
            str(out),
        ],
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    run = out / "di-p"
    sc = load_scenario(str(scenario))
    tm = sc.config.timing
    n_periods = math.ceil(tm.steps(duration) / tm.steps_per_period)
    trace = Realisation.read_csv(run / "trace.csv")
    lr = relay_lr_lost(run / "relay.jsonl")
    lr_lost = np.array([lr.get(k, False) for k in range(len(trace))])
    Realisation(lr_lost, trace.rl_lost, trace.tau).write_csv(tmp_path / "merged.csv")
    z = sensor_noise(seed, n_periods)
    replay = load_trace(str(tmp_path / "merged.csv"), sc, n_periods).with_noise(z)
    sim = simulate(sc.system(), "di-p", replay, duration=duration)
    fine = np.loadtxt(run / "fine.csv", delimiter=",", skiprows=1)
    y_rt = fine[:, 2]
    assert len(y_rt) == len(sim.y)
    local = json.loads((run / "local.json").read_text())
    worst_ms = local["lateness_ms"]["max"] / scale
    # the positions sent: the sensor's readings with this seed's draws
    with open(run / "log.csv", newline="") as f:
        sent = np.array([float(r["y"]) for r in csv.DictReader(f)])
    at_kNT = y_rt[:: tm.steps_per_period][: len(sent)]
    want = Sensor("output", QUANTUM, noise).measure(at_kNT, z[: len(sent)])
    speed = float(np.max(np.abs(np.diff(y_rt)))) / tm.t  # m/s
    assert np.max(np.abs(sent - want)) <= QUANTUM + speed * worst_ms * 1e-3 + 1e-12
    err = float(np.max(np.abs(y_rt - sim.y)))
    bar = 0.01 * 0.05 * max(1.0, worst_ms)
    print(f"output parity: max |y_runtime - y_simulate| = {err:.3g} m (lateness {worst_ms:.3g} ms)")
    assert err <= bar, f"max |y_runtime - y_simulate| = {err:.3g} m > {bar:.3g} m"
    remote = json.loads((run / "remote.json").read_text())
    assert (local["sensing"], remote["sensing"], remote["estimator"]) == ("output",) * 2 + (
        "kalman",
    )
